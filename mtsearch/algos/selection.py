"""Action selection over a batch of envs: preference (Algorithm 2, Eq. 21), sample, greedy.

Each env row b draws from its own RNG stream (a run's selection stream, separate from the
environment's), so a run selects the same actions alone or inside a population.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mtsearch import rng
from mtsearch.validation import check_choice, check_real, fail

SELECTIONS = ("preference", "sample", "greedy")
# Selector modes: the selections, and Algorithm 2 with a sampled (S1) instead of an argmax score.
MODES = (*SELECTIONS, "preference-sample")
PREFERENCE, SAMPLE, GREEDY, PREFERENCE_SAMPLE = 0, 1, 2, 3
# Stream index of a run's selection RNG: key (seed, SELECTION_STREAM), never used by an env.
SELECTION_STREAM = 0x5E1EC7


def selection_code(name: str) -> int:
    check_choice("selection", "selection", name, MODES)
    return MODES.index(name)


@njit(cache=True)
def _sample(weights, total, u):
    """Index drawn with probability weights[a] / total, from u ~ U[0, 1)."""
    acc = 0.0
    target = u * total
    for a in range(weights.shape[0]):
        acc += weights[a]
        if target < acc:
            return a
    return weights.shape[0] - 1


@njit(cache=True)
def _argmax(v):
    best = 0
    for a in range(1, v.shape[0]):
        if v[a] > v[best]:
            best = a
    return best


@njit(cache=True)
def select_actions(h, eps, omega2, mode, alpha, beta, active, states, actions, lam_out):
    """Fill actions [B, N] from preferences h [B, N, A]; rows with active[b] False are skipped.

    eps, omega2 [B] and mode [B] (PREFERENCE / SAMPLE / GREEDY / PREFERENCE_SAMPLE) are per
    env row; alpha and beta [B, N, A] are the Beta parameters of the preference rows, updated
    in place; lam_out [B, N, A] gets the preference rows' λ_t (for an on-policy log-prob).
    """
    n_env, n_agents, n_act = h.shape
    p = np.empty(n_act)
    score = np.empty(n_act)
    for b in range(n_env):
        if not active[b]:
            continue
        e = eps[b]
        w = omega2[b]
        for i in range(n_agents):
            for a in range(n_act):
                p[a] = (1.0 - e) * h[b, i, a] + e / n_act  # Algorithm 2 step 3
            if mode[b] == PREFERENCE or mode[b] == PREFERENCE_SAMPLE:
                total = 0.0
                for a in range(n_act):
                    lam = rng.beta(states[b], alpha[b, i, a], beta[b, i, a])  # λ_t ~ Beta(α, β)
                    eta = rng.uniform(states[b])  # η_t ~ U(0, 1)
                    score[a] = w * p[a] + (1.0 - w) * lam  # Eq. 21
                    total += score[a]
                    lam_out[b, i, a] = lam
                    if eta < lam:
                        alpha[b, i, a] += 1.0
                    else:
                        beta[b, i, a] += 1.0
                if mode[b] == PREFERENCE_SAMPLE:
                    actions[b, i] = _sample(score, total, rng.uniform(states[b]))
                else:
                    actions[b, i] = _argmax(p) if e == 0.0 else _argmax(score)
            elif mode[b] == SAMPLE:
                actions[b, i] = _sample(p, 1.0, rng.uniform(states[b]))
            else:
                actions[b, i] = _argmax(p)


class Selector:
    """Per-run selection state for B env rows: RNG streams and the Beta(α, β) parameters."""

    def __init__(self, seeds, modes, omega2, n_agents: int, n_actions: int) -> None:
        seeds = [int(s) for s in seeds]
        self.mode = np.array([selection_code(m) for m in modes], dtype=np.int64)
        self.omega2 = np.asarray(omega2, dtype=np.float64)
        if self.mode.shape != (len(seeds),) or self.omega2.shape != (len(seeds),):
            fail("Selector", "modes/omega2", (modes, omega2), f"{len(seeds)} values, one per seed")
        for b, w in enumerate(self.omega2.tolist()):
            check_real("Selector", f"omega2[{b}]", w, 0.0, 1.0)
        self.states = rng.new_streams(seeds, [SELECTION_STREAM] * len(seeds))
        self.alpha = np.ones((len(seeds), n_agents, n_actions))
        self.beta = np.ones((len(seeds), n_agents, n_actions))
        self.actions = np.zeros((len(seeds), n_agents), dtype=np.int64)
        self.lam = np.zeros((len(seeds), n_agents, n_actions))

    def reset(self) -> None:
        """α = β = 1 at each episode start (paper §4.2)."""
        self.alpha.fill(1.0)
        self.beta.fill(1.0)

    def get_rng_state(self) -> dict[str, np.ndarray]:
        """What carries over between episodes: the RNG streams [B, 4] and the last actions
        [B, N] (kept in rows that go inactive), for a trainer to save and resume."""
        return {"states": self.states.copy(), "actions": self.actions.copy()}

    def set_rng_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore what get_rng_state returned (of a Selector of the same shape)."""
        for name, dtype in (("states", np.uint64), ("actions", np.int64)):
            mine = getattr(self, name)
            arr = np.asarray(state.get(name) if isinstance(state, dict) else None)
            if arr.shape != mine.shape or arr.dtype != dtype:
                fail("Selector", f"set_rng_state.{name}", arr, f"a {dtype.__name__}{mine.shape}")
            mine[...] = arr

    def __call__(self, h: np.ndarray, eps: np.ndarray, active: np.ndarray) -> np.ndarray:
        select_actions(
            np.ascontiguousarray(h, dtype=np.float64),
            np.asarray(eps, dtype=np.float64),
            self.omega2,
            self.mode,
            self.alpha,
            self.beta,
            np.asarray(active, dtype=np.bool_),
            self.states,
            self.actions,
            self.lam,
        )
        return self.actions


