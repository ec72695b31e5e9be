"""Motion library: SMPL -> library -> FK round trip, resampling, velocities against analytic
values, hinge angles against the rotations, batched sampling, and the npz file's checks."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lma_core.errors import InputFileError, LmaError
from lma_core.motion.clip import SmplClip
from lma_core.motion.library import FORMAT, LibraryConfig, MotionLibrary, build_library, continuous_hinges
from lma_core.skeleton import fk, smpl
from lma_core.skeleton.rotations import hinge_xyz_to_quat
from tests.motion.synth import smpl_motion


def _clip(name="a", frames=90, fps=30.0, seed=0) -> SmplClip:
    q, root = smpl_motion(frames, fps, seed=seed)
    return SmplClip(name=name, fps=fps, local_rot=q, root_pos=root, source="synthetic")


def _slow_fk(q: np.ndarray, root: np.ndarray) -> np.ndarray:
    """Positions of one frame, joint by joint with scipy (body order)."""
    rots, pos = [], np.zeros((24, 3))
    for j, p in enumerate(smpl.BODY_PARENTS):
        r = Rotation.from_quat(np.roll(q[j], -1))
        if p < 0:
            rots.append(r)
            pos[j] = root
        else:
            rots.append(rots[p] * r)
            pos[j] = pos[p] + rots[p].apply(smpl.NEUTRAL_OFFSETS_ZUP_BODY[j])
    return pos


def test_round_trip_reproduces_joint_positions_within_a_millimetre(tmp_path: Path) -> None:
    clip = _clip()
    lib = MotionLibrary.load(build_library([clip]).save(tmp_path / "lib.npz"))
    got = lib.clip(0)["body_pos"]
    ref = np.stack([_slow_fk(clip.local_rot[f], clip.root_pos[f]) for f in range(clip.num_frames)])
    assert got.shape == ref.shape
    assert np.abs(got - ref).max() < 1e-3  # float32 storage: ~1e-6 in practice
    s = lib.sample(torch.zeros(clip.num_frames, dtype=torch.long), torch.arange(clip.num_frames) / 30.0)
    assert np.abs(s["body_pos"].numpy() - ref).max() < 1e-3


def test_resampling_120_to_30_hz_keeps_the_motion() -> None:
    fast = _clip(frames=361, fps=120.0)
    lib = build_library([fast])
    assert lib.clip_frames[0] == 91 and lib.fps == 30.0  # 3 s: frames at 0, 1/30, ..., 3
    c = lib.clip(0)
    every4 = fast.local_rot[::4]  # library frame k sits exactly on source frame 4k
    d = np.abs(np.sum(c["local_rot"] * every4, axis=-1))
    assert d.min() > 1 - 1e-6
    np.testing.assert_allclose(c["root_pos"], fast.root_pos[::4], atol=1e-6)


def test_velocities_against_analytic_motion() -> None:
    """Pelvis translating at (1, 0.5, 0) m/s and spinning about z at 2 rad/s, knee bending at 3 rad/s."""
    n, fps = 60, 30.0
    t = np.arange(n) / fps
    q = np.zeros((n, 24, 4))
    q[..., 0] = 1.0
    q[:, 0] = np.stack([np.cos(t), 0 * t, 0 * t, np.sin(t)], 1)  # angle 2t about z
    knee = smpl.BODY_NAMES.index("L_Knee")
    q[:, knee] = np.stack([np.cos(1.5 * t), 0 * t, np.sin(1.5 * t), 0 * t], 1)  # angle 3t about y
    root = np.stack([t, 0.5 * t, np.full(n, 0.9)], 1)
    lib = build_library([SmplClip(name="spin", fps=fps, local_rot=q, root_pos=root)], LibraryConfig(smooth_frames=1))
    c = lib.clip(0)
    np.testing.assert_allclose(c["body_vel"][:, 0], [[1.0, 0.5, 0.0]] * n, atol=1e-5)
    np.testing.assert_allclose(c["body_ang_vel"][:, 0], [[0.0, 0.0, 2.0]] * n, atol=1e-4)
    k = 3 * (knee - 1)
    want = np.stack([0 * t, 3 * t, 0 * t], 1)  # stored wrapped to [-pi, pi]
    np.testing.assert_allclose((c["dof_pos"][:, k:k + 3] - want + np.pi) % (2 * np.pi) - np.pi, 0.0, atol=1e-5)
    free = np.abs(np.cos(3 * t)) > 0.1  # away from the hinge lock at b = +-90 deg the rate is exact
    np.testing.assert_allclose(c["dof_vel"][free, k + 1], 3.0, atol=1e-6)
    np.testing.assert_allclose(c["dof_vel"][~free, k + 1], 3.0, rtol=0.01)  # damped there, still close
    # Root: qvel's angular part is in the pelvis frame (about its own z, which is world z here).
    s = lib.sample(torch.tensor([0]), torch.tensor([0.5]))
    np.testing.assert_allclose(s["qvel"][0, 3:6].numpy(), [0.0, 0.0, 2.0], atol=1e-4)
    assert s["qpos"].shape == (1, 76) and s["qvel"].shape == (1, 75)


def test_hinge_angles_rebuild_the_rotations_and_stay_continuous() -> None:
    lib = build_library([_clip(seed=3)])
    c = lib.clip(0)
    q = hinge_xyz_to_quat(torch.from_numpy(c["dof_pos"].astype(np.float64)).reshape(-1, 23, 3)).numpy()
    assert np.abs(np.abs(np.sum(q * c["local_rot"][:, 1:], -1)) - 1).max() < 1e-5
    # A knee bending through 90 degrees: the y hinge passes the gimbal, angles stay continuous.
    b = np.linspace(0.2, 2.2, 50)
    dof = np.zeros((50, 69))
    dof[:, 3 * 1 + 1] = b
    dof[:, 3 * 1 + 0] = 0.3
    wrapped = torch.from_numpy(dof)
    from lma_core.skeleton.fk import dof_to_local_quat, local_quat_to_dof

    decomposed = local_quat_to_dof(dof_to_local_quat(wrapped)).numpy()  # |b| <= pi/2 branch
    assert np.abs(np.diff(decomposed[:, 3], axis=0)).max() > 3  # the raw branch jumps by pi
    cont = continuous_hinges(decomposed)
    np.testing.assert_allclose(cont[:, 3:6], dof[:, 3:6], atol=1e-9)


def test_sample_interpolates_between_frames_and_clamps() -> None:
    lib = build_library([_clip("a"), _clip("b", frames=31, seed=2)])
    c = lib.clip(1)
    mid = lib.sample(torch.tensor([1, 1, 1]), torch.tensor([0.5 / 30.0, -5.0, 99.0]), dtype=torch.float64)
    np.testing.assert_allclose(mid["root_pos"][0].numpy(), 0.5 * (c["root_pos"][0] + c["root_pos"][1]), atol=1e-6)
    np.testing.assert_allclose(mid["root_pos"][1].numpy(), c["root_pos"][0], atol=1e-6)
    np.testing.assert_allclose(mid["root_pos"][2].numpy(), c["root_pos"][-1], atol=1e-6)
    qa, qb = c["local_rot"][0].astype(np.float64), c["local_rot"][1].astype(np.float64)
    half = mid["local_rot"][0].numpy()
    # slerp halfway: equal angle to both ends
    ang = lambda x, y: 2 * np.arccos(np.clip(np.abs(np.sum(x * y, -1)), 0, 1))
    np.testing.assert_allclose(ang(half, qa), ang(half, qb), atol=1e-4)  # float32 storage
    with pytest.raises(LmaError, match="clip ids must be in"):
        lib.sample(torch.tensor([2]), torch.tensor([0.0]))
    assert lib.clip_duration().tolist() == pytest.approx([89 / 30, 1.0])
    with pytest.raises(LmaError, match="similar: a"):
        lib.clip_index("aa")


def test_sampling_a_subset_of_keys_gives_the_full_samples_values_bit_for_bit() -> None:
    from lma_core.motion.library import SAMPLE_KEYS

    lib = build_library([_clip("a"), _clip("b", frames=31, seed=2)])
    g = torch.Generator().manual_seed(3)
    ids, t = torch.randint(0, 2, (40,), generator=g), torch.rand(40, generator=g, dtype=torch.float64) * 3.2
    full = lib.sample(ids, t)
    assert sorted(full) == sorted(SAMPLE_KEYS)
    for keys in (("body_pos", "body_rot", "body_vel", "body_ang_vel"), ("dof_pos",), ("qpos", "qvel"), ("root_rot",)):
        part = lib.sample(ids, t, keys=keys)
        assert tuple(part) == keys
        for k in keys:
            assert torch.equal(part[k], full[k]), k
    with pytest.raises(LmaError, match=r"unknown sample keys \['nope'\]"):
        lib.sample(ids, t, keys=("body_pos", "nope"))


def test_save_load_and_wrong_files(tmp_path: Path) -> None:
    lib = build_library([_clip("walk", frames=20)])
    p = lib.save(tmp_path / "lib.npz")
    back = MotionLibrary.load(p)
    assert back.names == ["walk"] and back.num_frames == 20 and back.meta[0]["source"] == "synthetic"
    for k, v in lib.arrays.items():
        np.testing.assert_allclose(back.arrays[k], v, atol=1e-6)
    with np.load(p, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    np.savez(tmp_path / "v2.npz", **{**arrays, "format_version": np.array(2)})
    with pytest.raises(InputFileError, match="format version 2"):
        MotionLibrary.load(tmp_path / "v2.npz")
    np.savez(tmp_path / "short.npz", **{**arrays, "dof_pos": arrays["dof_pos"][:5]})
    with pytest.raises(InputFileError, match="'dof_pos' has shape"):
        MotionLibrary.load(tmp_path / "short.npz")
    np.savez(tmp_path / "amass.npz", poses=np.zeros((3, 72)))
    with pytest.raises(InputFileError, match="not a motion library"):
        MotionLibrary.load(tmp_path / "amass.npz")
    (tmp_path / "trunc.npz").write_bytes(p.read_bytes()[:300])
    with pytest.raises(InputFileError, match="truncated or corrupt"):
        MotionLibrary.load(tmp_path / "trunc.npz")
    assert str(arrays["format"]) == FORMAT


def test_build_rejects_duplicates_and_nothing() -> None:
    with pytest.raises(LmaError, match="unique"):
        build_library([_clip("x"), _clip("x")])
    with pytest.raises(LmaError, match="no clips"):
        build_library([])
    with pytest.raises(InputFileError, match="NaN"):
        SmplClip(name="n", fps=30.0, local_rot=np.full((2, 24, 4), math.nan), root_pos=np.zeros((2, 3)))
