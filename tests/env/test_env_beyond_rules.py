"""SPEC §7 with known answers: the random walk's displacement variance and speed bound,
drift's mean velocity, evasion, walls, obstacles that block and bounce, the obstacle sensor,
and the layouts (obstacles placed by the rules, targets never inside one)."""

import math

import numpy as np
import pytest
from env_helpers import step_same

from mtsearch import EnvConfig
from mtsearch.env import BatchedSearchEnv, observation_dim, state_dim

CENTRE = (50.0, 50.0)


def _env(
    num_envs=1,
    targets=None,
    vel=None,
    agents=((5.0, 5.0),),
    heading=(math.pi / 2,),
    obstacles=None,
    seed=0,
    **config,
):
    """A reset env with agents, targets (velocities) and obstacles where the test says."""
    config.setdefault("n_agents", len(agents))
    config.setdefault("n_targets", 1 if targets is None else len(targets))
    config.setdefault("detection_prob", 0.0)  # nothing is found unless a test wants it
    if obstacles is not None:
        config.setdefault("n_obstacles", len(obstacles))
    cfg = EnvConfig(**config)
    env = BatchedSearchEnv(cfg, num_envs, seed=seed)
    env.reset()
    m = cfg.n_targets
    env.set_state(
        agent_pos=np.asarray(agents, float),
        heading=np.asarray(heading, float),
        target_pos=np.full((m, 2), CENTRE) if targets is None else np.asarray(targets, float),
        target_vel=np.zeros((m, 2)) if vel is None else np.asarray(vel, float),
        found=np.zeros(m, bool),
        obstacles=None if obstacles is None else np.asarray(obstacles, float),
    )
    return env


def test_random_walk_displacement_variance_is_sigma2_sum_of_squares():
    """From rest, v_t = ε_1 + ... + ε_t, so x_T - x_0 = Σ_k (T - k + 1)·ε_k: per axis a
    variance of σ_a²·T(T+1)(2T+1)/6 while ‖v‖ stays far below v_max and no wall is met."""
    steps, v_max, ratio = 40, 1.0, 0.001
    env = _env(
        num_envs=20,
        target_motion="random_walk",
        target_max_speed=v_max,
        target_accel_ratio=ratio,
        n_targets=200,
        max_steps=steps,
    )
    for _ in range(steps):
        step_same(env, [0])
    d = (np.asarray(env.target_pos) - CENTRE).reshape(-1, 2)
    sigma = ratio * v_max
    want = sigma**2 * steps * (steps + 1) * (2 * steps + 1) / 6
    # 4 000 samples per axis: the sample variance's standard error is sqrt(2/n) ~ 2.2 %.
    np.testing.assert_allclose(d.var(axis=0), want, rtol=0.1)
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=4 * math.sqrt(want / len(d)))


def test_random_walk_speed_never_exceeds_v_max_and_reaches_it():
    v_max = 0.2
    env = _env(
        num_envs=4,
        target_motion="random_walk",
        target_max_speed=v_max,
        target_accel_ratio=2.0,
        n_targets=50,
        max_steps=30,
    )
    before = np.array(env.target_pos)
    for _ in range(30):
        step_same(env, [0])
        after = np.array(env.target_pos)
        step = np.linalg.norm(after - before, axis=-1)
        assert step.max() <= v_max * (1 + 1e-12)
        before = after
    speed = np.linalg.norm(env.target_vel, axis=-1)
    assert speed.max() <= v_max * (1 + 1e-12)
    assert (speed > 0.99 * v_max).mean() > 0.5  # noise of 2·v_max per step saturates the bound


