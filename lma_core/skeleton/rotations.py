"""Rotation utilities shared by the whole project: torch, batched over leading dims, w-first quaternions.

Every quaternion here is ``(w, x, y, z)`` (MuJoCo's order) and represents the rotation that maps
a body-frame vector into the parent / world frame: ``v_world = quat_rotate(q, v_body)``.
Composition follows matrices: ``quat_mul(a, b)`` is "first b, then a", so a child's global
rotation is ``quat_mul(parent_global, child_local)``.

Functions accept any floating dtype and any leading batch shape; they never modify their input.
Numpy callers wrap with ``torch.from_numpy``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "quat_identity", "quat_mul", "quat_conj", "quat_normalize", "quat_canonical", "quat_rotate",
    "quat_rotate_inv", "quat_to_matrix", "matrix_to_quat", "axis_angle_to_quat",
    "quat_to_axis_angle", "quat_angle", "quat_slerp", "matrix_to_6d", "sixd_to_matrix",
    "quat_to_6d", "heading_angle", "heading_quat", "heading_quat_inv", "quat_about_axis",
    "hinge_xyz_to_quat", "quat_to_hinge_xyz", "quat_angular_velocity", "wrap_angle",
    "rot_yup_to_zup", "rot_zup_to_yup",
]

_SMALL_ANGLE = 1e-6
"""Below this rotation angle (rad) the axis-angle maps use their Taylor expansions."""

_GIMBAL_EPS_SCALE = 8.0
"""|cos(b)| below this many machine epsilons counts as gimbal lock (a and c no longer separable)."""


def quat_identity(shape: tuple[int, ...] = (), dtype: torch.dtype = torch.float32,
                  device: torch.device | str | None = None) -> Tensor:
    """Identity quaternions of the given batch shape: the rest pose of every joint."""
    q = torch.zeros(*shape, 4, dtype=dtype, device=device)
    q[..., 0] = 1.0
    return q


def quat_mul(a: Tensor, b: Tensor) -> Tensor:
    """Hamilton product ``a * b`` (apply b first, then a); broadcasts over leading dims."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack((
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ), dim=-1)


def quat_conj(q: Tensor) -> Tensor:
    """Conjugate = inverse for unit quaternions: undoes the rotation."""
    return torch.cat((q[..., :1], -q[..., 1:]), dim=-1)


def quat_normalize(q: Tensor, eps: float = 1e-12) -> Tensor:
    """Unit-length quaternion; integrators and network outputs drift off the unit sphere."""
    return q / q.norm(dim=-1, keepdim=True).clamp_min(eps)


def quat_canonical(q: Tensor) -> Tensor:
    """Flip the sign so that ``w >= 0``: q and -q are the same rotation; this picks one."""
    return torch.where(q[..., :1] < 0, -q, q)


def quat_rotate(q: Tensor, v: Tensor) -> Tensor:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``: body -> world."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def quat_rotate_inv(q: Tensor, v: Tensor) -> Tensor:
    """Rotate ``v`` by the inverse of ``q``: world -> body (e.g. velocities into the root frame)."""
    return quat_rotate(quat_conj(q), v)


def quat_to_matrix(q: Tensor) -> Tensor:
    """Rotation matrix ``(..., 3, 3)`` of (not necessarily unit) quaternions: columns are body axes."""
    q = quat_normalize(q)
    w, x, y, z = q.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    m = torch.stack((
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    ), dim=-1)
    return m.reshape(*q.shape[:-1], 3, 3)


