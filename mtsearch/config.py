"""EnvConfig: every model parameter of paper Table 1 / §3 and every SPEC §1 reading, as a field."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Any

from mtsearch.config_mixin import ConfigMixin
from mtsearch.validation import (
    check_bool,
    check_choice,
    check_int,
    check_real,
    fail,
)

START_MODES = ("distributed", "centralized")
TARGET_MODES = (0, 1, 2, "mix")
BOUNDARY_RULES = ("clip", "once", "reflect")  # SPEC §2.1 reading S6, docs/interpretations.md
TARGET_MOTIONS = ("static", "random_walk", "drift", "evasive")  # SPEC §7
# The fields of SPEC §7 (beyond the paper) at their defaults: today's static, obstacle-free task.
BEYOND_DEFAULTS = {
    "target_motion": TARGET_MOTIONS[0],
    "target_max_speed": 0.1,
    "target_accel_ratio": 0.05,
    "current_speed": 0.1,
    "current_heading": 0.0,
    "drift_spread": math.pi / 4,
    "drift_scale_min": 0.5,
    "drift_scale_max": 1.5,
    "evasion_radius": 25.0,
    "evasion_speed": 0.5,
    "n_obstacles": 0,
    "obstacle_radius": 7.5,
    "obstacle_gap": 7.5,
}
# Fields left out of to_dict at their default, so keys made before they existed are unchanged.
READING_DEFAULTS = {"boundary": BOUNDARY_RULES[0], **BEYOND_DEFAULTS}

_OWNER = "EnvConfig"


@dataclass(frozen=True)
class EnvConfig(ConfigMixin):
    """Search-model parameters; defaults are paper Table 1 and SPEC §1.

    Algorithm parameters of Table 1 (epsilon, omega2, M_e) live in the algorithm configs.
    """

    READING_DEFAULTS = READING_DEFAULTS

    width: float = 100.0  # m
    height: float = 100.0  # n
    n_agents: int = 3  # N_R
    n_targets: int = 15  # N_T
    detection_radius: float = 14.0  # R_v
    safe_distance: float = 1.0  # R_s
    avoidance_distance: float = 3.0  # D_a
    avoidance_factor: float = 0.8  # f_a
    speed: float = 1.0  # V_R
    yaw_actions_deg: tuple[float, ...] = (0.0, 20.0, -20.0)  # Δφ of Eq. 2, counter-clockwise
    max_yaw: float = math.pi / 4  # θ_max
    detection_prob: float = 0.9  # p_d
    false_alarm_prob: float = 0.1  # p_f
    odor_edges: tuple[float, float, float, float] = (14.0, 16.0, 18.0, 20.0)  # Eq. 5 ring edges
    odor_values: tuple[float, float, float] = (3.0, 2.0, 1.0)  # Eq. 5, innermost ring first
    find_reward: float = 5.0  # r_1, per agent per target
    all_found_reward: float = 100.0  # r_2
    boundary_penalty: float = -3.0  # r_p
    # SPEC §2.1 S6: r_p on every clipped move ("clip"), once per contact ("once"), or on every
    # clipped move with the heading reflected at the edge ("reflect").
    boundary: str = "clip"
    movement_cost: float = -1.0  # r_m, per agent
    collision_alpha: float = 1.0  # α of Eq. 6
    collision_beta: float = 0.1  # β of Eq. 6
    reference_direction: tuple[float, float] = (0.0, 1.0)  # R̄ of Eq. 6
    presence_penalty: float = 5.0  # ρ; last step adds ρ·R_p, R_p = -t/T_max
    max_steps: int = 400  # T_max
    gamma: float = 0.95  # γ (Eq. 7/12), used as the return discount
    omega1: float = 0.75  # ω₁ of Eq. 10
    start: str = "distributed"
    start_y: float = 5.0
    initial_heading: float = math.pi / 2
    target_mode: int | str = "mix"  # 0, 1, 2 or "mix" (mode 0 or 1 with prob. mix_prob_mode0)
    mix_prob_mode0: float = 0.5
    deter: bool = False  # mode 0: keep the base layout (True) or jitter it each episode
    target_jitter: float = 5.0  # mode 0, deter=False: uniform ±jitter per axis
    fixed_targets: tuple[tuple[float, float], ...] | None = None  # mode 2 layout; None = built-in
    fixed_layout_seed: int = 20240101  # mode 2 built-in layout, independent of the run's seed
    # SPEC §7, beyond the paper: moving targets (speeds in units per step, like V_R)...
    target_motion: str = "static"  # static, random_walk, drift or evasive
    target_max_speed: float = 0.1  # v_max of the random walk (and of evasive's walk)
    target_accel_ratio: float = 0.05  # σ_a / v_max: the walk's velocity noise per step
    current_speed: float = 0.1  # ‖c‖ of drift's current
    current_heading: float = 0.0  # direction of c, radians counter-clockwise from east
    drift_spread: float = math.pi / 4  # drift: each target's copy of c turns by U(-spread, spread)
    drift_scale_min: float = 0.5  # drift: ... and is scaled by U(min, max)
    drift_scale_max: float = 1.5
    evasion_radius: float = 25.0  # R_e
    evasion_speed: float = 0.5  # v_e, below V_R
    # ... and circular obstacles.
    n_obstacles: int = 0  # N_O
    obstacle_radius: float = 7.5  # R_O
    obstacle_gap: float = 7.5  # least edge-to-edge distance between two obstacles

    def __post_init__(self) -> None:
        # JSON gives lists; store tuples so the config stays hashable and frozen.
        for name in ("yaw_actions_deg", "odor_edges", "odor_values", "reference_direction"):
            value = getattr(self, name)
            if isinstance(value, list):
                object.__setattr__(self, name, tuple(value))
        if isinstance(self.fixed_targets, list):
            object.__setattr__(self, "fixed_targets", tuple(tuple(p) for p in self.fixed_targets))
        self._validate()

    def _validate(self) -> None:
        o = _OWNER
        check_real(o, "width", self.width, 0.0, lo_open=True)
        check_real(o, "height", self.height, 0.0, lo_open=True)
        check_int(o, "n_agents", self.n_agents, 1, 64)
        check_int(o, "n_targets", self.n_targets, 1, 1024)
        check_real(o, "avoidance_distance", self.avoidance_distance, 0.0, lo_open=True)
        check_real(o, "safe_distance", self.safe_distance, 0.0, self.avoidance_distance, True, True)
        check_real(o, "detection_radius", self.detection_radius, 0.0, lo_open=True)
        check_real(o, "avoidance_factor", self.avoidance_factor, 0.0)
        check_real(o, "speed", self.speed, 0.0, lo_open=True)
        check_real(o, "max_yaw", self.max_yaw, 0.0, math.pi)
        _check_tuple(o, "yaw_actions_deg", self.yaw_actions_deg, 2, 16)
        limit = math.degrees(self.max_yaw)
        for k, a in enumerate(self.yaw_actions_deg):
            check_real(o, f"yaw_actions_deg[{k}]", a)
            if abs(a) > limit * (1 + 1e-12):
                fail(o, f"yaw_actions_deg[{k}]", a, f"|Δφ| <= θ_max = {limit:g} degrees")
        check_real(o, "detection_prob", self.detection_prob, 0.0, 1.0)
        check_real(o, "false_alarm_prob", self.false_alarm_prob, 0.0, 1.0)
        _check_tuple(o, "odor_edges", self.odor_edges, 4, 4)
        for k, e in enumerate(self.odor_edges):
            check_real(o, f"odor_edges[{k}]", e, 0.0)
        if any(b <= a for a, b in zip(self.odor_edges, self.odor_edges[1:], strict=False)):
            fail(o, "odor_edges", self.odor_edges, "4 strictly increasing distances")
        _check_tuple(o, "odor_values", self.odor_values, 3, 3)
        for k, v in enumerate(self.odor_values):
            check_real(o, f"odor_values[{k}]", v)
        for name in (
            "find_reward",
            "all_found_reward",
            "boundary_penalty",
            "movement_cost",
            "collision_alpha",
            "collision_beta",
            "presence_penalty",
        ):
            check_real(o, name, getattr(self, name))
        check_choice(o, "boundary", self.boundary, BOUNDARY_RULES)
        _check_tuple(o, "reference_direction", self.reference_direction, 2, 2)
        for k, v in enumerate(self.reference_direction):
            check_real(o, f"reference_direction[{k}]", v)
        if math.hypot(*self.reference_direction) == 0.0:
            fail(o, "reference_direction", self.reference_direction, "a non-zero 2-vector")
        check_int(o, "max_steps", self.max_steps, 1, 1_000_000)
        check_real(o, "gamma", self.gamma, 0.0, 1.0)
        check_real(o, "omega1", self.omega1, 0.0, 1.0)
        check_choice(o, "start", self.start, START_MODES)
        check_real(o, "start_y", self.start_y, 0.0, self.height)
        check_real(o, "initial_heading", self.initial_heading)
        check_choice(o, "target_mode", self.target_mode, TARGET_MODES)
        check_real(o, "mix_prob_mode0", self.mix_prob_mode0, 0.0, 1.0)
        check_bool(o, "deter", self.deter)
        check_real(o, "target_jitter", self.target_jitter, 0.0)
        check_int(o, "fixed_layout_seed", self.fixed_layout_seed, 0, 2**63 - 1)
        if self.fixed_targets is not None:
            pts = self.fixed_targets
            if not isinstance(pts, tuple) or len(pts) != self.n_targets:
                fail(o, "fixed_targets", pts, f"None or n_targets={self.n_targets} (x, y) pairs")
            for k, p in enumerate(pts):
                if not isinstance(p, tuple) or len(p) != 2:
                    fail(o, f"fixed_targets[{k}]", p, "an (x, y) pair")
                check_real(o, f"fixed_targets[{k}][0]", p[0], 0.0, self.width)
                check_real(o, f"fixed_targets[{k}][1]", p[1], 0.0, self.height)
        for k, (x, y) in enumerate(start_positions(self)):
            if not (0.0 <= x <= self.width and 0.0 <= y <= self.height):
                fail(
                    o,
                    "start",
                    self.start,
                    f"a layout whose agents fit in the area (agent {k} would start at "
                    f"({x:.3g}, {y:.3g}), outside [0, {self.width}] x [0, {self.height}])",
                )
        self._validate_motion()
        self._validate_obstacles()

    def _validate_motion(self) -> None:
        """SPEC §7's target speeds: the active mode's no faster than the agents, v_e strictly
        slower; the other modes' only finite and non-negative (V_R may be changed alone)."""
        o, m = _OWNER, self.target_motion
        check_choice(o, "target_motion", m, TARGET_MOTIONS)
        walk = m in ("random_walk", "evasive")
        check_real(
            o, "target_max_speed", self.target_max_speed, 0.0, self.speed if walk else math.inf
        )
        check_real(o, "target_accel_ratio", self.target_accel_ratio, 0.0)
        check_real(o, "drift_spread", self.drift_spread, 0.0, math.pi)
        check_real(o, "drift_scale_max", self.drift_scale_max, 0.0)
        check_real(o, "drift_scale_min", self.drift_scale_min, 0.0, self.drift_scale_max)
        # A drift velocity is the mean of c and a copy scaled by at most drift_scale_max.
        fastest = 2 * self.speed / (1 + self.drift_scale_max) if m == "drift" else math.inf
        check_real(o, "current_speed", self.current_speed, 0.0, fastest)
        check_real(o, "current_heading", self.current_heading)
        check_real(o, "evasion_radius", self.evasion_radius, 0.0)
        v_e = self.speed if m == "evasive" else math.inf
        check_real(o, "evasion_speed", self.evasion_speed, 0.0, v_e, hi_open=True)  # v_e < V_R

    def _validate_obstacles(self) -> None:
        """SPEC §7's obstacles: sizes, then a placement that must succeed within 1 000 draws."""
        o = _OWNER
        check_int(o, "n_obstacles", self.n_obstacles, 0, 64)
        side = min(self.width, self.height)
        check_real(o, "obstacle_radius", self.obstacle_radius, 0.0, side / 2, lo_open=True)
        check_real(o, "obstacle_gap", self.obstacle_gap, 0.0)
        if self.n_obstacles == 0:
            return
        from mtsearch.env.obstacles import MAX_DRAWS, placeable

        if not placeable(self):
            fail(
                o,
                "n_obstacles",
                self.n_obstacles,
                f"a number of circles of obstacle_radius = {self.obstacle_radius:g}, "
                f"obstacle_gap = {self.obstacle_gap:g} apart edge to edge, at least "
                f"obstacle_radius from the walls and obstacle_radius + avoidance_distance from "
                f"every start, that {MAX_DRAWS} draws per circle place",
            )

    @property
    def beyond(self) -> bool:
        """Moving targets or obstacles: the task of SPEC §7 rather than the paper's."""
        return self.target_motion != "static" or self.n_obstacles > 0

    @property
    def yaw_actions(self) -> tuple[float, ...]:
        """Δφ in radians, one per discrete action."""
        return tuple(math.radians(a) for a in self.yaw_actions_deg)

    @property
    def n_actions(self) -> int:
        return len(self.yaw_actions_deg)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> EnvConfig:
        return cls.from_dict(json.loads(text))


def field_names() -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(EnvConfig))


def _check_tuple(owner: str, name: str, value: Any, lo: int, hi: int) -> None:
    if not isinstance(value, tuple) or not lo <= len(value) <= hi:
        size = f"{lo}" if lo == hi else f"{lo} to {hi}"
        fail(owner, name, value, f"a list of {size} numbers")


def start_positions(cfg: EnvConfig) -> list[tuple[float, float]]:
    """SPEC §1 start layouts: distributed along the bottom edge, or centralized 2·R_s apart."""
    n = cfg.n_agents
    if cfg.start == "distributed":
        return [((k + 0.5) * cfg.width / n, cfg.start_y) for k in range(n)]
    spacing = 2.0 * cfg.safe_distance
    return [(cfg.width / 2 + (k - (n - 1) / 2) * spacing, cfg.start_y) for k in range(n)]
