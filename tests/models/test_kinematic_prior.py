"""The latent tier's kinematic prior and its pose codec: round trips, the s_t layout, the
FrozenPrior interface (z = mu_R at a_h = 0, frozen through a policy's optimiser step),
checkpoints and their errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from lma_core.errors import InputFileError
from lma_core.models.kinematic_pose import (FEATURE_DIM, KinematicPose, body_state, integrate, kinematic_state,
                                            library_pose, observe, pose_features, rest_pose, sample_start_poses,
                                            valid_frames)
from lma_core.models.kinematic_prior import KinematicPrior, prior_from_tensors
from lma_core.models.task_policy import TaskActor
from lma_core.motion.quality import lowest_sole_height
from lma_core.sim.observations import PROPRIO_DIM, proprio_obs
from lma_core.skeleton import fk
from lma_core.skeleton.rotations import quat_about_axis, quat_angle, quat_conj, quat_mul, quat_normalize
from lma_core.train.kinematic_prior import load_kinematic_prior, save_random_kinematic_prior
from tests.models.kinematic_synth import gait_library

DT = 1.0 / 30.0


def _random_pose(n: int, gen: torch.Generator) -> KinematicPose:
    lq = quat_normalize(torch.randn(n, 24, 4, generator=gen))
    root = torch.randn(n, 3, generator=gen)
    root[:, 2] = 0.9 + 0.1 * root[:, 2]
    return KinematicPose(root, lq)


def _rot_err(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return quat_angle(quat_mul(quat_conj(a), b))


def test_feature_dim_is_the_documented_layout():
    assert FEATURE_DIM == 2 + 1 + 1 + 6 + 23 * 6 == 148


def test_codec_round_trip_on_random_poses():
    gen = torch.Generator().manual_seed(0)
    p0, p1 = _random_pose(64, gen), _random_pose(64, gen)
    q = integrate(p0, pose_features(p0, p1))
    assert torch.allclose(q.root_pos, p1.root_pos, atol=1e-5)
    assert _rot_err(q.local_quat, p1.local_quat).max() < 1e-3


def test_codec_round_trip_on_library_frames():
    lib = gait_library()
    f = valid_frames(lib, 0, 1)
    p0, p1 = library_pose(lib, f), library_pose(lib, f + 1)
    q = integrate(p0, pose_features(p0, p1))
    assert torch.allclose(q.root_pos, p1.root_pos, atol=1e-5)
    assert _rot_err(q.local_quat, p1.local_quat).max() < 1e-3
    # the whole skeleton lands where the library's FK put it
    assert np.allclose(body_state(q)[0].numpy(), lib.arrays["body_pos"][f.numpy() + 1], atol=1e-4)


def test_features_are_invariant_to_where_the_player_stands_and_faces():
    gen = torch.Generator().manual_seed(1)
    p0, p1 = _random_pose(8, gen), _random_pose(8, gen)
    yaw = torch.tensor(0.7)
    rz = quat_about_axis(yaw, 2)
    shift = torch.tensor([3.0, -2.0, 0.0])

    def move(p):
        lq = p.local_quat.clone()
        lq[:, 0] = quat_mul(rz.expand(8, 4), lq[:, 0])
        c, s = math.cos(0.7), math.sin(0.7)
        xy = torch.stack([c * p.root_pos[:, 0] - s * p.root_pos[:, 1], s * p.root_pos[:, 0] + c * p.root_pos[:, 1]], -1)
        return KinematicPose(torch.cat([xy, p.root_pos[:, 2:]], -1) + shift, lq)

    assert torch.allclose(pose_features(p0, p1), pose_features(move(p0), move(p1)), atol=1e-5)


def test_state_layout_is_proprio_obs_of_known_velocities():
    """A pose translating at v and turning about z at w: s_t's velocity blocks hold exactly the
    rigid-motion velocities, its other blocks proprio_obs of the FK state."""
    p1 = rest_pose((1,), yaw=0.3)
    v = torch.tensor([0.6, -0.2, 0.05])
    w = 0.9
    lq0 = p1.local_quat.clone()
    lq0[:, 0] = quat_mul(quat_about_axis(torch.tensor(-w * DT), 2).expand(1, 4), p1.local_quat[:, 0])
    # rotate the previous pose about the pelvis so the pelvis itself only translates
    p0 = KinematicPose(p1.root_pos - v * DT, lq0)
    s = observe(p0, p1, DT)
    pos, quat = fk.forward_kinematics(p1.local_quat, p1.root_pos)
    pos0, _ = fk.forward_kinematics(p0.local_quat, p0.root_pos)
    ang = torch.tensor([0.0, 0.0, w]).expand(1, 24, 3)
    ref = proprio_obs(pos, quat, (pos - pos0) / DT, ang)
    assert s.shape == (1, PROPRIO_DIM)
    assert torch.allclose(s, ref, atol=1e-4)
    # and the pelvis' own linear velocity (block v, body 0) is v in the heading frame
    c, sn = math.cos(0.3), math.sin(0.3)
    v_head = torch.tensor([c * v[0] + sn * v[1], -sn * v[0] + c * v[1], v[2]])
    assert torch.allclose(s[0, 1 + 69 + 144: 1 + 69 + 144 + 3], v_head, atol=1e-4)
    assert torch.allclose(kinematic_state(p0, p1, DT)[3], ang, atol=1e-4)


def test_rest_pose_stands_on_the_floor_facing_its_yaw():
    p = rest_pose((3,), yaw=torch.tensor([0.0, 1.0, -2.0]))
    pos, rot = body_state(p)
    sole = lowest_sole_height(pos.double().numpy(), rot.double().numpy())
    assert np.allclose(sole, 0.0, atol=1e-5)
    assert torch.allclose(pos[:, 0, 2], p.root_pos[:, 2])
    hands = pos[:, [18, 23], 2]
    assert (hands < pos[:, [15, 20], 2] - 0.3).all()  # arms hang down
    assert torch.allclose(observe(p, p, DT)[:, 214:], torch.zeros(3, 144), atol=1e-6)  # standing still


def test_library_starts_are_consecutive_frames_recentred():
    lib = gait_library()
    prev, pose = sample_start_poses(lib, 16, torch.Generator().manual_seed(0))
    assert torch.allclose(pose.root_pos[:, :2], torch.zeros(16, 2), atol=1e-6)
    step = (pose.root_pos - prev.root_pos)[:, :2].norm(dim=-1)
    assert (step > 0.6 * DT * 0.9).all() and (step < 1.0 * DT * 1.1).all()  # the gaits' ground speeds


def _prior(seed: int = 0) -> KinematicPrior:
    torch.manual_seed(seed)
    m = KinematicPrior(encoder_hidden=(32,), decoder_hidden=(32,), prior_hidden=(32,))
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.1 * torch.randn_like(p))
    return m


def test_z_is_mu_R_when_a_h_is_zero():
    m = _prior()
    s = torch.randn(5, PROPRIO_DIM)
    zero = torch.zeros(5, m.latent_dim)
    assert torch.equal(m.latent(s, zero), m.prior_mean(s))
    assert torch.equal(m(s, zero), m.decode(s, m.prior_mean(s)))
    a_h = torch.randn(5, m.latent_dim)
    assert torch.allclose(m.latent(s, a_h) - m.prior_mean(s), a_h, atol=1e-6)


def test_frozen_prior_is_bit_identical_through_a_policy_update():
    prior = KinematicPrior.from_tensors(_prior().tensors(), _prior().arch())
    before = {k: v.clone() for k, v in prior.tensors().items()}
    actor = TaskActor(PROPRIO_DIM, prior.latent_dim, (16,))
    opt = torch.optim.Adam(actor.parameters(), lr=1e-2)
    s = torch.randn(8, PROPRIO_DIM)
    for _ in range(3):
        actor.train()
        prior.train()  # later stages call .train() on whole module trees
        loss = prior(s, actor(s)).square().sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert not prior.training and not any(p.requires_grad for p in prior.parameters())
    assert all(torch.equal(before[k], v) for k, v in prior.tensors().items())
    assert all(p.grad is None for p in prior.parameters())


def test_tensors_round_trip_and_dispatch_by_tier():
    m = _prior()
    fp = prior_from_tensors(m.tensors(), m.vae_arch)
    assert isinstance(fp, KinematicPrior) and fp.encoder is None
    assert not any(k.startswith("encoder.") for k in m.tensors())
    s = torch.randn(4, PROPRIO_DIM)
    assert torch.equal(fp.decode(s, fp.prior_mean(s)), m.decode(s, m.prior_mean(s)))
    assert (fp.act_dim, fp.latent_dim, fp.s_dim) == (FEATURE_DIM, 32, PROPRIO_DIM)


def test_random_checkpoint_runs_end_to_end_and_loads_as_task_prior(tmp_path):
    from lma_core.train.task import load_frozen_prior

    path = save_random_kinematic_prior(tmp_path / "rand", encoder_hidden=(16,), decoder_hidden=(16,), prior_hidden=(16,))
    prior, meta = load_frozen_prior(path)
    assert isinstance(prior, KinematicPrior) and meta["arch"]["tier"] == "latent" and meta["_path"] == str(path)
    prev = pose = rest_pose((3,))
    for _ in range(20):
        s = observe(prev, pose, DT)
        prev, pose = pose, integrate(pose, prior(s, torch.zeros(3, 32)))
    assert torch.isfinite(pose.root_pos).all() and (pose.root_pos[:, 2] > 0.5).all()


def test_checkpoint_errors_name_the_file(tmp_path):
    path = save_random_kinematic_prior(tmp_path / "rand", encoder_hidden=(16,), decoder_hidden=(16,), prior_hidden=(16,))
    doc = json.loads(path.read_text())
    doc["arch"]["decoder_hidden"] = [17]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    (tmp_path / "bad.safetensors").write_bytes((tmp_path / "rand.safetensors").read_bytes())
    with pytest.raises(InputFileError, match="bad.json.*do not fit"):
        load_kinematic_prior(bad)
    doc["arch"] = {"s_dim": 358}  # a physics-tier architecture (no tier)
    bad.write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match="physics-tier prior"):
        load_kinematic_prior(bad)
    with pytest.raises(InputFileError, match="missing.json"):
        load_kinematic_prior(tmp_path / "missing.json")


def test_a_task_policy_checkpoint_on_a_kinematic_prior_rebuilds_it():
    from lma_core.models.policy import RunningNorm
    from lma_core.models.task_policy import PRIOR_PREFIX, TaskPolicy
    from lma_core.sim.observations import TASK_DIM

    prior = KinematicPrior.from_tensors(_prior().tensors(), _prior().arch())
    obs = PROPRIO_DIM + TASK_DIM
    actor, norm = TaskActor(obs, 32, (16,)), RunningNorm(obs)
    tensors = {**{f"actor.{k}": v for k, v in actor.state_dict().items()},
               **{f"obs_norm.{k}": v for k, v in norm.state_dict().items()},
               **{PRIOR_PREFIX + k: v for k, v in prior.tensors().items()}}
    arch = {"obs_dim": obs, "latent_dim": 32, "actor_hidden": [16], "activation": "silu", "obs_clip": 5.0,
            "prior_arch": prior.vae_arch}
    pol = TaskPolicy.from_tensors(tensors, arch)
    assert isinstance(pol.prior, KinematicPrior)
    s, g = torch.randn(3, PROPRIO_DIM), torch.randn(3, TASK_DIM)
    assert torch.equal(pol(s, g), prior(s, actor(norm(torch.cat([s, g], -1)))))


@pytest.mark.parametrize("n", [1, 2, 300])
def test_integrate_decodes_tilt_and_joints_in_one_batch_bit_for_bit(n):
    """``integrate`` turns the root tilt's and the 23 joints' 6D into quaternions in one call:
    the numbers of two separate calls (per-element operations), bit for bit."""
    from lma_core.models import kinematic_pose as kp
    from lma_core.skeleton.rotations import matrix_to_quat, quat_about_axis, quat_mul, quat_normalize, sixd_to_matrix

    gen = torch.Generator().manual_seed(11)
    pose = KinematicPose(torch.randn(n, 3, generator=gen), quat_normalize(torch.randn(n, 24, 4, generator=gen)))
    a = torch.randn(n, FEATURE_DIM, generator=gen)
    sl = kp.SLICES
    yaw1 = kp.heading_angle(pose.root_quat) + a[..., sl["root_dyaw"]][..., 0]
    tilt = kp._tilt(matrix_to_quat(sixd_to_matrix(a[..., sl["root_tilt"]])))
    root_q = quat_normalize(quat_mul(quat_about_axis(yaw1, 2), tilt))
    joints = matrix_to_quat(sixd_to_matrix(a[..., sl["joints"]].reshape(n, 23, 6)))
    got = integrate(pose, a)
    assert torch.equal(got.local_quat, torch.cat([root_q[:, None], joints], -2))
