"""Plausibility numbers for a retargeted clip: feet on the floor, bone lengths, joint speeds.

The importer prints them per clip and the tests assert them on the CMU clips, so a retargeting
regression shows up as numbers, not as a strange-looking animation found weeks later.
"""

from __future__ import annotations

from dataclasses import dataclass

import functools

import numpy as np

from lma_core.motion.clip import SmplClip
from lma_core.skeleton import fk, smpl

FOOT_BODIES = ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")
"""Bodies that stand on the floor."""
FOOT_INDEX = [smpl.BODY_NAMES.index(b) for b in FOOT_BODIES]


@functools.lru_cache(maxsize=1)
def _geom_points() -> tuple[np.ndarray, np.ndarray]:
    """Per body, 8 points (body frame) and radii whose lowest point bounds the collision geom.

    From the simulated humanoid itself (:func:`lma_core.sim.humanoid.body_geom_shapes`, neutral
    shape): box corners with radius 0, capsule end points (repeated) with the capsule radius. So
    "on the floor" here means what it means to the physics: a geom touching z = 0.
    """
    from lma_core.sim.humanoid import body_geom_shapes

    pts = np.zeros((len(smpl.BODY_NAMES), 8, 3))
    rad = np.zeros((len(smpl.BODY_NAMES), 8))
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    for i, name in enumerate(smpl.BODY_NAMES):
        shape = body_geom_shapes()[name]
        if shape[0] == "box":
            pts[i] = shape[1] + signs * shape[2]
        else:
            pts[i] = np.repeat(np.stack([shape[2], shape[3]]), 4, axis=0)
            rad[i] = shape[1]
    return pts, rad


def geom_lowest(body_pos: np.ndarray, body_rot: np.ndarray) -> np.ndarray:
    """(F, 24) height of each body's lowest collision-geom point, from FK positions and w-first rotations."""
    pts, rad = _geom_points()
    w, x, y, z = np.moveaxis(body_rot, -1, 0)
    # third row of each rotation matrix: world z of the body axes
    row = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    return body_pos[..., 2] + np.min(np.einsum("fjc,jkc->fjk", row, pts) - rad, axis=-1)


def lowest_sole_height(body_pos: np.ndarray, body_rot: np.ndarray) -> np.ndarray:
    """(F,) height above z = 0 of the lowest point of the feet."""
    return geom_lowest(body_pos, body_rot)[:, FOOT_INDEX].min(axis=1)


@dataclass(frozen=True)
class ClipQuality:
    """Per-clip plausibility summary (all metres / seconds)."""

    foot_on_floor_frac: float
    """Fraction of frames whose lowest foot point (collision geom) is within ``floor_tol`` of the floor."""
    median_lowest_sole: float
    """Median height of the lowest foot point (0 = standing on the floor)."""
    min_lowest_sole: float
    """Deepest floor penetration (negative) or lowest hover."""
    max_bone_length_error: float
    """Largest |bone length - neutral SMPL bone length| over frames and bones."""
    max_joint_speed: float
    """Fastest joint speed over the clip, m/s (finite differences)."""
    max_speed_ratio: float
    """Largest frame-to-frame jump relative to the joint's own 99th-percentile speed: spikes stand out."""
    max_body_turn_rate: float
    """Fastest body rotation over the clip, rad/s (frame-to-frame angle of the world rotations)."""

    def as_dict(self) -> dict[str, float]:
        """JSON-ready numbers."""
        return {k: round(float(v), 4) for k, v in self.__dict__.items()}


def clip_quality(clip: SmplClip, floor_tol: float = 0.03) -> ClipQuality:
    """Measure a clip on the neutral skeleton."""
    pos, rot = fk.forward_kinematics_np(clip.local_rot, clip.root_pos)
    h = lowest_sole_height(pos, rot)
    bones = np.linalg.norm(pos[:, 1:] - pos[:, list(smpl.BODY_PARENTS[1:])], axis=-1)
    ref = np.linalg.norm(smpl.NEUTRAL_OFFSETS_ZUP_BODY[1:], axis=-1)
    if clip.num_frames > 1:
        speed = np.linalg.norm(np.diff(pos, axis=0), axis=-1) * clip.fps
        p99 = np.maximum(np.percentile(speed, 99, axis=0), 0.5)
        ratio = float((speed / p99).max())
        vmax = float(speed.max())
        dots = np.clip(np.abs(np.sum(rot[1:] * rot[:-1], axis=-1)), 0.0, 1.0)
        turn = float((2 * np.arccos(dots)).max() * clip.fps)
    else:
        ratio, vmax, turn = 0.0, 0.0, 0.0
    return ClipQuality(
        foot_on_floor_frac=float(np.mean(np.abs(h) <= floor_tol)), median_lowest_sole=float(np.median(h)),
        min_lowest_sole=float(h.min()), max_bone_length_error=float(np.abs(bones - ref).max()),
        max_joint_speed=vmax, max_speed_ratio=ratio, max_body_turn_rate=turn,
    )
