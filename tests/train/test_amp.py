"""AMP: the reward's arithmetic, the gradient penalty, learning two separable Gaussians, the
observation built identically from clips and from s_t, clip selection and the replay buffer."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lma_core.errors import ConfigError
from lma_core.models.amp import AMPDiscriminator
from lma_core.sim.observations import proprio_obs
from lma_core.skeleton.smpl import NEUTRAL_OFFSETS_ZUP_BODY
from lma_core.train.amp import (AMP_FRAME_DIM, AMP_OBS_DIM, AMPConfig, AMPStyle, amp_frame_features, amp_observation,
                                amp_reward, discriminator_loss, sample_clip_transitions, select_clips)


@pytest.fixture
def one_thread():
    """Tiny networks: one thread avoids oversubscribing the shared 2-core machine (restored after)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_reward_hand_arithmetic():
    # r = max(0, 1 - 0.25 (d - 1)^2): d=1 -> 1; d=0 -> 1 - 0.25 = 0.75; d=-1 -> 1 - 0.25*4 = 0;
    # d=-3 -> 1 - 0.25*16 < 0 -> 0; d=2 -> 0.75; d=3 -> 0
    d = torch.tensor([1.0, 0.0, -1.0, -3.0, 2.0, 3.0])
    assert amp_reward(d).tolist() == [1.0, 0.75, 0.0, 0.0, 0.75, 0.0]


def test_gradient_penalty_of_a_linear_discriminator_is_its_squared_weight_norm():
    # D(n) = w . n + b has grad w everywhere in normalised space: E||grad||^2 = ||w||^2
    d = AMPDiscriminator(5, hidden=())
    cfg = AMPConfig(grad_penalty=0.0, logit_reg=0.0, weight_decay=0.0)
    real, fake = torch.randn(64, 5), torch.randn(64, 5)
    terms = discriminator_loss(d, real, fake, cfg)
    torch.testing.assert_close(terms["grad_penalty"], d.net.out.weight.square().sum().detach())
    # least squares: 0.5 (mean (D_real - 1)^2 + mean (D_fake + 1)^2), from the scores directly
    with torch.no_grad():
        ls = 0.5 * ((d(real) - 1).square().mean() + (d(fake) + 1).square().mean())
    torch.testing.assert_close(terms["least_squares"].detach(), ls)
    # total adds w_gp / 2 * gp
    cfg2 = AMPConfig(grad_penalty=4.0, logit_reg=0.0, weight_decay=0.0)
    t2 = discriminator_loss(d, real, fake, cfg2)
    torch.testing.assert_close(t2["total"].detach(), (ls + 2.0 * terms["grad_penalty"]).detach())


def test_learns_two_separable_gaussians(one_thread):
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    real = torch.randn(4096, 8, generator=g) * 0.5 + 1.5
    cfg = AMPConfig(hidden=(32, 32), lr=3e-3, minibatch_size=256, grad_penalty=1.0, replay_size=0)
    style = AMPStyle(cfg, real, seed=0)
    for _ in range(30):
        fake = torch.randn(512, 8, generator=g) * 0.5 - 1.5
        style.record(fake)
        style.update()
    real_test = torch.randn(1000, 8, generator=g) * 0.5 + 1.5
    fake_test = torch.randn(1000, 8, generator=g) * 0.5 - 1.5
    r_real, r_fake = style.reward(real_test).mean(), style.reward(fake_test).mean()
    assert r_real > 0.8, r_real
    assert r_fake < 0.2, r_fake  # least squares pulls fake scores to about -0.9 (r ~ 0.1)


def test_update_without_records_is_a_no_op_and_state_round_trips():
    real = torch.randn(100, 4)
    style = AMPStyle(AMPConfig(hidden=(8,), minibatch_size=16), real, seed=1)
    assert style.update() == {}
    style.record(torch.randn(40, 4))
    m = style.update()
    assert {"losses/amp_total", "losses/amp_d_real", "losses/amp_d_fake", "charts/amp_reward_real"} <= set(m)
    other = AMPStyle(AMPConfig(hidden=(8,), minibatch_size=16), real, seed=2)
    other.load_state_tensors(style.state_tensors())
    x = torch.randn(9, 4)
    torch.testing.assert_close(other.reward(x), style.reward(x), rtol=0, atol=0)


