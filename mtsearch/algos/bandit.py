"""A 3-armed bandit driven through Improved REINFORCE's own selector, returns, loss and RMSprop
(SPEC §2.1): the known answer that tells what its update does with the sign of the returns.

An episode is `pulls` pulls of one softmax policy over the arms (tabular logits, no state), with
γ = 0 so G_t = r_t; the Beta(α, β) of Algorithm 2 restart each episode, as in the search task.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from mtsearch.algos.optim import StackedRMSprop
from mtsearch.algos.population import single_thread
from mtsearch.algos.reinforce import (
    ReinforceConfig,
    discounted_returns,
    reinforce_loss,
    selector_mode,
    shape_returns,
)
from mtsearch.algos.selection import Selector
from mtsearch.validation import check_int, check_real, fail

NEGATIVE_ARMS = (-3.0, -2.0, -1.0)  # every return negative, as in the Table 3 runs
POSITIVE_ARMS = (1.0, 2.0, 3.0)
REWARD_STREAM = 0xBA4D17  # the arms' noise of a seed: numpy generator [seed, REWARD_STREAM]


@dataclass(frozen=True)
class BanditRun:
    """Final arm probabilities softmax(θ) [S, A] and the entropy after each episode [S, E]."""

    probs: np.ndarray
    entropy: np.ndarray

    @property
    def final_entropy(self) -> np.ndarray:
        return self.entropy[:, -1]


def bandit_config(**readings) -> ReinforceConfig:
    """The bandit's learner: SPEC's Improved REINFORCE with a step size for 600 episodes."""
    base = {"episodes": 600, "lr": 0.01, "checkpoints": 2}
    return ReinforceConfig(**{**base, **readings})


@torch.no_grad()
def _entropy(theta: torch.Tensor) -> np.ndarray:
    logp = torch.log_softmax(theta.double(), dim=-1)
    return -(logp.exp() * logp).sum(dim=-1).reshape(-1).numpy()


def run_bandit(
    config: ReinforceConfig,
    arm_means: Sequence[float] = NEGATIVE_ARMS,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    pulls: int = 8,
    noise: float = 0.5,
) -> BanditRun:
    """Train one tabular policy per seed for config.episodes episodes of `pulls` pulls."""
    check_int("run_bandit", "pulls", pulls, 1, 10_000)
    check_real("run_bandit", "noise", noise, 0.0)
    means = np.asarray(arm_means, dtype=np.float64)
    if means.ndim != 1 or means.size < 2:
        fail("run_bandit", "arm_means", arm_means, "a list of at least 2 numbers")
    seeds = [int(s) for s in seeds]
    s, a = len(seeds), means.size
    theta = torch.zeros((s, 1, a), requires_grad=True)
    clip = np.inf if config.grad_clip is None else config.grad_clip
    opt = StackedRMSprop(
        [theta], [config.lr] * s, [config.rmsprop_alpha] * s, [config.rmsprop_eps] * s, [clip] * s
    )
    selector = Selector(seeds, [selector_mode(config)] * s, [config.omega2] * s, 1, a)
    gens = [np.random.default_rng([seed, REWARD_STREAM]) for seed in seeds]
    lengths = np.full(s, pulls, dtype=np.int64)
    active = np.ones(s, dtype=bool)
    behaviour_on = torch.full((s,), config.log_prob == "behaviour")
    entropy = np.empty((s, config.episodes))
    with single_thread():
        for ep in range(config.episodes):
            eps = np.full(s, config.epsilon(ep))
            selector.reset()
            probs = torch.softmax(theta.detach().double(), dim=-1).numpy()
            acts = np.empty((s, pulls), dtype=np.int64)
            lams = np.empty((s, pulls, 1, a), dtype=np.float32)
            for t in range(pulls):
                acts[:, t] = selector(probs, eps, active)[:, 0]
                lams[:, t, 0] = selector.lam[:, 0]
            draws = np.stack([g.standard_normal(pulls) for g in gens])
            rewards = means[acts] + noise * draws
            returns = np.empty((s, pulls))
            discounted_returns(rewards, lengths, np.zeros(s), returns)  # γ = 0: G_t = r_t
            shape_returns(returns, lengths, [config.returns] * s, active)
            logits = theta.unsqueeze(1).expand(s, pulls, 1, a)
            loss = reinforce_loss(
                logits,
                torch.from_numpy(acts).unsqueeze(-1),
                torch.from_numpy(returns.astype(np.float32)),
                torch.from_numpy(lengths.astype(np.float32)),
                torch.from_numpy(eps.astype(np.float32)),
                (behaviour_on, torch.full((s,), config.omega2), torch.from_numpy(lams)),
            )
            loss.sum().backward()
            opt.step()
            entropy[:, ep] = _entropy(theta)
    with torch.no_grad():
        final = torch.softmax(theta.double(), dim=-1).reshape(s, a).numpy()
    return BanditRun(final, entropy)


def bandit_table(seeds: Sequence[int] = (0, 1, 2, 3, 4)) -> list[dict]:
    """The SPEC §2.1 bandit cases, one record each: reading, rewards, final entropy and the
    probability of the best arm per seed."""
    cases = (
        ("argmax (SPEC)", NEGATIVE_ARMS, {}),
        ("argmax (SPEC)", POSITIVE_ARMS, {}),
        ("argmax, centred returns (S5)", NEGATIVE_ARMS, {"returns": "centred"}),
        ("argmax, standardised returns (S5)", NEGATIVE_ARMS, {"returns": "standardised"}),
        ("sample, log p (S1)", NEGATIVE_ARMS, {"preference_action": "sample"}),
        (
            "sample, log q (S1 on-policy)",
            NEGATIVE_ARMS,
            {"preference_action": "sample", "log_prob": "behaviour"},
        ),
    )
    out = []
    for name, arms, readings in cases:
        run = run_bandit(bandit_config(**readings), arms, seeds)
        best = int(np.argmax(arms))
        out.append(
            {
                "reading": name,
                "arm_means": list(arms),
                "config": dataclasses.asdict(bandit_config(**readings)),
                "final_entropy": run.final_entropy.tolist(),
                "best_arm_prob": run.probs[:, best].tolist(),
            }
        )
    return out
