"""The entropy of a stored REINFORCE run's final policy, from its weights alone (no training):
the diagnostic that tells a learned policy from the uniform one SPEC §2.1 predicts."""

from __future__ import annotations

import math

import numpy as np
import torch

from mtsearch.algos.policy import PolicyStack
from mtsearch.algos.population import single_thread
from mtsearch.algos.reinforce import StackGreedyPolicy
from mtsearch.protocol import FINAL_STREAM, run_episodes
from mtsearch.runs import RunResult
from mtsearch.validation import check_int

UNIFORM_3 = math.log(3.0)  # the entropy of a uniform choice among the 3 yaw actions


class _EntropyProbe:
    """A run's ε = 0 play that adds up the entropy of softmax(h) over the active agent steps."""

    def __init__(self, policy: StackGreedyPolicy) -> None:
        self.policy = policy
        self.total = 0.0
        self.steps = 0

    def reset(self, runs: np.ndarray) -> None:
        self.policy.reset(runs)

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        actions = self.policy.act(obs, active)
        logp = torch.log_softmax(self.policy.last_logits.double(), dim=-1)
        ent = -(logp.exp() * logp).sum(dim=-1).cpu().numpy()  # [B, N]
        self.total += float(ent[np.asarray(active)].sum())
        self.steps += int(np.asarray(active).sum()) * ent.shape[1]
        return actions


def final_policy_entropy(result: RunResult, n_episodes: int = 20) -> float:
    """Mean entropy (nats) of the final policy over the agent steps of its first n_episodes
    final-protocol episodes, played as the protocol plays them."""
    check_int("final_policy_entropy", "n_episodes", n_episodes, 1, 10_000)
    if not result.weights:
        raise ValueError(f"final_policy_entropy: run {result.spec.name} stores no weights")
    stack = PolicyStack.from_weights([result.weights])
    sample = np.array([result.spec.algo_config.get("eval_action", "argmax") == "sample"])
    probe = _EntropyProbe(StackGreedyPolicy(stack, sample))
    # One intra-op thread: on a busy machine torch's thread pool makes these tiny matrices
    # about 80 times slower.
    with single_thread():
        run_episodes(probe, [result.spec.env], [result.spec.seed], FINAL_STREAM, n_episodes)
    return probe.total / probe.steps
