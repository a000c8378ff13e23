"""The optimisers of the stacked-parameter trainers, and their one clipping path.

Parameters of K runs are stacked on a leading axis. Each run's gradient is clipped to its own
global norm, as torch's clip_grad_norm_ applied to each run alone (coef = max / (norm + 1e-6),
at most 1); a non-finite norm in any run applies nothing and raises TrainingDiverged.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from mtsearch.algos.partial import TrainingDiverged


def run_grad_norms(params: list[torch.Tensor]) -> torch.Tensor:
    """Global grad norm of each run [K]. Summed in float32; where that sum overflows, the
    run's norm is summed again in float64 (finite unless the norm itself exceeds float32)."""
    norms = _sum_squares(params, torch.float32).sqrt()
    over = torch.isinf(norms)
    if over.any():
        wide = _sum_squares(params, torch.float64).sqrt()
        norms = torch.where(over, wide.to(torch.float32), norms)
    return norms


def _sum_squares(params: list[torch.Tensor], dtype: torch.dtype) -> torch.Tensor:
    total = None
    for p in params:
        s = p.grad.to(dtype).pow(2).sum(dim=tuple(range(1, p.ndim)))
        total = s if total is None else total + s
    return total


def clip_coefficients(
    params: list[torch.Tensor], max_norm, norms: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """(each run's norm before clipping [K], its clip coefficient [K]); with a non-finite norm
    the gradients are dropped and TrainingDiverged names the runs. `norms` (default
    `run_grad_norms`) lets a caller keep the summation order its stored runs were made with."""
    norms = run_grad_norms(params) if norms is None else norms
    bad = ~torch.isfinite(norms)
    if bad.any():
        for p in params:
            p.grad = None
        raise TrainingDiverged(torch.nonzero(bad).flatten().tolist())
    return norms, (max_norm / (norms + 1e-6)).clamp(max=1.0)


def per_run(coef: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """A [K] vector shaped to broadcast over a stacked [K, ...] tensor."""
    return coef.view((-1,) + (1,) * (like.ndim - 1))


class StackedOptimizer:
    """Clip each run's gradient, then `_update` each parameter with it."""

    def __init__(self, params: list[torch.Tensor], max_norm) -> None:
        self.params, self.max_norm = params, max_norm

    @torch.no_grad()
    def step(self) -> torch.Tensor:
        """Clip and apply each run's gradient; returns the norms before clipping [K]."""
        norms, coef = clip_coefficients(self.params, self.max_norm)
        self._begin()
        for i, p in enumerate(self.params):
            self._update(i, p, p.grad * per_run(coef, p))
            p.grad = None
        return norms

    def _begin(self) -> None:
        """Per-step bookkeeping before the updates (Adam's step count)."""

    def _update(self, i: int, p: torch.Tensor, g: torch.Tensor) -> None:
        raise NotImplementedError


class StackedRMSprop(StackedOptimizer):
    """RMSprop with per-run hyper-parameters (each a scalar or one value per run)."""

    def __init__(self, params: list[torch.Tensor], lr, alpha, eps, max_norm) -> None:
        k, dev = params[0].shape[0], params[0].device

        def runs(v) -> torch.Tensor:
            return torch.as_tensor(np.asarray(v, dtype=np.float32), device=dev).reshape(k)

        super().__init__(params, runs(max_norm))
        self.lr, self.alpha, self.eps = runs(lr), runs(alpha), runs(eps)
        self.square_avg = [torch.zeros_like(p) for p in params]

    def _update(self, i: int, p: torch.Tensor, g: torch.Tensor) -> None:
        sq, alpha = self.square_avg[i], per_run(self.alpha, p)
        sq.mul_(alpha).addcmul_(g, g * (1.0 - alpha))
        p.sub_(per_run(self.lr, p) * g / (sq.sqrt() + per_run(self.eps, p)))


class StackedAdam(StackedOptimizer):
    """torch.optim.Adam (β = 0.9, 0.999) with one lr and eps for every run."""

    def __init__(self, params: list[torch.Tensor], lr: float, eps: float, max_norm: float):
        super().__init__(params, max_norm)
        self.lr, self.eps = lr, eps
        self.beta1, self.beta2 = 0.9, 0.999
        self.m = [torch.zeros_like(p) for p in params]
        self.v = [torch.zeros_like(p) for p in params]
        self.t = 0

    def _begin(self) -> None:
        self.t += 1

    def _update(self, i: int, p: torch.Tensor, g: torch.Tensor) -> None:
        m, v = self.m[i], self.v[i]
        bias1, bias2 = 1.0 - self.beta1**self.t, 1.0 - self.beta2**self.t
        m.mul_(self.beta1).add_(g, alpha=1.0 - self.beta1)
        v.mul_(self.beta2).addcmul_(g, g, value=1.0 - self.beta2)
        p.addcdiv_(m, v.sqrt() / math.sqrt(bias2) + self.eps, value=-self.lr / bias1)
