"""DeepMimic motion files (``humanoid3d_*.txt``, JSON) into a :class:`SourceMotion`.

The pybullet wheel ships them under ``pybullet_data/data/motions``. Each frame is
``[duration, root position (3), root quaternion (w, x, y, z), then per joint a quaternion or, for
knees and elbows, one angle about the joint's z axis]`` in the order chest, neck, right hip,
right knee, right ankle, right shoulder, right elbow, left hip, left knee, left ankle, left
shoulder, left elbow: 44 numbers. The world is Y-up in metres, the humanoid faces +x with its
right side toward +z. Only the file is read: pybullet's simulator is never imported.

The skeleton below is ``pybullet_data/humanoid/humanoid.urdf`` (joint origins) times the 0.25
``globalScaling`` pybullet loads it with; its zero pose stands upright with the arms down. The
floor is y = 0 and the feet are the URDF's foot boxes, so retargeting keeps foot heights exact.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lma_core.errors import InputFileError
from lma_core.motion.clip import snap_fps
from lma_core.motion.source import MAX_FPS, MIN_FPS, SourceMotion, check_finite

_SCALE = 0.25
_JOINTS: tuple[tuple[str, int, tuple[float, float, float], str], ...] = (
    # name, parent index, offset in the parent's frame (URDF units), kind of channel
    ("root", -1, (0.0, 0.0, 0.0), "free"),
    ("chest", 0, (0.0, 0.944604, 0.0), "sphere"),
    ("neck", 1, (0.0, 0.895576, 0.0), "sphere"),
    ("right_hip", 0, (0.0, 0.0, 0.339548), "sphere"),
    ("right_knee", 3, (0.0, -1.686184, 0.0), "hinge"),
    ("right_ankle", 4, (0.0, -1.63948, 0.0), "sphere"),
    ("right_shoulder", 1, (-0.0962, 0.974, 0.73244), "sphere"),
    ("right_elbow", 6, (0.0, -1.099152, 0.0), "hinge"),
    ("right_wrist", 7, (0.0, -1.035788, 0.0), "fixed"),
    ("left_hip", 0, (0.0, 0.0, -0.339548), "sphere"),
    ("left_knee", 9, (0.0, -1.686184, 0.0), "hinge"),
    ("left_ankle", 10, (0.0, -1.63948, 0.0), "sphere"),
    ("left_shoulder", 1, (-0.0962, 0.974, -0.73244), "sphere"),
    ("left_elbow", 12, (0.0, -1.099152, 0.0), "hinge"),
    ("left_wrist", 13, (0.0, -1.035788, 0.0), "fixed"),
)
_FILE_ORDER = ("chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder", "right_elbow",
               "left_hip", "left_knee", "left_ankle", "left_shoulder", "left_elbow")
FRAME_WIDTH = 44
"""Numbers per DeepMimic humanoid3d frame."""

_END_SITES = {
    "neck": (0.0, 0.7, 0.0),            # head sphere centre (neck link visual origin)
    "right_ankle": (0.534, -0.2, 0.0),  # front of the sole: foot box centre (0.18, -0.09) + half size
    "left_ankle": (0.534, -0.2, 0.0),
    "right_wrist": (0.0, -0.3, 0.0),    # the hand continues the forearm
    "left_wrist": (0.0, -0.3, 0.0),
}


_FOOT_BOX = np.array([0.18, -0.09, 0.0]) + np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) \
    * np.array([0.708, 0.22, 0.36]) / 2
"""Corners of the URDF's foot collision box (centre (0.18, -0.09, 0), size 0.708 x 0.22 x 0.36) in the ankle frame."""


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(F, 4) w-first quaternions (normalised here) -> (F, 3, 3)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], axis=-1).reshape(-1, 3, 3)


