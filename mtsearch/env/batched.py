"""BatchedSearchEnv: B independent episodes of the search model, stepped by numba kernels."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from mtsearch.config import EnvConfig
from mtsearch.env import kernels as K
from mtsearch.env.generator import MODE_CODES, base_layout, start_layout
from mtsearch.env.motion import MOTION_CODES
from mtsearch.env.types import EnvRecord, EnvState, EnvTables, Scratch
from mtsearch.rng import new_streams

_OWNER = "BatchedSearchEnv"
_MAX_SEED = 2**63 - 1


def _bad(field: str, value: Any, allowed: str) -> ValueError:
    shown = repr(value)
    if isinstance(value, np.ndarray) and value.ndim > 0:
        shown = f"<array shape={value.shape} dtype={value.dtype}>"
    elif len(shown) > 60:
        shown = shown[:57] + "..."
    return ValueError(f"{_OWNER}.{field} = {shown} is invalid: allowed {allowed}")


def _is_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def param_row(config: EnvConfig) -> np.ndarray:
    """The kernels' parameter row of one config (columns P_* of kernels.py)."""
    p = np.zeros(K.N_PARAMS)
    p[K.P_WIDTH] = config.width
    p[K.P_HEIGHT] = config.height
    p[K.P_DET_R2] = config.detection_radius**2
    p[K.P_SAFE] = config.safe_distance
    p[K.P_AVOID] = config.avoidance_distance
    p[K.P_AVOID_FACTOR] = config.avoidance_factor
    p[K.P_SPEED] = config.speed
    p[K.P_PD] = config.detection_prob
    p[K.P_PF] = config.false_alarm_prob
    p[K.P_R1] = config.find_reward
    p[K.P_R2] = config.all_found_reward
    p[K.P_RP] = config.boundary_penalty
    p[K.P_RM] = config.movement_cost
    p[K.P_ALPHA] = config.collision_alpha
    p[K.P_BETA] = config.collision_beta
    norm = math.hypot(*config.reference_direction)
    p[K.P_REFX] = config.reference_direction[0] / norm
    p[K.P_REFY] = config.reference_direction[1] / norm
    p[K.P_RHO] = config.presence_penalty
    p[K.P_ODOR_NORM] = max(abs(v) for v in config.odor_values) or 1.0
    p[K.P_MIX] = config.mix_prob_mode0
    p[K.P_JITTER] = config.target_jitter
    p[K.P_HEADING0] = K.wrap_angle(config.initial_heading)
    p[K.P_DETER] = 1.0 if config.deter else 0.0
    p[K.P_MODE] = MODE_CODES[config.target_mode]
    for k, e in enumerate(config.odor_edges):
        p[K.P_EDGE2 + k] = e * e
    # Odor of each ring bit set of the kernels' scan (Eq. 5): the largest value among the rings
    # present (ring 0 inside the innermost edge and ring 4 past the outer one smell 0), 0 if none.
    ring_values = (0.0, *config.odor_values, 0.0)
    for bits in range(K.RING_SETS):
        present = [v for r, v in enumerate(ring_values) if bits >> r & 1]
        p[K.P_ODOR_TABLE + bits] = max(present, default=0.0)
    p[K.P_INV_W] = 1.0 / p[K.P_WIDTH]
    p[K.P_INV_H] = 1.0 / p[K.P_HEIGHT]
    p[K.P_INV_ODOR] = 1.0 / p[K.P_ODOR_NORM]
    p[K.P_GAIN] = p[K.P_SAFE] * p[K.P_AVOID_FACTOR] * p[K.P_SPEED]
    p[K.P_BETA_PI] = p[K.P_BETA] / math.pi
    p[K.P_SAFE2] = p[K.P_SAFE] * p[K.P_SAFE]
    p[K.P_AVOID2] = p[K.P_AVOID] * p[K.P_AVOID]
    p[K.P_ONCE] = 1.0 if config.boundary == "once" else 0.0
    p[K.P_REFLECT] = 1.0 if config.boundary == "reflect" else 0.0
    # SPEC §7.
    p[K.P_MOTION] = MOTION_CODES[config.target_motion]
    p[K.P_VMAX] = config.target_max_speed
    p[K.P_SIGMA] = config.target_accel_ratio * config.target_max_speed  # σ_a = ratio·v_max
    p[K.P_EVADE_R2] = config.evasion_radius**2
    p[K.P_VE] = config.evasion_speed
    p[K.P_CUR_X] = config.current_speed * math.cos(config.current_heading)
    p[K.P_CUR_Y] = config.current_speed * math.sin(config.current_heading)
    p[K.P_SPREAD] = config.drift_spread
    p[K.P_SCALE_LO] = config.drift_scale_min
    p[K.P_SCALE_HI] = config.drift_scale_max
    p[K.P_OBST_R] = config.obstacle_radius
    p[K.P_OBST_R2] = config.obstacle_radius**2
    p[K.P_GAP] = config.obstacle_gap
    p[K.P_CLEAR] = config.obstacle_radius + config.avoidance_distance
    p[K.P_INV_RV] = 1.0 / config.detection_radius
    return p


