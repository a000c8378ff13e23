"""One constructed scenario per model rule (paper §3, SPEC §1); expected values by hand."""

import math

import numpy as np
import pytest
from env_helpers import FAR, placed, step_same

from mtsearch import EnvConfig
from mtsearch.env import BatchedSearchEnv
from mtsearch.env.generator import layout_from_seed

QUIET = {"detection_prob": 0.0, "false_alarm_prob": 0.0}
SPREAD = [(20.0, 50.0), (50.0, 50.0), (80.0, 50.0)]  # pairwise 30 apart: no interaction


def comps(info, b=0):
    return {k: float(v[b]) for k, v in info["reward_components"].items()}


@pytest.mark.parametrize(("action", "yaw_deg"), [(0, 0.0), (1, 20.0), (2, -20.0)])
def test_motion_and_heading_each_action(action, yaw_deg):
    env = placed(SPREAD, [0.0, math.pi / 2, math.pi], **QUIET)
    step_same(env, [action] * 3)
    dphi = math.radians(yaw_deg)
    for i, phi0 in enumerate([0.0, math.pi / 2, math.pi]):
        phi = phi0 + dphi  # Eq. 2
        expect = (SPREAD[i][0] + math.cos(phi), SPREAD[i][1] + math.sin(phi))
        assert env.agent_pos[0, i] == pytest.approx(expect, abs=1e-12)
        # Heading kept in [-π, π): π + 20° reads as -160°.
        assert math.cos(env.heading[0, i]) == pytest.approx(math.cos(phi), abs=1e-12)
        assert math.sin(env.heading[0, i]) == pytest.approx(math.sin(phi), abs=1e-12)
        assert -math.pi <= env.heading[0, i] < math.pi


def test_movement_cost_per_agent():
    env = placed(SPREAD, [math.pi / 2] * 3, **QUIET)
    _, reward, *_, info = step_same(env, [0, 0, 0])
    assert comps(info)["movement"] == -3.0
    assert reward[0] == -3.0


def test_boundary_clip_keeps_heading_and_costs_rp_per_agent():
    agents = [(99.5, 50.0), (50.0, 0.4), (30.0, 50.0)]
    env = placed(agents, [0.0, -math.pi / 2, math.pi / 2], **QUIET)
    _, reward, *_, info = step_same(env, [0, 0, 0])
    assert env.agent_pos[0, 0] == pytest.approx((100.0, 50.0))
    assert env.agent_pos[0, 1, 1] == 0.0
    assert env.heading[0, 0] == 0.0 and env.heading[0, 1] == pytest.approx(-math.pi / 2)
    assert comps(info)["boundary"] == -6.0  # two agents clipped, r_p = -3 each
    assert reward[0] == -3.0 - 6.0
    _, _, *_, info = step_same(env, [0, 0, 0])
    assert comps(info)["boundary"] == -6.0  # both still head out of the area
    # Turned back inside: no penalty.
    env.set_state(heading=np.array([math.pi, math.pi / 2, math.pi / 2]))
    _, _, *_, info = step_same(env, [0, 0, 0])
    assert comps(info)["boundary"] == 0.0


def _wall_run(boundary, steps=3):
    """One agent driven straight into the right wall; the boundary component of each step."""
    env = placed([(99.5, 50.0)], [0.0], boundary=boundary, **QUIET)
    paid = [comps(step_same(env, [0])[4])["boundary"] for _ in range(steps)]
    return env, paid


def test_boundary_rules_on_a_wall():
    # SPEC §2.1 S6. clip: r_p on every clipped move; once: on the first move of the contact.
    _, paid = _wall_run("clip")
    assert paid == [-3.0, -3.0, -3.0]
    env, paid = _wall_run("once")
    assert paid == [-3.0, 0.0, 0.0]
    assert env.contact[0].tolist() == [True]
    assert env.agent_pos[0, 0, 0] == 100.0 and env.heading[0, 0] == 0.0
    # reflect: clipped and paid once, heading 0 reflected to π, then back inside unpaid.
    env, paid = _wall_run("reflect")
    assert paid == [-3.0, 0.0, 0.0]
    assert env.heading[0, 0] == pytest.approx(-math.pi)  # π, kept in [-π, π)
    assert env.agent_pos[0, 0] == pytest.approx((98.0, 50.0), abs=1e-12)


