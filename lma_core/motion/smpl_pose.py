"""SMPL pose sequences (axis-angle per joint, SMPL order) into SMPL clips; SMPL pose pickles.

SMPL's pose vector holds, per joint, the rotation relative to the parent in SMPL's Y-up model
axes; joint 0's rotation maps the model into the world (AMASS: a Z-up world). Our local
rotations are the same rotations seen in Z-up body axes, ``L = P R P^T`` with P the SMPL swizzle
(x, y, z) -> (z, x, y); the root becomes ``C R P^T`` with C the world's up -> +z rotation. SMPL
rotates the model about the pelvis joint, so the pelvis sits at ``trans + J0`` in the world.

Pickles are read only through :func:`lma_core.skeleton.safe_pickle.safe_load`, which refuses
anything but arrays and plain containers. Two layouts are understood: a pose dict
(``poses``/``pose_aa``/``smpl_poses`` or ``global_orient`` + ``body_pose``, with
``trans``/``transl``/``smpl_trans`` or a pelvis track ``root_trans_offset``, and a frame rate),
and a PHC-style dict of such dicts, one per clip.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from lma_core.errors import InputFileError, UnsafePickleError
from lma_core.motion import axes
from lma_core.motion.clip import SmplClip, continuous_quats, snap_fps
from lma_core.motion.floor import FloorConfig, face_plus_x, place_on_floor
from lma_core.motion.source import MAX_FPS, MIN_FPS
from lma_core.skeleton import smpl
from lma_core.skeleton.rotations import axis_angle_to_quat, matrix_to_quat, quat_mul, quat_rotate

_P_QUAT = torch.tensor([0.5, 0.5, 0.5, 0.5], dtype=torch.float64)
"""The swizzle (x, y, z) -> (z, x, y) as a quaternion: a 120-degree turn about (1, 1, 1)."""

FPS_KEYS = ("mocap_framerate", "mocap_frame_rate", "fps", "frame_rate", "framerate")
"""Keys a pose file may keep its frame rate under."""

MAX_TRANSLATION = 1e5
"""Metres; a clip wandering further than this is corrupt."""

MAX_FRAMES = 10_000_000
"""More frames than this is not a motion clip."""


def _as_float_array(path: str | Path, key: str, v: Any, ndim_min: int = 1) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputFileError(path, f"'{key}' is not a numeric array") from None
    if a.ndim < ndim_min:
        raise InputFileError(path, f"'{key}' has shape {a.shape}, expected at least {ndim_min} dimensions")
    if not np.all(np.isfinite(a)):
        raise InputFileError(path, f"'{key}' contains NaN or infinite values")
    return a


def read_fps(path: str | Path, d: Mapping[str, Any], override: float | None) -> float:
    """``override`` if given (the user's --fps), else the first of FPS_KEYS present; checked for sanity."""
    if override is not None:
        fps = float(override)
        if not (MIN_FPS <= fps <= MAX_FPS):
            raise InputFileError(path, f"--fps {fps:g} is outside [{MIN_FPS:g}, {MAX_FPS:g}]")
        return snap_fps(fps)
    for k in FPS_KEYS:
        if k in d:
            a = _as_float_array(path, k, d[k], ndim_min=0).reshape(-1)
            if a.size != 1:
                raise InputFileError(path, f"'{k}' should be one number, found shape {a.shape}")
            fps = float(a[0])
            break
    else:
        raise InputFileError(path, f"no frame rate (none of {', '.join(FPS_KEYS)}); give --fps")
    if not (MIN_FPS <= fps <= MAX_FPS):
        raise InputFileError(path, f"absurd frame rate {fps:g} fps (expected {MIN_FPS:g}-{MAX_FPS:g})")
    return snap_fps(fps)


def pose_to_axis_angle(path: str | Path, poses: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """(F, 72 | 66 | 156 | 165 | 24x3 | 22x3) pose array -> (F, 24, 3) SMPL axis-angles.

    SMPL-H (156) and SMPL-X (165) share SMPL's first 22 body joints; SMPL's two hand joints (22,
    23) have no counterpart there and are set to identity.
    """
    warnings: list[str] = []
    if poses.ndim == 3 and poses.shape[-1] == 3:
        poses = poses.reshape(poses.shape[0], -1)
    if poses.ndim != 2:
        raise InputFileError(path, f"poses have shape {poses.shape}, expected (frames, 72) or (frames, 156)")
    f, w = poses.shape
    if f == 0:
        raise InputFileError(path, "poses have zero frames (zero-length clip)")
    if f > MAX_FRAMES:
        raise InputFileError(path, f"{f} frames is too many")
    out = np.zeros((f, 24, 3))
    if w == 72:
        out[:] = poses.reshape(f, 24, 3)
    elif w in (66, 156, 165):
        out[:, :22] = poses[:, :66].reshape(f, 22, 3)
        if w != 66:
            warnings.append(f"{'SMPL-H' if w == 156 else 'SMPL-X'} poses: body joints kept, hands set to rest")
    else:
        raise InputFileError(path, f"pose vectors have {w} values; expected 72 (SMPL), 66 (body), 156 (SMPL-H) or 165 (SMPL-X)")
    if np.abs(out).max() > 100:
        raise InputFileError(path, "pose values exceed 100 rad: not axis-angle rotations")
    return out, warnings


def detect_up_axis(aa: np.ndarray) -> str:
    """World up axis of an SMPL sequence: where the root rotation sends the model's +Y on average."""
    q = axis_angle_to_quat(torch.from_numpy(aa[:, 0]))
    up = quat_rotate(q, torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64).expand(len(aa), 3)).mean(0).numpy()
    k = int(np.argmax(np.abs(up)))
    return axes.axis_name(k, float(np.sign(up[k]) or 1.0))


def smpl_sequence_to_clip(*, name: str, path: str | Path, aa: np.ndarray, pelvis: np.ndarray, fps: float,
                          up_axis: str, floor: FloorConfig, warnings: list[str] | None = None,
                          meta: dict | None = None) -> SmplClip:
    """SMPL-order axis-angles (F, 24, 3) + pelvis world positions (F, 3) -> an SMPL clip on the floor."""
    if pelvis.shape != (aa.shape[0], 3):
        raise InputFileError(path, f"translations have shape {pelvis.shape}, expected ({aa.shape[0]}, 3)")
    c = torch.from_numpy(axes.up_to_zup_matrix(up_axis))
    c_q = matrix_to_quat(c)
    q = axis_angle_to_quat(torch.from_numpy(aa))  # (F, 24, 4), SMPL model axes
    p, p_inv = _P_QUAT, _P_QUAT * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=torch.float64)
    local = quat_mul(quat_mul(p.expand_as(q), q), p_inv.expand_as(q))
    local[:, 0] = quat_mul(quat_mul(c_q.expand(len(q), 4), q[:, 0]), p_inv.expand(len(q), 4))
    body = continuous_quats(local[:, list(smpl.BODY_TO_SMPL)].numpy())
    root = pelvis @ c.numpy().T
    if floor.canonical_start:
        body, root = face_plus_x(body, root)
    root, info, warns = place_on_floor(body, root, fps, floor)
    m = {"up_axis": up_axis, **(meta or {}), **info}
    return SmplClip(name=name, fps=fps, local_rot=body, root_pos=root, source=str(path),
                    warnings=tuple((warnings or []) + warns), meta=m)


