"""Every stored run's spec, read back through today's configs, still hashes to its file name:
new config fields (the readings of SPEC §2.1) must leave the keys of stored runs unchanged."""

import json
from pathlib import Path

import pytest

from mtsearch.runs import RunSpec

RUNS = Path(__file__).resolve().parents[2] / "results" / "runs"
STORED = sorted(RUNS.glob("*.json"))


def test_the_store_holds_runs():
    assert len(STORED) > 100


@pytest.mark.parametrize("path", STORED, ids=[p.stem for p in STORED])
def test_stored_spec_hashes_to_its_file(path):
    record = json.loads(path.read_text())
    spec = RunSpec.from_dict(record["spec"])
    assert spec.name == path.stem == record["name"]
    assert spec.to_dict() == record["spec"]
