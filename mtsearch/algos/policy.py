"""The recurrent policy shared by all agents (SPEC §2), for one run or a stacked population.

Linear(input → H) → ReLU → GRUCell(H) → Linear(H → A); h = softmax of the output. The input
is the observation, the agent's one-hot id and its one-hot last action (zero at t = 0).
`PolicyStack` holds K runs' parameters stacked on a leading axis, so one batched matmul
(`torch.baddbmm`) serves the whole population; runs' parameters stay disjoint.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch
from numba import njit
from torch import nn


def input_dim(obs_dim: int, n_agents: int, n_actions: int) -> int:
    return obs_dim + n_agents + n_actions


def build_inputs(obs: np.ndarray, last_action: np.ndarray, n_actions: int) -> np.ndarray:
    """Policy inputs [B, N, I] (float32) from obs [B, N, D] and last actions [B, N] (-1 = none)."""
    b, n, d = obs.shape
    x = np.zeros((b, n, d + n + n_actions), dtype=np.float32)
    x[:, :, :d] = obs
    x[:, np.arange(n), d + np.arange(n)] = 1.0
    bi, ai = np.nonzero(last_action >= 0)
    x[bi, ai, d + n + last_action[bi, ai]] = 1.0
    return x


@njit(cache=True)
def fill_inputs(obs, last_action, active, out):
    """`build_inputs` written into out [B, N, I] in place; rows of inactive envs are zeroed."""
    b_envs, n, d = obs.shape
    out[:] = 0.0
    for b in range(b_envs):
        if not active[b]:
            continue
        for i in range(n):
            for j in range(d):
                out[b, i, j] = obs[b, i, j]
            out[b, i, d + i] = 1.0
            if last_action[b, i] >= 0:
                out[b, i, d + n + last_action[b, i]] = 1.0


class RecurrentPolicy(nn.Module):
    """One run's policy with standard torch layers: the reference for PolicyStack."""

    def __init__(self, in_dim: int, hidden: int = 64, n_actions: int = 3) -> None:
        super().__init__()
        self.fc = nn.Linear(in_dim, hidden)
        self.gru = nn.GRUCell(hidden, hidden)
        self.head = nn.Linear(hidden, n_actions)

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.gru(torch.relu(self.fc(x)), h)
        return self.head(h), h


