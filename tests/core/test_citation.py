from pathlib import Path

import yaml

from mtsearch.citation import main, validate

ROOT = Path(__file__).resolve().parents[2]


def test_repository_citation_is_valid_and_names_the_paper():
    data = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert validate(data) == []
    ref = data["preferred-citation"]
    assert ref["type"] == "article"
    assert [a["family-names"] for a in ref["authors"]] == ["Wang", "Fang"]
    assert "action preference selection strategy" in ref["title"]


def test_validator_reports_each_problem(tmp_path):
    bad = {"cff-version": "1.1.0", "title": "x", "authors": [], "preferred-citation": {"type": "x"}}
    problems = validate(bad)
    assert any(p.startswith("message") for p in problems)
    assert any(p.startswith("cff-version") for p in problems)
    assert any("root.authors" in p for p in problems)
    assert any("preferred-citation.title" in p for p in problems)
    assert any("preferred-citation.type" in p for p in problems)
    path = tmp_path / "CITATION.cff"
    path.write_text("cff-version: [unclosed")
    assert main([str(path)]) == 1
