"""QConfig: PyMARL defaults of SPEC §4 as validated fields, one subclass per algorithm."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from mtsearch.config_mixin import ConfigMixin
from mtsearch.validation import check_bool, check_choice, check_int, check_real

GAMES = ("search", "two-step", "matrix-qtran")
# The Q trainers' numerics: 2 = this code (episodes sorted by length with ended rows out of
# the recurrence, fused GRU gates, the narrow-layer matmuls, acting in numba); 1 = the code
# the stored Table 5 runs were trained with, readable but no longer trainable.
NUMERICS = 2


@dataclass(frozen=True)
class QConfig(ConfigMixin):
    """Fields shared by every value-based baseline (PyMARL default.yaml + qmix.yaml)."""

    episodes: int = 10_000  # M_e, training episodes per run
    buffer_size: int = 5000  # episodes kept in the replay buffer
    batch_size: int = 32  # episodes per train step
    envs_per_run: int = 1  # PyMARL batch_size_run; one train step per collected episode
    target_update_interval: int = 200  # episodes between target-network copies
    double_q: bool = True
    lr: float = 5e-4
    optim_alpha: float = 0.99  # RMSprop alpha
    optim_eps: float = 1e-5  # RMSprop eps
    grad_norm_clip: float = 10.0
    epsilon_start: float = 1.0
    epsilon_finish: float = 0.05
    epsilon_anneal_time: int = 50_000  # env steps of the linear ε schedule
    rnn_hidden_dim: int = 64
    checkpoints: int = 51  # paper protocol: before training and after every M_e/50 episodes
    final_episodes: int = 500  # final protocol: greedy episodes of the trained policy
    game: str = "search"  # "search": the run's EnvConfig; else a published game (mtsearch.games)
    numerics: int = NUMERICS

    STORED_BEFORE: ClassVar[dict[str, Any]] = {"numerics": 1}

    def __post_init__(self) -> None:
        self._validate()

    def _validate(self) -> None:
        o = type(self).__name__
        check_int(o, "episodes", self.episodes, 1)
        check_int(o, "buffer_size", self.buffer_size, 1)
        check_int(o, "batch_size", self.batch_size, 1, self.buffer_size)
        check_int(o, "envs_per_run", self.envs_per_run, 1, 4096)
        check_int(o, "target_update_interval", self.target_update_interval, 1)
        check_bool(o, "double_q", self.double_q)
        check_real(o, "lr", self.lr, 0.0, lo_open=True)
        check_real(o, "optim_alpha", self.optim_alpha, 0.0, 1.0, hi_open=True)
        check_real(o, "optim_eps", self.optim_eps, 0.0, lo_open=True)
        check_real(o, "grad_norm_clip", self.grad_norm_clip, 0.0, lo_open=True)
        check_real(o, "epsilon_start", self.epsilon_start, 0.0, 1.0)
        check_real(o, "epsilon_finish", self.epsilon_finish, 0.0, 1.0)
        check_int(o, "epsilon_anneal_time", self.epsilon_anneal_time, 1)
        check_int(o, "rnn_hidden_dim", self.rnn_hidden_dim, 1, 4096)
        check_int(o, "checkpoints", self.checkpoints, 2, 100_000)
        check_int(o, "episodes", self.episodes, self.checkpoints - 1)
        check_int(o, "final_episodes", self.final_episodes, 1)
        check_choice(o, "game", self.game, GAMES)
        check_int(o, "numerics", self.numerics, 1, NUMERICS)


@dataclass(frozen=True)
class QMixConfig(QConfig):
    """qmix.yaml: mixing_embed_dim 32, hypernet_layers 2, hypernet_embed 64."""

    mixing_embed_dim: int = 32
    hypernet_embed: int = 64

    def _validate(self) -> None:
        super()._validate()
        o = type(self).__name__
        check_int(o, "mixing_embed_dim", self.mixing_embed_dim, 1, 4096)
        check_int(o, "hypernet_embed", self.hypernet_embed, 1, 4096)


@dataclass(frozen=True)
class QTranConfig(QConfig):
    """qtran.yaml: qtran_base, mixing_embed_dim 64, opt_loss 1, nopt_min_loss 0.1."""

    mixing_embed_dim: int = 64  # width of the joint Q and V networks
    opt_loss: float = 1.0  # λ_opt
    nopt_min_loss: float = 0.1  # λ_nopt

    def _validate(self) -> None:
        super()._validate()
        o = type(self).__name__
        check_int(o, "mixing_embed_dim", self.mixing_embed_dim, 1, 4096)
        check_real(o, "opt_loss", self.opt_loss, 0.0)
        check_real(o, "nopt_min_loss", self.nopt_min_loss, 0.0)


@dataclass(frozen=True)
class MavenConfig(QMixConfig):
    """MAVEN noisemix_smac.yaml: noise_dim 2, mi_loss 1, discrim_size 64, discrim_layers 3."""

    noise_dim: int = 2  # categories of the uniform per-episode latent z
    mi_loss: float = 1.0  # weight of the discriminator (mutual-information) loss
    discrim_size: int = 64
    discrim_layers: int = 3

    def _validate(self) -> None:
        super()._validate()
        o = type(self).__name__
        check_int(o, "noise_dim", self.noise_dim, 1, 1024)
        check_real(o, "mi_loss", self.mi_loss, 0.0)
        check_int(o, "discrim_size", self.discrim_size, 1, 4096)
        check_int(o, "discrim_layers", self.discrim_layers, 1, 16)