def matrix_to_quat(m: Tensor) -> Tensor:
    """Quaternion (w >= 0) of rotation matrices, stable for every angle (Shepperd's method).

    Each of the four candidate formulas divides by a different diagonal combination; picking
    the largest per element avoids the cancellation that the naive ``w = sqrt(1 + trace)/2``
    suffers near 180 degrees.
    """
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    cands = torch.stack((
        1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22,
    ), dim=-1)
    # r[k] = 2 * |component k|. The chosen candidate has cands >= 1 (the four sum to 4); the
    # clamp only keeps sqrt's gradient finite for the discarded ones.
    r = torch.sqrt(cands.clamp_min(1e-12))
    qw = torch.stack((r[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01), dim=-1)
    qx = torch.stack((m21 - m12, r[..., 1] ** 2, m10 + m01, m02 + m20), dim=-1)
    qy = torch.stack((m02 - m20, m10 + m01, r[..., 2] ** 2, m21 + m12), dim=-1)
    qz = torch.stack((m10 - m01, m20 + m02, m21 + m12, r[..., 3] ** 2), dim=-1)
    all_q = torch.stack((qw, qx, qy, qz), dim=-1)  # (..., 4 candidates, 4 comps)
    all_q = all_q / (2.0 * r).unsqueeze(-1)
    best = cands.argmax(dim=-1, keepdim=True)
    q = torch.gather(all_q, -2, best.unsqueeze(-1).expand(*best.shape[:-1], 1, 4)).squeeze(-2)
    return quat_canonical(quat_normalize(q))


def axis_angle_to_quat(aa: Tensor) -> Tensor:
    """Rotation vector (axis * angle, rad) -> quaternion; exact at angle 0 via the sinc expansion."""
    angle = aa.norm(dim=-1, keepdim=True)
    half = 0.5 * angle
    small = angle < _SMALL_ANGLE
    safe = torch.where(small, torch.ones_like(angle), angle)
    k = torch.where(small, 0.5 - angle * angle / 48.0, torch.sin(half) / safe)
    return torch.cat((torch.cos(half), aa * k), dim=-1)


def quat_to_axis_angle(q: Tensor) -> Tensor:
    """Quaternion -> rotation vector with angle in [0, pi]; atan2 keeps it accurate near 0 and pi."""
    q = quat_canonical(quat_normalize(q))
    s = q[..., 1:].norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(s, q[..., :1])
    small = s < _SMALL_ANGLE
    safe = torch.where(small, torch.ones_like(s), s)
    k = torch.where(small, 2.0 / q[..., :1].clamp_min(1e-12), angle / safe)
    return q[..., 1:] * k


def quat_angle(q: Tensor) -> Tensor:
    """Rotation angle in [0, pi] of each quaternion (shape ``(...)``): the size of a pose error."""
    q = quat_normalize(q)
    return 2.0 * torch.atan2(q[..., 1:].norm(dim=-1), q[..., 0].abs())


def quat_slerp(q0: Tensor, q1: Tensor, t: Tensor | float) -> Tensor:
    """Spherical interpolation along the shortest arc (q1 is sign-flipped toward q0 first).

    ``t`` broadcasts against the batch dims (a float, or shape ``(...)`` / ``(..., 1)``).
    Nearly identical inputs fall back to normalised lerp, where slerp's 1/sin(theta) blows up.
    """
    t = torch.as_tensor(t, dtype=q0.dtype, device=q0.device)
    if t.dim() > 0 and t.shape[-1:] != (1,):
        t = t.unsqueeze(-1)
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin_theta = torch.sin(theta)
    near = sin_theta < 1e-6
    safe = torch.where(near, torch.ones_like(sin_theta), sin_theta)
    w0 = torch.where(near, 1.0 - t, torch.sin((1.0 - t) * theta) / safe)
    w1 = torch.where(near, t, torch.sin(t * theta) / safe)
    return quat_normalize(w0 * q0 + w1 * q1)


def matrix_to_6d(m: Tensor) -> Tensor:
    """Continuous 6D representation (Zhou et al. 2019): first and third matrix columns, ``(..., 6)``."""
    return torch.cat((m[..., :, 0], m[..., :, 2]), dim=-1)


def sixd_to_matrix(x: Tensor) -> Tensor:
    """Inverse of :func:`matrix_to_6d` by Gram-Schmidt, so any network output maps to a rotation.

    Column 0 is normalised first, column 2 is made orthogonal to it, and column 1 = z x x.
    """
    c0 = torch.nn.functional.normalize(x[..., 0:3], dim=-1)
    b = x[..., 3:6]
    c2 = torch.nn.functional.normalize(b - (c0 * b).sum(-1, keepdim=True) * c0, dim=-1)
    c1 = _cross(c2, c0)
    return torch.stack((c0, c1, c2), dim=-1)


def quat_to_6d(q: Tensor) -> Tensor:
    """Quaternion -> 6D representation (the observation encoding of body rotations)."""
    return matrix_to_6d(quat_to_matrix(q))


def quat_about_axis(angle: Tensor, axis: int) -> Tensor:
    """Quaternion of a rotation by ``angle (...)`` about body axis 0 (x), 1 (y) or 2 (z)."""
    half = 0.5 * angle
    zeros = torch.zeros_like(half)
    comps = [torch.cos(half), zeros, zeros, zeros]
    comps[1 + axis] = torch.sin(half)
    return torch.stack(comps, dim=-1)


def wrap_angle(a: Tensor) -> Tensor:
    """Wrap angles into [-pi, pi): differences of yaws or hinge angles must not jump by 2 pi."""
    return torch.remainder(a + math.pi, 2.0 * math.pi) - math.pi


def heading_angle(q: Tensor) -> Tensor:
    """Yaw (rad, about world z) of the body x-axis projected on the ground: where the body faces."""
    fwd = quat_rotate(q, _unit(q, 0))
    return torch.atan2(fwd[..., 1], fwd[..., 0])


def heading_quat(q: Tensor) -> Tensor:
    """Rotation about world z by the heading: the yaw-only part of a root orientation."""
    return quat_about_axis(heading_angle(q), 2)


def heading_quat_inv(q: Tensor) -> Tensor:
    """Rotation about world z by minus the heading: maps world vectors into the heading frame."""
    return quat_about_axis(-heading_angle(q), 2)


def hinge_xyz_to_quat(angles: Tensor) -> Tensor:
    """Three hinge angles ``(..., 3)`` about local x, then y, then z -> Rx(a) Ry(b) Rz(c) as a quaternion.

    This is the joint model of the simulated humanoid (intrinsic XYZ Euler), so ``dof_pos``
    converts to local rotations with it.
    """
    qx = quat_about_axis(angles[..., 0], 0)
    qy = quat_about_axis(angles[..., 1], 1)
    qz = quat_about_axis(angles[..., 2], 2)
    return quat_mul(quat_mul(qx, qy), qz)


def quat_to_hinge_xyz(q: Tensor) -> Tensor:
    """Decompose quaternions into hinge angles (a, b, c) with R = Rx(a) Ry(b) Rz(c), each in [-pi, pi].

    ``b`` lies in [-pi/2, pi/2]. Near gimbal lock (|cos b| ~ 0) only a +/- c is well determined, so
    ``c`` is always recovered from the residual ``Rz(c) = Ry(b)^T Rx(a)^T R``: an error in ``a``
    then costs only O(error * cos b) in the rebuilt rotation. At exact lock (cos b at machine
    precision) a = 0, so the result is deterministic.
    """
    m = quat_to_matrix(q)
    sb = m[..., 0, 2].clamp(-1.0, 1.0)
    cb = torch.sqrt(m[..., 1, 2] ** 2 + m[..., 2, 2] ** 2)
    b = torch.atan2(sb, cb)
    a = torch.atan2(-m[..., 1, 2], m[..., 2, 2])
    locked = cb < _GIMBAL_EPS_SCALE * torch.finfo(m.dtype).eps
    a = torch.where(locked, torch.zeros_like(a), a)
    qxy = quat_mul(quat_about_axis(a, 0), quat_about_axis(b, 1))
    qz = quat_mul(quat_conj(qxy), quat_normalize(q))
    c = wrap_angle(2.0 * torch.atan2(qz[..., 3], qz[..., 0]))
    return torch.stack((a, b, c), dim=-1)


def quat_angular_velocity(q0: Tensor, q1: Tensor, dt: float | Tensor) -> Tensor:
    """World-frame angular velocity (rad/s) that turns q0 into q1 in dt (shortest way): log(q1 q0^-1)/dt."""
    dq = quat_mul(q1, quat_conj(q0))
    return quat_to_axis_angle(dq) / dt


def rot_yup_to_zup(q: Tensor) -> Tensor:
    """SMPL Y-up rotation -> Z-up rotation, ``R_z = C R_y C^T`` with C: (x, y, z) -> (z, x, y).

    C is a proper rotation, so conjugating by it just permutes the quaternion's axis part the way
    :func:`lma_core.skeleton.smpl.yup_to_zup` permutes vectors.
    """
    return q[..., [0, 3, 1, 2]]


def rot_zup_to_yup(q: Tensor) -> Tensor:
    """Inverse of :func:`rot_yup_to_zup`: ``R_y = C^T R_z C``."""
    return q[..., [0, 2, 3, 1]]


def _unit(like: Tensor, axis: int) -> Tensor:
    """A unit basis vector broadcast to ``like``'s batch shape, dtype and device."""
    e = torch.zeros(*like.shape[:-1], 3, dtype=like.dtype, device=like.device)
    e[..., axis] = 1.0
    return e


def _cross(a: Tensor, b: Tensor) -> Tensor:
    """Cross product with full broadcasting (``torch.linalg.cross`` wants equal ranks)."""
    a, b = torch.broadcast_tensors(a, b)
    return torch.linalg.cross(a, b)
