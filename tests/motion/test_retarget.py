"""Retargeting against a known answer: an SMPL motion written as a BVH on an SMPL-shaped rig in
other conventions must come back as the same motion (joint positions relative to the pelvis,
local rotations), whatever the rig's up axis, units, channel order and rest pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from lma_core.errors import ConfigError, InputFileError
from lma_core.motion.bvh import read_bvh
from lma_core.motion.floor import FloorConfig
from lma_core.motion.joint_maps import SHIPPED, detect_joint_map, joint_map_from_dict, load_joint_map
from lma_core.motion.library import relative_rotation_error
from lma_core.motion.retarget import RetargetConfig, retarget
from lma_core.skeleton import fk
from tests.motion.synth import smpl_joint_map, smpl_motion, write_smpl_bvh

KEEP_WORLD = RetargetConfig(floor=FloorConfig(canonical_start=False))


@pytest.fixture(scope="module")
def motion():
    q, root = smpl_motion(90, 30.0, seed=1)
    pos, _ = fk.forward_kinematics_np(q, root)
    return q, root, pos


def _roundtrip(tmp_path: Path, motion, **kw):
    q, root, _ = motion
    p = tmp_path / "synth.bvh"
    write_smpl_bvh(p, q, root, 30.0, **kw)
    clip = retarget(read_bvh(p), joint_map_from_dict(smpl_joint_map()), KEEP_WORLD)
    pos, _ = fk.forward_kinematics_np(clip.local_rot, clip.root_pos)
    return clip, pos


@pytest.mark.parametrize(("up", "order", "units"), [("+y", "ZXY", 100.0), ("+z", "XYZ", 1.0), ("-x", "YZX", 1000.0)])
def test_tpose_rig_in_any_axes_and_units_is_recovered_exactly(tmp_path: Path, motion, up, order, units) -> None:
    q, root, pos0 = motion
    clip, pos = _roundtrip(tmp_path, motion, rest="tpose", up=up, order=order, units_per_m=units)
    assert clip.meta["up_axis"] == up
    assert clip.meta["units"] == {100.0: "cm", 1.0: "m", 1000.0: "mm"}[units]
    rel = lambda p: p - p[:, :1]  # the floor step moves the pelvis vertically; shape must not change
    assert np.abs(rel(pos) - rel(pos0)).max() < 1e-5  # 6-decimal text in the file
    np.testing.assert_allclose(clip.root_pos[:, :2], root[:, :2], atol=1e-6)
    err = relative_rotation_error(torch.from_numpy(q), torch.from_numpy(clip.local_rot))
    assert float(err.max()) < 1e-4


def test_arms_down_rest_with_extra_joints(tmp_path: Path, motion) -> None:
    q, _, pos0 = motion
    clip, pos = _roundtrip(tmp_path, motion, rest="arms_down", extra_joints=True)
    assert clip.meta["rest_alignment"] == "rest_pose"
    assert np.abs((pos - pos[:, :1]) - (pos0 - pos0[:, :1])).max() < 1e-5
    err = np.degrees(relative_rotation_error(torch.from_numpy(q), torch.from_numpy(clip.local_rot)).numpy())
    # Arms: the rest alignment twists about the body's forward axis, which is the rig's axis up
    # to the yaw of SMPL's slightly asymmetric hips (under a degree).
    assert err.max() < 1.5 and np.median(err) < 1e-3


def test_degenerate_rest_pose_uses_the_motion(tmp_path: Path, motion) -> None:
    """Every bone along its parent's +Y with a random twist (like the CC exports)."""
    q, _, pos0 = motion
    clip, pos = _roundtrip(tmp_path, motion, rest="bones_along_y")
    assert clip.meta["rest_alignment"] == "motion"
    assert any("not a T-pose" in w for w in clip.warnings)
    # Bone directions fix positions exactly; only the collars hang off a twist-estimated chest.
    assert np.abs((pos - pos[:, :1]) - (pos0 - pos0[:, :1])).max() < 2e-3
    err = np.degrees(relative_rotation_error(torch.from_numpy(q), torch.from_numpy(clip.local_rot)).numpy())
    assert err.max() < 6.0  # twists estimated as "smallest mean local rotation": degrees, not tens


def test_scale_and_floor(tmp_path: Path, motion) -> None:
    """A rig twice SMPL's size walks twice as far: scaled to SMPL, its pelvis track halves."""
    q, root, _ = motion
    p = tmp_path / "big.bvh"
    write_smpl_bvh(p, q, root, 30.0, units_per_m=200.0)  # in cm, offsets and root track both x2
    clip = retarget(read_bvh(p), joint_map_from_dict(smpl_joint_map()), KEEP_WORLD, units="cm")
    assert clip.meta["scale"] == pytest.approx(0.005, rel=1e-6)  # SMPL leg / (2 x leg in cm)
    np.testing.assert_allclose(clip.root_pos[:, :2], root[:, :2], atol=1e-6)
    pos, _ = fk.forward_kinematics_np(clip.local_rot, clip.root_pos)
    assert pos[..., 2].min() > -0.05  # nothing deep below the floor


