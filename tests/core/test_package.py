"""The package as a user installs it: a wheel, used from outside a checkout."""

from __future__ import annotations

import mtsearch.cli as cli


def test_reproduce_outside_a_checkout_is_one_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr("mtsearch.checkout.REPO_ROOT", tmp_path)
    code = cli.main(["reproduce", "--profile", "quick", "--not-a-flag"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "needs a clone of the mtsearch repository" in err
    assert not any(tmp_path.iterdir())  # no results/ begun where there is no checkout
