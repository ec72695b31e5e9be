"""Plausibility numbers for a retargeted clip: feet on the floor, bone lengths, joint speeds.

The importer prints them per clip and the tests assert them on the CMU clips, so a retargeting
regression shows up as numbers, not as a strange-looking animation found weeks later.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lma_core.motion.clip import SmplClip
from lma_core.skeleton import fk, smpl

FOOT_BODIES = ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")
"""Bodies whose joints stand for the soles."""


def sole_offsets() -> np.ndarray:
    """Height of each foot joint above its foot's lowest joint in the rest pose (ankle ~5 cm, toe 0)."""
    rest = fk.rest_joint_positions()
    idx = [smpl.BODY_NAMES.index(b) for b in FOOT_BODIES]
    z = rest[idx, 2]
    return np.array([z[0] - min(z[0], z[1]), z[1] - min(z[0], z[1]), z[2] - min(z[2], z[3]), z[3] - min(z[2], z[3])])


def lowest_sole_height(body_pos: np.ndarray) -> np.ndarray:
    """(F,) height above z = 0 of the lowest sole point, from (F, 24, 3) body positions."""
    idx = [smpl.BODY_NAMES.index(b) for b in FOOT_BODIES]
    return np.min(body_pos[:, idx, 2] - sole_offsets(), axis=1)


@dataclass(frozen=True)
class ClipQuality:
    """Per-clip plausibility summary (all metres / seconds)."""

    foot_on_floor_frac: float
    """Fraction of frames whose lowest sole point is within ``floor_tol`` of the floor."""
    median_lowest_sole: float
    """Median height of the lowest sole point (0 = standing on the floor)."""
    min_lowest_sole: float
    """Deepest floor penetration (negative) or lowest hover."""
    max_bone_length_error: float
    """Largest |bone length - neutral SMPL bone length| over frames and bones."""
    max_joint_speed: float
    """Fastest joint speed over the clip, m/s (finite differences)."""
    max_speed_ratio: float
    """Largest frame-to-frame jump relative to the joint's own 99th-percentile speed: spikes stand out."""

    def as_dict(self) -> dict[str, float]:
        """JSON-ready numbers."""
        return {k: round(float(v), 4) for k, v in self.__dict__.items()}


def clip_quality(clip: SmplClip, floor_tol: float = 0.03) -> ClipQuality:
    """Measure a clip on the neutral skeleton."""
    pos, _ = fk.forward_kinematics_np(clip.local_rot, clip.root_pos)
    h = lowest_sole_height(pos)
    bones = np.linalg.norm(pos[:, 1:] - pos[:, list(smpl.BODY_PARENTS[1:])], axis=-1)
    ref = np.linalg.norm(smpl.NEUTRAL_OFFSETS_ZUP_BODY[1:], axis=-1)
    if clip.num_frames > 1:
        speed = np.linalg.norm(np.diff(pos, axis=0), axis=-1) * clip.fps
        p99 = np.maximum(np.percentile(speed, 99, axis=0), 0.5)
        ratio = float((speed / p99).max())
        vmax = float(speed.max())
    else:
        ratio, vmax = 0.0, 0.0
    return ClipQuality(
        foot_on_floor_frac=float(np.mean(np.abs(h) <= floor_tol)), median_lowest_sole=float(np.median(h)),
        min_lowest_sole=float(h.min()), max_bone_length_error=float(np.abs(bones - ref).max()),
        max_joint_speed=vmax, max_speed_ratio=ratio,
    )
