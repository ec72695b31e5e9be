"""Gaussian actor-critic wrappers and running normalisers used by PPO in every stage.

An *actor* is any module mapping observations to an action mean (optionally also a log-std);
a *critic* maps observations to a value. Frozen or composed policies (prior + task_policy +
adjuster) are just actors whose forward calls other modules.
"""

from __future__ import annotations

import torch
from torch import nn

from lma_core.models.mlp import MLP


class RunningNorm(nn.Module):
    """Running mean / variance of a feature vector (parallel Welford update, float64 buffers).

    Stored as buffers so they travel in the checkpoint's safetensors.
    """

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-5):
        super().__init__()
        self.dim, self.clip, self.eps = int(dim), float(clip), float(eps)
        self.register_buffer("mean", torch.zeros(self.dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(self.dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold a batch [..., dim] into the running statistics."""
        x = x.reshape(-1, self.dim).to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        b_mean, b_var = x.mean(0), x.var(0, unbiased=False)
        delta, tot = b_mean - self.mean, self.count + n
        self.mean += delta * n / tot
        m2 = self.var * self.count + b_var * n + delta.square() * self.count * n / tot
        self.var.copy_(m2 / tot)
        self.count.copy_(tot)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        std = torch.sqrt(self.var + self.eps).to(x.dtype)
        y = (x - self.mean.to(x.dtype)) / std
        return y.clamp(-self.clip, self.clip) if self.clip > 0 else y

    def denormalize(self, y: torch.Tensor) -> torch.Tensor:
        """Inverse of forward (without the clip): used for normalised value predictions."""
        return y * torch.sqrt(self.var + self.eps).to(y.dtype) + self.mean.to(y.dtype)


class GaussianActor(nn.Module):
    """MLP producing the action mean; the log-std lives in PPO (fixed or learned)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], activation: str = "silu"):
        super().__init__()
        self.net = MLP(obs_dim, hidden, act_dim, activation, out_gain=0.01)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class Critic(nn.Module):
    """MLP producing one value per observation, shape [N]."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], activation: str = "silu"):
        super().__init__()
        self.net = MLP(obs_dim, hidden, 1, activation)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs).squeeze(-1)