def test_drift_mean_velocity_is_the_mean_of_c_and_its_noisy_copy():
    """E[v] = (c + E[s]·E[R(θ)]·c) / 2 with s ~ U(0.5, 1.5), θ ~ U(-45°, 45°): E[cos θ] =
    sin(π/4)/(π/4), E[sin θ] = 0; the current heads north here (current_heading = π/2)."""
    speed, steps = 0.1, 20
    env = BatchedSearchEnv(
        EnvConfig(
            target_motion="drift",
            current_speed=speed,
            current_heading=math.pi / 2,
            detection_prob=0.0,
            n_targets=100,
            target_mode=1,
            max_steps=steps,
        ),
        40,
        seed=1,
    )
    env.reset()
    env.set_state(target_pos=np.full((100, 2), (50.0, 40.0)))
    for _ in range(steps):
        step_same(env, [0, 0, 0])
    v = (np.asarray(env.target_pos) - (50.0, 40.0)).reshape(-1, 2) / steps
    along = 0.5 * speed * (1 + math.sin(math.pi / 4) / (math.pi / 4))
    # Per target v_y = 0.05 + 0.05·s·cos θ: standard deviation below 0.05·0.35.
    np.testing.assert_allclose(v.mean(axis=0), (0.0, along), atol=4 * 0.05 * 0.35 / 63)
    # Every drift velocity lies within the cone of c's copies: |v| <= (1 + 1.5)/2·‖c‖.
    assert np.linalg.norm(v, axis=1).max() <= 1.25 * speed * (1 + 1e-12)


def test_drift_stops_at_the_wall():
    env = _env(targets=[(99.95, 50.0)], vel=[(0.1, 0.0)], target_motion="drift")
    step_same(env, [0])
    np.testing.assert_array_equal(env.target_pos[0, 0], (100.0, 50.0))
    step_same(env, [0])
    np.testing.assert_array_equal(env.target_pos[0, 0], (100.0, 50.0))


def test_evasive_target_flees_the_nearest_agent_within_r_e_at_v_e():
    # Agents heading west: after their move the nearer one is at (49, 50), 11 from the target.
    env = _env(
        targets=[(60.0, 50.0)],
        agents=[(50.0, 50.0), (20.0, 50.0)],
        heading=[math.pi, math.pi],
        target_motion="evasive",
        evasion_speed=0.5,
    )
    step_same(env, [0, 0])
    np.testing.assert_allclose(env.target_pos[0, 0], (60.5, 50.0), rtol=0, atol=1e-12)
    # An agent off the line: the target moves straight away from it.
    env = _env(
        targets=[(60.0, 50.0)],
        agents=[(50.0, 41.0)],
        heading=[math.pi / 2],
        target_motion="evasive",
        evasion_speed=0.5,
    )
    step_same(env, [0])
    away = np.array([10.0, 8.0]) / math.hypot(10.0, 8.0)
    np.testing.assert_allclose(env.target_pos[0, 0], (60.0, 50.0) + 0.5 * away, atol=1e-12)


def test_evasive_target_beyond_r_e_walks():
    env = _env(
        targets=[(60.0, 50.0)],
        agents=[(10.0, 10.0)],
        target_motion="evasive",
        target_max_speed=0.1,
        evasion_speed=0.9,
    )
    step_same(env, [0])
    assert 0.0 < np.linalg.norm(env.target_pos[0, 0] - (60.0, 50.0)) <= 0.1 * (1 + 1e-12)


def test_evasive_target_is_clipped_at_the_wall():
    env = _env(
        targets=[(99.8, 50.0)],
        agents=[(91.0, 50.0)],
        heading=[0.0],
        target_motion="evasive",
        evasion_speed=0.5,
    )
    step_same(env, [0])
    np.testing.assert_allclose(env.target_pos[0, 0], (100.0, 50.0), atol=1e-12)


@pytest.mark.parametrize(
    ("start", "vel", "after", "vel_after"),
    [
        ((0.05, 50.0), (-0.1, 0.0), (0.05, 50.0), (0.1, 0.0)),
        ((99.97, 50.0), (0.1, 0.0), (99.93, 50.0), (-0.1, 0.0)),
        ((50.0, 0.02), (0.0, -0.1), (50.0, 0.08), (0.0, 0.1)),
        ((50.0, 99.99), (0.0, 0.1), (50.0, 99.91), (0.0, -0.1)),
    ],
)
def test_random_walk_reflects_at_the_walls(start, vel, after, vel_after):
    # σ_a = 0: the walk keeps its velocity, so the reflection alone moves it.
    env = _env(targets=[start], vel=[vel], target_motion="random_walk", target_accel_ratio=0.0)
    step_same(env, [0])
    np.testing.assert_allclose(env.target_pos[0, 0], after, rtol=0, atol=1e-12)
    np.testing.assert_allclose(env.target_vel[0, 0], vel_after, rtol=0, atol=1e-15)