def test_once_pays_again_after_leaving_and_touching_again():
    env = placed([(99.5, 50.0)], [0.0], boundary="once", **QUIET)
    assert [comps(step_same(env, [0])[4])["boundary"] for _ in range(2)] == [-3.0, 0.0]
    env.set_state(heading=np.array([math.pi]))  # contact kept: set_state leaves it alone
    assert comps(step_same(env, [0])[4])["boundary"] == 0.0  # left the wall: x = 99
    assert env.contact[0].tolist() == [False]
    env.set_state(agent_pos=np.array([(99.5, 50.0)]), heading=np.array([0.0]))
    assert comps(step_same(env, [0])[4])["boundary"] == -3.0  # a new contact
    # Each agent keeps its own flag; a new episode clears them.
    env.reset()
    assert not env.contact.any()


def test_once_a_move_ending_exactly_on_the_edge_starts_a_contact():
    # 99 + 1 = 100 exactly: not clipped, so "clip" pays nothing this step, "once" pays the
    # contact here and not again on the clipped moves that follow.
    for boundary, expect in (("clip", [0.0, -3.0, -3.0]), ("once", [-3.0, 0.0, 0.0])):
        env = placed([(99.0, 50.0)], [0.0], boundary=boundary, **QUIET)
        assert [comps(step_same(env, [0])[4])["boundary"] for _ in range(3)] == expect


def test_once_contact_flag_is_state_that_set_state_places():
    env = placed([(99.5, 50.0)], [0.0], boundary="once", **QUIET)
    env.set_state(contact=np.array([True]))
    assert comps(step_same(env, [0])[4])["boundary"] == 0.0  # already in contact
    with pytest.raises(ValueError, match=r"BatchedSearchEnv\.set_state\.contact = "):
        env.set_state(contact=np.array([1.0]))
    with pytest.raises(ValueError):
        env.contact[...] = False  # read-only


@pytest.mark.parametrize("boundary", ["clip", "once", "reflect"])
def test_avoidance_clip_is_no_move_for_any_boundary_rule(boundary):
    # After the move (0.2, 51) and (1.2, 51): the push of -0.8 is clipped at x = 0, unpaid and,
    # as the push is not a move, no contact.
    agents = [(0.2, 50.0), (1.2, 50.0), (80.0, 20.0)]
    env = placed(agents, [math.pi / 2] * 3, boundary=boundary, **QUIET)
    _, _, *_, info = step_same(env, [0, 0, 0])
    assert env.agent_pos[0, 0, 0] == 0.0
    assert comps(info)["boundary"] == 0.0
    assert not env.contact.any()
    assert env.heading[0, 0] == pytest.approx(math.pi / 2)  # no reflection either
    # Its next move out of the area is clipped and pays under every rule.
    env.set_state(heading=np.array([math.pi, math.pi / 2, math.pi / 2]))
    _, _, *_, info = step_same(env, [0, 0, 0])
    assert comps(info)["boundary"] == -3.0


@pytest.mark.parametrize(
    ("start", "phi", "reflected"),
    [
        ((99.5, 50.0), math.radians(20), math.radians(160)),  # right edge: cos flips
        ((0.5, 50.0), math.radians(160), math.radians(20)),  # left edge
        ((50.0, 99.5), math.radians(70), math.radians(-70)),  # top edge: sin flips
        ((50.0, 0.5), math.radians(-110), math.radians(110)),  # bottom edge
    ],
)
def test_reflect_flips_the_heading_component_normal_to_the_edge(start, phi, reflected):
    env = placed([start], [phi], boundary="reflect", **QUIET)
    obs, _, *_, info = step_same(env, [0])
    assert comps(info)["boundary"] == -3.0
    assert env.heading[0, 0] == pytest.approx(reflected, abs=1e-12)
    # The observation's (cos φ, sin φ) is the new heading's.
    assert obs[0, 0, 2:4] == pytest.approx((math.cos(reflected), math.sin(reflected)), abs=1e-12)
    # The position is clipped as under "clip"; the next move goes back inside, unpaid.
    edge = env.agent_pos[0, 0].copy()
    assert 0.0 in edge or 100.0 in edge
    _, _, *_, info = step_same(env, [0])
    assert comps(info)["boundary"] == 0.0
    expect = edge + (math.cos(reflected), math.sin(reflected))
    assert env.agent_pos[0, 0] == pytest.approx(expect, abs=1e-12)


