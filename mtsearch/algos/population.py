"""What every trainer shares: K runs in lockstep, the paper protocol's checkpoints, the partial
state that resumes a killed task bit for bit, the final protocol and the RunResults.

A trainer subclass says how to train one batch of episodes (`_train_batch`), how its runs
play greedily (`_policy`), and what of its model carries from one batch to the next
(`_model_state` / `_restore_model`); the loop, the save cadence, the resume checks, the
evaluation protocols, the result building and the progress reports live here, once.
`PopulationAlgorithm` is the matching registry object: config, population key and train().
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, ClassVar

import numpy as np
import torch

from mtsearch.algos.configs import config_class
from mtsearch.algos.partial import (
    CHECKPOINT_EVERY,
    PartialStateError,
    TrainingDiverged,
    buffered_partial_path,
    checkpoint_arrays,
    checkpoint_columns,
    load_partial,
    partial_path,
    save_partial,
)
from mtsearch.algos.registry import population_specs
from mtsearch.algos.training_log import TrainingLog
from mtsearch.interrupts import StopRequest, stop_requests
from mtsearch.protocol import (
    CHECKPOINT_STREAM,
    FINAL_STREAM,
    best_trajectory,
    checkpoint_episodes,
    run_episodes,
)
from mtsearch.runs import build_result
from mtsearch.validation import check_int, fail

Progress = Callable[[int], None] | None


def check_device(device) -> torch.device:
    """A usable torch device, or one ValueError naming the allowed values."""
    allowed = "'cpu' or an available accelerator such as 'cuda' / 'cuda:0'"
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        fail("train", "device", device, allowed)
    if dev.type == "cuda" and not torch.cuda.is_available():
        fail("train", "device", device, allowed + " (no CUDA device is available here)")
    return dev


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """torch on one intra-op thread: its matrices here are tiny, so threads only add waits."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def spec_runs(specs: Sequence[Any], cfg: Any) -> dict[str, Any]:
    """The base's run fields for specs sharing one algorithm config `cfg` (episodes,
    checkpoints, final_episodes; a `game` other than "search" plays a published game)."""
    search = getattr(cfg, "game", "search") == "search"
    return {
        "members": [s.key for s in specs],
        "seeds": [s.seed for s in specs],
        "env_configs": [s.env for s in specs] if search else None,
        "episodes": cfg.episodes,
        "checkpoints": cfg.checkpoints,
        "final_episodes": cfg.final_episodes,
    }


