"""ReinforceConfig: improved REINFORCE's settings (paper Table 1, SPEC §2 and the readings of
SPEC §2.1), importable without the trainer, so the run store decodes a run's config cheaply."""

from __future__ import annotations

from dataclasses import dataclass

from mtsearch.algos.selection import SELECTIONS
from mtsearch.config_mixin import ConfigMixin
from mtsearch.validation import check_choice, check_int, check_real, fail

# SPEC §2.1's open readings and the values each may take; the first is SPEC §2's reading.
READING_CHOICES = {
    "preference_action": ("argmax", "sample"),
    "log_prob": ("p", "behaviour"),
    "eval_action": ("argmax", "sample"),
    "eps_schedule": ("linear", "decay"),
    "loss_norm": ("steps", "steps_agents"),
    "returns": ("raw", "centred", "standardised"),
}
READING_DEFAULTS = {
    **{name: allowed[0] for name, allowed in READING_CHOICES.items()},
    "eps_decay": 0.00064,
    "eps_min": 0.02,
}


@dataclass(frozen=True)
class ReinforceConfig(ConfigMixin):
    """Improved REINFORCE hyper-parameters (paper Table 1 and SPEC §2)."""

    READING_DEFAULTS = READING_DEFAULTS

    episodes: int = 10000  # M_e
    omega2: float = 0.95  # ω₂ of Eq. 21
    selection: str = "preference"  # Algorithm 2; "sample" = plain REINFORCE; "greedy"
    eps_start: float = 0.5  # ε at the first training episode
    eps_end: float = 0.0  # ε at the last; linear in between
    lr: float = 1e-4
    rmsprop_alpha: float = 0.99  # torch default
    rmsprop_eps: float = 1e-8  # torch default
    grad_clip: float | None = 10.0  # max global grad norm per run; None: no clipping (S4)
    hidden: int = 64
    checkpoints: int = 51  # paper protocol: before training and after every M_e/50 episodes
    final_episodes: int = 500  # final protocol: greedy episodes of the trained policy
    # The readings SPEC §2.1 leaves open; each default is SPEC §2's reading.
    preference_action: str = "argmax"  # S1: argmax of Eq. 21's score, or a sample of it
    log_prob: str = "p"  # S1: the loss's log-probability: of p, or of the sampled score
    eval_action: str = "argmax"  # S2: protocols play argmax p, or sample p (at ε = 0)
    eps_schedule: str = "linear"  # S3: linear eps_start → eps_end, or a per-episode decay
    eps_decay: float = 0.00064  # S3 "decay": ε falls this much per episode ...
    eps_min: float = 0.02  # ... to this floor
    loss_norm: str = "steps"  # S4: Eq. 19's sum divided by T, or by T·N_R
    returns: str = "raw"  # S5: G_t as is, centred on the episode's mean, or standardised

    def __post_init__(self) -> None:
        o = type(self).__name__
        check_int(o, "episodes", self.episodes, 1, 10**8)
        check_real(o, "omega2", self.omega2, 0.0, 1.0)
        check_choice(o, "selection", self.selection, SELECTIONS)
        check_real(o, "eps_start", self.eps_start, 0.0, 1.0)
        check_real(o, "eps_end", self.eps_end, 0.0, 1.0)
        check_real(o, "lr", self.lr, 0.0, 1.0, lo_open=True)
        check_real(o, "rmsprop_alpha", self.rmsprop_alpha, 0.0, 1.0, hi_open=True)
        check_real(o, "rmsprop_eps", self.rmsprop_eps, 0.0, 1.0, lo_open=True)
        if self.grad_clip is not None:
            check_real(o, "grad_clip", self.grad_clip, 0.0, lo_open=True)
        check_int(o, "hidden", self.hidden, 1, 4096)
        check_int(o, "checkpoints", self.checkpoints, 2, self.episodes + 1)
        check_int(o, "final_episodes", self.final_episodes, 1, 10**7)
        for name, allowed in READING_CHOICES.items():
            check_choice(o, name, getattr(self, name), allowed)
        check_real(o, "eps_decay", self.eps_decay, 0.0, 1.0)
        check_real(o, "eps_min", self.eps_min, 0.0, 1.0)
        if self.selection != "preference":
            for name in ("preference_action", "log_prob"):
                if getattr(self, name) != READING_CHOICES[name][0]:
                    fail(
                        o,
                        name,
                        getattr(self, name),
                        f"{READING_CHOICES[name][0]!r} with selection {self.selection!r} "
                        "(a reading of Algorithm 2's preference selection only)",
                    )
        if self.log_prob == "behaviour" and self.preference_action == "argmax":
            fail(
                o,
                "log_prob",
                self.log_prob,
                "'p' with preference_action 'argmax' (an argmax has no probability of its own)",
            )

    def epsilon(self, episode: int) -> float:
        """ε of a training episode: linear from eps_start (first) to eps_end (last), SPEC §2;
        or (S3 "decay") eps_start less eps_decay per episode, down to eps_min."""
        if self.eps_schedule == "decay":
            return max(self.eps_min, self.eps_start - self.eps_decay * episode)
        frac = episode / (self.episodes - 1) if self.episodes > 1 else 1.0
        return self.eps_start + (self.eps_end - self.eps_start) * frac


@dataclass(frozen=True)
class PlainReinforceConfig(ReinforceConfig):
    """The sampling ablation: a ~ p (plain REINFORCE), everything else as ReinforceConfig."""

    selection: str = "sample"
