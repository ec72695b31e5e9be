"""AMASS .npz and SMPL pose pickles against a slow SMPL forward kinematics written here with
scipy in SMPL's own Y-up model axes; bad and hostile files raise InputFileError / UnsafePickleError."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from lma_core.errors import InputFileError, UnsafePickleError
from lma_core.motion.amass import read_amass
from lma_core.motion.floor import FloorConfig
from lma_core.motion.smpl_pose import read_smpl_pickle
from lma_core.skeleton import fk, smpl

KEEP_WORLD = FloorConfig(canonical_start=False)


def _smpl_reference(aa: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """Joint world positions (F, 24, 3), SMPL order: pelvis at trans + J0, p_j = p_parent + R_parent o_j."""
    out = np.zeros((len(aa), 24, 3))
    for f in range(len(aa)):
        rots = []
        for j, p in enumerate(smpl.SMPL_PARENTS):
            r = Rotation.from_rotvec(aa[f, j])
            if p < 0:
                rots.append(r)
                out[f, j] = trans[f] + smpl.NEUTRAL_PELVIS_REST_YUP
            else:
                rots.append(rots[p] * r)
                out[f, j] = out[f, p] + rots[p].apply(smpl.NEUTRAL_OFFSETS_YUP_SMPL[j])
    return out


def _amass_like(frames: int = 40, width: int = 156, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None] / 60.0
    poses = 0.3 * np.sin(2 * np.pi * rng.uniform(0.2, 1.0, width) * t + rng.uniform(0, 6, width))
    poses[:, :3] = Rotation.from_euler("xz", np.stack([np.full(frames, 90.0), 30 * t[:, 0]], 1), degrees=True).as_rotvec()
    trans = np.stack([0.8 * t[:, 0], 0.1 * t[:, 0], np.full(frames, 0.9)], 1)
    return poses, trans


def _body_rel(pos_smpl_order: np.ndarray) -> np.ndarray:
    p = pos_smpl_order[:, list(smpl.BODY_TO_SMPL)]
    return p - p[:, :1]


@pytest.mark.parametrize(("width", "fps_key", "gender"), [
    (156, "mocap_framerate", np.array("female")), (72, "mocap_frame_rate", np.array(b"male")), (66, "fps", np.array("neutral"))])
def test_amass_matches_slow_smpl_fk(tmp_path: Path, width, fps_key, gender) -> None:
    poses, trans = _amass_like(width=width)
    f = tmp_path / "seq_poses.npz"
    np.savez(f, poses=poses, trans=trans, betas=np.zeros(16), gender=gender, **{fps_key: np.array(60.0)})
    clip = read_amass(f, floor=KEEP_WORLD)
    assert clip.fps == 60.0 and clip.num_frames == 40 and clip.meta["up_axis"] == "+z"
    assert clip.meta["gender"] == str(gender.item().decode() if isinstance(gender.item(), bytes) else gender.item())
    aa = np.zeros((40, 24, 3))
    aa[:, :22] = poses[:, :66].reshape(40, 22, 3)  # SMPL's hand joints 22, 23 stay at rest
    ref = _smpl_reference(aa, trans)  # AMASS world is Z-up: no conversion
    pos, _ = fk.forward_kinematics_np(clip.local_rot, clip.root_pos)
    assert np.abs((pos - pos[:, :1]) - _body_rel(ref)).max() < 1e-9
    np.testing.assert_allclose(clip.root_pos[:, :2], (trans + smpl.NEUTRAL_PELVIS_REST_YUP)[:, :2], atol=1e-12)
    assert pos[:, [3, 4, 7, 8], 2].min() > -0.01  # feet on, not in, the floor


def test_pose_pickles_plain_phc_and_yup(tmp_path: Path) -> None:
    poses, trans = _amass_like(width=72)
    aa = poses.reshape(-1, 24, 3)
    ref = _body_rel(_smpl_reference(aa, trans))
    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps({"poses": poses, "trans": trans, "mocap_framerate": 60.0}))
    (clip,) = read_smpl_pickle(plain, floor=KEEP_WORLD)
    pos, _ = fk.forward_kinematics_np(clip.local_rot, clip.root_pos)
    assert clip.meta["up_axis"] == "+z"  # detected from where the root sends SMPL's +Y
    assert np.abs((pos - pos[:, :1]) - ref).max() < 1e-9
    phc = tmp_path / "phc.pkl"
    pelvis = trans + smpl.NEUTRAL_PELVIS_REST_YUP
    phc.write_bytes(pickle.dumps({"a": {"pose_aa": poses, "root_trans_offset": pelvis, "fps": 30},
                                  "b": {"pose_aa": poses[:10], "root_trans_offset": pelvis[:10], "fps": 30}}))
    clips = read_smpl_pickle(phc, floor=KEEP_WORLD)
    assert [c.name for c in clips] == ["a", "b"] and clips[1].num_frames == 10
    np.testing.assert_allclose(clips[0].root_pos[:, :2], pelvis[:, :2])
    # A Y-up world (AIST++ style): global_orient + body_pose, cm translations with smpl_scaling.
    aa_y = aa.copy()
    aa_y[:, 0] = (Rotation.from_euler("x", -90, degrees=True) * Rotation.from_rotvec(aa[:, 0])).as_rotvec()
    yup = tmp_path / "aist.pkl"
    yup.write_bytes(pickle.dumps({"global_orient": aa_y[:, 0], "body_pose": aa_y[:, 1:].reshape(-1, 69),
                                  "smpl_trans": (trans @ Rotation.from_euler("x", -90, degrees=True).as_matrix().T) * 100,
                                  "smpl_scaling": np.array([100.0]), "fps": 60}))
    (c,) = read_smpl_pickle(yup, floor=KEEP_WORLD)
    assert c.meta["up_axis"] == "+y"
    p2, _ = fk.forward_kinematics_np(c.local_rot, c.root_pos)
    # Same body shape over time; the world differs by the Y-up -> Z-up turn only (heights agree).
    np.testing.assert_allclose((p2 - p2[:, :1])[..., 2], ref[..., 2], atol=1e-9)


class _Evil:
    def __reduce__(self):
        import os

        return (os.system, ("echo pwned > /tmp/lma_pwned",))


@pytest.mark.parametrize(("payload", "error", "message"), [
    (lambda: pickle.dumps({"poses": _Evil()}), UnsafePickleError, "refused to load global"),
    (lambda: pickle.dumps({"poses": np.zeros((5, 72))})[:-7], InputFileError, "truncated or corrupt"),
    (lambda: pickle.dumps([1, 2, 3]), InputFileError, "expected a dict"),
    (lambda: pickle.dumps({"poses": np.zeros((5, 72)), "trans": np.zeros((5, 3))}), InputFileError, "no frame rate"),
    (lambda: pickle.dumps({"poses": np.zeros((5, 70)), "trans": np.zeros((5, 3)), "fps": 30}), InputFileError, "70 values"),
    (lambda: pickle.dumps({"poses": np.zeros((0, 72)), "trans": np.zeros((0, 3)), "fps": 30}), InputFileError, "zero frames"),
    (lambda: pickle.dumps({"poses": np.full((5, 72), np.nan), "trans": np.zeros((5, 3)), "fps": 30}), InputFileError, "NaN"),
    (lambda: pickle.dumps({"poses": np.zeros((5, 72)), "trans": np.zeros((4, 3)), "fps": 30}), InputFileError, r"expected \(5, 3\)"),
    (lambda: pickle.dumps({"poses": np.zeros((5, 72)), "trans": np.zeros((5, 3)), "fps": 1e6}), InputFileError, "absurd frame rate"),
    (lambda: pickle.dumps({"poses": "abc", "trans": np.zeros((5, 3)), "fps": 30}), InputFileError, "not a numeric array"),
])
def test_bad_and_hostile_pickles(tmp_path: Path, payload, error, message) -> None:
    f = tmp_path / "bad.pkl"
    f.write_bytes(payload())
    with pytest.raises(error, match=message) as e:
        read_smpl_pickle(f)
    assert str(f) in str(e.value)
    assert not Path("/tmp/lma_pwned").exists()


@pytest.mark.parametrize(("arrays", "message"), [
    ({"betas": np.zeros(16)}, "shape.npz"),
    ({"poses": np.zeros((3, 72)), "trans": np.zeros((3, 3)), "mocap_framerate": np.array(0.0)}, "absurd frame rate"),
    ({"poses": np.zeros((3, 72)), "trans": np.zeros((3, 3)), "mocap_framerate": np.array([30.0, 60.0])}, "one number"),
    ({"poses": np.zeros((3, 72)), "trans": np.full((3, 3), np.inf), "fps": np.array(30)}, "NaN or infinite"),
    ({"poses": np.zeros((3, 72)), "fps": np.array(30)}, "no translation"),
])
def test_bad_amass_files(tmp_path: Path, arrays, message) -> None:
    f = tmp_path / "bad.npz"
    np.savez(f, **arrays)
    with pytest.raises(InputFileError, match=message):
        read_amass(f)


def test_amass_object_arrays_are_not_unpickled(tmp_path: Path) -> None:
    poses, trans = _amass_like(width=72, frames=5)
    f = tmp_path / "obj.npz"
    np.savez(f, poses=poses, trans=trans, mocap_framerate=np.array(30.0), gender=np.array({"x": 1}, dtype=object))
    clip = read_amass(f)  # the object array (gender) is skipped, not loaded with pickle
    assert "gender" not in clip.meta
    f2 = tmp_path / "obj2.npz"
    np.savez(f2, poses=np.array([poses], dtype=object), trans=trans, mocap_framerate=np.array(30.0))
    with pytest.raises(InputFileError, match="no 'poses'"):
        read_amass(f2)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, 4000), flip=st.lists(st.tuples(st.integers(0, 4000), st.integers(0, 255)), max_size=4))
def test_fuzz_corrupt_npz_and_pickle(tmp_path: Path, cut: int, flip) -> None:
    poses, trans = _amass_like(width=72, frames=6)
    good = tmp_path / "g.npz"
    np.savez(good, poses=poses, trans=trans, mocap_framerate=np.array(30.0))
    pk = pickle.dumps({"poses": poses, "trans": trans, "fps": 30.0})
    for name, raw, reader in (("f.npz", good.read_bytes(), read_amass), ("f.pkl", pk, read_smpl_pickle)):
        b = bytearray(raw[: max(cut, 1)] if cut < len(raw) else raw)
        for i, v in flip:
            if i < len(b):
                b[i] = v
        p = tmp_path / name
        p.write_bytes(bytes(b))
        try:
            reader(p)
        except InputFileError:
            pass
