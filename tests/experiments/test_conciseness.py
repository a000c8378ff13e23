"""Fig. 16's conciseness measure (share of steps sensing no new ground) and its verdict."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mtsearch.config import EnvConfig
from mtsearch.experiments import bands, conciseness
from mtsearch.experiments.grids import BASELINES, REINFORCE
from mtsearch.paper import load_paper

ENV = EnvConfig()


def _walk(*legs):
    """One agent's positions: start at (50, 50), then unit steps along each (dx, dy, n) leg."""
    pos = [np.array([50.0, 50.0])]
    for dx, dy, n in legs:
        for _ in range(n):
            pos.append(pos[-1] + [dx, dy])
    return np.array(pos)[:, None, :]


def test_a_straight_walk_always_senses_new_ground():
    share = conciseness.invalid_share({"positions": _walk((1, 0, 20))}, ENV)
    assert share == 0.0


def test_walking_back_over_sensed_ground_is_invalid():
    # out 5 steps, back 5: the way back re-senses disks already sensed
    traj = {"positions": _walk((1, 0, 5), (-1, 0, 5))}
    assert conciseness.invalid_share(traj, ENV) == pytest.approx(0.5)


def test_standing_still_is_invalid_every_step():
    positions = np.full((11, 1, 2), 30.0)
    assert conciseness.invalid_share({"positions": positions}, ENV) == 1.0


def test_a_second_agent_on_the_first_ones_path_adds_nothing():
    one = _walk((0, 1, 10))
    assert conciseness.invalid_share({"positions": np.concatenate([one, one], 1)}, ENV) == 0.5


def test_a_disk_past_the_map_edge_is_clipped_and_an_empty_trajectory_is_nan():
    corner = np.array([[[0.0, 0.0]], [[0.5, 0.5]], [[99.9, 99.9]]])
    assert conciseness.invalid_share({"positions": corner}, ENV) == 0.0
    assert math.isnan(conciseness.invalid_share({}, ENV))
    assert math.isnan(conciseness.invalid_share({"positions": corner[:1]}, ENV))


def _lookup(shares):
    def lookup(section, selector, metric):
        assert metric == conciseness.METRIC
        vals = shares.get(selector["algo"])
        return None if vals is None else {"mean": float(np.mean(vals)), "per_seed": vals}

    return lookup


def _verdict(shares):
    claim = load_paper().claim(conciseness.CLAIM_ID)
    return conciseness.concise_check(claim, _lookup(shares))


def test_the_claim_holds_when_reinforce_has_the_smallest_share():
    shares = {REINFORCE: [0.10, 0.12, 0.11]} | {a: [0.5, 0.52, 0.48] for a in BASELINES}
    check = _verdict(shares)
    assert check.verdict == bands.REPRODUCED and check.id == conciseness.CLAIM_ID


def test_one_clearly_more_concise_baseline_refutes_it_even_with_others_missing():
    check = _verdict({REINFORCE: [0.5, 0.52, 0.48], "qmix": [0.10, 0.12, 0.11]})
    assert check.verdict == bands.NOT_REPRODUCED
    assert "algo=qmix - algo=reinforce-ap" in check.detail and conciseness.METRIC in check.detail


def test_missing_baselines_alone_leave_it_unjudged():
    check = _verdict({REINFORCE: [0.1, 0.1, 0.1], "qmix": [0.5, 0.5, 0.5]})
    assert check.verdict == bands.CANNOT_JUDGE