def test_canonical_start_faces_plus_x(tmp_path: Path, motion) -> None:
    q, root, _ = motion
    p = tmp_path / "s.bvh"
    write_smpl_bvh(p, q, root, 30.0)
    clip = retarget(read_bvh(p), joint_map_from_dict(smpl_joint_map()))
    from lma_core.skeleton.rotations import heading_angle

    assert abs(float(heading_angle(torch.from_numpy(clip.local_rot[0, 0])))) < 1e-9
    np.testing.assert_allclose(clip.root_pos[0, :2], 0.0, atol=1e-12)


def test_unknown_joint_names_are_named(tmp_path: Path, motion) -> None:
    q, root, _ = motion
    p = tmp_path / "s.bvh"
    write_smpl_bvh(p, q, root, 30.0, prefix="mixamorig:")
    with pytest.raises(InputFileError, match=r"lacks: 'Pelvis' \(did you mean 'mixamorig:Pelvis'\?\), 'L_Hip'"):
        retarget(read_bvh(p), joint_map_from_dict(smpl_joint_map()))
    with pytest.raises(InputFileError, match="no shipped joint map fits"):
        detect_joint_map(read_bvh(p).joint_names, p)
    clip = retarget(read_bvh(p), joint_map_from_dict(smpl_joint_map("mixamorig:")))
    assert clip.num_frames == 90


def test_joint_map_files_and_errors(tmp_path: Path) -> None:
    f = tmp_path / "rig.toml"
    f.write_text('name = "rig"\nunits = "cm"\n[joints]\n' + "\n".join(
        f'{k} = "{v}"' for k, v in smpl_joint_map()["joints"].items()))
    m = load_joint_map(f)
    assert m.name == "rig" and m.units == "cm" and m.joints["left_hip"] == "L_Hip"
    assert load_joint_map("cc_base") is SHIPPED["cc_base"]
    with pytest.raises(ConfigError, match="not an SMPL joint name; did you mean left_hip"):
        joint_map_from_dict({"joints": {"left_hipp": "X"}})
    with pytest.raises(ConfigError, match="must map"):
        joint_map_from_dict({"joints": {"pelvis": "Hips"}})
    with pytest.raises(ConfigError, match="up_axis"):
        joint_map_from_dict({**smpl_joint_map(), "up_axis": "w"})
    with pytest.raises(ConfigError, match="no such file"):
        load_joint_map(tmp_path / "missing.toml")
    # Body names and FBX names are accepted as keys.
    alias = joint_map_from_dict({"Pelvis": "a", "L_Hip": "b", "R_Hip": "c", "L_Knee": "d", "R_Knee": "e",
                                 "L_Ankle": "f", "R_Ankle": "g", "Spine1": "h"})
    assert alias.joints["spine1"] == "h" and alias.joints["left_ankle"] == "f"


def test_rotation_flips_are_repaired_but_fast_motion_is_kept() -> None:
    from scipy.spatial.transform import Rotation

    from lma_core.motion.retarget import repair_rotation_spikes

    fps, n = 60.0, 60
    t = np.arange(n) / fps
    smooth = Rotation.from_rotvec(np.stack([2.0 * t, 0 * t, 0 * t], 1)).as_matrix()  # 2 rad/s about x
    flip = Rotation.from_rotvec([0, 0, np.pi]).as_matrix()
    rot = np.stack([smooth, smooth.copy(), smooth.copy()], axis=1)  # (F, 3 joints, 3, 3)
    rot[20:24, 0] = flip @ rot[20:24, 0]  # joint 0: flipped for 4 frames, then back
    rot[55:, 1] = flip @ rot[55:, 1]  # joint 1: flipped for the last 5 frames
    spin = Rotation.from_rotvec(np.stack([0 * t, 0 * t, 60.0 * t], 1)).as_matrix()  # 60 rad/s, never back
    rot[:, 2] = spin
    fixed, count = repair_rotation_spikes(rot, fps, max_rate=40.0, max_flip_s=0.25)
    assert count == 2
    err = lambda a, b: Rotation.from_matrix(np.swapaxes(a, -1, -2) @ b).magnitude()
    assert err(fixed[:, 0], smooth).max() < 1e-6  # the flipped frames lie on the smooth path again
    assert err(fixed[:55, 1], smooth[:55]).max() < 1e-9 and err(fixed[55:, 1], smooth[54]).max() < 1e-6  # held
    np.testing.assert_allclose(fixed[:, 2], spin)  # real fast turning is not a glitch
