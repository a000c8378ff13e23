"""SPEC §6 applied to the committed results/: every banded value of Tables 2-5 and every claim.

A check passes when the paper's value lies in our band (or our data agree with the paper's
ordering), fails otherwise, and is a strict expected failure when results/deviations.json
records the deviation, so it flips to a failure once results move back into the band.
Without paper-profile results for a section its checks skip, saying so. Figs 13-14's
trajectory claims are scored in results/5.3/metrics.json and REPORT.md, not banded here.
$MTSEARCH_RESULTS_DIR points the checks at another results folder (the tests of this file).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from mtsearch.checkout import REPO_ROOT
from mtsearch.experiments.bands import (
    CANNOT_JUDGE,
    REPRODUCED,
    load_deviations,
    load_section_metrics,
)
from mtsearch.experiments.deviations import banded_checks
from mtsearch.paper import load_paper

RESULTS = Path(os.environ.get("MTSEARCH_RESULTS_DIR") or REPO_ROOT / "results")
PAPER = load_paper()
CELLS = load_section_metrics(RESULTS, "paper")
DEVIATIONS = load_deviations(RESULTS / "deviations.json")
# Our claim on the heuristic references (issue 6) is banded like the paper's own claims.
CHECKS = banded_checks(PAPER, RESULTS)


def _param(check):
    marks = []
    if check.id in DEVIATIONS:
        reason = DEVIATIONS[check.id]["reason"]
        marks.append(pytest.mark.xfail(strict=True, reason=f"recorded deviation: {reason}"))
    return pytest.param(check, id=check.id, marks=marks)


def test_deviations_name_known_checks():
    known = {c.id for c in CHECKS} | {c.id for c in PAPER.claims}
    assert set(DEVIATIONS) <= known, sorted(set(DEVIATIONS) - known)


@pytest.mark.parametrize("check", [_param(c) for c in CHECKS])
def test_paper_value_or_claim_within_our_band(check):
    if check.section not in CELLS:
        pytest.skip(
            f"no paper-profile results for §{check.section} in results/{check.section}/"
            "metrics.json yet (make reproduce PROFILE=paper SECTION=" + check.section + ")"
        )
    if check.verdict == CANNOT_JUDGE:
        pytest.skip(f"cannot be judged: {check.detail}")
    assert check.verdict == REPRODUCED, check.detail
    if check.kind == "value":
        lo, hi = check.ci
        assert lo <= check.paper <= hi, check.detail
