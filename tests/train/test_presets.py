"""The shipped training presets load, the full ones carry the paper's settings, and the cpu ones
are genuinely smaller."""

from __future__ import annotations

import pytest

from lma_core.config.loader import load_preset
from lma_core.errors import ConfigError
from lma_core.train.config import PriorConfig, TrackerConfig


def test_full_presets_have_the_paper_settings():
    t = load_preset("train/tracker_full", TrackerConfig)
    p = t.ppo
    assert (p.horizon, p.epochs, p.clip, p.lr, p.gamma, p.gae_lambda) == (32, 6, 0.2, 2e-5, 0.99, 0.95)
    assert (p.critic_coef, p.bounds_coef, p.entropy_coef, p.max_grad_norm, p.minibatch_size) == (5.0, 10.0, 0.0, 50.0, 16384)
    assert t.env.action_mode == "absolute" and t.env.termination_distance == 0.25
    pr = load_preset("train/prior_full", PriorConfig)
    assert pr.vae.decoder_hidden == (3096, 2048, 1024) and pr.vae.encoder_hidden == (1536, 1024, 512)
    assert pr.vae.prior_hidden == (1536, 1024, 512) and pr.vae.latent_dim == 32
    d = pr.distill
    assert (d.alpha, d.beta_start, d.beta_end, d.lr) == (0.005, 0.01, 0.001, 2e-5)
    assert (d.anneal_start_samples, d.anneal_end_samples) == (2_500_000_000, 5_000_000_000)


def test_cpu_presets_are_smaller_and_consistent():
    t = load_preset("train/tracker_cpu", TrackerConfig)
    full = load_preset("train/tracker_full", TrackerConfig)
    assert t.env.num_envs < full.env.num_envs and sum(t.net.actor_hidden) < sum(full.net.actor_hidden)
    pr = load_preset("train/prior_cpu", PriorConfig)
    assert pr.env.motion_lib == t.env.motion_lib and pr.env.holdout_clips == t.env.holdout_clips
    assert pr.env.future_frames == t.env.future_frames and pr.env.action_mode == "absolute"


def test_bad_override_is_a_clear_error():
    with pytest.raises(ConfigError, match="unknown key"):
        load_preset("train/tracker_cpu", TrackerConfig, ["ppo.learning_rate=1"])
    with pytest.raises(ConfigError, match="expected one of"):
        load_preset("train/tracker_cpu", TrackerConfig, ["env.action_mode=relative"])