def _first(d: Mapping[str, Any], keys: tuple[str, ...]) -> str | None:
    return next((k for k in keys if k in d), None)


def clip_from_pose_dict(path: str | Path, name: str, d: Mapping[str, Any], *, fps: float | None,
                        up_axis: str | None, floor: FloorConfig, default_up: str | None = None,
                        fmt: str = "smpl_pkl") -> SmplClip:
    """One clip from a pose dict (keys in the module docstring)."""
    warnings: list[str] = []
    pk = _first(d, ("poses", "pose_aa", "smpl_poses", "pose"))
    if pk is not None:
        poses = _as_float_array(path, pk, d[pk])
    elif "global_orient" in d and "body_pose" in d:
        go = _as_float_array(path, "global_orient", d["global_orient"]).reshape(-1, 3)
        bp = _as_float_array(path, "body_pose", d["body_pose"])
        bp = bp.reshape(bp.shape[0], -1)
        if bp.shape[0] != go.shape[0]:
            raise InputFileError(path, f"global_orient has {go.shape[0]} frames, body_pose {bp.shape[0]}")
        poses = np.concatenate([go, bp], axis=1)
        if poses.shape[1] not in (72, 66):
            raise InputFileError(path, f"global_orient + body_pose give {poses.shape[1]} values per frame, expected 72 or 66")
    else:
        raise InputFileError(path, f"no pose array (looked for poses, pose_aa, smpl_poses, pose, global_orient+body_pose); keys: {sorted(map(str, d))[:20]}")
    aa, w = pose_to_axis_angle(path, poses)
    warnings += w
    f = aa.shape[0]
    rate = read_fps(path, d, fps)
    if "root_trans_offset" in d:
        pelvis = _as_float_array(path, "root_trans_offset", d["root_trans_offset"]).reshape(f, -1)
    else:
        tk = _first(d, ("trans", "transl", "smpl_trans"))
        if tk is None:
            raise InputFileError(path, "no translation (trans, transl, smpl_trans or root_trans_offset)")
        trans = _as_float_array(path, tk, d[tk])
        if trans.shape != (f, 3):
            raise InputFileError(path, f"'{tk}' has shape {trans.shape}, expected ({f}, 3) to match the poses")
        if "smpl_scaling" in d:
            scale = _as_float_array(path, "smpl_scaling", d["smpl_scaling"], ndim_min=0).reshape(-1)
            if scale.size != 1 or not scale[0] > 0:
                raise InputFileError(path, "'smpl_scaling' should be one positive number")
            trans = trans / scale[0]
        pelvis = trans + smpl.NEUTRAL_PELVIS_REST_YUP
    if pelvis.shape != (f, 3):
        raise InputFileError(path, f"translations have shape {pelvis.shape}, expected ({f}, 3)")
    if np.abs(pelvis).max() > MAX_TRANSLATION:
        raise InputFileError(path, f"translations reach {np.abs(pelvis).max():g} m: not a motion clip")
    up = up_axis or default_up or detect_up_axis(aa)
    try:
        axes.parse_axis(up)
    except ValueError as e:
        raise InputFileError(path, str(e)) from None
    gender = d.get("gender")
    if isinstance(gender, np.ndarray) and gender.size == 1:
        gender = gender.reshape(-1)[0]
    if isinstance(gender, bytes):
        gender = gender.decode("utf-8", errors="replace")
    meta = {"format": fmt, "source_fps": rate, "source_frames": f}
    if isinstance(gender, str):
        meta["gender"] = gender.strip()
    if "betas" in d or "beta" in d:
        betas = _as_float_array(path, "betas", d.get("betas", d.get("beta"))).reshape(-1)
        meta["betas"] = [round(float(b), 5) for b in betas[:16]]
        if np.abs(betas).max() > 0:
            warnings.append("clip has body shape betas; retargeted onto the neutral shape (offsets differ slightly)")
    return smpl_sequence_to_clip(name=name, path=path, aa=aa, pelvis=pelvis, fps=rate, up_axis=up,
                                 floor=floor, warnings=warnings, meta=meta)


def read_smpl_pickle(path: str | Path, *, fps: float | None = None, up_axis: str | None = None,
                     floor: FloorConfig | None = None) -> list[SmplClip]:
    """Clips from an SMPL pose pickle (one pose dict, or a PHC-style dict of them)."""
    from lma_core.skeleton.safe_pickle import safe_load

    path = Path(path)
    floor = floor or FloorConfig()
    try:
        obj = safe_load(path)
    except UnsafePickleError as e:
        hint = " (joblib-compressed files: re-save with pickle or numpy.savez)" if "joblib" in str(e) else ""
        raise UnsafePickleError(path, e.problem + hint) from None
    if not isinstance(obj, Mapping) or not obj:
        raise InputFileError(path, f"expected a dict of SMPL pose arrays, found {type(obj).__name__}")
    if all(isinstance(v, Mapping) for v in obj.values()):
        return [clip_from_pose_dict(path, str(k), v, fps=fps, up_axis=up_axis, floor=floor, default_up="+z",
                                    fmt="phc_pkl") for k, v in obj.items()]
    return [clip_from_pose_dict(path, path.stem, obj, fps=fps, up_axis=up_axis, floor=floor)]