def test_replay_is_a_ring_of_the_newest_transitions():
    style = AMPStyle(AMPConfig(hidden=(4,), minibatch_size=2, replay_size=5), torch.randn(10, 1), seed=0)
    style._push_replay(torch.arange(3.0).view(-1, 1))
    style._push_replay(torch.arange(3.0, 7.0).view(-1, 1))  # 0..6 pushed, capacity 5: 2..6 remain
    assert sorted(style.replay.flatten().tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    style._push_replay(torch.arange(7.0, 20.0).view(-1, 1))  # more than the capacity at once
    assert sorted(style.replay.flatten().tolist()) == [15.0, 16.0, 17.0, 18.0, 19.0]


class _WalkLibrary:
    """Clips of the rest pose gliding along +x at 1 m/s (pelvis at 0.9 m): known features.
    Same interface as ``MotionLibrary`` (names, clip_duration(), sample -> body_pos/rot/vel/ang_vel)."""

    def __init__(self, names):
        self.names = list(names)
        self.durations = np.full(len(self.names), 2.0)
        self.clip_duration = lambda: self.durations
        off = torch.as_tensor(np.asarray(NEUTRAL_OFFSETS_ZUP_BODY), dtype=torch.float64)
        from lma_core.skeleton.smpl import BODY_PARENTS

        rest = torch.zeros(24, 3, dtype=torch.float64)
        for b in range(1, 24):
            rest[b] = rest[BODY_PARENTS[b]] + off[b]
        self.rest = rest - rest[0]
        self.calls = []

    def sample(self, clip, t):
        self.calls.append((clip.clone(), t.clone()))
        n = len(t)
        pos = self.rest.expand(n, 24, 3).clone()
        pos[..., 0] += t.view(-1, 1)
        pos[..., 2] += 0.9
        quat = torch.tensor([1.0, 0, 0, 0], dtype=torch.float64).expand(n, 24, 4)
        lin = torch.tensor([1.0, 0, 0], dtype=torch.float64).expand(n, 24, 3)
        return {"body_pos": pos, "body_rot": quat, "body_vel": lin, "body_ang_vel": torch.zeros(n, 24, 3)}


def test_clip_transitions_hand_checked_features():
    lib = _WalkLibrary(["tennis_swing_01", "walk"])
    x = sample_clip_transitions(lib, torch.tensor([0]), 1 / 30, 6, torch.Generator().manual_seed(0))
    assert x.shape == (6, AMP_OBS_DIM) and AMP_OBS_DIM == 2 * AMP_FRAME_DIM == 440
    f0, f1 = x[:, :AMP_FRAME_DIM], x[:, AMP_FRAME_DIM:]
    torch.testing.assert_close(f0, f1)  # a uniform glide looks the same at t and t + dt
    assert torch.allclose(f0[:, 0], torch.tensor(0.9))  # pelvis height
    torch.testing.assert_close(f0[:, 1:70].reshape(6, 23, 3), lib.rest[1:].float().expand(6, 23, 3))
    six = f0[:, 70:214].reshape(6, 24, 6)  # identity rotation: columns (1,0,0) and (0,0,1)
    torch.testing.assert_close(six, torch.tensor([1.0, 0, 0, 0, 0, 1]).expand(6, 24, 6))
    torch.testing.assert_close(f0[:, 214:217], torch.tensor([1.0, 0, 0]).expand(6, 3))  # pelvis velocity
    torch.testing.assert_close(f0[:, 217:220], torch.zeros(6, 3))  # pelvis angular velocity
    # the two samples of each transition are dt apart and inside the clip
    (c0, t0), (c1, t1) = lib.calls
    torch.testing.assert_close(t1 - t0, torch.full_like(t0, 1 / 30))
    assert bool((t1 <= 2.0).all()) and bool((c0 == 0).all())


def test_sim_and_clip_observations_use_the_same_function():
    lib = _WalkLibrary(["run"])
    r0, r1 = lib.sample(torch.tensor([0]), torch.tensor([0.3], dtype=torch.float64)), \
        lib.sample(torch.tensor([0]), torch.tensor([0.3 + 1 / 30], dtype=torch.float64))
    keys = ("body_pos", "body_rot", "body_vel", "body_ang_vel")
    s0 = proprio_obs(*(r0[k].float() for k in keys))
    s1 = proprio_obs(*(r1[k].float() for k in keys))
    torch.manual_seed(0)
    x = sample_clip_transitions(lib, torch.tensor([0]), 1 / 30, 1, torch.Generator().manual_seed(0))
    torch.testing.assert_close(x, amp_observation(s0, s1))
    with pytest.raises(ValueError, match="358"):
        amp_frame_features(torch.zeros(3, 300))


def test_select_clips_by_name_and_clear_error():
    lib = _WalkLibrary(["Tennis_Swing_01", "walk_02", "side_step", "jump"])
    assert select_clips(lib, ("swing", "side")).tolist() == [0, 2]
    assert select_clips(lib, ()).tolist() == [0, 1, 2, 3]
    with pytest.raises(ConfigError, match="walk_02"):
        select_clips(lib, ("backflip",))
    assert math.isclose(float(amp_reward(torch.tensor(1.0))), 1.0)


def _glide_library(tmp_path):
    """A real MotionLibrary (built and reloaded from npz) of rest-pose clips gliding at 1 m/s."""
    from lma_core.motion.clip import SmplClip
    from lma_core.motion.library import MotionLibrary, build_library

    clips = []
    for name, speed in (("cc_rig/002_07", 1.0), ("deepmimic/walk", 0.5)):
        t = np.arange(61) / 30.0
        root = np.stack([speed * t, np.zeros_like(t), np.full_like(t, 0.93)], -1)
        rot = np.tile(np.array([1.0, 0, 0, 0]), (61, 24, 1))
        clips.append(SmplClip(name=name, fps=30.0, local_rot=rot, root_pos=root))
    path = build_library(clips).save(tmp_path / "lib.npz")
    return MotionLibrary.load(path)


def test_transitions_from_a_real_motion_library(tmp_path):
    lib = _glide_library(tmp_path)
    ids = select_clips(lib, ("002_07",))
    assert ids.tolist() == [0]
    x = sample_clip_transitions(lib, ids, 1 / 30, 64, torch.Generator().manual_seed(1))
    f0, f1 = x[:, :AMP_FRAME_DIM], x[:, AMP_FRAME_DIM:]
    torch.testing.assert_close(f0[:, 0], torch.full((64,), 0.93), atol=1e-5, rtol=0)  # pelvis height
    # smoothed central differences of a linear glide: exactly 1 m/s away from the clip's ends
    inner = (f0[:, 214] - 1.0).abs() < 1e-3
    assert inner.float().mean() > 0.8
    torch.testing.assert_close(f0[:, 1:214], f1[:, 1:214], atol=1e-5, rtol=0)  # same pose at t and t + dt
