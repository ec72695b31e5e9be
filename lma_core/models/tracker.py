"""The PHC-style tracking controller (the ``tracker``, teacher pi_PHC+): a Gaussian actor and a
critic over [s_t, reference features], plus an inference wrapper that carries its own input
normalisation so a checkpoint alone can act."""

from __future__ import annotations

import torch
from torch import nn

from lma_core.models.policy import Critic, GaussianActor, RunningNorm


def build_tracker(obs_dim: int, act_dim: int, actor_hidden: tuple[int, ...], critic_hidden: tuple[int, ...],
                  activation: str = "silu") -> tuple[GaussianActor, Critic]:
    """Fresh actor and critic for PPO (PHC: 6 hidden layers 2048 ... 512, SiLU)."""
    return GaussianActor(obs_dim, act_dim, actor_hidden, activation), Critic(obs_dim, critic_hidden, activation)


class TrackerPolicy(nn.Module):
    """pi_PHC+(a | s_t, ref): normalise the raw observation, return the action mean."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], activation: str = "silu",
                 obs_clip: float = 5.0):
        super().__init__()
        self.obs_norm = RunningNorm(obs_dim, clip=obs_clip)
        self.actor = GaussianActor(obs_dim, act_dim, hidden, activation)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(self.obs_norm(obs))

    @classmethod
    def from_tensors(cls, tensors: dict[str, torch.Tensor], arch: dict) -> "TrackerPolicy":
        """Build from a tracker checkpoint's tensors (``actor.*``, ``obs_norm.*``) and its ``arch``."""
        pol = cls(arch["obs_dim"], arch["act_dim"], tuple(arch["actor_hidden"]), arch["activation"],
                  arch.get("obs_clip", 5.0))
        pol.actor.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("actor.")})
        pol.obs_norm.load_state_dict({k[9:]: v for k, v in tensors.items() if k.startswith("obs_norm.")})
        return pol
