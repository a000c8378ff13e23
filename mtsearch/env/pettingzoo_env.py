"""parallel_env: one search episode as a PettingZoo ParallelEnv, on the batched kernels."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import parallel_to_aec

from mtsearch.config import EnvConfig
from mtsearch.env.batched import BatchedSearchEnv, _is_int
from mtsearch.env.kernels import COMPONENTS
from mtsearch.env.viewer import Window, render_frame

RENDER_MODES = ("human", "rgb_array")
RENDER_FPS = 10
MAX_CYCLES = 1_000_000  # EnvConfig.max_steps's bound


def _bad(field: str, value: Any, allowed: str) -> ValueError:
    """BatchedSearchEnv's error phrasing, for parallel_env's own input."""
    shown = repr(value)
    if len(shown) > 60:
        shown = shown[:57] + "..."
    return ValueError(f"parallel_env.{field} = {shown} is invalid: allowed {allowed}")


def _float_dtype(dtype: Any) -> np.dtype:
    allowed = "np.float32 (the default) or np.float64, as a numpy type, dtype or name"
    try:
        dt = None if dtype is None or isinstance(dtype, bool) else np.dtype(dtype)
    except (TypeError, ValueError):
        dt = None
    if dt not in (np.float32, np.float64):
        raise _bad("dtype", dtype, allowed)
    return dt


class SearchParallelEnv(ParallelEnv):
    """N agents share the team reward of Eq. 7; each sees its SPEC §1 observation.

    reset(seed=s) starts the episode stream (s, 0) anew; reset() continues the current one.
    All agents finish together (all targets found, or T_max; `max_cycles`, PettingZoo's name,
    sets T_max in place of config.max_steps).

    Observations and state are BatchedSearchEnv's clipped to [-1, 1], then cast to `dtype`
    (float32 by default, as most PettingZoo envs and their clients' networks use; float64
    gives the kernels' numbers). The kernels keep (cos φ, sin φ) by the angle-sum rule, whose
    rounding drifts a few ulp past ±1; the clip moves only those entries (the others lie in
    [-1, 1] already), by that much. The batched env and the trainers stay float64.

    Each agent's info has the same flat scalar keys at reset and step: `reward_<component>`
    (the team reward's terms, 0.0 at reset), `sensor` and `odor` (the agent's detection flag
    and odor of the last step or reset) and `targets_found` (the team's count so far).
    """

    metadata = {
        "render_modes": list(RENDER_MODES),
        "name": "mtsearch_v0",
        "is_parallelizable": True,
        "render_fps": RENDER_FPS,
    }

    def __init__(
        self,
        config: EnvConfig | None = None,
        seed: int = 0,
        render_mode: str | None = None,
        *,
        max_cycles: int | None = None,
        dtype: Any = np.float32,
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise _bad("render_mode", render_mode, "None, 'human', 'rgb_array'")
        self.dtype = _float_dtype(dtype)
        config = config if config is not None else EnvConfig()
        if max_cycles is not None:
            if not _is_int(max_cycles) or not 1 <= max_cycles <= MAX_CYCLES:
                allowed = f"None or an integer in [1, {MAX_CYCLES}] (T_max, config.max_steps)"
                raise _bad("max_cycles", max_cycles, allowed)
            config = config.replace(max_steps=int(max_cycles))
        self.config = config
        self.render_mode = render_mode
        self.possible_agents = [f"agent_{i}" for i in range(self.config.n_agents)]
        self.agents: list[str] = []
        self._env = BatchedSearchEnv(self.config, 1, seed=seed)
        self._trail: list[np.ndarray] = []
        self._target_trail: list[np.ndarray] = []
        self._window = Window(RENDER_FPS) if render_mode == "human" else None
        dim = self._env.observation_dim
        self._obs_space = spaces.Box(-1.0, 1.0, shape=(dim,), dtype=self.dtype)
        self._act_space = spaces.Discrete(self.config.n_actions)
        self.state_space = spaces.Box(-1.0, 1.0, shape=(self._env.state_dim,), dtype=self.dtype)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space  # one shared object, as the API asks

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_space

    @property
    def batched(self) -> BatchedSearchEnv:
        """The underlying one-env BatchedSearchEnv (views, set_state)."""
        return self._env

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._env = BatchedSearchEnv(self.config, 1, seed=seed)
        obs = self._env.reset()[0]
        self.agents = list(self.possible_agents)
        self._trail = [self._env.agent_pos[0].copy()]
        self._target_trail = [self._env.target_pos[0].copy()]
        return self._split(obs), self._infos(dict.fromkeys(COMPONENTS, 0.0))

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("parallel_env.step called on a finished episode; call reset()")
        obs, reward, term, trunc, info = self._env.step(self._actions(actions))
        self._trail.append(self._env.agent_pos[0].copy())
        self._target_trail.append(self._env.target_pos[0].copy())
        r = float(reward[0])
        agents = self.agents
        observations = self._split(obs[0])
        rewards = dict.fromkeys(agents, r)
        terminations = dict.fromkeys(agents, bool(term[0]))
        truncations = dict.fromkeys(agents, bool(trunc[0]))
        infos = self._infos({k: float(v[0]) for k, v in info["reward_components"].items()})
        if term[0] or trunc[0]:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _actions(self, actions: Any) -> np.ndarray:
        """The [1, N] action array of a step's dict, or one ValueError naming the bad entry
        (checked here, before the batched env, whose message would be about its own array)."""
        if not isinstance(actions, Mapping):
            raise _bad("step.actions", actions, "a dict agent -> action")
        for a in actions:
            if a not in self.agents:
                raise _bad(
                    f"step.actions[{a!r}]", actions[a], f"keys that are live agents, {self.agents}"
                )
        missing = [a for a in self.agents if a not in actions]
        if missing:
            # The parallel API's step takes one action per live agent (the AEC wrapper sends a
            # full dict too); no default action is made up for the others.
            raise _bad(
                "step.actions",
                sorted(actions),
                f"a dict in which every live agent acts (missing {missing})",
            )
        n = self.config.n_actions
        allowed = f"an integer in [0, {n - 1}] (int or numpy integer; not bool)"
        acts = np.empty((1, len(self.possible_agents)), dtype=np.int64)
        for i, a in enumerate(self.possible_agents):
            act = actions[a]
            # 0-d integer arrays pass as gymnasium's Discrete.contains lets them.
            if isinstance(act, np.ndarray) and act.shape == ():
                act = act[()]
            if not _is_int(act) or not 0 <= act < n:
                raise _bad(f"step.actions[{a!r}]", actions[a], allowed)
            acts[0, i] = act
        return acts

    def _infos(self, components: dict[str, float]) -> dict[str, dict[str, float | int]]:
        """One dict per agent (clients may write into theirs), flat scalars only."""
        e = self._env
        team = {f"reward_{k}": v for k, v in components.items()}
        found = int(e.found[0].sum())
        # SPEC §7: the episode's obstacle contacts, only where there are obstacles.
        contacts = {"obstacle_contacts": int(e.contacts[0])} if e.n_obstacles else {}
        return {
            a: {
                **team,
                "sensor": float(e.sensor[0, i]),
                "odor": float(e.odor[0, i]),
                "targets_found": found,
                **contacts,
            }
            for i, a in enumerate(self.possible_agents)
        }

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        obs = np.clip(obs, -1.0, 1.0).astype(self.dtype, copy=False)
        return {a: obs[i].copy() for i, a in enumerate(self.possible_agents)}

    def state(self) -> np.ndarray:
        return np.clip(self._env.state()[0], -1.0, 1.0).astype(self.dtype, copy=False)

    def render(self) -> np.ndarray | None:
        """An RGB frame ("rgb_array"), or the frame shown in a window ("human"; None)."""
        if self.render_mode is None:
            return None
        e = self._env
        frame = (
            self.config,
            e.agent_pos[0],
            e.target_pos[0],
            e.found[0],
            np.stack(self._trail) if self._trail else None,
            f"t = {int(e.t[0])}",
        )
        beyond = {}
        if self.config.n_obstacles:
            beyond["obstacles"] = e.obstacles[0]
        if self.config.target_motion != "static" and self._target_trail:
            beyond["target_trails"] = np.stack(self._target_trail)
        if self._window is not None:
            self._window.show(*frame, **beyond)
            return None
        return render_frame(*frame, **beyond)

    def close(self) -> None:
        self.agents = []
        if self._window is not None:
            self._window.close()


def parallel_env(
    config: EnvConfig | None = None,
    seed: int = 0,
    render_mode: str | None = None,
    *,
    max_cycles: int | None = None,
    dtype: Any = np.float32,
) -> SearchParallelEnv:
    """The search model (paper §3) as a PettingZoo ParallelEnv."""
    return SearchParallelEnv(
        config, seed=seed, render_mode=render_mode, max_cycles=max_cycles, dtype=dtype
    )


def env(
    config: EnvConfig | None = None,
    seed: int = 0,
    render_mode: str | None = None,
    *,
    max_cycles: int | None = None,
    dtype: Any = np.float32,
) -> AECEnv:
    """The same env under PettingZoo's AEC API (agents act in turn; a step is one cycle)."""
    return parallel_to_aec(
        parallel_env(config, seed, render_mode, max_cycles=max_cycles, dtype=dtype)
    )
