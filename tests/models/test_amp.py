"""The AMP discriminator module: raw-input scoring through its own normaliser, rebuild from arch."""

from __future__ import annotations

import torch

from lma_core.models.amp import AMPDiscriminator


def test_scores_raw_input_through_its_normaliser():
    d = AMPDiscriminator(6, hidden=(8,))
    x = torch.randn(50, 6) * 4 + 3
    d.norm.update(x)
    # forward(raw) must equal the network on (x - mean) / std, computed here by hand
    n = (x - d.norm.mean.float()) / torch.sqrt(d.norm.var.float() + d.norm.eps)
    torch.testing.assert_close(d(x), d.net(n.clamp(-5, 5)).squeeze(-1))
    assert d(x).shape == (50,)


def test_rebuilds_from_arch_and_state_dict():
    d = AMPDiscriminator(10, hidden=(16, 8), activation="relu", obs_clip=4.0)
    d.norm.update(torch.randn(30, 10))
    again = AMPDiscriminator.from_arch(d.arch())
    again.load_state_dict(d.state_dict(), strict=True)
    x = torch.randn(7, 10)
    torch.testing.assert_close(again(x), d(x), rtol=0, atol=0)
    assert d.logit_weight().shape == (1, 8)
