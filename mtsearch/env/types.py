"""The environment's records: config tables, per-env state, scratch, and the handle on them.

Records are NamedTuples of arrays: inside numba they cost nothing (a tuple is passed as its
fields). Passed from Python they would cost: numba types a NamedTuple through its Python
fallback, ~80 ns per array per call, ~2 µs per step (a step at B = 1 takes ~8 µs). So Python
hands the kernels one EnvRecord, a numba StructRef built once per env that numba types and
unboxes in ~1 µs whatever it holds; each kernel reads the records out of it once per call.

Shapes: B envs, P distinct configs, N agents, M targets, A actions; column, plane and row
names are those of kernels.py.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numba.core import types
from numba.experimental import structref
from numba.extending import overload


class EnvTables(NamedTuple):
    """What a batch's configs fix; no kernel writes it."""

    params: np.ndarray  # [P, N_PARAMS] one row per distinct config (columns P_*)
    pidx: np.ndarray  # [B] int64: env b reads params[pidx[b]]
    yaw: np.ndarray  # [P, A, 3] (Δφ, cos Δφ, sin Δφ) of action a in config row p
    envp: np.ndarray  # [N_ENV_ROWS, B] envp[r, b] = params[pidx[b], ENV_COLUMNS[r]]
    start: np.ndarray  # [B, N, 2] start positions
    base: np.ndarray  # [B, M, 2] mode-0 base layouts
    t_max: int  # T_max
    n_actions: int
    rules: bool  # some env has a boundary rule other than "clip" (SPEC §2.1 S6)
    motion: bool  # some env's targets move (SPEC §7)
    obstacles: bool  # the envs have obstacles (SPEC §7; all envs of a batch have as many)


class EnvState(NamedTuple):
    """The state of every env of a batch (kernels.py describes the layouts)."""

    agents: np.ndarray  # [N_PLANES, N, B] agent planes A_*, batch innermost
    target_pos: np.ndarray  # [B, M, 2]
    found: np.ndarray  # [B, M] bool
    found_step: np.ndarray  # [B, M] int64, -1 while unfound
    t: np.ndarray  # [B] int64
    done: np.ndarray  # [B] bool
    terminated: np.ndarray  # [B] bool
    truncated: np.ndarray  # [B] bool
    sensor: np.ndarray  # [B, N] detection flag of the last step, 0.0 / 1.0
    odor: np.ndarray  # [B, N] odor of Eq. 5
    live: np.ndarray  # [B, M] int64 live list: unfound target indices, increasing
    live_xy: np.ndarray  # [B, 2, M padded to LIVE_BLOCK] their x and y
    n_live: np.ndarray  # [B] int64
    rings: np.ndarray  # [B, N] int64 ring bit sets of the last scan
    rng: np.ndarray  # [B, 4] uint64 xoshiro256** state per env
    target_vel: np.ndarray  # [B, M, 2] velocity of each moving target (SPEC §7)
    obstacles: np.ndarray  # [B, K, 2] obstacle centres (SPEC §7), K = n_obstacles
    contacts: np.ndarray  # [B] int64 obstacle contacts (blocked moves) of the episode
    obstacle_xy: np.ndarray  # [2, K, B] the obstacle centres' x and y, batch innermost


# EnvState's fields that are an episode's state, and the caches the kernels derive from them
# (live lists, ring bits of the last scan, obstacle planes): an oracle of the episode needs
# the first only.
EPISODE_FIELDS = (
    "agents",
    "target_pos",
    "found",
    "found_step",
    "t",
    "done",
    "terminated",
    "truncated",
    "sensor",
    "odor",
    "rng",
    "target_vel",
    "obstacles",
    "contacts",
)
DERIVED_FIELDS = ("live", "live_xy", "n_live", "rings", "obstacle_xy")


class Scratch(NamedTuple):
    """The step's working rows, rewritten by every step."""

    push: np.ndarray  # [B, N, 2] avoidance push of Eq. 3
    yawed: np.ndarray  # [3, N, B] each agent's (Δφ, cos Δφ, sin Δφ)
    moved: np.ndarray  # [N_MOVED, B] rows M_*
    prev: np.ndarray  # [N_PLANES, N, B] planes A_X, A_Y, A_CONTACT before the step (SPEC §7)
    nearest: np.ndarray  # [3, B] one agent's nearest obstacle: squared distance, dx, dy


class StepOut(NamedTuple):
    """A step's fresh outputs, arrays the caller owns."""

    reward: np.ndarray  # [B]
    components: np.ndarray  # [B, N_COMPONENTS]
    obs: np.ndarray  # [B, N, D]
    sensor: np.ndarray  # [B, N]
    odor: np.ndarray  # [B, N]


@structref.register
class EnvRecordType(types.StructRef):
    pass


class EnvRecord(structref.StructRefProxy):
    """The kernels' handle on a batch's tables, state and scratch (their arrays, not copies)."""

    __slots__ = ()

    def __new__(cls, tables: EnvTables, state: EnvState, scratch: Scratch) -> EnvRecord:
        return _new_record(tables, state, scratch)


structref.define_boxing(EnvRecordType, EnvRecord)


def _record(tables, state, scratch):
    """Placeholder that numba types through the overload below."""


@overload(_record)
def _record_impl(tables, state, scratch):
    record_type = EnvRecordType([("tables", tables), ("state", state), ("scratch", scratch)])

    def impl(tables, state, scratch):
        record = structref.new(record_type)
        record.tables = tables
        record.state = state
        record.scratch = scratch
        return record

    return impl


# Cached, unlike define_proxy's constructor, which compiles anew in every process (~1 s).
@njit(cache=True)
def _new_record(tables, state, scratch):
    return _record(tables, state, scratch)
