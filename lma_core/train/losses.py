"""The distillation loss of paper Eq. 1, term by term, as small pure functions.

L = ||a_teacher - a||^2 + alpha * L_reg + beta * KL(pi_e || R), with PULSE's choices:
L_reg = ||mu_t - 0.99 mu_{t-1}||^2 (AR(1) form) masked where t starts a new episode, and beta
annealed linearly. Reductions follow the equation: every term is a squared L2 norm (or a KL)
summed over its vector's dimensions, then averaged over samples. The action term must be summed
over the 69 action dimensions too: averaging it over them (an MSE) shrank it 69-fold against the
KL term, so with beta = 0.01 the encoder carried no information (KL ~ 4e-4 nats in the first
CPU run) and the decoder learned the mean action of each state.
"""

from __future__ import annotations

import torch


def action_loss(a_student: torch.Tensor, a_teacher: torch.Tensor) -> torch.Tensor:
    """||a_teacher - a||_2^2: summed over action dimensions, averaged over samples."""
    return (a_student - a_teacher).square().sum(-1).mean()


def gaussian_kl(mu_q: torch.Tensor, logvar_q: torch.Tensor, mu_p: torch.Tensor, logvar_p: torch.Tensor) -> torch.Tensor:
    """KL(N(mu_q, var_q) || N(mu_p, var_p)) per sample, summed over latent dimensions."""
    return 0.5 * (logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p).square()) / logvar_p.exp() - 1.0).sum(-1)


def ar1_latent_loss(mu: torch.Tensor, episode_start: torch.Tensor, coef: float = 0.99) -> torch.Tensor:
    """||mu_t - coef * mu_{t-1}||^2 over time-major ``mu [T, N, D]``, skipping pairs whose t starts
    an episode (``episode_start [T, N]`` true where step t is the first of its episode)."""
    if mu.shape[0] < 2:
        return mu.sum() * 0.0
    d = (mu[1:] - coef * mu[:-1]).square().sum(-1)
    valid = (~episode_start[1:].bool()).to(d.dtype)
    return (d * valid).sum() / valid.sum().clamp_min(1.0)


def beta_schedule(samples: int, beta_start: float, beta_end: float, start: int, end: int) -> float:
    """beta after ``samples`` training samples: beta_start until ``start``, linear to beta_end at ``end``."""
    if samples <= start:
        return beta_start
    if samples >= end or end <= start:
        return beta_end
    f = (samples - start) / (end - start)
    return beta_start + f * (beta_end - beta_start)