def test_reflect_at_a_corner_flips_both_components():
    env = placed([(99.8, 99.8)], [math.pi / 4], boundary="reflect", **QUIET)
    obs, _, *_, info = step_same(env, [0])
    assert env.agent_pos[0, 0].tolist() == [100.0, 100.0]
    assert comps(info)["boundary"] == -3.0  # one move, one r_p
    assert env.heading[0, 0] == pytest.approx(-3 * math.pi / 4, abs=1e-12)
    assert obs[0, 0, 2:4] == pytest.approx((-math.sqrt(0.5), -math.sqrt(0.5)), abs=1e-12)
    _, _, *_, info = step_same(env, [0])
    assert comps(info)["boundary"] == 0.0
    assert env.agent_pos[0, 0] == pytest.approx((100 - math.sqrt(0.5),) * 2, abs=1e-12)


def test_reflect_keeps_the_yaw_actions():
    # The reflection is no yaw action (θ_max bounds Δφ only): the next turn starts from it.
    env = placed([(99.5, 50.0)], [0.0], boundary="reflect", **QUIET)
    step_same(env, [0])
    step_same(env, [1])  # π + 20° reads as -160°
    assert env.heading[0, 0] == pytest.approx(math.radians(-160), abs=1e-12)


def test_avoidance_push_values():
    # After the move: (50, 51) and (52, 51), d = 2 in [R_s, D_a): push 0.8·(±2, 0)/4 = ±0.4.
    env = placed([(50.0, 50.0), (52.0, 50.0), (80.0, 20.0)], [math.pi / 2] * 3, **QUIET)
    _, _, *_, info = step_same(env, [0, 0, 0])
    assert env.agent_pos[0, 0] == pytest.approx((49.6, 51.0), abs=1e-12)  # Eq. 3-4
    assert env.agent_pos[0, 1] == pytest.approx((52.4, 51.0), abs=1e-12)
    assert comps(info)["collision"] == 0.0


def test_avoidance_uses_pre_push_positions_for_every_pair():
    # Three in a row 1.5 apart after the move: the middle one feels both pushes, which cancel.
    agents = [(48.5, 50.0), (50.0, 50.0), (51.5, 50.0)]
    env = placed(agents, [math.pi / 2] * 3, **QUIET)
    step_same(env, [0, 0, 0])
    k = 0.8  # R_s·f_a·V_R
    # The outer pair is 3 apart, not < D_a: only the neighbour at 1.5 pushes each outer one.
    left = k * (-1.5) / 1.5**2
    assert env.agent_pos[0, 0] == pytest.approx((48.5 + left, 51.0), abs=1e-12)
    assert env.agent_pos[0, 1] == pytest.approx((50.0, 51.0), abs=1e-12)
    assert env.agent_pos[0, 2] == pytest.approx((51.5 - left, 51.0), abs=1e-12)


def test_avoidance_push_is_clipped_to_the_area():
    env = placed([(0.2, 50.0), (1.2, 50.0), (80.0, 20.0)], [math.pi / 2] * 3, **QUIET)
    _, _, *_, info = step_same(env, [0, 0, 0])
    assert env.agent_pos[0, 0, 0] == 0.0  # 0.2 - 0.8 clipped
    assert env.agent_pos[0, 1, 0] == pytest.approx(2.0)
    assert comps(info)["boundary"] == 0.0  # r_p is for moves, not for pushes


