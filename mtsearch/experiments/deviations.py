"""Record the checks our results fail in results/deviations.json, numbers taken from the checks.

`python -m mtsearch.experiments.deviations --section 5.2.1 --reason ... --evidence ...` adds a
record for every check of the section that is "not reproduced" and not recorded yet; the paper
value, ours and the CI come from the committed metrics, never typed by hand. Records of checks
still not reproduced get their numbers refreshed (more runs may have arrived since); records
whose check reproduces again are listed, not deleted: the strict xfail of the band test flags
them. With --revise, the reason and evidence of the section's records still not reproduced
(or of the --claim ones only) are rewritten instead, e.g. once a run they named has arrived.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from mtsearch.checkout import REPO_ROOT
from mtsearch.experiments.bands import (
    NOT_REPRODUCED,
    REPRODUCED,
    Check,
    claim_checks,
    load_deviations,
    load_section_metrics,
    make_lookup,
    value_checks,
)
from mtsearch.experiments.references import reference_check
from mtsearch.paper import Paper, load_paper


def banded_checks(paper: Paper, results_dir: Path) -> list[Check]:
    """Every check SPEC §6 bands: table values, the paper's claims, our reference claim."""
    lookup = make_lookup(load_section_metrics(results_dir, "paper"), "paper")
    checks = value_checks(paper, lookup) + claim_checks(paper, lookup) + [reference_check(lookup)]
    return [c for c in checks if c.kind != "trajectory"]


def _plain(value):
    return json.loads(json.dumps(value, default=float))


def _check_text(reason: str, evidence: str) -> None:
    if not reason.strip() or not evidence.strip():
        raise ValueError("deviations: --reason and --evidence must both be non-empty")


def new_records(
    checks: Sequence[Check], recorded: dict, sections: Sequence[str], reason: str, evidence: str
) -> list[dict]:
    _check_text(reason, evidence)
    return [
        {
            "claim": c.id,
            "paper": _plain(c.paper),
            "ours": _plain(c.ours),
            "ci": _plain(c.ci),
            "reason": reason,
            "evidence": evidence,
        }
        for c in checks
        if c.section in sections and c.verdict == NOT_REPRODUCED and c.id not in recorded
    ]


def revise_records(
    checks: Sequence[Check],
    recorded: dict,
    sections: Sequence[str],
    claims: Sequence[str],
    reason: str,
    evidence: str,
) -> int:
    """Set reason and evidence of the recorded, still failing checks of `sections` (only the
    ids in `claims`, if any); returns how many changed."""
    _check_text(reason, evidence)
    unknown = sorted(set(claims) - set(recorded))
    if unknown:
        raise ValueError(f"deviations: --claim {unknown[0]} has no record to revise")
    changed = 0
    for c in checks:
        rec = recorded.get(c.id)
        if rec is None or c.section not in sections or c.verdict != NOT_REPRODUCED:
            continue
        if claims and c.id not in claims:
            continue
        if (rec["reason"], rec["evidence"]) != (reason, evidence):
            rec.update(reason=reason, evidence=evidence)
            changed += 1
    return changed


def refresh_numbers(checks: Sequence[Check], recorded: dict) -> int:
    """Set paper, ours and ci of each record whose check is still not reproduced to the
    check's current numbers (reason and evidence stay); returns how many changed."""
    changed = 0
    for c in checks:
        rec = recorded.get(c.id)
        if rec is None or c.verdict != NOT_REPRODUCED:
            continue
        now = {"paper": _plain(c.paper), "ours": _plain(c.ours), "ci": _plain(c.ci)}
        if any(rec.get(k) != v for k, v in now.items()):
            rec.update(now)
            changed += 1
    return changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mtsearch.experiments.deviations")
    parser.add_argument("--section", action="append", required=True, help="e.g. 5.2.1")
    parser.add_argument("--reason", required=True)
    parser.add_argument("--evidence", required=True)
    parser.add_argument("--results-dir", type=Path, default=REPO_ROOT / "results")
    parser.add_argument(
        "--revise", action="store_true", help="rewrite recorded reasons instead of adding"
    )
    parser.add_argument("--claim", action="append", default=[], help="with --revise: only this")
    args = parser.parse_args(argv)
    if args.claim and not args.revise:
        parser.error("--claim needs --revise")
    path = args.results_dir / "deviations.json"
    recorded = load_deviations(path)
    checks = banded_checks(load_paper(), args.results_dir)
    added, revised = [], 0
    try:
        if args.revise:
            revised = revise_records(
                checks, recorded, args.section, args.claim, args.reason, args.evidence
            )
        else:
            added = new_records(checks, recorded, args.section, args.reason, args.evidence)
    except ValueError as err:
        parser.error(str(err))
    stale = [c.id for c in checks if c.id in recorded and c.verdict == REPRODUCED]
    refreshed = refresh_numbers(checks, recorded)
    records = [*recorded.values(), *added]
    path.write_text(json.dumps(records, indent=1) + "\n")
    print(
        f"{path.name}: {len(added)} added, {revised} revised, {refreshed} refreshed, "
        f"{len(records)} recorded"
    )
    for cid in stale:
        print(f"reproduces again, remove its record: {cid}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