class PopulationTrainer:
    """Trains K runs together and turns each into a RunResult (see the module docstring).

    With a checkpoint_dir, train() saves the complete state to the task's partial file every
    checkpoint_every training episodes and once trained, and resumes from that file when it
    exists: the numbers are the same, bit for bit, as without the interruption.
    """

    PARTIAL_TRAINER: ClassVar[str] = ""  # the partial file's trainer tag ...
    PARTIAL_VERSION: ClassVar[int] = 0  # ... and version: bump when its contents change
    BUFFERED: ClassVar[bool] = False  # the task also keeps a buffer folder beside its file
    ONE_THREAD: ClassVar[bool] = False  # torch on one thread while training and evaluating

    def __init__(
        self,
        owner: str,
        members: Sequence[str],
        seeds: Sequence[int],
        env_configs: Sequence[Any] | None,
        *,
        episodes: int,
        checkpoints: int,
        final_episodes: int,
        batch: int = 1,
        progress: Progress = None,
        checkpoint_dir: str | os.PathLike[str] | None = None,
        checkpoint_every: int = CHECKPOINT_EVERY,
        ckpt_at: np.ndarray | None = None,
    ) -> None:
        """`env_configs` None: the runs play a published game (see `_evaluate`); `batch`:
        training episodes per `_train_batch` call."""
        check_int(owner, "checkpoint_every", checkpoint_every, 1)
        self.members = [str(m) for m in members]
        self.seeds = [int(s) for s in seeds]
        if len(self.members) != len(self.seeds):
            fail(owner, "members", list(members), f"{len(self.seeds)} names, one per run")
        self.k = len(self.seeds)
        self.env_configs = None if env_configs is None else list(env_configs)
        self.search = self.env_configs is not None
        self.episodes, self.batch, self.final_episodes = episodes, batch, final_episodes
        self.progress, self.checkpoint_every = progress, checkpoint_every
        self.checkpoint_dir, self.partial = checkpoint_dir, None
        if checkpoint_dir is not None:
            if len(set(self.members)) != len(self.members):
                fail(owner, "specs", self.members, "distinct runs to checkpoint")
            path = buffered_partial_path if self.BUFFERED else partial_path
            self.partial = path(checkpoint_dir, self.members)
        self.ckpt_at = checkpoint_episodes(episodes, checkpoints) if ckpt_at is None else ckpt_at
        self.curves: dict[str, np.ndarray] = {}
        self.ckpt: dict[str, list] = {}
        self.wall_s = 0.0

    # The subclass's part ---------------------------------------------------------------------

    def _train_batch(self, episode: int) -> None:
        """Train episodes [episode, episode + batch) of every run, filling their curves."""
        raise NotImplementedError

    def _policy(self, runs: Sequence[int]):
        """Greedy play of these runs (the protocols' policy interface; its run i is runs[i])."""
        raise NotImplementedError

    def _model_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(JSON fields, arrays) of everything but curves and checkpoints that carries on."""
        raise NotImplementedError

    def _restore_model(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        raise NotImplementedError

    def _weights(self, r: int) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _checkpoint_policy(self):
        return self._policy(range(self.k))

    def _evaluate(self, policy, stream: int, n_episodes: int, runs: Sequence[int]) -> dict:
        """Greedy episodes [len(runs), n_episodes] of these runs from `stream`."""
        configs = [self.env_configs[r] for r in runs]
        return run_episodes(policy, configs, [self.seeds[r] for r in runs], stream, n_episodes)

    def _run_curves(self, r: int) -> dict[str, np.ndarray]:
        return {key: v[r].copy() for key, v in self.curves.items()}

    def _result_episodes(self) -> int:
        return self.episodes

    def _diverged(self, err: TrainingDiverged, episode: int) -> TrainingDiverged:
        """One line: which run, which batch, its last finite norm, where its state is kept."""
        r = err.runs[0]
        last = ""
        if "grad_norm" in self.curves:
            norms = self.curves["grad_norm"][r, :episode]
            finite = norms[np.isfinite(norms)]
            last = f" (last finite norm {finite[-1]:.3g})" if finite.size else " (none before)"
        at = f"at training episode {episode}"
        if self.batch > 1:
            at = f"in the batch from training episode {episode}"
        kept = f"; its last saved state is kept in {self.partial}" if self.partial else ""
        return TrainingDiverged(
            err.runs,
            f"run {self.members[r]} diverged {at}: its gradient norm is not finite{last}; "
            f"no update applied{kept}",
        )

    # Hooks of a trainer with a buffer folder ---------------------------------------------------

    def _start_fresh(self) -> None:
        """No partial file: training starts at episode 0."""

    def _resumed(self, first: int) -> None:
        """The state of episode `first` is restored."""

    def _before_save(self, done: int) -> None:
        """`done` episodes are trained and about to be saved."""

    def _after_save(self, done: int) -> None:
        """The state after `done` episodes is saved."""

    # The loop --------------------------------------------------------------------------------

    @classmethod
    def threads(cls):
        return single_thread() if cls.ONE_THREAD else contextlib.nullcontext()

    def train(self) -> None:
        with self.threads():
            self._warm_up()
            self._train()

    def _warm_up(self) -> None:
        """One untimed greedy episode per run, thrown away: numba compiles the env's and the
        policy's kernels on their first call, which would otherwise be timed as part of the
        first protocol's episodes (its wall_ms). A fresh policy plays it and episodes are
        keyed on their stream, so no other number changes."""
        self._evaluate(self._policy(range(self.k)), CHECKPOINT_STREAM, 1, range(self.k))

    def _train(self) -> None:
        start = time.perf_counter()
        first, ckpt, before = self._resume()
        if first and self.progress is not None:
            self.progress(self.k * first)
        log = None
        if self.checkpoint_dir is not None and first < self.episodes:
            # Every per-episode curve, as it is trained: beside the partial state.
            log = TrainingLog(self.checkpoint_dir, self.members, list(self.curves), first)
        with stop_requests() as stop:
            with log if log is not None else contextlib.nullcontext():
                ckpt = self._episodes(first, ckpt, before, start, log, stop)
            self.wall_s = before + time.perf_counter() - start
            if first < self.episodes:
                # Trained: a kill during the final protocol (results) then costs no training.
                self._save(self.episodes, ckpt, self.wall_s)
        if stop.requested:
            raise stop.interrupt("once trained")

    def _episodes(
        self, first: int, ckpt: int, before: float, start: float, log, stop: StopRequest
    ) -> int:
        """Train from episode `first` to the end; returns the checkpoints done. A stop
        signal ends it after the batch in training, its state saved."""
        for episode in range(first, self.episodes, self.batch):
            while ckpt < len(self.ckpt_at) and self.ckpt_at[ckpt] <= episode:
                self._checkpoint(ckpt)
                ckpt += 1
            try:
                self._train_batch(episode)
            except TrainingDiverged as err:
                raise self._diverged(err, episode) from None
            if log is not None:
                cols = slice(episode, episode + self.batch)
                log.write(episode, {key: v[:, cols] for key, v in self.curves.items()})
            done, every = episode + self.batch, self.checkpoint_every
            if done < self.episodes and (done // every > episode // every or stop.requested):
                self._save(done, ckpt, before + time.perf_counter() - start)
                if stop.requested:
                    raise stop.interrupt(f"after training episode {done - 1}")
            if self.progress is not None:
                self.progress(self.k * self.batch)
        while ckpt < len(self.ckpt_at):
            self._checkpoint(ckpt)
            ckpt += 1
        return ckpt

    def next_save(self, done: int) -> int:
        """Episodes trained at the save after the one at `done` (the final one at the end)."""
        target = (done // self.checkpoint_every + 1) * self.checkpoint_every
        return min(-(-target // self.batch) * self.batch, self.episodes)

    def _checkpoint(self, c: int) -> None:
        res = self._evaluate(self._checkpoint_policy(), CHECKPOINT_STREAM + c, 1, range(self.k))
        for key in self.ckpt:
            self.ckpt[key].append(res[key][:, 0])

    # Partial state ---------------------------------------------------------------------------

    def _state(self, ckpt: int) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta, arrays = self._model_state()
        for key, v in self.curves.items():
            arrays[f"curve.{key}"] = v
        done = {key: cols[:ckpt] for key, cols in self.ckpt.items()}
        arrays.update(checkpoint_arrays(done, self.k, len(self.ckpt_at)))
        return meta, arrays

    def _save(self, done: int, ckpt: int, wall_s: float) -> None:
        if self.partial is None:
            return
        self._before_save(done)
        meta, arrays = self._state(ckpt)
        meta.update(episode=done, checkpoints_done=ckpt, wall_s=wall_s)
        save_partial(
            self.partial, self.PARTIAL_TRAINER, self.PARTIAL_VERSION, self.members, meta, arrays
        )
        self._after_save(done)

    def _resume(self) -> tuple[int, int, float]:
        """(first training episode, checkpoints done, wall seconds so far) from the partial
        file, its state restored; (0, 0, 0.0) without one."""
        if self.partial is None:
            return 0, 0, 0.0
        template = self._state(0)[1]
        loaded = load_partial(
            self.partial, self.PARTIAL_TRAINER, self.PARTIAL_VERSION, self.members, template
        )
        if loaded is None:
            self._start_fresh()
            return 0, 0, 0.0
        meta, arrays = loaded
        first, ckpt, wall = meta.get("episode"), meta.get("checkpoints_done"), meta.get("wall_s")
        try:
            # Checkpoints due at or before the last batch's first episode were played before it.
            due = -1
            if isinstance(first, int):
                due = int(np.searchsorted(self.ckpt_at, first - self.batch, side="right"))
            if not (
                isinstance(first, int)
                and 0 < first <= self.episodes
                and first % self.batch == 0
                and ckpt == (len(self.ckpt_at) if first == self.episodes else due)
                and isinstance(wall, float)
            ):
                raise ValueError("inconsistent progress fields")
            self._restore_model(meta, arrays)
        except (KeyError, TypeError, ValueError) as err:
            raise PartialStateError(f"{self.partial}: {err} in {meta!r}") from err
        for key in self.curves:
            self.curves[key][...] = arrays[f"curve.{key}"]
        self.ckpt = checkpoint_columns(arrays, list(self.ckpt), ckpt)
        if first < self.episodes:
            self._resumed(first)
        return first, ckpt, wall

    # Results ---------------------------------------------------------------------------------

    def results(self, specs: Sequence[Any]) -> Iterator:
        """Final protocol per run, then its RunResult (yielded one run at a time)."""
        checkpoints = {key: np.stack(v, axis=1) for key, v in self.ckpt.items()}
        for r, spec in enumerate(specs):
            with self.threads():
                yield self._result(r, spec, checkpoints)

    def _result(self, r: int, spec, checkpoints: dict[str, np.ndarray]):
        start = time.perf_counter()
        policy = self._policy([r])
        final = self._evaluate(policy, FINAL_STREAM, self.final_episodes, [r])
        final = {key: v[0] for key, v in final.items()}
        trajectory: dict[str, Any] = {}
        if self.search:
            trajectory = best_trajectory(policy, self.env_configs[r], self.seeds[r], final)
        ckpt = {key: v[r] for key, v in checkpoints.items()}
        ckpt["episode"] = self.ckpt_at.copy()
        # A population's training time is shared evenly between its runs.
        wall = self.wall_s / self.k + (time.perf_counter() - start)
        return build_result(
            spec,
            curves=self._run_curves(r),
            checkpoints=ckpt,
            final_episodes=final,
            trajectory=trajectory,
            weights=self._weights(r),
            wall_time_s=wall,
            episodes=self._result_episodes(),
            n_targets=spec.env.n_targets if self.search else 1,
        )


class PopulationAlgorithm:
    """Registry object of a trainer: its name, config class (the one configs.CONFIGS names
    for it) and population key, and train()."""

    trainer_cls: ClassVar[type[PopulationTrainer]]

    def __init__(self, name: str) -> None:
        self.name = name
        self.config_cls = config_class(name)

    def config(self, spec) -> Any:
        return self.config_cls.from_dict(dict(spec.algo_config))

    def population_key(self, spec) -> tuple:
        """Runs train together when the env shapes and every algorithm setting agree."""
        cfg = self.config(spec)
        env = spec.env
        shape = (env.n_agents, env.n_targets, env.max_steps, env.n_actions, env.n_obstacles)
        settings = json.dumps(cfg.to_dict(), sort_keys=True)
        game = getattr(cfg, "game", "search")
        return (self.name, shape if game == "search" else game, settings)

    def make_trainer(self, specs: list, device, progress: Progress, **resume) -> PopulationTrainer:
        raise NotImplementedError

    def train(
        self,
        specs,
        device="cpu",
        progress: Progress = None,
        checkpoint_dir: str | os.PathLike[str] | None = None,
        checkpoint_every: int = CHECKPOINT_EVERY,
    ) -> Iterator:
        """Train the specs (one population) and yield each run's RunResult when final.

        With a checkpoint_dir the population's state is saved there every checkpoint_every
        training episodes and once trained, and a call with the same specs resumes from it;
        the caller removes it (`partial.discard_partial`) once the results are stored.
        """
        specs = population_specs(self, specs)
        device = check_device(device)
        resume = {"checkpoint_dir": checkpoint_dir, "checkpoint_every": checkpoint_every}
        # One thread from the start where the trainer trains on one: MAPPO's orthogonal
        # init (a QR) rounds by the thread count too.
        with self.trainer_cls.threads():
            trainer = self.make_trainer(specs, device, progress, **resume)
        trainer.train()
        yield from trainer.results(specs)
