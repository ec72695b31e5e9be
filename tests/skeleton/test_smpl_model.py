"""SMPL model loading and skinning on a synthetic SMPL-format model (no licensed file needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from lma_core.errors import InputFileError
from lma_core.skeleton import fk, smpl
from lma_core.skeleton.rotations import axis_angle_to_quat, quat_to_matrix
from lma_core.skeleton.smpl_model import SMPLModel, load_smpl_model
from tests.skeleton.synthetic_smpl import build_arrays, write_npz, write_py2_pickle


@pytest.fixture(scope="module")
def arrays() -> dict[str, np.ndarray]:
    return build_arrays(seed=0)


@pytest.fixture(scope="module", params=["npz", "pkl"])
def model(request, arrays, tmp_path_factory) -> SMPLModel:
    d = tmp_path_factory.mktemp("smpl")
    if request.param == "npz":
        return load_smpl_model(write_npz(arrays, d / "SMPL_NEUTRAL.npz"))
    return load_smpl_model(write_py2_pickle(arrays, d / "basicModel_neutral.pkl"))


def _identity(n: int = 24) -> np.ndarray:
    q = np.zeros((n, 4))
    q[:, 0] = 1.0
    return q


def test_fields_and_joints(model: SMPLModel, arrays) -> None:
    assert model.num_vertices == 288 and model.num_betas == 10
    assert model.faces.dtype == np.int64 and model.posedirs is not None
    np.testing.assert_allclose(model.joints(), arrays["J_regressor"] @ arrays["v_template"], atol=1e-12)
    betas = np.linspace(-2, 2, 10)
    shaped = arrays["v_template"] + np.einsum("vcb,b->vc", arrays["shapedirs"], betas)
    np.testing.assert_allclose(model.joints(betas), arrays["J_regressor"] @ shaped, atol=1e-12)
    np.testing.assert_allclose(model.joints(betas[:3]), model.joints(np.r_[betas[:3], np.zeros(7)]))


def test_offsets_zup_body_reproduce_joints_through_fk(model: SMPLModel) -> None:
    betas = np.full(10, 0.5)
    off = model.offsets_zup_body(betas)
    rest = fk.rest_joint_positions(off) + model.pelvis_rest_zup(betas)
    expect = smpl.yup_to_zup(model.joints(betas))[list(smpl.BODY_TO_SMPL)]
    np.testing.assert_allclose(rest, expect, atol=1e-12)
    # The synthetic joints sit near the neutral skeleton, so its offsets are close to the table's.
    np.testing.assert_allclose(off, smpl.NEUTRAL_OFFSETS_ZUP_BODY, atol=0.1)


def test_identity_pose_skins_to_rest_mesh(model: SMPLModel) -> None:
    root = model.pelvis_rest_zup()
    v = model.skin(None, _identity(), root)
    np.testing.assert_allclose(v, smpl.yup_to_zup(model.v_template), atol=1e-12)
    # A pure root translation moves every vertex by the same amount.
    shift = np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(model.skin(None, _identity(), root + shift), v + shift, atol=1e-12)


def test_rotating_a_leaf_moves_exactly_its_vertices(model: SMPLModel) -> None:
    hand_b = smpl.BODY_NAMES.index("L_Hand")
    hand_s = smpl.BODY_TO_SMPL[hand_b]
    q = _identity()
    q[hand_b] = axis_angle_to_quat(torch.tensor([0.3, -0.9, 0.4], dtype=torch.float64)).numpy()
    root = model.pelvis_rest_zup()
    rest = model.skin(None, _identity(), root)
    posed = model.skin(None, q, root)
    moved = np.linalg.norm(posed - rest, axis=1) > 1e-12
    np.testing.assert_array_equal(moved, model.weights[:, hand_s] > 0)
    # By hand for a blended vertex: x' = w x + (1 - w) (R (x - J) + J), rotation about the hand joint.
    j = smpl.yup_to_zup(model.joints())[hand_s]
    r = quat_to_matrix(torch.from_numpy(q[hand_b])).numpy()
    for v in np.flatnonzero(model.weights[:, hand_s] > 0):
        w = model.weights[v, hand_s]
        expect = (1 - w) * rest[v] + w * (r @ (rest[v] - j) + j)
        np.testing.assert_allclose(posed[v], expect, atol=1e-12)


def test_rotating_the_knee_moves_the_leg_below_it(model: SMPLModel) -> None:
    knee_b = smpl.BODY_NAMES.index("L_Knee")
    q = _identity()
    q[knee_b] = axis_angle_to_quat(torch.tensor([0.0, 1.2, 0.0], dtype=torch.float64)).numpy()
    root = model.pelvis_rest_zup()
    moved = np.linalg.norm(model.skin(None, q, root) - model.skin(None, _identity(), root), axis=1) > 1e-12
    subtree = [smpl.SMPL_JOINTS.index(n) for n in ("left_knee", "left_ankle", "left_foot")]
    np.testing.assert_array_equal(moved, model.weights[:, subtree].sum(1) > 0)


def test_skin_batches_over_frames(model: SMPLModel) -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(70, 24, 4))  # more than one internal chunk of 64
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    root = rng.normal(size=(70, 3))
    out = model.skin(np.ones(10), q, root)
    assert out.shape == (70, 288, 3)
    np.testing.assert_allclose(out[67], model.skin(np.ones(10), q[67], root[67]), atol=1e-12)


# --- validation: every bad file names the file and the key -----------------------------------

@pytest.mark.parametrize("key,value,match", [
    ("v_template", lambda a: a["v_template"][:, :2], "v_template: expected shape"),
    ("shapedirs", lambda a: a["shapedirs"][:-1], r"shapedirs: expected shape \(288, 3, \*\)"),
    ("J_regressor", lambda a: a["J_regressor"][:23], "J_regressor: expected shape"),
    ("weights", lambda a: a["weights"] * 2, "weights: rows must"),
    ("weights", lambda a: np.where(a["weights"] > 0, np.nan, 0.0), "weights: contains NaN"),
    ("f", lambda a: a["f"] + 1000, "f: face indices"),
    ("kintree_table", lambda a: a["kintree_table"][:, ::-1], "kintree_table: not SMPL"),
    ("posedirs", lambda a: a["posedirs"][..., 0], "posedirs: expected 3 dimensions"),
])
def test_bad_arrays_are_named(tmp_path: Path, arrays, key, value, match) -> None:
    bad = dict(arrays)
    bad[key] = value(arrays)
    path = write_npz(bad, tmp_path / "bad.npz")
    with pytest.raises(InputFileError, match=match) as err:
        load_smpl_model(path)
    assert "bad.npz" in str(err.value)


def test_missing_key_wrong_suffix_and_object_npz(tmp_path: Path, arrays) -> None:
    partial = {k: v for k, v in arrays.items() if k != "weights"}
    with pytest.raises(InputFileError, match=r"missing SMPL key\(s\) \['weights'\]"):
        load_smpl_model(write_npz(partial, tmp_path / "partial.npz"))
    (tmp_path / "model.fbx").write_bytes(b"x")
    with pytest.raises(InputFileError, match="unsupported SMPL model format"):
        load_smpl_model(tmp_path / "model.fbx")
    with pytest.raises(InputFileError, match="not found"):
        load_smpl_model(tmp_path / "nope.pkl")
    obj = dict(arrays)
    obj["extra"] = np.array([{"a": 1}], dtype=object)
    np.savez(tmp_path / "obj.npz", **obj)
    with pytest.raises(InputFileError, match="object arrays"):
        load_smpl_model(tmp_path / "obj.npz")


def test_too_many_betas(model: SMPLModel) -> None:
    with pytest.raises(InputFileError, match="11 betas given but the model has only 10"):
        model.joints(np.zeros(11))
