"""Episode replay buffer: preallocated tensors on the learner's device, one ring per run.

For resumable training the rings are mirrored to .npy memmaps (one per run and field) as
episodes are inserted, so a checkpoint never rewrites the buffer whole: it flushes the files
and keeps an undo copy of the slots the episodes until the next checkpoint will overwrite.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from mtsearch.algos.marl.mixers import Batch
from mtsearch.algos.partial import PartialStateError, load_partial, save_partial

FIELDS = ("obs", "state", "actions", "reward", "terminated", "mask", "noise")
# Undo files (written with mtsearch.algos.partial); bump when their contents change.
_UNDO_TRAINER, _UNDO_VERSION = "episode-buffer-undo", 1
_NUMPY = {torch.float32: np.dtype(np.float32), torch.int64: np.dtype(np.int64)}


class EpisodeBuffer:
    """K rings of `capacity` episodes, padded to max_steps; runs insert and sample in lockstep.

    obs/state keep max_steps + 1 slots so the last step of a time-limit ending can bootstrap.
    """

    def __init__(
        self,
        n_runs: int,
        capacity: int,
        max_steps: int,
        n_agents: int,
        obs_dim: int,
        state_dim: int,
        device: torch.device | str = "cpu",
    ) -> None:
        k, c, t = n_runs, capacity, max_steps
        f32 = dict(dtype=torch.float32, device=device)
        self.obs = torch.zeros(k, c, t + 1, n_agents, obs_dim, **f32)
        self.state = torch.zeros(k, c, t + 1, state_dim, **f32)
        self.actions = torch.zeros(k, c, t, n_agents, dtype=torch.int64, device=device)
        self.reward = torch.zeros(k, c, t, **f32)
        self.terminated = torch.zeros(k, c, t, **f32)
        self.mask = torch.zeros(k, c, t, **f32)
        self.noise = torch.zeros(k, c, dtype=torch.int64, device=device)
        self.lengths = np.zeros((k, c), dtype=np.int64)  # episode length per run and slot
        self.n_runs, self.capacity, self.device = k, c, device
        self.size = 0
        self._next = 0
        self.folder: Path | None = None
        self._files: list[dict[str, np.memmap]] = []

    def insert(self, episodes: dict[str, np.ndarray]) -> None:
        """Store E episodes per run: arrays [K, E, ...] (obs [K, E, T+1, N, D], noise [K, E])."""
        e = episodes["reward"].shape[1]
        slots = (self._next + np.arange(e)) % self.capacity
        idx = torch.as_tensor(slots, device=self.device)
        for name in FIELDS:
            dst = getattr(self, name)
            dst[:, idx] = torch.as_tensor(episodes[name], device=self.device).to(dst.dtype)
            for r, files in enumerate(self._files):
                files[name][slots] = episodes[name][r]
        self.lengths[:, slots] = episodes["mask"].sum(-1).astype(np.int64)
        self._next = int((self._next + e) % self.capacity)
        self.size = min(self.size + e, self.capacity)

    def can_sample(self, batch_size: int) -> bool:
        return self.size >= batch_size

    def sample(self, rngs: list[np.random.Generator], batch_size: int) -> Batch:
        """Each run draws its own batch (no replacement), ordered longest episode first; time
        is cut to the longest episode of the drawn slots over all runs."""
        picks = np.stack([g.choice(self.size, batch_size, replace=False) for g in rngs])
        run_np = np.arange(self.n_runs)[:, None]
        order = np.argsort(-self.lengths[run_np, picks], axis=1, kind="stable")
        picks = np.take_along_axis(picks, order, axis=1)
        lengths = self.lengths[run_np, picks]
        t = max(int(lengths.max()), 1)
        idx = torch.as_tensor(picks, device=self.device)
        run = torch.arange(self.n_runs, device=self.device)[:, None]
        return Batch(
            obs=self.obs[run, idx, : t + 1],
            state=self.state[run, idx, : t + 1],
            actions=self.actions[run, idx, :t],
            reward=self.reward[run, idx, :t],
            terminated=self.terminated[run, idx, :t],
            mask=self.mask[run, idx, :t],
            noise=self.noise[run, idx],
            lengths=lengths,
        )

    def attach(
        self, folder: str | os.PathLike[str], members: Sequence[str], resume: bool = False
    ) -> None:
        """Mirror the rings to `folder` (file `<member>.<field>.npy` per run); with `resume`
        the rings are loaded from the files there, else the files start empty."""
        self.folder = Path(folder)
        self.members = [str(m) for m in members]
        if not resume:
            self.folder.mkdir(parents=True, exist_ok=True)
            for old in self.folder.glob("undo-*.npz"):
                old.unlink()
        self._files = []
        for r, member in enumerate(self.members):
            files = {}
            for name in FIELDS:
                dst = getattr(self, name)
                path = self.folder / f"{member}.{name}.npy"
                shape, dtype = tuple(dst.shape[1:]), _NUMPY[dst.dtype]
                if not resume:
                    files[name] = np.lib.format.open_memmap(path, "w+", dtype, shape)
                    continue
                files[name] = _open_ring(path, shape, dtype)
                dst[r].copy_(torch.from_numpy(np.asarray(files[name])))
            self._files.append(files)

    def get_state(self) -> tuple[dict[str, int], dict[str, np.ndarray]]:
        """(size and write position, per-run arrays) that restore the ring bookkeeping."""
        return {"size": self.size, "next": self._next}, {"lengths": self.lengths.copy()}

    def set_state(self, meta: dict[str, int], arrays: dict[str, np.ndarray]) -> None:
        self.size, self._next = int(meta["size"]), int(meta["next"])
        self.lengths[...] = arrays["lengths"]

    def save_undo(self, tag: int, n_inserts: int) -> None:
        """Flush the files and keep a copy of the stored episodes that the next `n_inserts`
        inserts overwrite, so `rollback(tag, n_inserts)` undoes those inserts."""
        for files in self._files:
            for arr in files.values():
                arr.flush()
        idx = torch.as_tensor(self._ahead(n_inserts), device=self.device)
        arrays = {name: getattr(self, name)[:, idx].cpu().numpy() for name in FIELDS}
        save_partial(self._undo_path(tag), _UNDO_TRAINER, _UNDO_VERSION, self.members, {}, arrays)

    def rollback(self, tag: int, n_inserts: int) -> None:
        """Put back the slots saved by `save_undo(tag, n_inserts)` (ring state already restored
        by set_state): the files and rings are then as they were at that checkpoint."""
        slots = self._ahead(n_inserts)
        idx = torch.as_tensor(slots, device=self.device)
        template = {name: getattr(self, name)[:, idx].cpu().numpy() for name in FIELDS}
        path = self._undo_path(tag)
        if not path.exists():
            raise _unusable(path, "missing")
        _, arrays = load_partial(path, _UNDO_TRAINER, _UNDO_VERSION, self.members, template)
        for name in FIELDS:
            getattr(self, name)[:, idx] = torch.as_tensor(arrays[name], device=self.device)
            for r, files in enumerate(self._files):
                files[name][slots] = arrays[name][r]

    def prune(self, tag: int) -> None:
        """Remove the undo files of checkpoints before `tag` (once `tag`'s partial is saved)."""
        keep = self._undo_path(tag)
        for old in self.folder.glob("undo-*.npz"):
            if old != keep:
                old.unlink()

    def detach(self) -> None:
        """Stop mirroring and remove the files (training done: no resume needs them)."""
        self._files = []
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)
        self.folder = None

    def _ahead(self, n_inserts: int) -> np.ndarray:
        """Slots the next n_inserts inserts write that hold an episode now."""
        slots = (self._next + np.arange(min(n_inserts, self.capacity))) % self.capacity
        return slots[slots < self.size]

    def _undo_path(self, tag: int) -> Path:
        return self.folder / f"undo-{int(tag)}.npz"


def _open_ring(path: Path, shape: tuple[int, ...], dtype: np.dtype) -> np.memmap:
    """An existing ring file, checked against the buffer's shape and dtype."""
    try:
        arr = np.lib.format.open_memmap(path, "r+")
    except (OSError, ValueError) as err:
        why = f"missing or not a ring file ({type(err).__name__}: {err})"
        raise _unusable(path, why) from err
    if arr.shape != shape or arr.dtype != dtype:
        why = f"ring is {arr.dtype}{list(arr.shape)}, expected {dtype}{list(shape)}"
        raise _unusable(path, why)
    return arr


def _unusable(path: Path, why: str) -> PartialStateError:
    return PartialStateError(
        f"{path}: {why}; the buffer cannot resume the task (remove the task's partial file to "
        "start the task over)"
    )
