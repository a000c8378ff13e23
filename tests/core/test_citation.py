import json
from pathlib import Path

import pytest

from mtsearch import citation
from mtsearch.citation import load, main, validate

ROOT = Path(__file__).resolve().parents[2]


def test_repository_citation_is_valid_and_names_the_paper():
    data = load(ROOT / "CITATION.cff")
    assert validate(data) == []
    assert main([str(ROOT / "CITATION.cff")]) == 0
    ref = data["preferred-citation"]
    assert ref["type"] == "article"
    assert [a["family-names"] for a in ref["authors"]] == ["Wang", "Fang"]
    assert "action preference selection strategy" in ref["title"]


def test_the_schema_is_the_official_cff_1_2_0_schema():
    schema = citation.schema()
    assert schema["$id"] == "https://citation-file-format.github.io/1.2.0/schema.json"
    assert schema["required"] == ["authors", "cff-version", "message", "title"]
    assert len(schema["definitions"]) > 20 and "license-enum" in schema["definitions"]


def broken(tmp_path, edit) -> Path:
    """A copy of the repository's CITATION.cff with one edit."""
    data = load(ROOT / "CITATION.cff")
    edit(data)
    path = tmp_path / "CITATION.cff"
    path.write_text(json.dumps(data))  # JSON is YAML
    return path


@pytest.mark.parametrize(
    "edit, line",
    [
        (lambda d: d.update({"date-released": "13/12/2026"}), "date-released: '13/12/2026'"),
        (lambda d: d.update({"date-released": "2026-02-30"}), "date-released: '2026-02-30'"),
        (lambda d: d.pop("authors"), "authors: required"),
        (lambda d: d.update({"cff-version": "1.1.0"}), "cff-version: '1.1.0'"),
        (lambda d: d.update({"colour": "red"}), "colour: not a CFF 1.2.0 key"),
        (
            lambda d: d["preferred-citation"].update(type="paper"),
            "preferred-citation.type: 'paper'",
        ),
        (
            lambda d: d["preferred-citation"]["authors"][1].update({"given-names": 3}),
            "preferred-citation.authors[1].given-names: 3 is not of type 'string'",
        ),
    ],
)
def test_a_bad_field_is_one_line_naming_it(tmp_path, capsys, edit, line):
    path = broken(tmp_path, edit)
    assert main([str(path)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"{path}: {line}"), err


def test_dates_are_checked_as_written_not_as_yaml_dates(tmp_path):
    path = tmp_path / "CITATION.cff"
    path.write_text((ROOT / "CITATION.cff").read_text().replace("2026-12-13", "2026-12-1"))
    assert [p.split(":")[0] for p in validate(load(path))] == ["date-released"]


def test_unreadable_yaml_is_one_line(tmp_path, capsys):
    path = tmp_path / "CITATION.cff"
    path.write_text("cff-version: [unclosed")
    assert main([str(path)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"{path}: cannot be read as YAML")
