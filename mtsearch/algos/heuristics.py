"""Heuristic references no paper row has (SPEC §4): uniform random actions and a
boustrophedon (lawnmower) sweep split between the agents, in two plans: "sweep" (lanes 2·R_v
apart, SPEC §4 as first written; kept so its stored runs stay explainable) and "sweep-cover"
(SPEC §4 revision 2: lanes close enough that every point passes within R_v of an agent).
"sweep-cycle" (SPEC §7) flies sweep-cover's lanes in a cycle until T_max, for targets that
move; with obstacles, every sweep detours around them (`detour`).

Neither learns: `train` only scores the evaluation protocols. Their "training curve" is the
paper protocol's episodes, since a fixed policy's training episodes would be draws from the
same distribution.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from mtsearch.algos import detour
from mtsearch.algos.population import PopulationAlgorithm, PopulationTrainer, Progress
from mtsearch.algos.registry import population_specs
from mtsearch.config import EnvConfig
from mtsearch.protocol import EPISODE_KEYS, beyond_keys


class RandomPolicy:
    """Uniform actions; run r draws from its own generator, so populations do not mix draws."""

    def __init__(self, env_configs: Sequence[EnvConfig], seeds: Sequence[int]) -> None:
        self.n_actions = [c.n_actions for c in env_configs]
        self.rngs = [np.random.default_rng([int(s), 21]) for s in seeds]

    def reset(self, runs: np.ndarray) -> None:
        self._runs = np.asarray(runs)

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        b, n, _ = obs.shape
        out = np.zeros((b, n), dtype=np.int64)
        for r in np.unique(self._runs):
            rows = np.flatnonzero(self._runs == r)
            out[rows] = self.rngs[r].integers(0, self.n_actions[r], size=(len(rows), n))
        return out


def sweep_lanes(cfg: EnvConfig) -> np.ndarray:
    """Lane x-positions 2·R_v apart from x = R_v, plus one at m − R_v if the last leaves a gap."""
    r = cfg.detection_radius
    if 2 * r >= cfg.width:
        return np.array([cfg.width / 2])
    lanes = list(np.arange(r, cfg.width - r + 1e-9, 2 * r))
    if lanes[-1] + r < cfg.width - 1e-9:
        lanes.append(cfg.width - r)
    return np.array(lanes)


def turning_radius(cfg: EnvConfig) -> float:
    """Radius of the tightest circle the agent can fly: chord V_R per smallest non-zero yaw."""
    turn = min((abs(a) for a in cfg.yaw_actions if a != 0.0), default=math.pi)
    return cfg.speed / (2 * math.sin(turn / 2))


def waypoint_tolerance(cfg: EnvConfig) -> float:
    """Distance at which an agent takes its next waypoint: a turning radius plus one step, so
    it can start the turn onto the next leg before it overshoots the waypoint."""
    return turning_radius(cfg) + cfg.speed


def sweep_plan(cfg: EnvConfig) -> list[np.ndarray]:
    """Waypoints of "sweep": lanes of `sweep_lanes`, ending two turning radii from the top and
    bottom edges, so the turns between lanes stay inside the area."""
    return _boustrophedon(cfg, sweep_lanes(cfg), min(2 * turning_radius(cfg), cfg.height / 2))


def cover_half_spacing(cfg: EnvConfig) -> float:
    """Largest h such that lanes 2h apart, the outer ones h from the side edges and all ending
    R_turn from the top and bottom edges, leave no point farther than R_v from every track.

    An agent's track stays within tol (`waypoint_tolerance`) of every point of its lanes
    (docs/interpretations.md, "Covering sweep"), so a point within R_v − tol of a lane is seen.
    The farthest points from the lanes are on the top and bottom edges, midway between lanes
    (and the corners): h² + R_turn² = (R_v − tol)².
    """
    reach = cfg.detection_radius - waypoint_tolerance(cfg)
    end = turning_radius(cfg)
    if reach <= end:
        raise ValueError(
            f"sweep-cover: R_v = {cfg.detection_radius:g} leaves no lane spacing: it needs "
            f"R_v > 2·R_turn + V_R = {waypoint_tolerance(cfg) + end:g}"
        )
    return math.sqrt(reach**2 - end**2)


def cover_lanes(cfg: EnvConfig) -> np.ndarray:
    """The fewest lanes at most 2h apart (h = `cover_half_spacing`), evenly spread: lane k at
    (k + ½)·m / L, so the outer lanes sit m / (2L) <= h from the side edges."""
    count = math.ceil(cfg.width / (2 * cover_half_spacing(cfg)))
    return (np.arange(count) + 0.5) * cfg.width / count


def cover_plan(cfg: EnvConfig) -> list[np.ndarray]:
    """Waypoints of "sweep-cover": lanes of `cover_lanes`, ending R_turn from the top and bottom
    edges (a turn carries an agent at most R_turn past the line where it starts)."""
    return _boustrophedon(cfg, cover_lanes(cfg), min(turning_radius(cfg), cfg.height / 2))


def _boustrophedon(cfg: EnvConfig, lanes: np.ndarray, end: float) -> list[np.ndarray]:
    """Waypoints [W, 2] per agent: its contiguous share of the lanes, up one lane, down the
    next, each lane from y = end to y = n − end."""
    y_lo, y_hi = end, max(cfg.height - end, end)
    shares = np.array_split(lanes, cfg.n_agents)
    plans = []
    for i, share in enumerate(shares):
        if share.size == 0:
            # More agents than lanes: extra agents re-sweep the lane nearest their share index.
            share = lanes[[min(i * len(lanes) // cfg.n_agents, len(lanes) - 1)]]
        points = []
        for j, x in enumerate(share):
            ys = (y_lo, y_hi) if j % 2 == 0 else (y_hi, y_lo)
            points += [(x, ys[0]), (x, ys[1])]
        plans.append(np.array(points))
    return plans


class SweepPolicy:
    """Follows each agent's lane waypoints, turning by the yaw action closest to the bearing;
    at the end of its plan an agent sweeps it back in reverse, or with `cyclic` starts it
    again from its first waypoint. Reads pose from the observation (own x/m, y/n, cos φ, sin φ:
    SPEC §1) and, with obstacles, the obstacle sensor (SPEC §7), so it needs no access to the
    env."""

    def __init__(
        self,
        env_configs: Sequence[EnvConfig],
        plan: Callable[[EnvConfig], list[np.ndarray]] = sweep_plan,
        cyclic: bool = False,
    ) -> None:
        self.configs = list(env_configs)
        self.plans = [plan(c) for c in self.configs]
        self.tol = [waypoint_tolerance(c) for c in self.configs]
        self.cyclic = cyclic

    def reset(self, runs: np.ndarray) -> None:
        self._runs = np.asarray(runs)
        n = self.configs[0].n_agents
        self._idx = np.zeros((len(runs), n), dtype=np.int64)
        self._dir = np.ones((len(runs), n), dtype=np.int64)
        self._side = np.zeros((len(runs), n), dtype=np.int64)  # detour side, 0 = none

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        b, n, _ = obs.shape
        out = np.zeros((b, n), dtype=np.int64)
        for e in range(b):
            r = self._runs[e]
            cfg, plans = self.configs[r], self.plans[r]
            yaw = np.array(cfg.yaw_actions)
            for i in range(n):
                x, y = obs[e, i, 0] * cfg.width, obs[e, i, 1] * cfg.height
                heading = math.atan2(obs[e, i, 3], obs[e, i, 2])
                plan = plans[i]
                centre = None
                if cfg.n_obstacles:
                    centre = detour.seen_centre(cfg, x, y, heading, obs[e, i, -3:])
                w = self._waypoint(plan[self._idx[e, i]], centre, r)
                # A waypoint an obstacle hides against a wall counts as reached.
                if (w is None or math.hypot(w[0] - x, w[1] - y) < self.tol[r]) and len(plan) > 1:
                    nxt = self._idx[e, i] + self._dir[e, i]
                    if self.cyclic and nxt == len(plan):
                        nxt = 0
                    elif not 0 <= nxt < len(plan):
                        self._dir[e, i] *= -1
                        nxt = self._idx[e, i] + self._dir[e, i]
                    self._idx[e, i] = nxt
                    w = self._waypoint(plan[nxt], centre, r)
                wx, wy = plan[self._idx[e, i]] if w is None else w
                bearing = math.atan2(wy - y, wx - x)
                miss = np.abs(np.angle(np.exp(1j * (bearing - heading - yaw))))
                if centre is not None:
                    bearing = self._around(cfg, e, i, (x, y), (wx, wy), centre, bearing)
                    miss = np.abs(np.angle(np.exp(1j * (bearing - heading - yaw))))
                    # SPEC §7: never into the obstacle, while some action keeps clear of it.
                    safe = detour.safe_actions(cfg, x, y, heading, centre)
                    miss = np.where(safe, miss, np.inf) if any(safe) else miss
                out[e, i] = int(np.argmin(miss))
        return out

    def _waypoint(self, w, centre, r: int) -> tuple[float, float] | None:
        """The waypoint, moved out of the detour circle of a seen obstacle (SPEC §7); None
        where that puts it outside the area."""
        if centre is None:
            return w[0], w[1]
        return detour.clear_waypoint(self.configs[r], centre, w, self.tol[r])

    def _around(self, cfg, e: int, i: int, p, w, centre, bearing: float) -> float:
        """The bearing to the waypoint, or around the obstacle while it is in the way, on the
        side chosen when the detour began (SPEC §7)."""
        if not detour.blocks(cfg, p, w, centre):
            self._side[e, i] = 0
            return bearing
        if self._side[e, i] == 0:
            self._side[e, i] = detour.side(p, w, centre)
        return detour.detour_bearing(cfg, p, centre, int(self._side[e, i]))


class HeuristicTrainer(PopulationTrainer):
    """No training: the paper protocol's episodes stand for its checkpoints (and its curves),
    then the final protocol, per run."""

    def __init__(self, algo: Heuristic, specs: list, progress: Progress = None) -> None:
        cfg = algo.config(specs[0])
        super().__init__(
            algo.name,
            [s.key for s in specs],
            [s.seed for s in specs],
            [s.env for s in specs],
            episodes=0,
            checkpoints=cfg.checkpoints,
            final_episodes=cfg.final_episodes,
            ckpt_at=np.arange(cfg.checkpoints, dtype=np.int64),
        )
        self.make_policy, self.report = algo.make_policy, progress
        self.ckpt = {key: [] for key in EPISODE_KEYS + beyond_keys(self.env_configs)}
        # One policy plays every checkpoint: its draws run on from one protocol episode to the
        # next, as a fixed policy's would.
        self.population_policy = self.make_policy(self.env_configs, self.seeds)

    def _checkpoint_policy(self):
        return self.population_policy

    def _policy(self, runs):
        runs = list(runs)
        return self.make_policy([self.env_configs[r] for r in runs], [self.seeds[r] for r in runs])

    def _run_curves(self, r: int) -> dict[str, np.ndarray]:
        return {k: np.stack(v, axis=1)[r].copy() for k, v in self.ckpt.items() if k != "success"}

    def _result_episodes(self) -> int:
        return len(self.ckpt_at) + self.final_episodes

    def _weights(self, r: int) -> dict[str, np.ndarray]:
        return {}

    def _result(self, r: int, spec, checkpoints: dict[str, np.ndarray]):
        result = super()._result(r, spec, checkpoints)
        if self.report is not None:
            self.report(1)
        return result


class Heuristic(PopulationAlgorithm):
    """Registry object of "random" / "sweep" / "sweep-cover" / "sweep-cycle": a fixed policy's
    protocols."""

    trainer_cls = HeuristicTrainer

    def __init__(self, name: str, make_policy: Callable[[list, list], Any]) -> None:
        super().__init__(name)
        self.make_policy = make_policy

    def train(self, specs, device="cpu", progress: Progress = None) -> Iterator:
        """No training (and nothing to resume): scores the paper and final protocols and
        yields each RunResult."""
        specs = population_specs(self, specs)
        trainer = HeuristicTrainer(self, specs, progress)
        trainer.train()
        yield from trainer.results(specs)


RANDOM = Heuristic("random", lambda configs, seeds: RandomPolicy(configs, seeds))
SWEEP = Heuristic("sweep", lambda configs, seeds: SweepPolicy(configs))
SWEEP_COVER = Heuristic("sweep-cover", lambda configs, seeds: SweepPolicy(configs, cover_plan))
SWEEP_CYCLE = Heuristic(
    "sweep-cycle", lambda configs, seeds: SweepPolicy(configs, cover_plan, cyclic=True)
)
