"""Paper §3: the search model as batched numba kernels, with a PettingZoo face."""

from mtsearch.config import EnvConfig
from mtsearch.env.batched import BatchedSearchEnv
from mtsearch.env.kernels import COMPONENTS, observation_dim, state_dim


def parallel_env(
    config: EnvConfig | None = None, seed: int = 0, render_mode: str | None = None, **options
):
    """The search model as a PettingZoo ParallelEnv (render_mode None, "human" or "rgb_array";
    options max_cycles and dtype, see SearchParallelEnv).

    Imported on first use, so `import mtsearch.env` does not load pettingzoo or matplotlib.
    """
    from mtsearch.env.pettingzoo_env import parallel_env as make

    return make(config, seed=seed, render_mode=render_mode, **options)


__all__ = ["COMPONENTS", "BatchedSearchEnv", "observation_dim", "parallel_env", "state_dim"]
