# Every target builds .venv from environment/ first, so a fresh clone needs only Python 3.11.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PROFILE ?= paper
SECTION ?= all
WORKERS ?= 2
ALGOS ?=
DEVICE ?= cpu

.PHONY: test reproduce bench gpu-check lab lint clean-venv

# requirements-dev.txt includes requirements.txt; pyproject.toml for the editable install's metadata.
$(STAMP): environment/requirements.txt environment/requirements-dev.txt \
		environment/requirements-nodeps.txt pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found; mtsearch needs Python 3.11 (set PYTHON=...)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -r environment/requirements-dev.txt
	$(PY) -m pip install --quiet --no-deps -r environment/requirements-nodeps.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(PY) -m mtsearch.citation CITATION.cff

test: lint
	$(PY) -m pytest -q

reproduce: $(STAMP)
	$(PY) -m mtsearch reproduce --profile $(PROFILE) --section $(SECTION) --workers $(WORKERS) \
		$(if $(ALGOS),--algos $(ALGOS))

bench: $(STAMP)
	$(PY) -m mtsearch.bench --device $(DEVICE)

# QMIX, MAPPO and REINFORCE on cuda beside the CPU, results checked against the CPU's.
gpu-check: $(STAMP)
	$(PY) -m mtsearch.bench.gpu_check

lab: $(STAMP)
	$(VENV)/bin/jupyter lab notebooks/

clean-venv:
	rm -rf $(VENV)
