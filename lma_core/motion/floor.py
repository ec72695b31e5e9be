"""Put an SMPL clip on the floor and face it along +x: the last step of every importer.

Whatever the source (a rig with other proportions, an AMASS subject with other betas, a mocap
floor that drifts by centimetres), the neutral SMPL feet decide: where the lowest foot point
stands still, the floor is there (:func:`floor_height`); the pelvis height is shifted per frame
by that floor, interpolated across flights, so jumps keep their height above the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from lma_core.motion.quality import FOOT_INDEX, geom_lowest
from lma_core.skeleton import fk, smpl
from lma_core.skeleton.rotations import heading_angle, quat_about_axis, quat_mul


@dataclass(frozen=True, kw_only=True)
class FloorConfig:
    """How clips are put on the floor and turned to face +x."""

    follow_contacts: bool = True
    """Let the floor follow the stance feet (mocap floors drift); False: one constant floor per clip."""
    contact_speed: float = 0.25
    """A foot point moving slower than this over the ground (m/s) may be standing on the floor."""
    contact_vertical_speed: float = 0.1
    """...or whose height changes slower than this (m/s): a foot pivoting or sliding on the floor."""
    contact_height: float = 0.04
    """...if it is at most this much (m) above the lowest foot height nearby in time."""
    contact_smooth_s: float = 0.05
    """Foot positions are box-smoothed over this many seconds before measuring their speed."""
    window_s: float = 0.5
    """The floor height is a running median of contact heights over this window (seconds)."""
    percentile: float = 2.0
    """Constant floor (no contacts): this percentile of the per-frame lowest sole height."""
    min_body_height: float = 0.0
    """Collision geoms of bodies other than the feet stay at least this high (m): hands on, not in, the floor."""
    max_foot_penetration: float = 0.01
    """Where the interpolated floor would leave a foot deeper than this in the ground (m), the body is lifted."""
    canonical_start: bool = True
    """Rotate about z and shift so the first frame faces +x with the pelvis above the origin."""


def _box(x: np.ndarray, half: int) -> np.ndarray:
    """Box filter along axis 0 with edge padding (same length)."""
    k = np.ones(2 * half + 1) / (2 * half + 1)
    flat = x.reshape(len(x), -1)
    out = np.stack([np.convolve(np.pad(flat[:, c], half, mode="edge"), k, mode="valid") for c in range(flat.shape[1])], 1)
    return out.reshape(x.shape)


def _running(x: np.ndarray, half: int, fn) -> np.ndarray:
    view = np.lib.stride_tricks.sliding_window_view(np.pad(x, half, mode="edge"), 2 * half + 1)
    return fn(view, axis=1)


def floor_height(h_pts: np.ndarray, xy_pts: np.ndarray, fps: float, cfg: FloorConfig) -> tuple[np.ndarray, int]:
    """Per-frame floor height under a clip, and the number of contact frames it rests on.

    ``h_pts (F, K)`` lowest heights of the foot geoms, ``xy_pts (F, K, 2)`` their ground positions.
    A contact frame is one whose lowest point moves slower than ``cfg.contact_speed`` over the
    ground (or keeps its height: a pivot) and is within ``cfg.contact_height`` of the lowest
    height nearby; the floor is a running median of
    those frames' heights, interpolated between them and held at the ends. Without contacts (or
    with ``follow_contacts`` off) it is a constant low percentile of the lowest-point height.
    """
    F = h_pts.shape[0]
    low = h_pts.min(axis=1)
    if F < 3 or not cfg.follow_contacts:
        return np.full(F, np.percentile(low, cfg.percentile)), 0
    half = max(1, int(round(cfg.contact_smooth_s * fps / 2)))
    xy = _box(xy_pts, half)
    speed = np.linalg.norm(np.gradient(xy, axis=0), axis=-1) * fps
    vspeed = np.abs(np.gradient(_box(h_pts, half), axis=0)) * fps
    w = max(1, int(round(cfg.window_s * fps / 2)))
    k = h_pts.argmin(axis=1)
    slow = (speed[np.arange(F), k] < cfg.contact_speed) | (vspeed[np.arange(F), k] < cfg.contact_vertical_speed)
    contact = np.flatnonzero(slow & (low - _running(low, w, np.min) < cfg.contact_height))
    if len(contact) == 0:
        return np.full(F, np.percentile(low, cfg.percentile)), 0
    samples = low[contact]
    lo = np.searchsorted(contact, contact - w, side="left")
    hi = np.searchsorted(contact, contact + w, side="right")
    smooth = np.array([np.median(samples[a:b]) for a, b in zip(lo, hi)])
    return np.interp(np.arange(F), contact, smooth), len(contact)


def place_on_floor(local_rot: np.ndarray, root: np.ndarray, fps: float, cfg: FloorConfig,
                   target_height: np.ndarray | None = None) -> tuple[np.ndarray, dict, list[str]]:
    """New (F, 3) root positions with the feet on z = 0 (body-order local rotations in, see module doc).

    ``target_height (F,)``, when the source's own feet and floor are known (DeepMimic), is how high
    above the floor the lowest foot point must be in each frame; otherwise stance feet decide.
    """
    pos, rot = fk.forward_kinematics_np(local_rot, root)
    low = geom_lowest(pos, rot)
    if target_height is not None:
        floor, n_contact = low[:, FOOT_INDEX].min(axis=1) - target_height, -1
        warnings: list[str] = []
    else:
        floor, n_contact = floor_height(low[:, FOOT_INDEX], pos[:, FOOT_INDEX, :2], fps, cfg)
        warnings = [] if n_contact else ["no foot contact found; the floor is a low percentile of the foot heights"]
    out = root.copy()
    out[:, 2] -= floor
    others = [j for j in range(len(smpl.BODY_NAMES)) if j not in FOOT_INDEX]
    below = np.maximum(cfg.min_body_height - (low[:, others].min(axis=1) - floor),
                       -cfg.max_foot_penetration - (low[:, FOOT_INDEX].min(axis=1) - floor))
    w = max(1, int(round(0.1 * fps)))
    lift = _box(_running(np.maximum(0.0, below), w, np.max), w)  # smooth and (nearly) above the need
    out[:, 2] += lift
    info = {"contact_frames": n_contact, "floor_drift_m": round(float(floor.max() - floor.min()), 4),
            "lifted_frames": int(np.sum(lift > 1e-4))}
    return out, info, warnings


def face_plus_x(local_rot: np.ndarray, root: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn a clip about z so frame 0 faces +x and shift it so frame 0's pelvis is above the origin."""
    q = torch.from_numpy(np.asarray(local_rot, dtype=np.float64))
    yaw = heading_angle(q[0, 0])
    turn = quat_about_axis(-yaw, 2)
    out_q = q.clone()
    out_q[:, 0] = quat_mul(turn.expand(len(q), 4), q[:, 0])
    c, s = float(torch.cos(yaw)), float(torch.sin(yaw))
    rz = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # rotation by -yaw
    out_p = root @ rz.T
    out_p[:, :2] -= out_p[0, :2]
    return out_q.numpy(), out_p
