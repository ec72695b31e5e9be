"""Rotation utilities against scipy (scalar-last, so every comparison reorders), finite differences
and round trips. Quaternions are compared up to sign: q and -q are the same rotation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lma_core.skeleton import rotations as R
from lma_core.skeleton.smpl import yup_to_zup

N = 256


def _wxyz(r: Rotation) -> torch.Tensor:
    """scipy (x, y, z, w) -> our (w, x, y, z), float64."""
    return torch.from_numpy(np.roll(r.as_quat(), 1, axis=-1))


def _scipy(q: torch.Tensor) -> Rotation:
    return Rotation.from_quat(np.roll(q.detach().numpy(), -1, axis=-1))


def _assert_same_rotation(a: torch.Tensor, b: torch.Tensor, atol: float = 1e-9) -> None:
    """Sign-insensitive quaternion comparison: |<a, b>| = 1."""
    dot = (R.quat_normalize(a) * R.quat_normalize(b)).sum(-1).abs()
    np.testing.assert_allclose(dot.numpy(), 1.0, atol=atol)


@pytest.fixture(scope="module")
def rots() -> Rotation:
    return Rotation.random(N, random_state=0)


def test_mul_conj_rotate_match_scipy(rots: Rotation) -> None:
    other = Rotation.random(N, random_state=1)
    qa, qb = _wxyz(rots), _wxyz(other)
    _assert_same_rotation(R.quat_mul(qa, qb), _wxyz(rots * other))
    _assert_same_rotation(R.quat_conj(qa), _wxyz(rots.inv()))
    v = torch.from_numpy(np.random.default_rng(2).normal(size=(N, 3)))
    np.testing.assert_allclose(R.quat_rotate(qa, v).numpy(), rots.apply(v.numpy()), atol=1e-12)
    np.testing.assert_allclose(R.quat_rotate_inv(qa, v).numpy(), rots.inv().apply(v.numpy()), atol=1e-12)


def test_rotate_broadcasts_one_quat_over_many_vectors(rots: Rotation) -> None:
    q = _wxyz(rots[0])
    v = torch.randn(5, 7, 3, dtype=torch.float64)
    out = R.quat_rotate(q, v)
    assert out.shape == (5, 7, 3)
    np.testing.assert_allclose(out.numpy(), rots[0].apply(v.reshape(-1, 3).numpy()).reshape(5, 7, 3), atol=1e-12)


def test_matrix_conversions_match_scipy(rots: Rotation) -> None:
    q = _wxyz(rots)
    np.testing.assert_allclose(R.quat_to_matrix(q).numpy(), rots.as_matrix(), atol=1e-12)
    back = R.matrix_to_quat(torch.from_numpy(rots.as_matrix()))
    _assert_same_rotation(back, q)
    assert (back[:, 0] >= 0).all()


def test_matrix_to_quat_near_180_degrees() -> None:
    # Rotations by ~pi about assorted axes: where the trace-based formula loses all precision.
    axes = np.random.default_rng(3).normal(size=(64, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    rv = axes * (math.pi - np.geomspace(1e-9, 1e-2, 64))[:, None]
    r = Rotation.from_rotvec(rv)
    _assert_same_rotation(R.matrix_to_quat(torch.from_numpy(r.as_matrix())), _wxyz(r), atol=1e-12)


def test_axis_angle_matches_scipy_and_round_trips(rots: Rotation) -> None:
    rv = rots.as_rotvec()  # scipy: angle in [0, pi]
    q = R.axis_angle_to_quat(torch.from_numpy(rv))
    _assert_same_rotation(q, _wxyz(rots))
    np.testing.assert_allclose(R.quat_to_axis_angle(_wxyz(rots)).numpy(), rv, atol=1e-9)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 1e-4, math.pi - 1e-7, math.pi])
def test_axis_angle_extreme_angles(angle: float) -> None:
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    rv = torch.from_numpy(axis * angle)
    q = R.axis_angle_to_quat(rv)
    _assert_same_rotation(q, _wxyz(Rotation.from_rotvec(rv.numpy())), atol=1e-14)
    back = R.quat_to_axis_angle(q)
    if angle < math.pi - 1e-6:
        np.testing.assert_allclose(back.numpy(), rv.numpy(), atol=1e-12)
    else:  # at pi the axis sign is arbitrary: compare the rotation
        _assert_same_rotation(R.axis_angle_to_quat(back), q, atol=1e-12)
    assert torch.isfinite(back).all()


def test_axis_angle_gradient_finite_at_zero() -> None:
    aa = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    R.axis_angle_to_quat(aa).sum().backward()
    assert torch.isfinite(aa.grad).all()


def test_gradients_finite_at_identity() -> None:
    q = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64, requires_grad=True)
    (R.quat_to_axis_angle(q).sum() + R.quat_angle(q) + R.quat_to_hinge_xyz(q).sum()).backward()
    assert torch.isfinite(q.grad).all()
    m = torch.eye(3, dtype=torch.float64, requires_grad=True)
    R.matrix_to_quat(m).sum().backward()
    assert torch.isfinite(m.grad).all()


def test_quat_angle(rots: Rotation) -> None:
    np.testing.assert_allclose(R.quat_angle(_wxyz(rots)).numpy(), rots.magnitude(), atol=1e-9)
    np.testing.assert_allclose(R.quat_angle(-_wxyz(rots)).numpy(), rots.magnitude(), atol=1e-9)


def test_slerp_matches_scipy_and_takes_short_path(rots: Rotation) -> None:
    from scipy.spatial.transform import Slerp

    q0, q1 = _wxyz(rots[:32]), _wxyz(rots[32:64])
    t = torch.linspace(0.0, 1.0, 32, dtype=torch.float64)
    out = R.quat_slerp(q0, -q1, t)  # the sign flip must not change the path
    for i in range(32):
        ref = Slerp([0.0, 1.0], Rotation.concatenate([rots[i], rots[32 + i]]))([t[i].item()])
        _assert_same_rotation(out[i], _wxyz(ref)[0])
    _assert_same_rotation(R.quat_slerp(q0, q0, 0.3), q0)  # degenerate: identical inputs


def test_sixd_round_trip_and_definition(rots: Rotation) -> None:
    m = torch.from_numpy(rots.as_matrix())
    six = R.matrix_to_6d(m)
    np.testing.assert_allclose(six[:, :3].numpy(), rots.as_matrix()[:, :, 0])
    np.testing.assert_allclose(six[:, 3:].numpy(), rots.as_matrix()[:, :, 2])
    np.testing.assert_allclose(R.sixd_to_matrix(six).numpy(), m.numpy(), atol=1e-12)
    np.testing.assert_allclose(R.quat_to_6d(_wxyz(rots)).numpy(), six.numpy(), atol=1e-12)
    # A perturbed 6D vector still maps to a proper rotation.
    noisy = R.sixd_to_matrix(six + 0.1 * torch.randn_like(six))
    eye = torch.eye(3, dtype=torch.float64).expand_as(noisy)
    np.testing.assert_allclose((noisy.transpose(-1, -2) @ noisy).numpy(), eye.numpy(), atol=1e-12)
    np.testing.assert_allclose(torch.linalg.det(noisy).numpy(), 1.0, atol=1e-12)


def test_hinge_xyz_matches_scipy_intrinsic_xyz() -> None:
    angles = np.random.default_rng(4).uniform(-math.pi, math.pi, size=(N, 3))
    q = R.hinge_xyz_to_quat(torch.from_numpy(angles))
    _assert_same_rotation(q, _wxyz(Rotation.from_euler("XYZ", angles)))
    # By hand: Rx(a) Ry(b) Rz(c) as matrices.
    a, b, c = angles[0]
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    np.testing.assert_allclose(R.quat_to_matrix(q[0]).numpy(), rx @ ry @ rz, atol=1e-12)


def test_hinge_decomposition_round_trip(rots: Rotation) -> None:
    angles = R.quat_to_hinge_xyz(_wxyz(rots))
    assert (angles.abs() <= math.pi + 1e-12).all()
    assert (angles[:, 1].abs() <= math.pi / 2 + 1e-12).all()
    _assert_same_rotation(R.hinge_xyz_to_quat(angles), _wxyz(rots), atol=1e-12)
    np.testing.assert_allclose(angles.numpy(), rots.as_euler("XYZ"), atol=1e-9)
    # In the principal range the decomposition is the identity on angles.
    small = torch.from_numpy(np.random.default_rng(5).uniform(-1.5, 1.5, size=(N, 3)))
    np.testing.assert_allclose(R.quat_to_hinge_xyz(R.hinge_xyz_to_quat(small)).numpy(), small.numpy(), atol=1e-9)


@pytest.mark.parametrize("b", [math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-5, -math.pi / 2 + 1e-8])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_hinge_decomposition_near_gimbal_lock(b: float, dtype: torch.dtype) -> None:
    rng = np.random.default_rng(6)
    ang = torch.tensor(np.stack([rng.uniform(-3, 3, 64), np.full(64, b), rng.uniform(-3, 3, 64)], 1), dtype=dtype)
    q = R.hinge_xyz_to_quat(ang)
    back = R.quat_to_hinge_xyz(q)
    assert torch.isfinite(back).all()
    assert (back.abs() <= math.pi + 1e-6).all()
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    m_in, m_out = R.quat_to_matrix(q), R.quat_to_matrix(R.hinge_xyz_to_quat(back))
    np.testing.assert_allclose(m_out.double().numpy(), m_in.double().numpy(), atol=tol)


def test_heading() -> None:
    yaw = torch.linspace(-3.0, 3.0, 13, dtype=torch.float64)
    tilt = R.quat_about_axis(torch.full_like(yaw, 0.4), 1)  # pitch the body forward
    roll = R.quat_about_axis(torch.full_like(yaw, -0.3), 0)
    q = R.quat_mul(R.quat_about_axis(yaw, 2), R.quat_mul(tilt, roll))
    # Body x after roll (about x itself) then pitch (about y) stays in the x-z plane: yaw is untouched.
    np.testing.assert_allclose(R.heading_angle(q).numpy(), yaw.numpy(), atol=1e-12)
    _assert_same_rotation(R.heading_quat(q), R.quat_about_axis(yaw, 2))
    flat = R.quat_mul(R.heading_quat_inv(q), q)
    np.testing.assert_allclose(R.heading_angle(flat).numpy(), 0.0, atol=1e-12)
    # Independent: scipy's body x-axis projected on the ground.
    r = Rotation.random(50, random_state=7)
    x = r.apply([1.0, 0.0, 0.0])
    np.testing.assert_allclose(R.heading_angle(_wxyz(r)).numpy(), np.arctan2(x[:, 1], x[:, 0]), atol=1e-12)


def test_angular_velocity_against_finite_difference() -> None:
    # q(t) = exp(w t) q0 with constant world-frame omega; one step of dt must recover omega.
    rng = np.random.default_rng(8)
    omega = rng.normal(size=(N, 3)) * 3.0
    q0 = Rotation.random(N, random_state=9)
    dt = 1.0 / 30.0
    q1 = Rotation.from_rotvec(omega * dt) * q0
    w = R.quat_angular_velocity(_wxyz(q0), -_wxyz(q1), dt)  # sign of q1 must not matter
    np.testing.assert_allclose(w.numpy(), omega, atol=1e-9)
    # Central difference of the world-frame derivative: dR/dt R^T = [omega]_x (not R^T dR/dt,
    # which would be the body-frame velocity).
    h = 1e-5
    mp = (Rotation.from_rotvec(omega * h) * q0).as_matrix()
    mm = (Rotation.from_rotvec(-omega * h) * q0).as_matrix()
    skew = (mp - mm) / (2 * h) @ np.transpose(q0.as_matrix(), (0, 2, 1))
    fd = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], 1)
    np.testing.assert_allclose(w.numpy(), fd, atol=1e-6)


def test_yup_zup_rotation_conversion(rots: Rotation) -> None:
    c = yup_to_zup(np.eye(3)).T  # columns: images of the basis under the vector map
    v = np.random.default_rng(10).normal(size=(N, 3))
    np.testing.assert_allclose(v @ c.T, yup_to_zup(v))
    qz = R.rot_yup_to_zup(_wxyz(rots))
    np.testing.assert_allclose(R.quat_to_matrix(qz).numpy(), c @ rots.as_matrix() @ c.T, atol=1e-12)
    # Rotating in Y-up then converting == converting then rotating in Z-up.
    np.testing.assert_allclose(
        R.quat_rotate(qz, torch.from_numpy(yup_to_zup(v))).numpy(), yup_to_zup(rots.apply(v)), atol=1e-12)
    _assert_same_rotation(R.rot_zup_to_yup(qz), _wxyz(rots))


def test_float32_batched_shapes() -> None:
    q = R.quat_normalize(torch.randn(4, 5, 4))
    assert R.quat_to_matrix(q).shape == (4, 5, 3, 3)
    assert R.quat_to_6d(q).shape == (4, 5, 6)
    assert R.quat_to_hinge_xyz(q).dtype == torch.float32
    assert R.heading_angle(q).shape == (4, 5)
    _assert_same_rotation(R.matrix_to_quat(R.quat_to_matrix(q)).double(), q.double(), atol=1e-5)
    assert R.quat_identity((2, 3)).shape == (2, 3, 4)