def test_random_walk_reflects_off_an_obstacle():
    # Heading for the centre, the target would end 7.45 from it: mirrored to 7.55, v flipped.
    env = _env(
        targets=[(50.0, 42.45)],
        vel=[(0.0, 0.1)],
        obstacles=[CENTRE],
        target_motion="random_walk",
        target_accel_ratio=0.0,
    )
    step_same(env, [0])
    np.testing.assert_allclose(env.target_pos[0, 0], (50.0, 42.45), rtol=0, atol=1e-9)
    np.testing.assert_allclose(env.target_vel[0, 0], (0.0, -0.1), rtol=0, atol=1e-15)


def test_found_targets_stop():
    env = _env(
        targets=[(5.0, 10.0)],
        vel=[(0.0, 0.1)],
        target_motion="random_walk",
        target_accel_ratio=0.0,
        detection_prob=1.0,
        n_targets=1,
        max_steps=10,
    )
    step_same(env, [0])  # found on the first step, after moving once
    assert env.found[0, 0]
    np.testing.assert_allclose(env.target_pos[0, 0], (5.0, 10.1), atol=1e-12)


@pytest.mark.parametrize("action", [0, 1, 2])
def test_move_into_an_obstacle_is_blocked_and_penalised(action):
    """Heading north 7.5 + 0.5 below the centre, every yaw action's move ends inside: the
    position is kept, the turn is made, r_o = r_p is paid and one contact is counted."""
    env = _env(agents=[(50.0, 42.0)], obstacles=[CENTRE], n_targets=1)
    _, reward, _, _, info = step_same(env, [action])
    np.testing.assert_array_equal(env.agent_pos[0, 0], (50.0, 42.0))
    turn = (0.0, math.radians(20), -math.radians(20))[action]
    assert env.heading[0, 0] == pytest.approx(math.pi / 2 + turn, abs=1e-12)
    assert info["reward_components"]["boundary"][0] == -3.0
    assert env.contacts[0] == 1
    assert reward[0] == pytest.approx(-1.0 - 3.0, abs=1e-12)  # r_m + r_o, nothing else near


def test_a_free_move_beside_an_obstacle_costs_nothing():
    env = _env(agents=[(40.0, 42.0)], obstacles=[CENTRE], n_targets=1)
    _, _, _, _, info = step_same(env, [0])
    np.testing.assert_allclose(env.agent_pos[0, 0], (40.0, 43.0), atol=1e-12)
    assert info["reward_components"]["boundary"][0] == 0.0
    assert env.contacts[0] == 0


def test_contacts_count_per_episode_and_reset():
    env = _env(agents=[(50.0, 42.0)], obstacles=[CENTRE], n_targets=1, max_steps=5)
    for _ in range(3):
        step_same(env, [0])  # heading kept north: blocked every time
    assert env.contacts[0] == 3
    env.reset()
    assert env.contacts[0] == 0


def test_obstacle_sensor_gives_surface_distance_over_r_v_and_bearing():
    # Heading north; the obstacle 15 ahead (7.5 from its surface), then 15 to the west (left).
    for centre, bearing in (((50.0, 45.0), (1.0, 0.0)), ((35.0, 30.0), (0.0, 1.0))):
        env = _env(agents=[(50.0, 30.0)], obstacles=[centre])
        obs = env.observe()[0, 0]
        assert obs.shape == (observation_dim(1, 1),) == (2 * 1 + 6 + 3,)
        np.testing.assert_allclose(obs[-3:], (7.5 / 14.0, *bearing), rtol=0, atol=1e-12)
    # Farther than R_v from the surface: the distance reads 1.
    env = _env(agents=[(5.0, 5.0)], obstacles=[(80.0, 80.0)])
    assert env.observe()[0, 0, -3] == 1.0