def test_zero_distance_no_push_no_nan():
    env = placed([(50.0, 50.0), (50.0, 50.0), (80.0, 20.0)], [math.pi / 2] * 3, **QUIET)
    obs, reward, *_, info = step_same(env, [0, 0, 0])
    assert env.agent_pos[0, 0] == pytest.approx((50.0, 51.0))
    assert env.agent_pos[0, 1] == pytest.approx((50.0, 51.0))
    assert np.isfinite(obs).all() and np.isfinite(reward).all()
    # d = 0 and heading along R̄: r_c = -α·0 - (β/π)·arccos(1) = 0 for each agent.
    assert comps(info)["collision"] == pytest.approx(0.0, abs=1e-12)


def test_collision_penalty_value():
    # After the move: agent 0 at (51, 50) heading 0, agent 1 at (51.3, 50) heading π/2.
    env = placed([(50.0, 50.0), (51.3, 49.0), (80.0, 20.0)], [0.0, math.pi / 2, 0.0], **QUIET)
    _, _, *_, info = step_same(env, [0, 0, 0])
    d = 0.3
    r0 = -1.0 * d - 0.1 / math.pi * (math.pi / 2)  # heading ⟂ R̄: arccos 0 = π/2 (Eq. 6)
    r1 = -1.0 * d - 0.1 / math.pi * 0.0  # heading along R̄
    assert comps(info)["collision"] == pytest.approx(r0 + r1, abs=1e-9)


def test_collision_weights_alpha_beta_and_reference_direction():
    env = placed(
        [(50.0, 50.0), (50.5, 50.0), (80.0, 20.0)],
        [0.0, 0.0, 0.0],
        collision_alpha=2.0,
        collision_beta=0.5,
        reference_direction=(-3.0, 0.0),
        **QUIET,
    )
    _, _, *_, info = step_same(env, [0, 0, 0])
    per_agent = -2.0 * 0.5 - 0.5 / math.pi * math.pi  # heading (1, 0) against R̄ = (-1, 0)
    assert comps(info)["collision"] == pytest.approx(2 * per_agent, abs=1e-9)


EDGE = 1e-9


@pytest.mark.parametrize(
    ("distance", "ring"),
    [
        (14.0, 0.0),
        (14.0 + EDGE, 3.0),
        (16.0, 3.0),
        (16.0 + EDGE, 2.0),
        (18.0, 2.0),
        (18.0 + EDGE, 1.0),
        (20.0, 1.0),
        (20.0 + EDGE, 0.0),
        (5.0, 0.0),
    ],
)
def test_odor_rings_at_and_past_each_edge(distance, ring):
    # The single agent ends at (50, 51); the target lies straight above it.
    env = placed([(50.0, 50.0)], [math.pi / 2], targets=[(50.0, 51.0 + distance)], **QUIET)
    obs, _, *_, info = step_same(env, [0])
    assert env.agent_pos[0, 0, 1] == 51.0
    assert comps(info)["odor"] == ring  # Eq. 5
    assert info["odor"][0, 0] == ring
    assert obs[0, 0, 3 + 2] == ring / 3.0  # layout: pose 4, sensor, odor


def test_odor_is_a_max_over_unfound_targets():
    targets = [(50.0, 66.0), (50.0, 68.0), (50.0, 70.0)]  # rings 3, 2, 1 from (50, 51)
    env = placed([(50.0, 50.0)], [math.pi / 2], targets=targets, **QUIET)
    _, _, *_, info = step_same(env, [0])
    assert comps(info)["odor"] == 3.0
    env = placed([(50.0, 50.0)], [math.pi / 2], targets=targets, found=[True, False, True], **QUIET)
    _, _, *_, info = step_same(env, [0])
    assert comps(info)["odor"] == 2.0


def test_odor_summed_over_agents():
    agents = [(20.0, 50.0), (50.0, 50.0), (80.0, 50.0)]
    targets = [(20.0, 66.0), (50.0, 70.0), (2.0, 2.0)]  # agent 0 ring 3, agent 1 ring 1
    env = placed(agents, [math.pi / 2] * 3, targets=targets, **QUIET)
    _, _, *_, info = step_same(env, [0, 0, 0])
    assert comps(info)["odor"] == 4.0