def _resample_uniform(times: np.ndarray, dt: float, rot: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames at irregular ``times`` -> frames every ``dt`` (slerp rotations, lerp positions)."""
    import torch

    from lma_core.skeleton.rotations import matrix_to_quat, quat_slerp, quat_to_matrix

    t_new = np.arange(0.0, times[-1] + 1e-9, dt)
    k = np.clip(np.searchsorted(times, t_new, side="right") - 1, 0, len(times) - 2)
    u = np.clip((t_new - times[k]) / (times[k + 1] - times[k]), 0.0, 1.0)
    q = matrix_to_quat(torch.from_numpy(rot))
    qi = quat_slerp(q[k], q[k + 1], torch.from_numpy(u)[:, None].expand(-1, rot.shape[1]))
    p = pos[k] + (pos[k + 1] - pos[k]) * u[:, None, None]
    return quat_to_matrix(qi).numpy(), p


def read_deepmimic(path: str | Path) -> SourceMotion:
    """Parse a DeepMimic humanoid3d motion file; InputFileError for anything malformed."""
    path = Path(path)
    try:
        doc = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from None
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise InputFileError(path, f"not a DeepMimic motion (invalid JSON: {e})") from None
    if not isinstance(doc, dict) or "Frames" not in doc:
        raise InputFileError(path, "not a DeepMimic motion: no 'Frames' list")
    frames = doc["Frames"]
    if not isinstance(frames, list) or not frames:
        raise InputFileError(path, "'Frames' is empty (zero-length clip)")
    if not all(isinstance(f, list) and len(f) == FRAME_WIDTH for f in frames):
        bad = next(i for i, f in enumerate(frames) if not (isinstance(f, list) and len(f) == FRAME_WIDTH))
        got = len(frames[bad]) if isinstance(frames[bad], list) else type(frames[bad]).__name__
        raise InputFileError(path, f"frame {bad} has {got} values; a humanoid3d frame has {FRAME_WIDTH}")
    try:
        data = np.array(frames, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputFileError(path, "frames hold values that are not numbers") from None
    check_finite(path, "Frames (frame, value)", data)
    if np.abs(data).max() > 1e6:
        raise InputFileError(path, f"absurd value {data.flat[int(np.abs(data).argmax())]:g} in Frames")
    durations = data[:-1, 0] if len(data) > 1 else data[:, 0]
    dt = float(np.median(durations))
    if not (dt > 0 and MIN_FPS <= 1.0 / dt <= MAX_FPS):
        raise InputFileError(path, f"absurd frame duration {dt:g} s")
    warnings = []
    n, j = len(data), len(_JOINTS)
    local_rot = np.broadcast_to(np.eye(3), (n, j, 3, 3)).copy()
    offsets = np.array([o for _, _, o, _ in _JOINTS]) * _SCALE
    local_pos = np.broadcast_to(offsets, (n, j, 3)).copy()
    local_pos[:, 0] = data[:, 1:4]
    if np.any(np.linalg.norm(data[:, 4:8], axis=-1) < 1e-6):
        raise InputFileError(path, "the root has a zero quaternion")
    local_rot[:, 0] = _quat_to_matrix(data[:, 4:8])
    col = 8
    names = [name for name, *_ in _JOINTS]
    for name in _FILE_ORDER:
        k = names.index(name)
        if _JOINTS[k][3] == "hinge":
            a = data[:, col]
            c, s = np.cos(a), np.sin(a)
            local_rot[:, k, 0, 0], local_rot[:, k, 0, 1], local_rot[:, k, 1, 0], local_rot[:, k, 1, 1] = c, -s, s, c
            col += 1
        else:
            q = data[:, col:col + 4]
            if np.any(np.linalg.norm(q, axis=-1) < 1e-6):
                raise InputFileError(path, f"joint {name} has a zero quaternion")
            local_rot[:, k] = _quat_to_matrix(q)
            col += 4
    if np.any(np.abs(durations - dt) > 0.01 * dt):
        if np.any(durations <= 0):
            raise InputFileError(path, "a frame has a zero or negative duration")
        warnings.append(f"frame durations vary ({durations.min():g}-{durations.max():g} s); resampled at {dt:g} s")
        local_rot, local_pos = _resample_uniform(np.concatenate([[0.0], np.cumsum(durations)]), dt, local_rot, local_pos)
    return SourceMotion(
        name=path.stem.removeprefix("humanoid3d_"), path=str(path), fmt="deepmimic",
        joint_names=tuple(names), parents=tuple(p for _, p, _, _ in _JOINTS), offsets=offsets,
        local_rot=local_rot, local_pos=local_pos, fps=snap_fps(1.0 / dt),
        end_sites={names.index(k): np.array(v) * _SCALE for k, v in _END_SITES.items()},
        up_axis="+y", unit_scale=1.0, warnings=tuple(warnings), floor=0.0,
        foot_points={names.index(a): _FOOT_BOX * _SCALE for a in ("right_ankle", "left_ankle")},
    )
