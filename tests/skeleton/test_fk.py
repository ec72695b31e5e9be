"""Forward kinematics against a slow per-joint scipy loop, plus the rest skeleton's anatomy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lma_core.skeleton import fk, smpl
from lma_core.skeleton.rotations import quat_normalize


def _slow_fk(local_wxyz: np.ndarray, root: np.ndarray, offsets: np.ndarray, parents) -> tuple[np.ndarray, np.ndarray]:
    """One frame, one joint at a time, with scipy rotations: R_j = R_parent * R_local, p_j = p_parent + R_parent o_j."""
    rots: list[Rotation] = []
    pos = np.zeros((24, 3))
    for j, p in enumerate(parents):
        local = Rotation.from_quat(np.roll(local_wxyz[j], -1))
        if p < 0:
            rots.append(local)
            pos[j] = root
        else:
            rots.append(rots[p] * local)
            pos[j] = pos[p] + rots[p].apply(offsets[j])
    return pos, np.stack([np.roll(r.as_quat(), 1) for r in rots])


def _same_quats(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(np.abs((a * b).sum(-1)), 1.0, atol=1e-10)


@pytest.mark.parametrize("order", ["body", "smpl"])
def test_fk_matches_slow_reference(order: str) -> None:
    rng = np.random.default_rng(0)
    q = quat_normalize(torch.from_numpy(rng.normal(size=(3, 24, 4))))
    root = torch.from_numpy(rng.normal(size=(3, 3)))
    offsets = fk.neutral_offsets_zup(order) * rng.uniform(0.8, 1.2, size=(24, 1))
    pos, rot = fk.forward_kinematics(q, root, offsets, order=order)
    for b in range(3):
        ref_p, ref_q = _slow_fk(q[b].numpy(), root[b].numpy(), offsets, fk.parents_for(order))
        np.testing.assert_allclose(pos[b].numpy(), ref_p, atol=1e-12)
        _same_quats(rot[b].numpy(), ref_q)


def test_body_and_smpl_order_agree() -> None:
    rng = np.random.default_rng(1)
    q_body = quat_normalize(torch.from_numpy(rng.normal(size=(5, 24, 4))))
    root = torch.zeros(3, dtype=torch.float64)
    p_body, r_body = fk.forward_kinematics(q_body, root)
    q_smpl = q_body[:, list(smpl.SMPL_TO_BODY)]
    p_smpl, r_smpl = fk.forward_kinematics(q_smpl, root, order="smpl")
    np.testing.assert_allclose(p_smpl[:, list(smpl.BODY_TO_SMPL)].numpy(), p_body.numpy(), atol=1e-12)
    _same_quats(r_smpl[:, list(smpl.BODY_TO_SMPL)].numpy(), r_body.numpy())


def test_numpy_and_torch_agree_and_batch_shapes() -> None:
    rng = np.random.default_rng(2)
    q = rng.normal(size=(2, 4, 24, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    root = rng.normal(size=(2, 4, 3))
    p_np, r_np = fk.forward_kinematics_np(q, root)
    p_t, r_t = fk.forward_kinematics(torch.from_numpy(q).float(), torch.from_numpy(root).float())
    assert p_np.shape == (2, 4, 24, 3) and r_np.shape == (2, 4, 24, 4)
    np.testing.assert_allclose(p_t.numpy(), p_np, atol=1e-5)
    np.testing.assert_allclose(r_t.numpy(), r_np, atol=1e-5)
    # One pose broadcast over many root positions.
    p_b, _ = fk.forward_kinematics(torch.from_numpy(q[0, 0]), torch.from_numpy(root[0]))
    p_ref, _ = fk.forward_kinematics_np(np.broadcast_to(q[0, 0], (4, 24, 4)), root[0])
    np.testing.assert_allclose(p_b.numpy(), p_ref, atol=1e-12)


def test_identity_pose_is_rest_skeleton() -> None:
    ident = np.zeros((24, 4))
    ident[:, 0] = 1.0
    root = np.array([0.3, -0.2, 0.95])
    pos, rot = fk.forward_kinematics_np(ident, root)
    rest = fk.rest_joint_positions()
    np.testing.assert_allclose(pos - root, rest, atol=1e-12)
    np.testing.assert_allclose(rot, ident)
    name = smpl.BODY_NAMES.index
    # Head: spine1 .109 + spine2 .1352 + spine3 .0529 + neck .2139 + head .065 = 0.5760 m up.
    assert rest[name("Head"), 2] == pytest.approx(0.5760, abs=1e-4)
    # Lowest joint (a toe): -.0914 - .3752 - .3980 - .0558 = -0.9204 m (left side).
    assert rest[:, 2].min() == pytest.approx(-0.9204, abs=1e-4)
    assert rest[name("L_Toe"), 2] == pytest.approx(-0.9204, abs=1e-4)
    # Facing +x: toes ahead of the ankles; the left side at +y.
    assert rest[name("L_Toe"), 0] > rest[name("L_Ankle"), 0] + 0.1
    assert rest[name("L_Hip"), 1] > 0 > rest[name("R_Hip"), 1]
    assert rest[name("L_Hand"), 1] > 0.6  # arms out in the T-pose


def test_dof_round_trip_and_hinge_meaning() -> None:
    rng = np.random.default_rng(3)
    dof = torch.from_numpy(rng.uniform(-1.4, 1.4, size=(7, 69)))
    q = fk.dof_to_local_quat(dof)
    assert q.shape == (7, 23, 4)
    np.testing.assert_allclose(fk.local_quat_to_dof(q).numpy(), dof.numpy(), atol=1e-9)
    # Independent: body j's three hinges are intrinsic x, y, z (scipy 'XYZ').
    ref = Rotation.from_euler("XYZ", dof[0].reshape(23, 3).numpy())
    _same_quats(q[0].numpy(), np.roll(ref.as_quat(), 1, axis=-1))
    full = torch.cat([torch.tensor([[[1.0, 0, 0, 0]]], dtype=torch.float64).expand(7, 1, 4), q], dim=1)
    np.testing.assert_allclose(fk.local_quat_to_dof(full).numpy(), dof.numpy(), atol=1e-9)


def test_knee_bend_moves_only_the_shank() -> None:
    # Rotating L_Knee by +90 deg about y (hinge index 1) swings the ankle from straight below
    # the knee to behind/in front of it, leaving everything outside that sub-tree in place.
    dof = torch.zeros(69, dtype=torch.float64)
    knee = smpl.BODY_NAMES.index("L_Knee")
    dof[3 * (knee - 1) + 1] = np.pi / 2
    q = torch.cat([torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64), fk.dof_to_local_quat(dof)])
    pos, _ = fk.forward_kinematics(q, torch.zeros(3, dtype=torch.float64))
    rest = torch.from_numpy(fk.rest_joint_positions())
    moved = (pos - rest).norm(dim=-1) > 1e-9
    sub = {smpl.BODY_NAMES.index(n) for n in ("L_Ankle", "L_Toe")}
    assert {int(i) for i in torch.nonzero(moved)} == sub
    # Ry(90) maps the shank offset (x, y, z) to (z, y, -x): the ankle swings 0.398 m behind the knee.
    off = smpl.NEUTRAL_OFFSETS_ZUP_BODY[smpl.BODY_NAMES.index("L_Ankle")]
    expect = rest[knee].numpy() + np.array([off[2], off[1], -off[0]])
    np.testing.assert_allclose(pos[smpl.BODY_NAMES.index("L_Ankle")].numpy(), expect, atol=1e-12)


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="24, 4"):
        fk.forward_kinematics(torch.zeros(23, 4), torch.zeros(3))
    with pytest.raises(ValueError, match="69"):
        fk.dof_to_local_quat(torch.zeros(68))
    with pytest.raises(ValueError, match="order"):
        fk.parents_for("mujoco")  # type: ignore[arg-type]


def _joint_by_joint(local_quats, root_trans, offsets=None, order="body"):
    """Forward kinematics one joint at a time down the parent table (the level-batched
    implementation must give these numbers bit for bit)."""
    from lma_core.skeleton.rotations import quat_mul, quat_rotate

    off = torch.as_tensor(fk.neutral_offsets_zup(order) if offsets is None else offsets, dtype=local_quats.dtype)
    batch = np.broadcast_shapes(tuple(local_quats.shape[:-2]), tuple(root_trans.shape[:-1]), tuple(off.shape[:-2]))
    local_quats = local_quats.expand(*batch, 24, 4)
    gq, gp = [], []
    for j, p in enumerate(fk.parents_for(order)):
        if p < 0:
            gq.append(local_quats[..., j, :])
            gp.append(root_trans.expand(*batch, 3))
        else:
            gq.append(quat_mul(gq[p], local_quats[..., j, :]))
            gp.append(gp[p] + quat_rotate(gq[p], off[..., j, :]))
    return torch.stack(gp, -2), torch.stack(gq, -2)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(), (1,), (2,), (7, 3)])
@pytest.mark.parametrize("order", ["body", "smpl"])
def test_level_batched_fk_equals_joint_by_joint_bit_for_bit(dtype, shape, order):
    gen = torch.Generator().manual_seed(3)
    lq = quat_normalize(torch.randn(*shape, 24, 4, generator=gen, dtype=dtype))
    rt = torch.randn(*shape, 3, generator=gen, dtype=dtype)
    for off in (None, torch.randn(*shape, 24, 3, generator=gen, dtype=dtype)):
        got, want = fk.forward_kinematics(lq, rt, off, order), _joint_by_joint(lq, rt, off, order)
        assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])


def test_fk_first_called_in_inference_mode_still_serves_autograd(monkeypatch):
    monkeypatch.setattr(fk, "_LEVELS", {})
    with torch.inference_mode():
        fk.forward_kinematics(quat_normalize(torch.randn(24, 4)), torch.zeros(3))
    lq = quat_normalize(torch.randn(24, 4)).requires_grad_()
    pos, _ = fk.forward_kinematics(lq, torch.zeros(3))
    pos.sum().backward()
    assert lq.grad is not None and torch.isfinite(lq.grad).all()
