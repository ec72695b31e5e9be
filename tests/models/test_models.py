"""Model modules: MLP shapes and initial output scale, the VAE's residual encoder and prior path,
architecture round trips, and the tracker inference wrapper's normalisation."""

from __future__ import annotations

import pytest
import torch

from lma_core.models.mlp import MLP
from lma_core.models.tracker import TrackerPolicy
from lma_core.models.vae import MotionVAE


def test_mlp_shapes_and_small_output_layer():
    torch.manual_seed(0)
    m = MLP(10, (32, 16), 4, "silu", out_gain=0.01)
    assert m(torch.zeros(7, 10)).shape == (7, 4)
    assert m(torch.randn(3, 5, 10)).shape == (3, 5, 4)
    assert float(m.out.weight.abs().max()) < 0.01 and float(m.out.bias.abs().max()) == 0.0
    assert m.arch() == {"in_dim": 10, "hidden": [32, 16], "out_dim": 4, "activation": "silu"}
    with pytest.raises(ValueError, match="unknown activation"):
        MLP(1, (), 1, "gelu")


def _vae(**kw) -> MotionVAE:
    torch.manual_seed(0)
    return MotionVAE(6, 5, 3, latent_dim=4, encoder_hidden=(8,), decoder_hidden=(8,), prior_hidden=(8,), **kw)


def test_residual_encoder_adds_the_prior_mean():
    vae = _vae(residual_encoder=True)
    s, ref = torch.randn(2, 6), torch.randn(2, 5)
    mu_e, _, mu_p, _ = vae.encode(s, ref)
    delta, _ = vae.encoder(torch.cat([vae.s_norm(s), vae.ref_norm(ref)], -1))
    torch.testing.assert_close(mu_e, mu_p + delta)
    plain = _vae(residual_encoder=False)
    mu_e2, _, _, _ = plain.encode(s, ref)
    torch.testing.assert_close(mu_e2, plain.encoder(torch.cat([plain.s_norm(s), plain.ref_norm(ref)], -1))[0])


def test_vae_forward_and_prior_path():
    vae = _vae()
    s, ref = torch.randn(3, 6), torch.randn(3, 5)
    out = vae(s, ref, sample=False)
    torch.testing.assert_close(out["z"], out["mu_e"])
    torch.testing.assert_close(out["action"], vae.decode(s, out["mu_e"]))
    mu_p, _ = vae.prior_dist(s)
    torch.testing.assert_close(vae.act_from_prior(s, sample=False), vae.decode(s, mu_p))
    torch.manual_seed(1)
    a1 = vae.act_from_prior(s, sample=True)
    assert not torch.allclose(a1, vae.act_from_prior(s, sample=False))


def test_vae_arch_round_trip():
    vae = _vae()
    again = MotionVAE.from_arch(vae.arch())
    again.load_state_dict(vae.state_dict())
    s, ref = torch.randn(2, 6), torch.randn(2, 5)
    torch.testing.assert_close(again(s, ref, sample=False)["action"], vae(s, ref, sample=False)["action"])


def test_tracker_policy_normalises_inputs():
    arch = {"obs_dim": 4, "act_dim": 2, "actor_hidden": [8], "activation": "silu"}
    pol = TrackerPolicy(4, 2, (8,))
    pol.obs_norm.mean.fill_(3.0)
    pol.obs_norm.var.fill_(4.0)
    tensors = {**{f"actor.{k}": v for k, v in pol.actor.state_dict().items()},
               **{f"obs_norm.{k}": v for k, v in pol.obs_norm.state_dict().items()}}
    again = TrackerPolicy.from_tensors(tensors, arch)
    x = torch.full((1, 4), 5.0)  # normalised: (5 - 3) / sqrt(4 + 1e-5) ~= 1
    torch.testing.assert_close(again(x), pol.actor(torch.ones(1, 4)), atol=1e-5, rtol=1e-5)