def test_find_reward_r1_times_agents_per_target():
    targets = [(20.0, 55.0), (25.0, 51.0), FAR]
    env = placed(SPREAD, [math.pi / 2] * 3, targets=targets, detection_prob=1.0)
    _, reward, term, _, info = step_same(env, [0, 0, 0])
    c = comps(info)
    assert c["find"] == 5.0 * 3 * 2
    assert env.found[0].tolist() == [True, True, False]
    assert env.found_step[0].tolist() == [1, 1, -1]
    assert c["all_found"] == 0.0 and not term[0]
    assert info["sensor"][0, 0] == 1.0


def test_target_seen_by_two_agents_at_once_rewarded_once():
    agents = [(45.0, 50.0), (55.0, 50.0), (90.0, 10.0)]
    env = placed(agents, [math.pi / 2] * 3, targets=[(50.0, 52.0), FAR], detection_prob=1.0)
    _, _, _, _, info = step_same(env, [0, 0, 0])
    assert comps(info)["find"] == 5.0 * 3  # once, not twice
    assert info["sensor"][0, :2].tolist() == [1.0, 1.0]
    assert env.found[0].tolist() == [True, False]


def test_all_found_bonus_once_and_presence_on_the_last_step():
    env = placed(
        SPREAD,
        [math.pi / 2] * 3,
        targets=[FAR, (50.0, 55.0)],
        found=[True, False],
        t=9,
        detection_prob=1.0,
    )
    _, reward, term, trunc, info = step_same(env, [0, 0, 0])
    c = comps(info)
    assert term[0] and not trunc[0]
    assert c["find"] == 15.0 and c["all_found"] == 100.0
    assert c["presence"] == pytest.approx(-5.0 * 10 / 400)  # ρ·R_p, R_p = -t/T_max, t = 10
    assert reward[0] == pytest.approx(sum(c.values()))
    # Finished: later steps are no-ops with zero reward; flags and positions stay.
    pos = env.agent_pos.copy()
    _, reward, term, trunc, info = step_same(env, [1, 1, 1])
    assert reward[0] == 0.0 and all(v == 0.0 for v in comps(info).values())
    assert term[0] and not trunc[0] and env.done[0]
    np.testing.assert_array_equal(env.agent_pos, pos)
    assert env.t[0] == 10


def test_presence_penalty_only_on_the_truncating_step():
    env = placed(SPREAD, [math.pi / 2] * 3, max_steps=5, **QUIET)
    for k in range(1, 6):
        _, reward, term, trunc, info = step_same(env, [0, 0, 0])
        c = comps(info)
        assert not term[0]
        assert trunc[0] == (k == 5)
        assert c["presence"] == (-5.0 if k == 5 else 0.0)
        assert env.t[0] == k
    assert env.done[0]


def test_false_alarm_sets_only_the_sensor_flag():
    env = placed(SPREAD, [math.pi / 2] * 3, detection_prob=1.0, false_alarm_prob=1.0)
    obs, _, _, _, info = step_same(env, [0, 0, 0])
    assert info["sensor"][0].tolist() == [1.0, 1.0, 1.0]
    assert obs[0, :, 4 + 2 * 2].tolist() == [1.0, 1.0, 1.0]
    assert not env.found[0].any() and comps(info)["find"] == 0.0


def test_missed_target_in_range_leaves_flag_clear_even_with_false_alarms():
    env = placed(
        [(50.0, 50.0)],
        [math.pi / 2],
        targets=[(50.0, 55.0)],
        detection_prob=0.0,
        false_alarm_prob=1.0,
    )
    _, _, _, _, info = step_same(env, [0])
    assert info["sensor"][0, 0] == 0.0  # a target in range: p_f does not apply


@pytest.mark.parametrize(
    ("start", "xs"),
    [("distributed", [100 / 6, 50.0, 500 / 6]), ("centralized", [48.0, 50.0, 52.0])],
)
def test_start_layouts(start, xs):
    env = BatchedSearchEnv(EnvConfig(start=start), 2, seed=0)
    env.reset()
    for b in range(2):
        assert env.agent_pos[b, :, 0] == pytest.approx(xs)
        assert env.agent_pos[b, :, 1] == pytest.approx([5.0] * 3)
        assert env.heading[b] == pytest.approx([math.pi / 2] * 3)
    # Centralized agents are 2·R_s apart: no collision penalty on the first straight step.
    _, _, _, _, info = env.step(np.zeros((2, 3), np.int64))
    assert (info["reward_components"]["collision"] == 0.0).all()


