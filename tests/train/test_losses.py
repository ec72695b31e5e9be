"""Each term of Eq. 1 against hand arithmetic."""

from __future__ import annotations

import math

import torch

from lma_core.train.losses import action_loss, ar1_latent_loss, beta_schedule, gaussian_kl


def test_action_loss_hand():
    # errors (1, -2) and (0, 3): squared norms 5 and 9 -> mean over samples 7 (Eq. 1's ||.||_2^2,
    # not an MSE over dimensions, which would give 3.5)
    a = torch.tensor([[1.0, 0.0], [0.0, 3.0]])
    t = torch.tensor([[0.0, 2.0], [0.0, 0.0]])
    assert float(action_loss(a, t)) == 7.0


def test_gaussian_kl_hand():
    # 1-D: q = N(1, 1), p = N(0, e^2 -> logvar 2):
    # 0.5 * (2 - 0 + (1 + 1) / e^2 - 1) = 0.5 * (1 + 2 / e^2)
    kl = gaussian_kl(torch.tensor([[1.0]]), torch.tensor([[0.0]]), torch.tensor([[0.0]]), torch.tensor([[2.0]]))
    assert math.isclose(float(kl), 0.5 * (1 + 2 / math.e**2), rel_tol=1e-6)
    # identical distributions -> 0; sums over dimensions: two identical dims double the value
    z = torch.zeros(1, 3)
    assert float(gaussian_kl(z, z, z, z)) == 0.0
    two = gaussian_kl(torch.ones(1, 2), torch.zeros(1, 2), torch.zeros(1, 2), torch.full((1, 2), 2.0))
    assert math.isclose(float(two), 2 * float(kl), rel_tol=1e-6)


def test_gaussian_kl_matches_torch_distributions():
    g = torch.Generator().manual_seed(0)
    mq, lq, mp, lp = (torch.randn(5, 4, generator=g) for _ in range(4))
    q = torch.distributions.Normal(mq, (0.5 * lq).exp())
    p = torch.distributions.Normal(mp, (0.5 * lp).exp())
    torch.testing.assert_close(gaussian_kl(mq, lq, mp, lp), torch.distributions.kl_divergence(q, p).sum(-1))


def test_ar1_latent_hand_and_reset_mask():
    # one env, T = 3, D = 1: mu = 1, 2, 4.  Pairs: (2 - 0.99*1)^2 = 1.01^2 = 1.0201,
    # (4 - 0.99*2)^2 = 2.02^2 = 4.0804 -> mean 2.55025
    mu = torch.tensor([[[1.0]], [[2.0]], [[4.0]]])
    none = torch.zeros(3, 1, dtype=torch.bool)
    assert math.isclose(float(ar1_latent_loss(mu, none)), (1.0201 + 4.0804) / 2, rel_tol=1e-6)
    # step 2 starts a new episode: only the first pair counts
    start = torch.tensor([[False], [False], [True]])
    assert math.isclose(float(ar1_latent_loss(mu, start)), 1.0201, rel_tol=1e-6)
    # every pair masked -> 0, not NaN
    assert float(ar1_latent_loss(mu, torch.ones(3, 1, dtype=torch.bool))) == 0.0


def test_beta_schedule_linear():
    # PULSE: 0.01 until 2.5e9 samples, 0.001 from 5e9, halfway 0.0055
    args = (0.01, 0.001, 2_500_000_000, 5_000_000_000)
    assert beta_schedule(0, *args) == 0.01
    assert math.isclose(beta_schedule(3_750_000_000, *args), 0.0055)
    assert beta_schedule(6_000_000_000, *args) == 0.001


def _fit_vae(loss_fn, steps: int = 300) -> tuple[float, float]:
    """Fit a tiny VAE to actions that depend on the reference only; (final action loss, KL)."""
    from lma_core.models.vae import MotionVAE

    g = torch.Generator().manual_seed(0)
    s_dim, ref_dim, act_dim = 8, 6, 69
    w = torch.randn(ref_dim, act_dim, generator=g) * 0.3
    vae = MotionVAE(s_dim, ref_dim, act_dim, latent_dim=8, encoder_hidden=(64,), decoder_hidden=(64,),
                    prior_hidden=(64,))
    opt = torch.optim.Adam(vae.parameters(), lr=3e-3)
    torch.manual_seed(0)
    for _ in range(steps):
        s, ref = torch.randn(256, s_dim, generator=g), torch.randn(256, ref_dim, generator=g)
        out = vae(s, ref)
        kl = gaussian_kl(out["mu_e"], out["logvar_e"], out["mu_p"], out["logvar_p"]).mean()
        loss = loss_fn(out["action"], ref @ w) + 0.01 * kl
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float(loss_fn(out["action"], ref @ w)), float(kl)


def test_action_loss_keeps_information_in_the_latent_at_beta_001():
    # The teacher's action is a function of the reference alone, so the decoder can only predict it
    # through z: with Eq. 1's summed norm the encoder must carry several nats, and the action error
    # must fall well below the label variance (69 * 0.3^2 * 6 = 37 per sample).
    err, kl = _fit_vae(action_loss)
    assert kl > 2.0
    assert err < 0.25 * 69 * 0.09 * 6
    # The per-dimension mean (the old reduction) prices information 69x higher: far less KL.
    _, kl_mean = _fit_vae(lambda a, t: (a - t).square().mean())
    assert kl_mean < 0.5 * kl