class PolicyStack:
    """K runs' policy parameters, each tensor shaped [K, ...] (weights stored as [K, in, out])."""

    def __init__(self, params: dict[str, torch.Tensor]) -> None:
        self.params = params
        self._work: tuple[np.ndarray, np.ndarray] | None = None  # BPTT buffers, reused
        self.k, self.in_dim, self.hidden = params["w_fc"].shape
        self.n_actions = params["w_head"].shape[2]

    @classmethod
    def init(
        cls, seeds, in_dim: int, hidden: int = 64, n_actions: int = 3, device="cpu"
    ) -> PolicyStack:
        """torch's default init (U(±1/√fan_in)), each run drawn from its own seeded generator."""
        weights = []
        for seed in seeds:
            g = torch.Generator().manual_seed(int(seed))
            w = {}
            for name, shape, fan_in in (
                ("fc.weight", (hidden, in_dim), in_dim),
                ("fc.bias", (hidden,), in_dim),
                ("gru.weight_ih", (3 * hidden, hidden), hidden),
                ("gru.bias_ih", (3 * hidden,), hidden),
                ("gru.weight_hh", (3 * hidden, hidden), hidden),
                ("gru.bias_hh", (3 * hidden,), hidden),
                ("head.weight", (n_actions, hidden), hidden),
                ("head.bias", (n_actions,), hidden),
            ):
                bound = 1.0 / math.sqrt(fan_in)
                w[name] = (torch.rand(shape, generator=g, dtype=torch.float64) * 2 - 1) * bound
            weights.append({k: v.to(torch.float32).numpy() for k, v in w.items()})
        return cls.from_weights(weights, device)

    @classmethod
    def from_weights(cls, weights: list[dict[str, np.ndarray]], device="cpu") -> PolicyStack:
        """Stack per-run state dicts (RecurrentPolicy names) into one population."""

        def stack(name: str, transpose: bool) -> torch.Tensor:
            arrs = [np.asarray(w[name], dtype=np.float32) for w in weights]
            arrs = [a.T if transpose else a[None, :] for a in arrs]
            t = torch.tensor(np.stack(arrs), device=device)
            return t.contiguous().requires_grad_(True)

        params = {
            "w_fc": stack("fc.weight", True),
            "b_fc": stack("fc.bias", False),
            "w_ih": stack("gru.weight_ih", True),
            "b_ih": stack("gru.bias_ih", False),
            "w_hh": stack("gru.weight_hh", True),
            "b_hh": stack("gru.bias_hh", False),
            "w_head": stack("head.weight", True),
            "b_head": stack("head.bias", False),
        }
        return cls(params)

    def run_weights(self, k: int) -> dict[str, np.ndarray]:
        """Run k's parameters as a RecurrentPolicy state dict (numpy, float32)."""
        p = {n: t.detach()[k].cpu().numpy() for n, t in self.params.items()}
        return {
            "fc.weight": p["w_fc"].T.copy(),
            "fc.bias": p["b_fc"][0].copy(),
            "gru.weight_ih": p["w_ih"].T.copy(),
            "gru.bias_ih": p["b_ih"][0].copy(),
            "gru.weight_hh": p["w_hh"].T.copy(),
            "gru.bias_hh": p["b_hh"][0].copy(),
            "head.weight": p["w_head"].T.copy(),
            "head.bias": p["b_head"][0].copy(),
        }

    def select(self, runs: np.ndarray) -> PolicyStack:
        """A stack of the given runs' current parameters (detached copies)."""
        idx = torch.as_tensor(np.asarray(runs), device=self.params["w_fc"].device)
        return PolicyStack({n: t.detach()[idx].clone() for n, t in self.params.items()})

    def initial_hidden(self, rows: int) -> torch.Tensor:
        dev = self.params["w_fc"].device
        return torch.zeros(self.k, rows, self.hidden, device=dev)

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        """Input-side GRU pre-activations [K, R, 3H] from inputs [K, R, I]."""
        p = self.params
        z = torch.relu(torch.baddbmm(p["b_fc"], x, p["w_fc"]))
        return torch.baddbmm(p["b_ih"], z, p["w_ih"])

    def recur(self, gi: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """One GRUCell update (torch's gate order r, z, n) from input pre-activations gi."""
        gh = torch.baddbmm(self.params["b_hh"], h, self.params["w_hh"])
        hd = self.hidden
        rz = torch.sigmoid(gi[..., : 2 * hd] + gh[..., : 2 * hd])
        r, z = rz[..., :hd], rz[..., hd:]
        n = torch.tanh(gi[..., 2 * hd :] + r * gh[..., 2 * hd :])
        return n + z * (h - n)

    def logits(self, h: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.params["b_head"], h, self.params["w_head"])

    def step(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One step for inputs x [K, R, I] and hidden h [K, R, H] → (logits [K, R, A], h)."""
        h = self.recur(self.embed(x), h)
        return self.logits(h), h

    def sequence(self, xs: torch.Tensor) -> torch.Tensor:
        """Logits [K, T, R, A] of whole episodes xs [K, T, R, I] from a zero hidden state,
        with autograd (the reference that `accumulate_grads` is tested against)."""
        k, t, r, i = xs.shape
        gi = self.embed(xs.reshape(k, t * r, i)).reshape(k, t, r, -1)
        h = self.initial_hidden(r)
        hs = []
        # unbind: indexing gi[:, s] would make each step's backward zero-fill all of gi.
        for g in gi.unbind(1):
            h = self.recur(g, h)
            hs.append(h)
        hs = torch.stack(hs, dim=1)
        return self.logits(hs.reshape(k, t * r, -1)).reshape(k, t, r, -1)

    def rollout_step(
        self, x: torch.Tensor, h: torch.Tensor, rec: dict[str, torch.Tensor], t: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """`step` without autograd, keeping what the hand BPTT needs in rec[..][t].

        rec (from `new_records`) holds time-major float32 tensors [T, K, R, ·], so each step
        writes contiguous slices: "h" (the step's output), "rz" (r and z gates), "n"
        (candidate) and "gh" (hidden-side pre-activations).
        """
        p = self.params
        hd = self.hidden
        with torch.no_grad():
            gi = self.embed(x)
            gh = torch.baddbmm(p["b_hh"], h, p["w_hh"], out=rec["gh"][t])
            rz = torch.add(gi[..., : 2 * hd], gh[..., : 2 * hd], out=rec["rz"][t]).sigmoid_()
            n = torch.addcmul(gi[..., 2 * hd :], rz[..., :hd], gh[..., 2 * hd :], out=rec["n"][t])
            n.tanh_()
            h_new = torch.lerp(n, h, rz[..., hd:], out=rec["h"][t])  # (1 - z)·n + z·h
            return self.logits(h_new), h_new

    def accumulate_grads(
        self,
        xs: np.ndarray,
        rec: dict[str, torch.Tensor],
        steps: int,
        loss_fn: Callable[[torch.Tensor], torch.Tensor],
    ) -> torch.Tensor:
        """Set the parameters' .grad to d loss_fn(logits) / d params; returns the loss.

        xs [K, T, R, I] (float32) are an episode's inputs and rec the records `rollout_step`
        kept; rows after a run's end must be zero in xs and rec["h"][t, k] and get zero gradient
        from loss_fn. Backpropagation through time is by hand (CPU): only one
        [R, 3H] x [3H, H] matmul per step and run is sequential (numba); every weight
        gradient is one matmul batched over all T steps. `steps` = the longest episode.
        """
        p = {n: t.detach() for n, t in self.params.items()}
        k, t, r, i = xs.shape
        hd = self.hidden
        rows = t * r
        # A [K, T·R, H] copy of the time-major record, so it can be the autograd leaf.
        hs = torch.empty(k, t, r, hd).copy_(rec["h"].transpose(0, 1)).view(k, rows, hd)
        h_leaf = hs.detach().requires_grad_(True)
        w_head = self.params["w_head"]
        b_head = self.params["b_head"]
        loss = loss_fn(torch.baddbmm(b_head, h_leaf, w_head).reshape(k, t, r, -1))
        w_head.grad = b_head.grad = None
        loss.backward()
        d_head = h_leaf.grad.reshape(k, t, r, hd).numpy()
        shape = (k, t, r, 3 * hd)
        if self._work is None or self._work[0].shape != shape:
            self._work = (np.empty(shape, dtype=np.float32), np.empty(shape, dtype=np.float32))
        d_gi, d_gh = self._work
        w_hh_t = np.ascontiguousarray(p["w_hh"].numpy().transpose(0, 2, 1))
        gru_backward(
            d_head,
            rec["rz"].numpy(),
            rec["n"].numpy(),
            rec["gh"].numpy(),
            rec["h"].numpy(),
            w_hh_t,
            steps,
            d_gi,
            d_gh,
        )
        d_gi_t = torch.from_numpy(d_gi).reshape(k, rows, 3 * hd)
        d_gh_t = torch.from_numpy(d_gh).reshape(k, rows, 3 * hd)
        x = torch.from_numpy(xs).reshape(k, rows, i)
        z = torch.baddbmm(p["b_fc"], x, p["w_fc"]).relu_()
        d_z = torch.bmm(d_gi_t, p["w_ih"].transpose(1, 2)).mul_(z > 0)  # through the ReLU
        grads = {
            "w_ih": torch.bmm(z.transpose(1, 2), d_gi_t),
            "b_ih": d_gi_t.sum(dim=1, keepdim=True),
            # h_{t-1} of step 0 is zero, so its rows drop out of the product.
            "w_hh": torch.bmm(hs[:, : rows - r].transpose(1, 2), d_gh_t[:, r:]),
            "b_hh": d_gh_t.sum(dim=1, keepdim=True),
            "w_fc": torch.bmm(x.transpose(1, 2), d_z),
            "b_fc": d_z.sum(dim=1, keepdim=True),
        }
        for name, g in grads.items():
            self.params[name].grad = g
        return loss.detach()


def new_records(k: int, t: int, r: int, hidden: int) -> dict[str, torch.Tensor]:
    """Zeroed time-major rollout records [T, K, R, ·] for `PolicyStack.rollout_step` (CPU)."""
    sizes = {"h": hidden, "rz": 2 * hidden, "n": hidden, "gh": 3 * hidden}
    return {n: torch.zeros(t, k, r, w) for n, w in sizes.items()}


@njit(cache=True, fastmath=True)
def gru_backward(d_head, rec_rz, rec_n, rec_gh, rec_h, w_hh_t, steps, d_gi, d_gh):
    """BPTT of the GRUCell: gradients of gi and gh [K, T, R, 3H] from d loss / d h_t.

    d_head [K, T, R, H] is the gradient reaching h_t from the head; the records are
    time-major [T, K, R, ·]; rows from `steps` on are zero.
    """
    k_runs, t_max, rows, hd = d_head.shape
    one = np.float32(1.0)
    carry = np.zeros((rows, hd), dtype=np.float32)
    zero = np.zeros((rows, hd), dtype=np.float32)
    d_gi[:, steps:] = 0.0
    d_gh[:, steps:] = 0.0
    for k in range(k_runs):
        carry[:] = 0.0
        for s in range(steps - 1, -1, -1):
            h_prev = rec_h[s - 1, k] if s > 0 else zero
            for i in range(rows):
                # 1-D rows keep the inner loop simple enough to vectorize.
                rz, nn, gh, hp = rec_rz[s, k, i], rec_n[s, k, i], rec_gh[s, k, i], h_prev[i]
                dhead, c, dgi, dgh = d_head[k, s, i], carry[i], d_gi[k, s, i], d_gh[k, s, i]
                for j in range(hd):
                    dh = dhead[j] + c[j]
                    rg = rz[j]
                    zg = rz[hd + j]
                    n = nn[j]
                    d_n = dh * (one - zg) * (one - n * n)  # through tanh
                    d_r = d_n * gh[2 * hd + j] * rg * (one - rg)
                    d_z = dh * (hp[j] - n) * zg * (one - zg)
                    dgi[j] = d_r
                    dgi[hd + j] = d_z
                    dgi[2 * hd + j] = d_n
                    dgh[j] = d_r
                    dgh[hd + j] = d_z
                    dgh[2 * hd + j] = d_n * rg
                    c[j] = dh * zg
            carry += np.dot(d_gh[k, s], w_hh_t[k])
