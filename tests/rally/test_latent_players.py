"""Latent-tier task policies in rallies: kinematic prior bodies over the simulated ball, the same
Rally file, USD and BVH as every other player method."""

from __future__ import annotations

import numpy as np
import pytest

from lma_core.config.loader import load_preset
from lma_core.rally.format import Rally
from lma_core.rally.generate import generate_rally
from lma_core.sim.humanoid import racket_grip
from lma_core.sim.sport import load_sport
from lma_core.skeleton.rotations import quat_rotate
from lma_core.skeleton.smpl import BODY_NAMES
from lma_core.train import checkpoint as ck
from lma_core.train.kinematic_prior import save_random_kinematic_prior
from lma_core.train.task import TaskConfig, TaskTrainer
from tests.export.test_usd import validation_errors

HAND = BODY_NAMES.index("R_Hand")


@pytest.fixture(scope="module")
def latent_policy(tmp_path_factory):
    """A task policy over a small random kinematic prior, written by the task stage's trainer."""
    d = tmp_path_factory.mktemp("latent_players")
    prior = save_random_kinematic_prior(d / "kprior", encoder_hidden=(16,), decoder_hidden=(32,), prior_hidden=(16,))
    cfg = load_preset("train/task_latent_table_tennis_cpu", TaskConfig,
                      [f'prior="{prior}"', "env.num_envs=2", "net.actor_hidden=[16]", "net.critic_hidden=[16]"])
    tt = TaskTrainer(cfg)
    try:
        return ck.save_checkpoint(d / "task", tt.weights(), {**tt.meta(), "kind": "task_policy", "env_steps": 0, "updates": 0})
    finally:
        tt.env.env.close()


@pytest.fixture(scope="module")
def rally(latent_policy):
    return generate_rally("table_tennis", checkpoints=[latent_policy], seconds=2.0, seed=1)


def test_latent_players_make_a_rally_of_the_latent_tier(rally):
    assert rally.meta["tier"] == "latent" and rally.meta["body"] == "latent"
    assert [p["tier"] for p in rally.meta["players"]] == ["latent", "latent"]
    assert rally.body_pos.shape == (61, 2, 24, 3) and np.isfinite(rally.body_pos).all()
    assert "Latent tier" in rally.meta["notes"]
    assert all("foot_cleanup" in p for p in rally.meta["players"])


def test_the_racket_is_in_the_hand_in_every_frame(rally):
    grip, _ = racket_grip(load_sport("table_tennis").scene.racket)
    import torch

    hp = torch.from_numpy(rally.body_pos[:, :, HAND])
    hq = torch.from_numpy(rally.body_quat[:, :, HAND])
    want = hp + quat_rotate(hq, torch.as_tensor(grip).expand_as(hp))
    gap = np.linalg.norm(rally.racket_pos - want.numpy(), axis=-1)
    # the racket is the ball world's free body moved onto the grip over each step: float32 rounding only
    assert gap.max() < 1e-4, gap.max()


def test_latent_rally_is_deterministic_and_round_trips(rally, latent_policy, tmp_path):
    again = generate_rally("table_tennis", checkpoints=[latent_policy], seconds=2.0, seed=1)
    np.testing.assert_array_equal(rally.body_pos, again.body_pos)
    np.testing.assert_array_equal(rally.ball_pos, again.ball_pos)
    path = rally.save(tmp_path / "r.npz")
    back = Rally.load(path)
    np.testing.assert_array_equal(back.local_quat, rally.local_quat)
    assert back.meta["tier"] == "latent"


def test_latent_rally_exports_valid_usd_and_bvh(rally, tmp_path):
    from pxr import Usd

    rally.to_usd(tmp_path / "r.usd")
    assert validation_errors(Usd.Stage.Open(str(tmp_path / "r.usd"))) == []
    rally.to_bvh(tmp_path / "bvh")
    assert len(list((tmp_path / "bvh").glob("*.bvh"))) == 2


def test_latent_players_plain_calls_are_the_module_path(latent_policy):
    """The plain-call twin decodes through the kinematic prior's feature denormaliser: the module
    path's actions bit for bit, per seat and both seats in one batch."""
    import torch

    from lma_core.rally.players import load_player

    p = load_player("task_policy", preset=load_sport("table_tennis"), seat=0, checkpoint=latent_policy)
    assert p.body == "latent"
    gen = torch.Generator().manual_seed(5)
    pol = p.policy
    for n in (1, 2):
        obs = {"s_t": torch.randn(n, pol.prior.s_dim, generator=gen),
               "s_g": torch.randn(n, pol.obs_norm.mean.numel() - pol.prior.s_dim, generator=gen)}
        p.fast, p._fast_fn = True, None
        fast = p.act(obs)
        p.fast = False
        slow = p.act(obs)
        assert fast.shape == (n, pol.prior.act_dim) and torch.equal(fast, slow)
        assert not torch.equal(fast, pol.prior.decode_normalised(obs["s_t"], pol.latent(obs["s_t"], obs["s_g"])).detach())
