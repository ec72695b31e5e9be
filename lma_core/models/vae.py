"""The motion VAE of PULSE (paper §3.1): encoder pi_e(z | s_t, ref), decoder pi_l(a | s_t, z) and
the learned conditional prior R(z | s_t), z in R^d_z.

``prior`` in this project means pi_l together with R: the part later stages keep frozen. The
encoder is only needed for distillation (and for tracking with the student). Inputs are raw
observations; the VAE carries its own normalisers (initialised from the teacher's statistics).
"""

from __future__ import annotations

import torch
from torch import nn

from lma_core.models.mlp import MLP
from lma_core.models.policy import RunningNorm


class GaussianHead(nn.Module):
    """MLP -> (mu, logvar) of a diagonal Gaussian over z."""

    def __init__(self, in_dim: int, latent_dim: int, hidden: tuple[int, ...], activation: str):
        super().__init__()
        self.net = MLP(in_dim, hidden, 2 * latent_dim, activation, out_gain=0.1)
        self.latent_dim = latent_dim

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, logvar = self.net(x).split(self.latent_dim, dim=-1)
        return mu, logvar.clamp(-10.0, 5.0)


class MotionVAE(nn.Module):
    """pi_e, pi_l and R with input normalisation; ``residual_encoder``: mu_e = mu_R + delta (PULSE)."""

    def __init__(self, s_dim: int, ref_dim: int, act_dim: int, latent_dim: int = 32,
                 encoder_hidden: tuple[int, ...] = (1536, 1024, 512), decoder_hidden: tuple[int, ...] = (3096, 2048, 1024),
                 prior_hidden: tuple[int, ...] = (1536, 1024, 512), activation: str = "silu",
                 residual_encoder: bool = True, obs_clip: float = 5.0):
        super().__init__()
        self.s_dim, self.ref_dim, self.act_dim, self.latent_dim = s_dim, ref_dim, act_dim, latent_dim
        self.residual_encoder = residual_encoder
        self.s_norm = RunningNorm(s_dim, clip=obs_clip)
        self.ref_norm = RunningNorm(ref_dim, clip=obs_clip)
        self.encoder = GaussianHead(s_dim + ref_dim, latent_dim, encoder_hidden, activation)
        self.prior = GaussianHead(s_dim, latent_dim, prior_hidden, activation)
        self.decoder = MLP(s_dim + latent_dim, decoder_hidden, act_dim, activation, out_gain=0.01)
        self._arch = {"s_dim": s_dim, "ref_dim": ref_dim, "act_dim": act_dim, "latent_dim": latent_dim,
                      "encoder_hidden": list(encoder_hidden), "decoder_hidden": list(decoder_hidden),
                      "prior_hidden": list(prior_hidden), "activation": activation,
                      "residual_encoder": residual_encoder, "obs_clip": obs_clip}

    def arch(self) -> dict:
        """Constructor arguments, for checkpoints."""
        return dict(self._arch)

    def prior_dist(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """R(z | s_t): (mu, logvar) from raw proprioception."""
        return self.prior(self.s_norm(s))

    def encode(self, s: torch.Tensor, ref: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """pi_e(z | s_t, ref) and R(z | s_t): (mu_e, logvar_e, mu_p, logvar_p)."""
        ns = self.s_norm(s)
        mu_p, logvar_p = self.prior(ns)
        mu_e, logvar_e = self.encoder(torch.cat([ns, self.ref_norm(ref)], -1))
        if self.residual_encoder:
            mu_e = mu_e + mu_p
        return mu_e, logvar_e, mu_p, logvar_p

    def decode(self, s: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """pi_l(a | s_t, z): the action (mean) from raw proprioception and a latent."""
        return self.decoder(torch.cat([self.s_norm(s), z], -1))

    def forward(self, s: torch.Tensor, ref: torch.Tensor, sample: bool = True) -> dict[str, torch.Tensor]:
        """Encode, sample z (reparameterised) or take the mean, decode."""
        mu_e, logvar_e, mu_p, logvar_p = self.encode(s, ref)
        z = mu_e + torch.randn_like(mu_e) * (0.5 * logvar_e).exp() if sample else mu_e
        return {"action": self.decode(s, z), "z": z, "mu_e": mu_e, "logvar_e": logvar_e, "mu_p": mu_p,
                "logvar_p": logvar_p}

    @torch.no_grad()
    def act_from_prior(self, s: torch.Tensor, sample: bool = True) -> torch.Tensor:
        """Prior-alone action: z ~ R(z | s_t) (or its mean), a = pi_l(s_t, z)."""
        mu_p, logvar_p = self.prior_dist(s)
        z = mu_p + torch.randn_like(mu_p) * (0.5 * logvar_p).exp() if sample else mu_p
        return self.decode(s, z)

    @classmethod
    def from_arch(cls, arch: dict) -> "MotionVAE":
        """Inverse of arch()."""
        a = dict(arch)
        for k in ("encoder_hidden", "decoder_hidden", "prior_hidden"):
            a[k] = tuple(a[k])
        return cls(**a)
