"""pi_h and the frozen prior: z = mu_R(s) at a_h = 0, frozen means frozen, checkpoint round trip."""

from __future__ import annotations

import torch

from lma_core.models.policy import RunningNorm
from lma_core.models.task_policy import PRIOR_PREFIX, FrozenPrior, TaskActor, TaskPolicy, task_obs_dim
from lma_core.models.vae import MotionVAE


def _vae(seed: int = 0) -> MotionVAE:
    torch.manual_seed(seed)
    vae = MotionVAE(358, 12, 69, 8, (16,), (32, 16), (24,))
    with torch.no_grad():  # non-trivial normaliser so "raw s_t" vs "normalised s_t" mistakes show
        vae.s_norm.mean.copy_(torch.linspace(-1, 1, 358, dtype=torch.float64))
        vae.s_norm.var.copy_(torch.linspace(0.5, 2.0, 358, dtype=torch.float64))
    return vae


def test_zero_residual_gives_the_prior_mean_and_the_prior_action():
    vae = _vae()
    fp = FrozenPrior(vae)
    s = torch.randn(5, 358)
    mu_r, _ = vae.prior_dist(s)  # independent path: the VAE's own prior head
    torch.testing.assert_close(fp.latent(s, torch.zeros(5, 8)), mu_r, rtol=0, atol=0)
    torch.testing.assert_close(fp(s, torch.zeros(5, 8)), vae.act_from_prior(s, sample=False), rtol=0, atol=0)
    a_h = torch.randn(5, 8)
    torch.testing.assert_close(fp.latent(s, a_h), mu_r + a_h)
    torch.testing.assert_close(fp(s, a_h), vae.decode(s, mu_r + a_h))


def test_frozen_prior_has_no_gradients_and_refuses_train_mode():
    fp = FrozenPrior(_vae())
    assert all(not p.requires_grad for p in fp.parameters())
    fp.train()
    assert not fp.training and not any(m.training for m in fp.modules())
    pol = TaskPolicy(TaskActor(task_obs_dim(), 8, (16,)), RunningNorm(task_obs_dim()), fp)
    pol.train()  # a later stage putting the whole tree in train mode must not unfreeze the prior
    assert pol.actor.training and not fp.training
    s, g = torch.randn(3, 358), torch.randn(3, 15)
    pol(s, g).sum().backward()
    assert all(p.grad is None for p in fp.parameters())
    assert all(p.grad is not None for p in pol.actor.parameters())


def test_fresh_actor_starts_near_the_prior_mean():
    # out_gain 0.01: the untrained policy's residual is small compared with the exploration std 0.37
    actor = TaskActor(task_obs_dim(), 32, (64, 64))
    a_h = actor(torch.randn(256, task_obs_dim()))
    assert a_h.abs().mean() < 0.05


def test_task_policy_round_trip_through_tensors():
    fp = FrozenPrior(_vae(1))
    actor = TaskActor(task_obs_dim(), 8, (16, 8))
    norm = RunningNorm(task_obs_dim())
    norm.update(torch.randn(100, task_obs_dim()) * 3 + 1)
    pol = TaskPolicy(actor, norm, fp)
    tensors = {**{f"actor.{k}": v for k, v in actor.state_dict().items()},
               **{f"obs_norm.{k}": v for k, v in norm.state_dict().items()},
               **{PRIOR_PREFIX + k: v for k, v in fp.tensors().items()}}
    arch = {"obs_dim": task_obs_dim(), "latent_dim": 8, "actor_hidden": [16, 8], "activation": "silu",
            "obs_clip": 5.0, "prior_arch": fp.vae_arch}
    again = TaskPolicy.from_tensors(tensors, arch)
    s, g = torch.randn(4, 358), torch.randn(4, 15)
    torch.testing.assert_close(again(s, g), pol(s, g), rtol=0, atol=0)
    # the encoder is not part of the frozen prior: later stages never need it
    assert not any(k.startswith("encoder.") for k in fp.tensors())


def test_sampled_latent_has_the_fixed_std():
    fp = FrozenPrior(_vae(2))
    pol = TaskPolicy(TaskActor(task_obs_dim(), 8, (16,)), RunningNorm(task_obs_dim()), fp, log_std=-1.0)
    s, g = torch.randn(1, 358).expand(20000, 358), torch.randn(1, 15).expand(20000, 15)
    z = pol.latent(s, g, sample=True, generator=torch.Generator().manual_seed(0))
    mean_z = pol.latent(s[:1], g[:1])
    torch.testing.assert_close(z.mean(0), mean_z[0], atol=0.02, rtol=0)
    # exp(-1) = 0.3679
    torch.testing.assert_close(z.std(0), torch.full((8,), 0.3679), atol=0.01, rtol=0)
