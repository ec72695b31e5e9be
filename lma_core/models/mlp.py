"""Plain multilayer perceptrons, the building block of every network in the project."""

from __future__ import annotations

import torch
from torch import nn

ACTIVATIONS = {"silu": nn.SiLU, "relu": nn.ReLU, "elu": nn.ELU, "tanh": nn.Tanh}
"""Activation names accepted in configs (the paper uses SiLU)."""


class MLP(nn.Module):
    """Linear layers with an activation between them and a linear output (no output activation).

    The output layer can start small (``out_gain``) so a fresh policy's actions are near zero,
    which keeps freshly initialised humanoids near their PD targets' rest pose.
    """

    def __init__(self, in_dim: int, hidden: tuple[int, ...] | list[int], out_dim: int,
                 activation: str = "silu", out_gain: float = 1.0):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}; known: {sorted(ACTIVATIONS)}")
        self.in_dim, self.out_dim = int(in_dim), int(out_dim)
        self.hidden, self.activation = tuple(int(h) for h in hidden), activation
        layers: list[nn.Module] = []
        last = self.in_dim
        for h in self.hidden:
            layers += [nn.Linear(last, h), ACTIVATIONS[activation]()]
            last = h
        self.out = nn.Linear(last, self.out_dim)
        if out_gain != 1.0:
            with torch.no_grad():
                self.out.weight.mul_(out_gain)
                self.out.bias.zero_()
        self.body = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.body(x))

    def arch(self) -> dict:
        """The constructor arguments, for a checkpoint's JSON."""
        return {"in_dim": self.in_dim, "hidden": list(self.hidden), "out_dim": self.out_dim,
                "activation": self.activation}