def preference_frequencies(
    h, omega2s, epsilons, n_samples: int = 20000, seed: int = 0
) -> np.ndarray:
    """Chosen-action frequencies [len(epsilons), len(omega2s), A] of Eq. 21 for one fixed
    preference vector h, each draw a fresh agent (α = β = 1)."""
    h = np.asarray(h, dtype=np.float64)
    out = np.empty((len(epsilons), len(omega2s), h.size))
    hb = np.broadcast_to(h, (n_samples, 1, h.size)).copy()
    sel = Selector(
        seed + np.arange(n_samples), ["preference"] * n_samples, [0.0] * n_samples, 1, h.size
    )
    active = np.ones(n_samples, dtype=np.bool_)
    for i, e in enumerate(epsilons):
        for j, w in enumerate(omega2s):
            sel.omega2[:] = w
            sel.reset()
            a = sel(hb, np.full(n_samples, e), active)
            out[i, j] = np.bincount(a[:, 0], minlength=h.size) / n_samples
    return out


def beta_trace(h, steps: int, eps: float, omega2: float, seed: int = 0) -> dict[str, np.ndarray]:
    """One agent with fixed preferences h over `steps` steps of an episode: α, β [steps+1, A]
    (before each step, then after the last) and the chosen actions [steps]."""
    h = np.asarray(h, dtype=np.float64).reshape(1, 1, -1)
    sel = Selector([seed], ["preference"], [omega2], 1, h.shape[-1])
    alpha, beta, actions = [sel.alpha[0, 0].copy()], [sel.beta[0, 0].copy()], []
    for _ in range(steps):
        actions.append(int(sel(h, np.array([eps]), np.array([True]))[0, 0]))
        alpha.append(sel.alpha[0, 0].copy())
        beta.append(sel.beta[0, 0].copy())
    return {"alpha": np.array(alpha), "beta": np.array(beta), "actions": np.array(actions)}
