"""The pose codec of the latent (kinematic) tier: what the decoder pi_l outputs, and how a pose
moves by it.

A pose is the root (pelvis) position plus one rotation per joint, ``local_quat[..., 0]`` being
the pelvis' world orientation and every other entry relative to its parent (the convention of
``lma_core.skeleton.fk`` and of the Rally file). The decoder does not output a pose: it outputs
the **feature vector a** (``FEATURE_DIM`` = 148) of the NEXT frame relative to the current one,
so the prior is invariant to where on the floor the player stands and which way it faces:

====================  ===  =====================================================================
block                 dim  meaning
====================  ===  =====================================================================
``root_dxy``            2  pelvis displacement on the ground, in the current heading frame (m)
``root_dyaw``           1  heading change (rad), wrapped to [-pi, pi)
``root_height``         1  pelvis height of the next frame (m, world z)
``root_tilt``           6  pelvis orientation of the next frame in its own heading frame (6D)
``joints``            138  local rotations of bodies 1..23 of the next frame (6D each)
====================  ===  =====================================================================

Rotations use the continuous 6D encoding (first and third matrix columns, Zhou et al. 2019), the
one s_t already uses; any network output maps back to a rotation by Gram-Schmidt. The height and
tilt are absolute (not deltas), so errors there cannot accumulate in a self-driven rollout; only
the ground position and the heading integrate, and those are free for a player anyway.

``kinematic_state`` turns two consecutive poses into the world body state the physics tier
reports (positions and rotations by forward kinematics, velocities by backward finite
differences), so ``proprio_obs`` gives the same 358-d s_t for both tiers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from lma_core.sim.observations import proprio_obs
from lma_core.skeleton import fk, smpl
from lma_core.skeleton.rotations import (heading_angle, matrix_to_quat, quat_about_axis, quat_angular_velocity,
                                         quat_conj, quat_mul, quat_normalize, quat_to_6d, sixd_to_matrix, wrap_angle)

NUM_JOINTS = smpl.NUM_JOINTS
"""Bodies of the skeleton (pelvis + 23)."""
FEATURE_BLOCKS: dict[str, int] = {"root_dxy": 2, "root_dyaw": 1, "root_height": 1, "root_tilt": 6,
                                  "joints": 6 * (NUM_JOINTS - 1)}
"""Blocks of the feature vector a, in order, with their sizes."""
FEATURE_DIM = sum(FEATURE_BLOCKS.values())
"""Size of a (148): the decoder's output and the kinematic world's action."""


def feature_slices() -> dict[str, slice]:
    """Where each block of ``FEATURE_BLOCKS`` sits inside a."""
    out, i = {}, 0
    for k, n in FEATURE_BLOCKS.items():
        out[k] = slice(i, i + n)
        i += n
    return out


SLICES = feature_slices()


class KinematicPose(NamedTuple):
    """One pose per batch entry: ``root_pos (..., 3)`` and ``local_quat (..., 24, 4)`` (w-first;
    entry 0 is the pelvis' world rotation)."""

    root_pos: Tensor
    local_quat: Tensor

    @property
    def root_quat(self) -> Tensor:
        """The pelvis' world orientation ``(..., 4)``."""
        return self.local_quat[..., 0, :]

    def detach(self) -> "KinematicPose":
        return KinematicPose(self.root_pos.detach(), self.local_quat.detach())

    def to(self, *args, **kw) -> "KinematicPose":
        return KinematicPose(self.root_pos.to(*args, **kw), self.local_quat.to(*args, **kw))


def where(mask: Tensor, a: KinematicPose, b: KinematicPose) -> KinematicPose:
    """Per batch entry, ``a`` where ``mask (...)`` is true, else ``b``."""
    return KinematicPose(torch.where(mask[..., None], a.root_pos, b.root_pos),
                         torch.where(mask[..., None, None], a.local_quat, b.local_quat))


def _yaw_rotate(v: Tensor, yaw: Tensor) -> Tensor:
    """Rotate ground vectors ``(..., 2)`` by ``yaw (...)`` about z."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def _tilt(q: Tensor) -> Tensor:
    """The root orientation with its heading removed (heading_quat_inv(q) * q): zero yaw."""
    return quat_mul(quat_about_axis(-heading_angle(q), 2), q)


def pose_features(pose: KinematicPose, nxt: KinematicPose) -> Tensor:
    """The feature vector a ``(..., FEATURE_DIM)`` that turns ``pose`` into ``nxt`` (see module doc)."""
    yaw0, yaw1 = heading_angle(pose.root_quat), heading_angle(nxt.root_quat)
    dxy = _yaw_rotate(nxt.root_pos[..., :2] - pose.root_pos[..., :2], -yaw0)
    joints = quat_to_6d(nxt.local_quat[..., 1:, :]).flatten(-2)
    return torch.cat([dxy, wrap_angle(yaw1 - yaw0)[..., None], nxt.root_pos[..., 2:3], quat_to_6d(_tilt(nxt.root_quat)),
                      joints], -1)


def integrate(pose: KinematicPose, a: Tensor) -> KinematicPose:
    """The next pose: ``pose`` moved by the features ``a (..., FEATURE_DIM)``.

    The decoded tilt is stripped of any heading it carries, so the heading is exactly the
    integrated yaw and ``pose_features(pose, integrate(pose, a))`` reproduces ``a`` for features
    computed from real poses.
    """
    if a.shape[-1] != FEATURE_DIM:
        raise ValueError(f"features must be (..., {FEATURE_DIM}), got {tuple(a.shape)}")
    yaw0 = heading_angle(pose.root_quat)
    yaw1 = yaw0 + a[..., SLICES["root_dyaw"]][..., 0]
    xy = pose.root_pos[..., :2] + _yaw_rotate(a[..., SLICES["root_dxy"]], yaw0)
    root_pos = torch.cat([xy, a[..., SLICES["root_height"]]], -1)
    # the tilt's and the joints' 6D as one batch (per-element operations: the same numbers as two calls)
    six = torch.cat([a[..., None, SLICES["root_tilt"]], a[..., SLICES["joints"]].reshape(*a.shape[:-1], NUM_JOINTS - 1, 6)], -2)
    quats = matrix_to_quat(sixd_to_matrix(six))
    tilt = _tilt(quats[..., 0, :])
    root_q = quat_normalize(quat_mul(quat_about_axis(yaw1, 2), tilt))
    joints = quats[..., 1:, :]
    return KinematicPose(root_pos, torch.cat([root_q[..., None, :], joints], -2))


def body_state(pose: KinematicPose, offsets: Tensor | np.ndarray | None = None) -> tuple[Tensor, Tensor]:
    """World body positions ``(..., 24, 3)`` and rotations ``(..., 24, 4)`` (forward kinematics)."""
    return fk.forward_kinematics(pose.local_quat, pose.root_pos, offsets)


def kinematic_state(prev: KinematicPose, pose: KinematicPose, dt: float,
                    offsets: Tensor | np.ndarray | None = None) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """World ``body_pos, body_quat, body_linvel, body_angvel`` of ``pose`` (``(..., 24, 3|4)``).

    Velocities are backward differences over ``dt`` from ``prev`` (the only ones a rollout can
    know at step t); angular velocities are world-frame, like the simulator's.
    """
    p0, q0 = body_state(prev, offsets)
    p1, q1 = body_state(pose, offsets)
    return p1, q1, (p1 - p0) / dt, quat_angular_velocity(q0, q1, dt)


def observe(prev: KinematicPose, pose: KinematicPose, dt: float, offsets: Tensor | np.ndarray | None = None) -> Tensor:
    """s_t ``(..., 358)`` of the kinematic state: ``proprio_obs`` of ``kinematic_state``."""
    return proprio_obs(*kinematic_state(prev, pose, dt, offsets))


def library_pose(lib, frames: Tensor, device: torch.device | str = "cpu") -> KinematicPose:
    """Poses of global library frame indices ``frames (...)`` (float32)."""
    idx = frames.detach().cpu().numpy()
    rp = torch.as_tensor(lib.arrays["root_pos"][idx], dtype=torch.float32, device=device)
    lq = torch.as_tensor(lib.arrays["local_rot"][idx], dtype=torch.float32, device=device)
    return KinematicPose(rp, quat_normalize(lq))


# --- episode starts ------------------------------------------------------------------------------

REST_JOINT_ANGLES: dict[str, tuple[int, float]] = {
    "L_Shoulder": (0, -1.4), "R_Shoulder": (0, 1.4),    # arms down beside the body (T-pose arms along +-y)
    "L_Elbow": (2, -0.5), "R_Elbow": (2, 0.5),          # forearms slightly forward
    "L_Hip": (1, -0.15), "R_Hip": (1, -0.15),           # thighs slightly forward ...
    "L_Knee": (1, 0.3), "R_Knee": (1, 0.3),             # ... knees slightly bent ...
    "L_Ankle": (1, -0.15), "R_Ankle": (1, -0.15),       # ... soles flat again
}
"""The ready stance: (local axis, angle in rad) per joint; every other joint is at rest (identity).
Angles follow the Z-up body axes of the rest pose (facing +x, left arm along +y)."""


def rest_pose(batch: tuple[int, ...] = (), yaw: Tensor | float = 0.0, xy: Tensor | None = None,
              offsets: Tensor | np.ndarray | None = None, device: torch.device | str = "cpu") -> KinematicPose:
    """A standing ready pose (``REST_JOINT_ANGLES``) with the soles on the floor, facing ``yaw``.

    The pelvis height is set so that the lowest point of the feet' collision geoms is at z = 0
    (``lma_core.motion.quality.lowest_sole_height``, the same measure the importer's floor uses).
    Start an episode with ``prev = pose`` (standing still).
    """
    from lma_core.motion.quality import lowest_sole_height

    lq = torch.zeros(NUM_JOINTS, 4)
    lq[:, 0] = 1.0
    for name, (axis, angle) in REST_JOINT_ANGLES.items():
        lq[smpl.BODY_NAMES.index(name)] = quat_about_axis(torch.tensor(angle), axis)
    pos, rot = fk.forward_kinematics(lq.double(), torch.zeros(3, dtype=torch.float64), offsets)
    h = -float(lowest_sole_height(pos.numpy()[None], rot.numpy()[None])[0])
    yaw_t = torch.as_tensor(yaw, dtype=torch.float32).expand(batch).to(device)
    lq = lq.to(device).expand(*batch, NUM_JOINTS, 4).clone()
    lq[..., 0, :] = quat_about_axis(yaw_t, 2)
    root = torch.zeros(*batch, 3, device=device)
    root[..., 2] = h
    if xy is not None:
        root[..., :2] = xy.to(root)
    return KinematicPose(root, lq)


def sample_start_frames(lib, n: int, generator: torch.Generator, min_history: int = 1, min_future: int = 0) -> Tensor:
    """``n`` global library frame indices with ``min_history`` frames before and ``min_future``
    after them inside the same clip, uniform over such frames."""
    starts = valid_frames(lib, min_history, min_future)
    if len(starts) == 0:
        raise ValueError(f"no clip of the library has {min_history + min_future + 1} frames")
    pick = torch.randint(len(starts), (n,), generator=generator)
    return starts[pick]


def valid_frames(lib, min_history: int, min_future: int) -> Tensor:
    """Global frame indices with ``min_history`` frames before and ``min_future`` after in their clip."""
    parts = [torch.arange(s + min_history, s + n - min_future) for s, n in zip(lib.clip_start.tolist(), lib.clip_frames.tolist())
             if n > min_history + min_future]
    return torch.cat(parts) if parts else torch.zeros(0, dtype=torch.long)


def sample_start_poses(lib, n: int, generator: torch.Generator, recenter: bool = True,
                       device: torch.device | str = "cpu") -> tuple[KinematicPose, KinematicPose]:
    """``(prev, pose)`` pairs of consecutive library frames for episode starts (moving players).

    With ``recenter`` both frames are shifted so the pelvis of ``pose`` stands over the origin.
    """
    f = sample_start_frames(lib, n, generator, 1, 0)
    prev, pose = library_pose(lib, f - 1, device), library_pose(lib, f, device)
    if recenter:
        shift = torch.zeros_like(pose.root_pos)
        shift[..., :2] = pose.root_pos[..., :2]
        prev, pose = KinematicPose(prev.root_pos - shift, prev.local_quat), KinematicPose(pose.root_pos - shift, pose.local_quat)
    return prev, pose


def relative_quat(a: Tensor, b: Tensor) -> Tensor:
    """a^-1 b: the rotation from a to b (for tests and metrics)."""
    return quat_mul(quat_conj(a), b)
