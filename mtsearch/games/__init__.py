"""Published cooperative games behind the search env's interface, for checking the baselines."""

from __future__ import annotations

from collections.abc import Sequence

from mtsearch.games.base import BatchedGame
from mtsearch.games.matrix import MatrixGame
from mtsearch.games.two_step import TwoStepGame
from mtsearch.validation import fail

GAMES: dict[str, type[BatchedGame]] = {"two-step": TwoStepGame, "matrix-qtran": MatrixGame}


def make_env(
    name: str, num_envs: int = 1, seed: int | Sequence[int] = 0, stream: int = 0
) -> BatchedGame:
    """A batched game by name ("two-step" or "matrix-qtran"), same interface as BatchedSearchEnv."""
    if name not in GAMES:
        fail("games", "name", name, "one of " + ", ".join(repr(n) for n in GAMES))
    return GAMES[name](num_envs, seed=seed, stream=stream)


__all__ = ["GAMES", "BatchedGame", "MatrixGame", "TwoStepGame", "make_env"]
