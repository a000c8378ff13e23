"""Every EnvConfig validation rule raises one ValueError naming the field and allowed values."""

import hashlib
import math

import pytest

import mtsearch.cli as cli
from mtsearch import EnvConfig
from mtsearch.config import BEYOND_DEFAULTS, READING_DEFAULTS, field_names

# (field named in the message, overrides that break exactly that rule)
BAD = [
    ("width", {"width": 0.0}),
    ("width", {"width": "100"}),
    ("height", {"height": -1.0}),
    ("height", {"height": math.inf}),
    ("n_agents", {"n_agents": 0}),
    ("n_agents", {"n_agents": 65}),
    ("n_agents", {"n_agents": 2.0}),
    ("n_agents", {"n_agents": True}),
    ("n_targets", {"n_targets": 0}),
    ("n_targets", {"n_targets": 1025}),
    ("avoidance_distance", {"avoidance_distance": 0.0}),
    ("safe_distance", {"safe_distance": 0.0}),
    ("safe_distance", {"safe_distance": 3.0}),  # R_s < D_a
    ("detection_radius", {"detection_radius": 0.0}),
    ("avoidance_factor", {"avoidance_factor": -0.1}),
    ("speed", {"speed": 0.0}),
    ("max_yaw", {"max_yaw": -0.1}),
    ("max_yaw", {"max_yaw": 4.0}),
    ("yaw_actions_deg", {"yaw_actions_deg": (0.0,)}),
    ("yaw_actions_deg", {"yaw_actions_deg": tuple(range(17))}),
    ("yaw_actions_deg[1]", {"yaw_actions_deg": (0.0, 50.0, -20.0)}),  # beyond θ_max = 45°
    ("yaw_actions_deg[2]", {"yaw_actions_deg": (0.0, 20.0, math.nan)}),
    ("yaw_actions_deg[1]", {"max_yaw": math.radians(10), "yaw_actions_deg": (0.0, 20.0)}),
    ("detection_prob", {"detection_prob": 1.1}),
    ("detection_prob", {"detection_prob": -0.1}),
    ("false_alarm_prob", {"false_alarm_prob": 1.5}),
    ("odor_edges", {"odor_edges": (14.0, 16.0, 18.0)}),
    ("odor_edges", {"odor_edges": (14.0, 18.0, 16.0, 20.0)}),
    ("odor_edges[0]", {"odor_edges": (-1.0, 16.0, 18.0, 20.0)}),
    ("odor_values", {"odor_values": (3.0, 2.0)}),
    ("odor_values[1]", {"odor_values": (3.0, math.inf, 1.0)}),
    ("find_reward", {"find_reward": math.nan}),
    ("all_found_reward", {"all_found_reward": "100"}),
    ("boundary_penalty", {"boundary_penalty": math.inf}),
    ("movement_cost", {"movement_cost": None}),
    ("collision_alpha", {"collision_alpha": math.nan}),
    ("collision_beta", {"collision_beta": math.nan}),
    ("presence_penalty", {"presence_penalty": -math.inf}),
    ("boundary", {"boundary": "bounce"}),
    ("boundary", {"boundary": None}),
    ("reference_direction", {"reference_direction": (0.0, 0.0)}),
    ("reference_direction", {"reference_direction": (0.0, 1.0, 0.0)}),
    ("reference_direction[0]", {"reference_direction": (math.nan, 1.0)}),
    ("max_steps", {"max_steps": 0}),
    ("max_steps", {"max_steps": 10.5}),
    ("gamma", {"gamma": 1.5}),
    ("omega1", {"omega1": -0.1}),
    ("start", {"start": "diagonal"}),
    ("start_y", {"start_y": 101.0}),
    ("start_y", {"start_y": -1.0}),
    ("initial_heading", {"initial_heading": math.inf}),
    ("target_mode", {"target_mode": 3}),
    ("target_mode", {"target_mode": "uniform"}),
    ("target_mode", {"target_mode": True}),
    ("mix_prob_mode0", {"mix_prob_mode0": 2.0}),
    ("deter", {"deter": 1}),
    ("target_jitter", {"target_jitter": -1.0}),
    ("fixed_layout_seed", {"fixed_layout_seed": -1}),
    ("fixed_targets", {"target_mode": 2, "n_targets": 2, "fixed_targets": ((1.0, 1.0),)}),
    ("fixed_targets[0]", {"n_targets": 1, "fixed_targets": ((1.0, 1.0, 1.0),)}),
    ("fixed_targets[0][0]", {"n_targets": 1, "fixed_targets": ((101.0, 1.0),)}),
    ("fixed_targets[0][1]", {"n_targets": 1, "fixed_targets": ((1.0, -1.0),)}),
    # 64 centralized agents 2·R_s apart need 126 units of a 100-wide area.
    ("start", {"start": "centralized", "n_agents": 64}),
    # SPEC §7: target motion and obstacles.
    ("target_motion", {"target_motion": "brownian"}),
    ("target_motion", {"target_motion": None}),
    ("target_max_speed", {"target_max_speed": -0.1}),
    ("target_max_speed", {"target_motion": "random_walk", "target_max_speed": 1.5}),  # > V_R
    ("target_max_speed", {"target_motion": "evasive", "speed": 0.05}),  # v_max 0.1 > V_R
    ("target_accel_ratio", {"target_accel_ratio": -1.0}),
    ("target_accel_ratio", {"target_accel_ratio": math.nan}),
    ("current_speed", {"current_speed": -0.1}),
    ("current_speed", {"target_motion": "drift", "current_speed": 0.9}),  # 1.25·0.9 > V_R
    ("current_heading", {"current_heading": math.inf}),
    ("drift_spread", {"drift_spread": 4.0}),
    ("drift_scale_max", {"drift_scale_max": -1.0}),
    ("drift_scale_min", {"drift_scale_min": 2.0}),  # above drift_scale_max
    ("evasion_radius", {"evasion_radius": -1.0}),
    ("evasion_speed", {"target_motion": "evasive", "evasion_speed": 1.0}),  # v_e < V_R
    ("evasion_speed", {"target_motion": "evasive", "speed": 0.4}),  # v_e 0.5 >= V_R
    ("evasion_speed", {"evasion_speed": -0.5}),
    ("n_obstacles", {"n_obstacles": -1}),
    ("n_obstacles", {"n_obstacles": 65}),
    ("n_obstacles", {"n_obstacles": 2.0}),
    ("n_obstacles", {"n_obstacles": 40}),  # 40 circles 22.5 apart do not fit in 100 x 100
    ("n_obstacles", {"n_obstacles": 1, "obstacle_radius": 48.0}),  # within R_O + D_a of a start
    ("obstacle_radius", {"obstacle_radius": 0.0}),
    ("obstacle_radius", {"obstacle_radius": 50.5}),
    ("obstacle_gap", {"obstacle_gap": -1.0}),
]


