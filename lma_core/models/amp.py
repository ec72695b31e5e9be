"""The AMP discriminator D (Peng et al. 2021, "Adversarial Motion Priors"), a reusable style critic.

D scores a state transition ``(o_t, o_{t+1})``: trained (``lma_core.train.amp``) with least-squares
targets +1 for transitions taken from motion clips and -1 for simulated ones, so that
``r_AMP = max(0, 1 - 0.25 (D - 1)^2)`` rewards motion that looks like the clips. The paper uses it
in the tennis task stage (A.2: reward 0.5 r_g + 0.5 r_AMP).

The module holds its own input normaliser (running statistics of the transitions it was trained
on), so a checkpoint of D is usable on raw AMP observations.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from lma_core.models.mlp import MLP
from lma_core.models.policy import RunningNorm


class AMPDiscriminator(nn.Module):
    """D(o_t, o_{t+1}) -> one unbounded score per transition (least-squares GAN discriminator)."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...] = (1024, 512), activation: str = "relu",
                 obs_clip: float = 5.0):
        super().__init__()
        self.obs_dim = int(obs_dim)
        self.norm = RunningNorm(self.obs_dim, clip=obs_clip)
        self.net = MLP(self.obs_dim, hidden, 1, activation)
        self._arch = {"obs_dim": self.obs_dim, "hidden": list(hidden), "activation": activation, "obs_clip": obs_clip}

    def arch(self) -> dict[str, Any]:
        """Constructor arguments, for checkpoints."""
        return dict(self._arch)

    def normalize(self, amp_obs: torch.Tensor) -> torch.Tensor:
        """Raw transitions -> what the network reads (gradient penalties are taken here)."""
        return self.norm(amp_obs)

    def score_normalized(self, nobs: torch.Tensor) -> torch.Tensor:
        """D on normalised input, shape [N]."""
        return self.net(nobs).squeeze(-1)

    def forward(self, amp_obs: torch.Tensor) -> torch.Tensor:
        """D on raw transitions, shape [N]."""
        return self.score_normalized(self.normalize(amp_obs))

    def logit_weight(self) -> torch.Tensor:
        """Weights of the output layer (AMP regularises them to keep scores from drifting)."""
        return self.net.out.weight

    @classmethod
    def from_arch(cls, arch: dict[str, Any]) -> "AMPDiscriminator":
        """Inverse of arch()."""
        return cls(arch["obs_dim"], tuple(arch["hidden"]), arch["activation"], arch["obs_clip"])