def test_default_observation_and_state_sizes_are_the_papers():
    env = BatchedSearchEnv(EnvConfig(), 1)
    assert env.observation_dim == 12 == observation_dim(3)
    assert env.state_dim == 4 * 3 + 3 * 15 + 1 == state_dim(3, 15)


def test_state_appends_obstacle_centres_and_radius_and_carries_moving_targets():
    env = _env(
        targets=[(30.0, 60.0)],
        vel=[(0.1, 0.0)],
        obstacles=[CENTRE, (20.0, 80.0)],
        target_motion="drift",
    )
    state = env.state()[0]
    assert state.shape == (state_dim(1, 1, 2),)
    np.testing.assert_allclose(state[-6:], (0.5, 0.5, 0.075, 0.2, 0.8, 0.075), atol=1e-15)
    step_same(env, [0])
    np.testing.assert_allclose(env.state()[0][4:6], (30.1 / 100, 0.6), atol=1e-15)


@pytest.mark.parametrize("target_mode", [0, 1, 2, "mix"])
def test_obstacles_follow_the_placement_rules_and_hold_no_target(target_mode):
    cfg = EnvConfig(n_obstacles=8, target_mode=target_mode)
    env = BatchedSearchEnv(cfg, 64, seed=5)
    r, gap = cfg.obstacle_radius, cfg.obstacle_gap
    starts = np.array([(50 / 3, 5.0), (50.0, 5.0), (250 / 3, 5.0)])
    for _ in range(3):
        env.reset()
        centres = np.array(env.obstacles)
        assert (centres >= r).all() and (centres <= 100 - r).all()
        apart = np.linalg.norm(centres[:, :, None] - centres[:, None], axis=-1)
        apart[:, range(8), range(8)] = np.inf
        assert apart.min() >= 2 * r + gap
        assert np.linalg.norm(centres[:, :, None] - starts, axis=-1).min() >= r + 3.0
        d = np.linalg.norm(np.asarray(env.target_pos)[:, :, None] - centres[:, None], axis=-1)
        assert d.min() >= r
    # Layouts differ from episode to episode (drawn from the episode's stream).
    env.reset()
    assert not np.array_equal(centres, env.obstacles)


def test_moving_targets_never_enter_an_obstacle():
    cfg = EnvConfig(
        n_obstacles=8,
        target_motion="random_walk",
        target_max_speed=0.8,
        target_accel_ratio=0.5,
        detection_prob=0.0,
        max_steps=200,
    )
    env = BatchedSearchEnv(cfg, 16, seed=2)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(200):
        env.step(rng.integers(0, 3, (16, 3)))
        d = np.linalg.norm(np.asarray(env.target_pos)[:, :, None] - env.obstacles[:, None], axis=-1)
        assert d.min() >= cfg.obstacle_radius
        assert (
            np.linalg.norm(env.agent_pos[:, :, None] - env.obstacles[:, None], axis=-1)
            >= cfg.obstacle_radius
        ).all()


def test_batch_configs_must_agree_on_n_obstacles():
    with pytest.raises(ValueError, match=r"config\[1\]\.n_obstacles = 4 is invalid"):
        BatchedSearchEnv([EnvConfig(), EnvConfig(n_obstacles=4)])


def test_a_population_of_motions_steps_each_its_own_way():
    configs = [EnvConfig(target_motion=m, detection_prob=0.0) for m in ("static", "drift")]
    env = BatchedSearchEnv(configs, seed=0)
    env.reset()
    start = np.array(env.target_pos)
    step_same(env, [0, 0, 0])
    moved = np.linalg.norm(np.asarray(env.target_pos) - start, axis=-1)
    assert (moved[0] == 0).all() and (moved[1] > 0).all()
