"""MappoConfig: MAPPO's settings, importable without the trainer, so the run store decodes a
run's config cheaply."""

from __future__ import annotations

from dataclasses import dataclass

from mtsearch.config_mixin import ConfigMixin
from mtsearch.games import GAMES
from mtsearch.numerics import PRECISIONS, matmul_precision
from mtsearch.validation import check_choice, check_int, check_real, fail


@dataclass(frozen=True)
class MappoConfig(ConfigMixin):
    """MAPPO hyper-parameters; defaults from marlbenchmark/on-policy onpolicy/config.py unless
    said otherwise (γ is the env's, EnvConfig.gamma)."""

    episodes: int = 10000  # training episodes per run (the paper's M_e)
    game: str = "search"  # "search": the run's EnvConfig; else a published game (mtsearch.games)
    rollout_threads: int = 10  # episodes per PPO batch (--n_rollout_threads; 32 there)
    lr: float = 5e-4  # --lr (actor Adam)
    critic_lr: float = 5e-4  # --critic_lr
    opti_eps: float = 1e-5  # --opti_eps (Adam ε)
    # --ppo_epoch is 15 there (SMAC's easy maps); the MAPPO paper advises 10 or 5 epochs on
    # difficult tasks, and 5 keeps 5 seeds x 10 000 episodes near an hour on 2 CPU cores.
    ppo_epoch: int = 5
    data_chunk_length: int = 10  # --data_chunk_length (GRU training chunks)
    clip_param: float = 0.2  # --clip_param (ratio and value clipping)
    entropy_coef: float = 0.01  # --entropy_coef
    value_loss_coef: float = 1.0  # --value_loss_coef
    max_grad_norm: float = 10.0  # --max_grad_norm (per network)
    gae_lambda: float = 0.95  # --gae_lambda
    huber_delta: float = 10.0  # --huber_delta
    hidden: int = 64  # --hidden_size
    gain: float = 0.01  # --gain (orthogonal init gain of the action head)
    # Not MAPPO's (float32 there): bfloat16 matmuls with float32 accumulation (torch.autocast;
    # norms, softmax and losses stay float32) halve the update's time on a CPU with native bf16
    # and are ~6x slower than float32 without it (make bench). "auto" is resolved when the
    # config is built (mtsearch.numerics.matmul_precision), so a run's key records the
    # precision it ran in: on a bf16 CPU exactly the key of the runs stored before "auto".
    matmul_precision: str = "auto"
    checkpoints: int = 51  # paper protocol: before training and after every episodes/50
    final_episodes: int = 500  # final protocol: greedy episodes of the trained actor

    def __post_init__(self) -> None:
        o = type(self).__name__
        check_int(o, "episodes", self.episodes, 1, 10**8)
        check_choice(o, "game", self.game, ("search", *GAMES))
        check_int(o, "rollout_threads", self.rollout_threads, 1, 4096)
        if self.episodes % self.rollout_threads:
            fail(
                o,
                "episodes",
                self.episodes,
                f"a multiple of rollout_threads ({self.rollout_threads})",
            )
        check_real(o, "lr", self.lr, 0.0, 1.0, lo_open=True)
        check_real(o, "critic_lr", self.critic_lr, 0.0, 1.0, lo_open=True)
        check_real(o, "opti_eps", self.opti_eps, 0.0, 1.0, lo_open=True)
        check_int(o, "ppo_epoch", self.ppo_epoch, 1, 1000)
        check_int(o, "data_chunk_length", self.data_chunk_length, 1, 10**6)
        check_real(o, "clip_param", self.clip_param, 0.0, 1.0, lo_open=True)
        check_real(o, "entropy_coef", self.entropy_coef, 0.0, 10.0)
        check_real(o, "value_loss_coef", self.value_loss_coef, 0.0, 100.0, lo_open=True)
        check_real(o, "max_grad_norm", self.max_grad_norm, 0.0, lo_open=True)
        check_real(o, "gae_lambda", self.gae_lambda, 0.0, 1.0)
        check_real(o, "huber_delta", self.huber_delta, 0.0, lo_open=True)
        check_int(o, "hidden", self.hidden, 1, 4096)
        check_real(o, "gain", self.gain, 0.0, 100.0, lo_open=True)
        check_choice(o, "matmul_precision", self.matmul_precision, PRECISIONS)
        object.__setattr__(self, "matmul_precision", matmul_precision(self.matmul_precision))
        check_int(o, "checkpoints", self.checkpoints, 2, self.episodes + 1)
        check_int(o, "final_episodes", self.final_episodes, 1, 10**7)