def test_distributed_five_agents():
    env = BatchedSearchEnv(EnvConfig(n_agents=5), 1, seed=0)
    env.reset()
    assert env.agent_pos[0, :, 0] == pytest.approx([10.0, 30.0, 50.0, 70.0, 90.0])


def _episodes(config, n, seed=0, stream=0):
    """Target layouts [n, M, 2] of n consecutive episodes of one env."""
    env = BatchedSearchEnv(config, 1, seed=seed, stream=stream)
    layouts = []
    for _ in range(n):
        env.reset()
        layouts.append(env.target_pos[0].copy())
    return np.stack(layouts)


def test_mode0_deter_keeps_the_seed_layout():
    cfg = EnvConfig(target_mode=0, deter=True)
    eps = _episodes(cfg, 3, seed=11)
    base = layout_from_seed(11, 15, 100.0, 100.0)
    for e in eps:
        np.testing.assert_array_equal(e, base)
    # Other streams of the same seed (evaluation envs) see the same base layout.
    np.testing.assert_array_equal(_episodes(cfg, 1, seed=11, stream=99)[0], base)
    assert not np.allclose(_episodes(cfg, 1, seed=12)[0], base)


def test_mode0_jitter_within_five_per_axis_and_clipped():
    cfg = EnvConfig(target_mode=0, deter=False)
    base = layout_from_seed(3, 15, 100.0, 100.0)
    eps = _episodes(cfg, 200, seed=3)
    offsets = eps - base
    assert np.abs(offsets).max() <= 5.0 + 1e-12
    assert ((eps >= 0.0) & (eps <= 100.0)).all()
    inner = (base > 5.0) & (base < 95.0)  # unclipped coordinates spread over ±5
    assert np.abs(offsets[:, inner]).max() > 4.9
    assert abs(offsets[:, inner].mean()) < 0.2  # uniform ±5: sd 2.9, n ≈ 5000
    assert not np.array_equal(eps[0], eps[1])


def test_mode1_uniform_in_the_area():
    from scipy import stats

    eps = _episodes(EnvConfig(target_mode=1), 100, seed=5)
    for axis in range(2):
        p = stats.kstest(eps[:, :, axis].ravel() / 100.0, "uniform").pvalue
        assert p > 1e-3
    assert not np.array_equal(eps[0], eps[1])


def test_mode2_fixed_layout_independent_of_seed():
    cfg = EnvConfig(target_mode=2)
    a = _episodes(cfg, 2, seed=1)
    b = _episodes(cfg, 1, seed=2)
    np.testing.assert_array_equal(a[0], a[1])
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[0], layout_from_seed(cfg.fixed_layout_seed, 15, 100, 100))
    pts = ((1.0, 2.0), (3.0, 4.0))
    given = _episodes(EnvConfig(target_mode=2, n_targets=2, fixed_targets=pts), 1, seed=9)
    np.testing.assert_array_equal(given[0], np.array(pts))


def test_mixture_half_mode0_half_uniform():
    base = layout_from_seed(4, 15, 100.0, 100.0)
    env = BatchedSearchEnv(EnvConfig(target_mode="mix"), 400, seed=4)
    env.reset()
    near_base = (np.abs(env.target_pos - base) <= 5.0 + 1e-12).all(axis=(1, 2))
    # A uniform layout has all 15 targets within ±5 of the base with probability ~ 1e-20.
    assert 0.4 < near_base.mean() < 0.6  # Binomial(400, ½): ±4σ
    # Mode 0 in the mixture always jitters (deter=False).
    assert not (env.target_pos[near_base] == base).all(axis=(1, 2)).any()
    skewed = BatchedSearchEnv(EnvConfig(target_mode="mix", mix_prob_mode0=0.9), 400, seed=4)
    skewed.reset()
    near = (np.abs(skewed.target_pos - base) <= 5.0 + 1e-12).all(axis=(1, 2))
    assert 0.85 < near.mean() < 0.95
