"""Detection and false-alarm frequencies match p_d and p_f (fixed seeds, ±4σ)."""

import math

import numpy as np
import pytest
from env_helpers import placed, step_same

B = 4000


def _band(p):
    return 4.0 * math.sqrt(p * (1.0 - p) / B)


@pytest.mark.parametrize("p_d", [0.9, 0.3])
def test_detection_frequency_within_rv_is_pd(p_d):
    env = placed(
        [(50.0, 50.0)],
        [math.pi / 2],
        targets=[(50.0, 60.0)],
        num_envs=B,
        seed=1,
        detection_prob=p_d,
        false_alarm_prob=0.0,
    )
    _, _, _, _, info = step_same(env, [0])
    rate = env.found[:, 0].mean()
    assert abs(rate - p_d) < _band(p_d)
    # The sensor flag reports a hit exactly when the target was found.
    np.testing.assert_array_equal(info["sensor"][:, 0] == 1.0, env.found[:, 0])


def test_two_agents_in_range_find_with_one_minus_miss_squared():
    env = placed(
        [(48.0, 50.0), (52.0, 50.0)],
        [math.pi / 2] * 2,
        targets=[(50.0, 55.0)],
        num_envs=B,
        seed=2,
        detection_prob=0.5,
        false_alarm_prob=0.0,
    )
    step_same(env, [0, 0])
    assert abs(env.found[:, 0].mean() - 0.75) < _band(0.75)  # independent draws per agent


@pytest.mark.parametrize("p_f", [0.1, 0.4])
def test_false_alarm_frequency_is_pf(p_f):
    env = placed(
        [(50.0, 50.0)],
        [math.pi / 2],
        targets=[(50.0, 90.0)],
        num_envs=B,
        seed=3,
        detection_prob=0.9,
        false_alarm_prob=p_f,
    )
    _, _, _, _, info = step_same(env, [0])
    assert abs(info["sensor"][:, 0].mean() - p_f) < _band(p_f)
    assert not env.found.any()


def test_target_just_outside_rv_is_never_found():
    env = placed(
        [(50.0, 50.0)],
        [math.pi / 2],
        targets=[(50.0, 65.0 + 1e-9)],
        num_envs=200,
        seed=4,
        detection_prob=1.0,
        false_alarm_prob=0.0,
    )
    step_same(env, [0])
    assert not env.found.any()
    env = placed(
        [(50.0, 50.0)],
        [math.pi / 2],
        targets=[(50.0, 65.0)],
        num_envs=200,
        seed=4,
        detection_prob=1.0,
        false_alarm_prob=0.0,
    )
    step_same(env, [0])
    assert env.found.all()  # d = R_v exactly counts as within