class RewardComponents(Mapping):
    """info["reward_components"] of a step: component name -> its [B] column of the step's
    components [B, C], a view made on access (building a dict of all seven views costs ~1 µs,
    ~1 % of a step at B = 1024)."""

    __slots__ = ("_comps",)
    _COLUMN = {name: c for c, name in enumerate(K.COMPONENTS)}

    def __init__(self, comps: np.ndarray) -> None:
        self._comps = comps

    def __getitem__(self, name: str) -> np.ndarray:
        return self._comps[:, self._COLUMN[name]]

    def __iter__(self) -> Iterator[str]:
        return iter(K.COMPONENTS)

    def __len__(self) -> int:
        return K.N_COMPONENTS

    def __repr__(self) -> str:
        return f"RewardComponents({dict(self)!r})"


def _wrap_headings(heading: np.ndarray) -> np.ndarray:
    """Headings into [-π, π), the kernels' convention."""
    return heading - 2.0 * np.pi * np.floor((heading + np.pi) / (2.0 * np.pi))


class BatchedSearchEnv:
    """B independent search episodes (paper §3) stepped together.

    `config`: one EnvConfig (then `num_envs` is required) or B configs that agree on
    n_agents, n_targets, max_steps and the number of actions. With an int `seed`, env b draws
    from stream key (seed, stream + b); with B seeds, env b draws from (seeds[b], stream).
    The mode-0 base layout of env b depends only on its seed, never on the stream.

    `threads` > 1 steps chunks of the batch in parallel (numba threads); results are the same
    numbers as with one thread.

    No auto-reset: once an env is done (terminated or truncated) its later steps are no-ops
    with zero reward and flags kept, until reset() (or reset(mask) for some envs) starts it anew.
    """

    def __init__(
        self,
        config: EnvConfig | Sequence[EnvConfig],
        num_envs: int | None = None,
        seed: int | Sequence[int] = 0,
        stream: int = 0,
        *,
        threads: int = 1,
    ) -> None:
        configs = self._configs(config, num_envs)
        n_batch = len(configs)
        if not _is_int(threads) or threads < 1:
            raise _bad("threads", threads, "an integer >= 1 (step() splits the batch into chunks)")
        self.threads = int(threads)
        if not _is_int(stream) or not 0 <= stream <= _MAX_SEED:
            raise _bad("stream", stream, f"an integer in [0, {_MAX_SEED}]")
        if _is_int(seed):
            if not 0 <= seed <= _MAX_SEED:
                raise _bad("seed", seed, f"an integer in [0, {_MAX_SEED}]")
            seeds = [int(seed)] * n_batch
            streams = [int(stream) + b for b in range(n_batch)]
        else:
            seeds = list(seed) if isinstance(seed, Sequence | np.ndarray) else None
            if seeds is None or len(seeds) != n_batch:
                raise _bad("seed", seed, f"an integer or a sequence of {n_batch} integers")
            for b, s in enumerate(seeds):
                if not _is_int(s) or not 0 <= s <= _MAX_SEED:
                    raise _bad(f"seed[{b}]", s, f"an integer in [0, {_MAX_SEED}]")
            seeds = [int(s) for s in seeds]
            streams = [int(stream)] * n_batch
        if streams[-1] > _MAX_SEED:
            raise _bad("stream", stream, f"stream + num_envs - 1 <= {_MAX_SEED}")

        first = configs[0]
        self.configs: tuple[EnvConfig, ...] = tuple(configs)
        self.config = first
        self.num_envs = n_batch
        self.n_agents = first.n_agents
        self.n_targets = first.n_targets
        self.n_actions = first.n_actions
        self.max_steps = first.max_steps
        self.n_obstacles = first.n_obstacles
        self.seeds = tuple(seeds)
        self.streams = tuple(streams)
        n, m = self.n_agents, self.n_targets

        # One parameter row per distinct config; env b reads row pidx[b].
        rows: dict[EnvConfig, int] = {}
        pidx = np.array([rows.setdefault(c, len(rows)) for c in configs], dtype=np.int64)
        params = np.ascontiguousarray(np.stack([param_row(c) for c in rows]))
        self._tables = EnvTables(
            params=params,
            pidx=pidx,
            # (Δφ, cos Δφ, sin Δφ) per action, with math's cos/sin as the reference uses.
            yaw=np.array(
                [[(a, math.cos(a), math.sin(a)) for a in c.yaw_actions] for c in rows],
                dtype=np.float64,
            ),
            envp=np.ascontiguousarray(params[pidx][:, K.ENV_COLUMNS].T),
            start=np.ascontiguousarray(np.stack([start_layout(c) for c in configs])),
            base=np.ascontiguousarray(
                np.stack([base_layout(c, s) for c, s in zip(configs, seeds, strict=True)])
            ),
            t_max=self.max_steps,
            n_actions=self.n_actions,
            rules=bool(params[:, [K.P_ONCE, K.P_REFLECT]].any()),
            motion=bool(params[:, K.P_MOTION].any()),
            obstacles=self.n_obstacles > 0,
        )
        m_pad = int(K.live_padded(m))
        self._state = EnvState(
            agents=np.zeros((K.N_PLANES, n, n_batch)),
            target_pos=np.zeros((n_batch, m, 2)),
            found=np.zeros((n_batch, m), dtype=np.bool_),
            found_step=np.full((n_batch, m), -1, dtype=np.int64),
            t=np.zeros(n_batch, dtype=np.int64),
            done=np.zeros(n_batch, dtype=np.bool_),
            terminated=np.zeros(n_batch, dtype=np.bool_),
            truncated=np.zeros(n_batch, dtype=np.bool_),
            sensor=np.zeros((n_batch, n)),
            odor=np.zeros((n_batch, n)),
            live=np.zeros((n_batch, m), dtype=np.int64),
            live_xy=np.zeros((n_batch, 2, m_pad)),
            n_live=np.zeros(n_batch, dtype=np.int64),
            rings=np.zeros((n_batch, n), dtype=np.int64),
            rng=new_streams(seeds, streams),
            target_vel=np.zeros((n_batch, m, 2)),
            obstacles=np.zeros((n_batch, self.n_obstacles, 2)),
            contacts=np.zeros(n_batch, dtype=np.int64),
            obstacle_xy=np.zeros((2, self.n_obstacles, n_batch)),
        )
        self._scratch = Scratch(
            push=np.zeros((n_batch, n, 2)),
            yawed=np.zeros((3, n, n_batch)),
            moved=np.zeros((K.N_MOVED, n_batch)),
            prev=np.zeros((K.N_PLANES, n, n_batch)),
            nearest=np.zeros((3, n_batch)),
        )
        self._obs_shape = (n_batch, n, K.observation_dim(n, self.n_obstacles))
        self._all = np.ones(n_batch, dtype=np.bool_)
        self._started = False
        self._link()

    def _link(self) -> None:
        """The record and the views on the records' arrays (what a pickle leaves out)."""
        # The kernels' handle on the three records: one argument that numba types fast.
        self._record = EnvRecord(self._tables, self._state, self._scratch)
        # Agent state with the batch innermost (kernels.py); agent_pos, heading and contact
        # view into it.
        agents = self._state.agents
        self._agent_pos = agents[K.A_X : K.A_Y + 1].transpose(2, 1, 0)
        self._heading = agents[K.A_PHI].T
        self._contact = agents[K.A_CONTACT].T
        self._unused: tuple[np.ndarray, ...] | None = None  # step_into's unused outputs

    # The StructRef record holds numba memory that cannot be pickled, and a pickled view would
    # come back as a copy cut off from the state it views; both are rebuilt on the copy's arrays.
    _LINKED = ("_record", "_agent_pos", "_heading", "_contact", "_unused")

    def __getstate__(self) -> dict[str, Any]:
        """The plain state: configs, tables, state (RNG states included) and scratch."""
        return {k: v for k, v in self.__dict__.items() if k not in self._LINKED}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._link()

    @staticmethod
    def _configs(config: Any, num_envs: Any) -> list[EnvConfig]:
        if isinstance(config, EnvConfig):
            if not _is_int(num_envs) or num_envs < 1:
                raise _bad("num_envs", num_envs, "an integer >= 1 when one config is given")
            return [config] * int(num_envs)
        if not isinstance(config, Sequence) or len(config) == 0:
            raise _bad("config", config, "an EnvConfig or a non-empty sequence of EnvConfig")
        configs = list(config)
        for b, c in enumerate(configs):
            if not isinstance(c, EnvConfig):
                raise _bad(f"config[{b}]", c, "an EnvConfig")
        if num_envs is not None and num_envs != len(configs):
            raise _bad("num_envs", num_envs, f"None or len(config) = {len(configs)}")
        first = configs[0]
        for b, c in enumerate(configs):
            for name in ("n_agents", "n_targets", "max_steps", "n_actions", "n_obstacles"):
                if getattr(c, name) != getattr(first, name):
                    raise _bad(
                        f"config[{b}].{name}",
                        getattr(c, name),
                        f"{getattr(first, name)} (all configs of a batch must agree on {name})",
                    )
        return configs

    # Sizes -----------------------------------------------------------------------------------
    @property
    def observation_dim(self) -> int:
        return K.observation_dim(self.n_agents, self.n_obstacles)

    @property
    def state_dim(self) -> int:
        return K.state_dim(self.n_agents, self.n_targets, self.n_obstacles)

    # Episode control -------------------------------------------------------------------------
    def reset(self, mask: Any = None) -> np.ndarray:
        """Start new episodes (all, or where the bool mask [B] is true); returns obs [B, N, D]."""
        if mask is None:
            mask = self._all
        else:
            arr = np.asarray(mask)
            if arr.dtype != np.bool_ or arr.shape != (self.num_envs,):
                raise _bad("reset.mask", mask, f"None or a bool array of shape ({self.num_envs},)")
            mask = np.ascontiguousarray(arr)
            if not self._started and not mask.all():
                raise _bad("reset.mask", mask, "all true (or None) on the first reset")
        K.reset_kernel(self._record, mask)
        self._started = True
        return self.observe()

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Apply actions [B, N] (ints in [0, n_actions)); returns obs, reward, terminated,
        truncated, info (reward_components, sensor, odor)."""
        # The kernel writes the per-step outputs straight into fresh arrays the caller owns,
        # so nothing is copied out of internal buffers (observe() recomputes obs from state).
        obs = np.empty(self._obs_shape)
        reward = np.empty(self.num_envs)
        comps = np.empty((self.num_envs, K.N_COMPONENTS))
        sensor = np.empty((self.num_envs, self.n_agents))
        odor = np.empty((self.num_envs, self.n_agents))
        self._step(actions, obs, reward, comps, sensor, odor)
        info = {"reward_components": RewardComponents(comps), "sensor": sensor, "odor": odor}
        return obs, reward, self._state.terminated.copy(), self._state.truncated.copy(), info

    def step_into(self, actions: Any, obs: np.ndarray, reward: np.ndarray) -> None:
        """step() for a training loop: obs [B, N, D] and reward [B] (float64, C-contiguous)
        are written into the caller's arrays, and no info is built; flags are in `done`."""
        if obs.shape != self._obs_shape or obs.dtype != np.float64 or not obs.flags.c_contiguous:
            raise _bad("step_into.obs", obs, f"a C-contiguous float64 array {self._obs_shape}")
        if reward.shape != (self.num_envs,) or reward.dtype != np.float64:
            raise _bad("step_into.reward", reward, f"a float64 array ({self.num_envs},)")
        if self._unused is None:
            b, n = self.num_envs, self.n_agents
            self._unused = (np.empty((b, K.N_COMPONENTS)), np.empty((b, n)), np.empty((b, n)))
        self._step(actions, obs, reward, *self._unused)

    def _step(self, actions, obs, reward, comps, sensor, odor) -> None:
        """The one kernel call of step() and step_into(), into the given output arrays."""
        if not self._started:
            raise RuntimeError(f"{_OWNER}.step called before reset()")
        acts = self._check_actions(actions)
        if self.threads > 1:
            valid = K.step_kernel_parallel(
                self._record, self.threads, acts, reward, comps, obs, sensor, odor
            )
        else:
            valid = K.step_checked(self._record, acts, reward, comps, obs, sensor, odor)
        if not valid:
            raise self._bad_actions(actions)

    def _check_actions(self, actions: Any) -> np.ndarray:
        """actions as a C-contiguous int64 [B, N] array; their range is checked by the kernel."""
        arr = np.asarray(actions)
        if arr.shape != (self.num_envs, self.n_agents) or arr.dtype.kind not in "iu":
            raise self._bad_actions(actions)
        if arr.dtype != np.int64 or not arr.flags.c_contiguous:
            arr = np.ascontiguousarray(arr, dtype=np.int64)
        return arr

    def _bad_actions(self, actions: Any) -> ValueError:
        shape = (self.num_envs, self.n_agents)
        allowed = f"an integer array of shape {shape} with values in [0, {self.n_actions - 1}]"
        return _bad("step.actions", actions, allowed)

    def record(self, envs: slice = slice(None)) -> EnvState:
        """A copy of the state record of these envs (batch axes cut to them)."""
        cut = {name: (slice(None), slice(None), envs) for name in ("agents", "obstacle_xy")}
        return EnvState(
            **{
                name: np.array(v[cut.get(name, envs)])
                for name, v in zip(EnvState._fields, self._state, strict=True)
            }
        )

    def state(self) -> np.ndarray:
        """Global state [B, S] (SPEC §1): agents' poses, targets' (x, y, found), t / T_max."""
        out = np.empty((self.num_envs, self.state_dim))
        K.state_kernel(self._record, out)
        return out

    def observe(self) -> np.ndarray:
        """The current observations [B, N, D]."""
        obs = np.empty(self._obs_shape)
        K.observe_into(self._record, obs)
        return obs

    def get_rng_state(self) -> np.ndarray:
        """The envs' RNG states [B, 4] (uint64): with the seeds they fix every later episode
        from a reset on, so a trainer saves them to resume between episodes."""
        return self._state.rng.copy()

    def set_rng_state(self, state: Any) -> None:
        """Restore states from get_rng_state (of an env with the same configs and seeds)."""
        rng = self._state.rng
        arr = np.asarray(state)
        if arr.shape != rng.shape or arr.dtype != np.uint64:
            raise _bad("set_rng_state.state", state, f"a uint64 array of shape {rng.shape}")
        rng[...] = arr

    def set_state(
        self,
        agent_pos: Any = None,
        heading: Any = None,
        target_pos: Any = None,
        found: Any = None,
        t: Any = None,
        contact: Any = None,
        target_vel: Any = None,
        obstacles: Any = None,
    ) -> np.ndarray:
        """Place agents, headings, targets, found flags, time, boundary contact flags
        (`contact`, SPEC §2.1 S6), target velocities and obstacle centres (SPEC §7) exactly;
        returns obs. Obstacles are taken as given (the placement rules are reset's).

        Each argument may have the full batch shape or lack the batch axis (then it applies
        to every env); one left out (None) keeps its value. Targets newly marked found get
        found_step = t; the sensor flag clears; envs with every target found count as
        terminated.
        The call is all or nothing: every argument is checked before anything is written.
        """
        b, n, m = self.num_envs, self.n_agents, self.n_targets
        if agent_pos is not None:
            agent_pos = self._points("agent_pos", agent_pos, n)
        if heading is not None:
            heading = _wrap_headings(self._array("heading", heading, (b, n), np.float64))
        if target_pos is not None:
            target_pos = self._points("target_pos", target_pos, m)
        if t is not None:
            arr = np.broadcast_to(np.asarray(t), (b,)) if np.ndim(t) == 0 else np.asarray(t)
            if arr.shape != (b,) or arr.dtype.kind not in "iu":
                raise _bad(
                    "set_state.t", t, f"an integer or {b} integers in [0, {self.max_steps - 1}]"
                )
            if arr.min() < 0 or arr.max() >= self.max_steps:
                raise _bad("set_state.t", t, f"integers in [0, {self.max_steps - 1}]")
            t = arr
        if found is not None:
            found = self._array("found", found, (b, m), np.bool_)
        if contact is not None:
            contact = self._array("contact", contact, (b, n), np.bool_)
        if target_vel is not None:
            target_vel = self._array("target_vel", target_vel, (b, m, 2), np.float64)
        if obstacles is not None:
            obstacles = self._points("obstacles", obstacles, self.n_obstacles)

        if not self._started:
            self.reset()
        if agent_pos is not None:
            self._agent_pos[...] = agent_pos
        if heading is not None:
            self._heading[...] = heading
        if target_pos is not None:
            self._state.target_pos[...] = target_pos
        s = self._state
        if t is not None:
            s.t[...] = t
        if found is not None:
            # After t: targets newly found get the new time as their found step.
            newly = found & ~s.found
            s.found_step[newly] = np.broadcast_to(s.t[:, None], (b, m))[newly]
            s.found_step[~found] = -1
            s.found[...] = found
        if contact is not None:
            self._contact[...] = contact
        if target_vel is not None:
            s.target_vel[...] = target_vel
        if obstacles is not None:
            s.obstacles[...] = obstacles
        s.sensor[...] = 0.0
        s.terminated[...] = s.found.all(axis=1)
        s.truncated[...] = False
        s.done[...] = s.terminated
        K.refresh_kernel(self._record)
        return self.observe()

    def _points(self, name: str, value: Any, count: int) -> np.ndarray:
        arr = self._array(name, value, (self.num_envs, count, 2), np.float64)
        params, pidx = self._tables.params, self._tables.pidx
        w = params[pidx, K.P_WIDTH, None]
        h = params[pidx, K.P_HEIGHT, None]
        inside = (arr[..., 0] >= 0) & (arr[..., 0] <= w) & (arr[..., 1] >= 0) & (arr[..., 1] <= h)
        if not inside.all():
            out = int(np.flatnonzero(~inside.all(axis=1))[0])
            area = f"[0, {w[out, 0]:.15g}] x [0, {h[out, 0]:.15g}]"
            if (w == w[0]).all() and (h == h[0]).all():
                allowed = f"points inside the area {area}"
            else:
                allowed = f"points inside each env's area (env {out}: {area})"
            raise _bad(f"set_state.{name}", value, allowed)
        return arr

    def _array(self, name: str, value: Any, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
        arr = np.asarray(value)
        ok_kind = arr.dtype == np.bool_ if dtype is np.bool_ else arr.dtype.kind in "iuf"
        if ok_kind and arr.shape == shape[1:]:
            arr = np.broadcast_to(arr, shape)
        if not ok_kind or arr.shape != shape or not np.isfinite(arr.astype(np.float64)).all():
            raise _bad(f"set_state.{name}", value, f"finite values of shape {shape} or {shape[1:]}")
        return np.ascontiguousarray(arr, dtype=dtype)

    # Read-only views -------------------------------------------------------------------------
    @property
    def _params(self) -> np.ndarray:
        """The parameter rows, one per distinct config (kernels.py columns P_*)."""
        return self._tables.params

    @staticmethod
    def _view(arr: np.ndarray) -> np.ndarray:
        v = arr.view()
        v.flags.writeable = False
        return v

    @property
    def agent_pos(self) -> np.ndarray:
        return self._view(self._agent_pos)

    @property
    def heading(self) -> np.ndarray:
        return self._view(self._heading)

    @property
    def contact(self) -> np.ndarray:
        """[B, N] bool, kept by the boundary rule "once" (SPEC §2.1 S6): the agent's last move
        ended on the area's edge. Reset to False at episode start; only "once" updates it."""
        return self._view(self._contact != 0.0)

    @property
    def target_pos(self) -> np.ndarray:
        return self._view(self._state.target_pos)

    @property
    def found(self) -> np.ndarray:
        return self._view(self._state.found)

    @property
    def found_step(self) -> np.ndarray:
        return self._view(self._state.found_step)

    @property
    def t(self) -> np.ndarray:
        return self._view(self._state.t)

    @property
    def done(self) -> np.ndarray:
        return self._view(self._state.done)

    @property
    def terminated(self) -> np.ndarray:
        return self._view(self._state.terminated)

    @property
    def truncated(self) -> np.ndarray:
        return self._view(self._state.truncated)

    @property
    def target_vel(self) -> np.ndarray:
        """[B, M, 2] target velocities (SPEC §7; zero for static targets)."""
        return self._view(self._state.target_vel)

    @property
    def obstacles(self) -> np.ndarray:
        """[B, K, 2] obstacle centres of the episodes (SPEC §7), radius config.obstacle_radius."""
        return self._view(self._state.obstacles)

    @property
    def contacts(self) -> np.ndarray:
        """[B] obstacle contacts (moves not made) of each episode so far (SPEC §7)."""
        return self._view(self._state.contacts)

    @property
    def sensor(self) -> np.ndarray:
        return self._view(self._state.sensor)

    @property
    def odor(self) -> np.ndarray:
        return self._view(self._state.odor)