@pytest.mark.parametrize(
    ("field", "overrides"), BAD, ids=[f"{f}-{i}" for i, (f, _) in enumerate(BAD)]
)
def test_bad_value_names_field_value_and_range(field, overrides):
    with pytest.raises(ValueError) as err:
        EnvConfig(**overrides)
    msg = str(err.value)
    assert msg.startswith(f"EnvConfig.{field} = "), msg
    assert "allowed" in msg


def test_defaults_are_table_1():
    c = EnvConfig()
    assert (c.width, c.height, c.n_agents, c.n_targets) == (100.0, 100.0, 3, 15)
    assert (c.detection_radius, c.safe_distance, c.avoidance_distance) == (14.0, 1.0, 3.0)
    assert (c.detection_prob, c.false_alarm_prob, c.max_steps) == (0.9, 0.1, 400)
    assert c.yaw_actions == pytest.approx((0.0, math.pi / 9, -math.pi / 9))


def test_json_round_trip_and_unknown_keys():
    c = EnvConfig(target_mode=2, n_targets=2, fixed_targets=((1.0, 2.0), (3.0, 4.0)))
    assert EnvConfig.from_json(c.to_json()) == c
    with pytest.raises(ValueError, match="unknown key.*colour"):
        EnvConfig.from_dict({**c.to_dict(), "colour": "red"})


