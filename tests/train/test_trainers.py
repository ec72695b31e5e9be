"""End-to-end smoke tests of the tracker and prior trainers on the synthetic library, and the
tracker's learning signal on one short clip."""

from __future__ import annotations

import pytest
import torch

from lma_core.config.loader import from_dict
from lma_core.train.config import PriorConfig, TrackerConfig
from tests.train.synthetic import SyntheticLibrary

pytest.importorskip("mujoco")

TINY_ENV = {"num_envs": 4, "physics_threads": 1, "max_episode_s": 1.0}
TINY_RUN = {"total_env_steps": 4 * 8 * 2, "eval_every": 2, "eval_episodes": 2, "checkpoint_every_s": 1e9}


def _tracker_cfg(**env):
    return from_dict(TrackerConfig, {"ppo": {"horizon": 8, "epochs": 1, "minibatch_size": 32, "lr": 1e-4},
                                     "net": {"actor_hidden": [32], "critic_hidden": [32]},
                                     "env": {**TINY_ENV, **env}, "run": TINY_RUN})


def test_tracker_then_prior_end_to_end(tmp_path):
    from lma_core.train.distill import PriorTrainer, load_prior, train_prior
    from lma_core.train.tracker import load_tracker, train_tracker

    lib = SyntheticLibrary(("wave", "stand"), 1.0)
    s = train_tracker(_tracker_cfg(action_mode="reference_residual", velocity_feedforward=1.0, holdout_clips=["stand_1"]),
                      tmp_path / "tr", library=lib)
    assert s["env_steps"] == 64
    for k in ("eval/train_success", "eval/train_mpjpe_mm", "eval/train_progress", "eval/holdout_success"):
        assert k in s["final_eval"], k
    pol, meta = load_tracker(tmp_path / "tr" / "final.json")
    assert meta["arch"]["action_mode"] == "reference_residual" and pol(torch.zeros(2, 934)).shape == (2, 69)
    assert meta["arch"]["velocity_feedforward"] == 1.0

    pcfg = from_dict(PriorConfig, {"distill": {"horizon": 8, "epochs": 1, "minibatch_size": 16, "lr": 1e-4,
                                               "eval_prior_s": 0.5},
                                   "vae": {"encoder_hidden": [32], "decoder_hidden": [32], "prior_hidden": [32]},
                                   "env": {**TINY_ENV, "holdout_clips": ["stand_1"]}, "run": TINY_RUN})
    # the student learns the teacher's absolute targets, velocity lead included
    assert PriorTrainer(pcfg, tmp_path / "tr" / "final.json", library=lib).teacher_feedforward == 1.0
    s = train_prior(pcfg, tmp_path / "tr" / "final.json", tmp_path / "pr", library=lib)
    ev = s["final_eval"]
    for k in ("eval/train_success", "eval/teacher_train_success", "eval/kl", "eval/prior_fall_rate",
              "eval/prior_mean_fall_rate", "eval/prior_mean_time_to_fall_s"):
        assert k in ev, k
    assert 0.0 <= ev["eval/prior_fall_rate"] <= 1.0 and ev["eval/kl"] >= 0.0
    vae, meta = load_prior(tmp_path / "pr" / "final.json")
    assert vae.act_from_prior(torch.zeros(3, 358)).shape == (3, 69)
    # the student's inputs are normalised with the teacher's statistics
    torch.testing.assert_close(vae.s_norm.mean, pol.obs_norm.mean[:358])


@pytest.mark.slow
def test_tracker_learns_one_short_clip(tmp_path):
    """Episode length (time the clip is followed before a body strays 25 cm) clearly rises."""
    from lma_core.train.tracker import train_tracker

    torch.manual_seed(0)
    cfg = from_dict(TrackerConfig, {
        "ppo": {"horizon": 32, "epochs": 4, "minibatch_size": 512, "lr": 3e-4, "init_log_std": -3.5},
        "net": {"actor_hidden": [256, 256], "critic_hidden": [256, 256]},
        "env": {"num_envs": 32, "physics_threads": 2, "action_mode": "reference_residual"},
        "run": {"total_env_steps": 32 * 32 * 22, "eval_every": 0, "eval_episodes": 1, "checkpoint_every_s": 1e9}})
    train_tracker(cfg, tmp_path, library=SyntheticLibrary(("wave",), 3.0))
    from lma_core.train.logging import read_series

    steps, lengths = read_series(tmp_path / "metrics.csv")["charts/episode_length"]
    first, last = sum(lengths[:3]) / 3, sum(lengths[-4:]) / 4
    assert last > 1.3 * first, (first, last)
