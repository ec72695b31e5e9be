"""BVH export: one file per player with the SMPL skeleton (joint names in body order).

BVH is Y-up by convention (Blender's importer, MotionBuilder, most retargeting tools expect
it), so the Z-up world is written in SMPL's own axes: (x, y, z)_Z-up -> (y, z, x)_Y-up, i.e.
forward becomes +Z and left +X. Units are metres (Blender imports them at scale 1). Each joint
has ``Zrotation Xrotation Yrotation`` channels in degrees (R = Rz Rx Ry, the common BVH order);
the root also has ``X/Y/Zposition``. Angles are unwrapped over time so no joint spins by 360
degrees between frames.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from lma_core.atomic import write_bytes_atomic
from lma_core.skeleton.rotations import quat_to_matrix, rot_zup_to_yup
from lma_core.skeleton.smpl import BODY_NAMES, BODY_PARENTS, zup_to_yup

if TYPE_CHECKING:
    from lma_core.rally.format import Rally

END_SITE_FRACTION = 0.5
"""A leaf joint's end site continues its bone by this fraction of the bone's length."""
_GIMBAL = 1e-7
"""|cos(x angle)| below which Z and Y are not separable; Y is then set to 0."""


def matrix_to_zxy_degrees(m: np.ndarray) -> np.ndarray:
    """Angles (z, x, y) in degrees with ``m = Rz(z) Rx(x) Ry(y)`` for rotation matrices ``(..., 3, 3)``.

    From the product: m21 = sin x, m01 = -sin z cos x, m11 = cos z cos x, m20 = -cos x sin y,
    m22 = cos x cos y.
    """
    x = np.arcsin(np.clip(m[..., 2, 1], -1.0, 1.0))
    cx = np.cos(x)
    z = np.arctan2(-m[..., 0, 1], m[..., 1, 1])
    y = np.arctan2(-m[..., 2, 0], m[..., 2, 2])
    lock = np.abs(cx) < _GIMBAL
    z = np.where(lock, np.arctan2(m[..., 1, 0], m[..., 0, 0]), z)
    y = np.where(lock, 0.0, y)
    return np.degrees(np.stack((z, x, y), axis=-1))


def _children(j: int) -> list[int]:
    return [c for c, p in enumerate(BODY_PARENTS) if p == j]


def hierarchy_text(offsets_yup: np.ndarray) -> str:
    """The HIERARCHY section for one player's rest offsets ``(24, 3)`` in Y-up metres."""
    lines: list[str] = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        head = "ROOT" if j == 0 else "JOINT"
        lines.append(f"{pad}{head} {BODY_NAMES[j]}")
        lines.append(f"{pad}{{")
        off = np.zeros(3) if j == 0 else offsets_yup[j]
        lines.append(f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        if j == 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        kids = _children(j)
        for c in kids:
            emit(c, depth + 1)
        if not kids:
            end = offsets_yup[j] * END_SITE_FRACTION
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {end[0]:.6f} {end[1]:.6f} {end[2]:.6f}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    return "\n".join(lines) + "\n"


def motion_channels(root_pos_zup: np.ndarray, local_quat_zup: np.ndarray) -> np.ndarray:
    """(T, 3 + 24*3) channel values: root position (Y-up metres) then z, x, y degrees per joint.

    Channels follow the hierarchy's depth-first order, which is the body order itself.
    """
    q_yup = rot_zup_to_yup(torch.from_numpy(np.ascontiguousarray(local_quat_zup)))
    mats = quat_to_matrix(q_yup).numpy()
    ang = np.unwrap(matrix_to_zxy_degrees(mats), period=360.0, axis=0)
    t = root_pos_zup.shape[0]
    return np.concatenate((zup_to_yup(root_pos_zup), ang.reshape(t, -1)), axis=1)


def bvh_text(offsets_zup: np.ndarray, root_pos_zup: np.ndarray, local_quat_zup: np.ndarray, fps: float) -> str:
    """A whole BVH document for one player (offsets ``(24, 3)``, root ``(T, 3)``, quats ``(T, 24, 4)``)."""
    chans = motion_channels(root_pos_zup, local_quat_zup)
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in chans)
    return (hierarchy_text(zup_to_yup(offsets_zup)) + "MOTION\n"
            f"Frames: {chans.shape[0]}\nFrame Time: {1.0 / fps:.8f}\n" + body + "\n")


def write_bvh(rally: "Rally", directory: str | Path, *, fps: float | None = None, stem: str = "player") -> list[Path]:
    """Write ``<stem><k>.bvh`` for every player of the Rally, sampled at ``fps`` (default: the Rally's)."""
    from lma_core.export.resample import resample

    motion = resample(rally, fps)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(rally.num_players):
        path = directory / f"{stem}{k}.bvh"
        text = bvh_text(rally.offsets[k], motion.root_pos[:, k], motion.local_quat[:, k], motion.fps)
        write_bytes_atomic(path, text.encode("utf-8"))
        paths.append(path)
    return paths