def test_bad_boundary_rule_names_the_allowed_rules():
    with pytest.raises(ValueError) as err:
        EnvConfig(boundary="Reflect")
    allowed = "allowed one of 'clip', 'once', 'reflect'"
    assert str(err.value) == f"EnvConfig.boundary = 'Reflect' is invalid: {allowed}"


# sha256 of EnvConfig().to_json() before EnvConfig.boundary existed: run keys hash to_dict().
DEFAULT_JSON_SHA = "b11e35b046d1900b8f40a3d97290b4136d9d2e032d494a94c4e792e5bb894c4e"


def test_boundary_left_out_of_to_dict_at_its_default():
    default = EnvConfig()
    assert set(default.to_dict()) == set(field_names()) - set(READING_DEFAULTS)
    assert hashlib.sha256(default.to_json().encode()).hexdigest() == DEFAULT_JSON_SHA
    # from_dict takes it absent or present.
    assert EnvConfig.from_dict(default.to_dict()) == default
    assert EnvConfig.from_dict({**default.to_dict(), "boundary": "clip"}) == default
    for rule in ("once", "reflect"):
        c = EnvConfig(boundary=rule)
        assert c.to_dict()["boundary"] == rule
        assert set(c.to_dict()) == set(field_names()) - set(BEYOND_DEFAULTS)
        assert EnvConfig.from_json(c.to_json()) == c


def test_cli_boundary_flag_lists_the_rules_and_rejects_a_bad_one(capsys):
    parser = cli.build_parser(cli.train.algo_in(["train"]))
    train = parser._subparsers._group_actions[0].choices["train"]
    text = " ".join(train.format_help().split())
    assert "--boundary {clip,once,reflect} one of clip, once, reflect; default clip" in text
    assert getattr(parser.parse_args(["train", "--boundary", "once"]), "env:boundary") == "once"
    with pytest.raises(SystemExit) as stop:
        cli.main(["train", "--boundary", "bounce"])
    assert stop.value.code == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    allowed = "allowed one of 'clip', 'once', 'reflect'"
    assert errors == [f"mtsearch train: error: argument --boundary: 'bounce' is invalid: {allowed}"]


def test_an_impossible_obstacle_layout_names_every_field_of_the_rule():
    with pytest.raises(ValueError) as err:
        EnvConfig(n_obstacles=40)
    msg = str(err.value)
    assert msg.startswith("EnvConfig.n_obstacles = 40 is invalid: allowed ")
    for name in ("obstacle_radius = 7.5", "obstacle_gap = 7.5", "avoidance_distance", "1000"):
        assert name in msg


def test_motion_speeds_are_checked_against_v_r_only_for_the_motion_in_use():
    # V_R = 0.4 leaves evasive's v_e = 0.5 unused by the static task: no error.
    assert EnvConfig(speed=0.4).evasion_speed == 0.5
    assert EnvConfig(target_motion="evasive", speed=0.4, evasion_speed=0.39).speed == 0.4


def test_beyond_fields_left_out_of_to_dict_at_their_defaults():
    default = EnvConfig()
    assert not set(BEYOND_DEFAULTS) & set(default.to_dict())
    assert EnvConfig(**BEYOND_DEFAULTS) == default
    assert EnvConfig(**BEYOND_DEFAULTS).to_json() == default.to_json()
    assert {k: getattr(default, k) for k in BEYOND_DEFAULTS} == BEYOND_DEFAULTS
    moving = EnvConfig(target_motion="drift", n_obstacles=4)
    assert moving.to_dict()["target_motion"] == "drift"
    assert moving.to_dict()["n_obstacles"] == 4
    assert EnvConfig.from_json(moving.to_json()) == moving
    assert hashlib.sha256(moving.to_json().encode()).hexdigest() != DEFAULT_JSON_SHA
