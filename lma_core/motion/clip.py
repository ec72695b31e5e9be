"""An SMPL clip: what every importer hands to the motion library.

Local rotations are in body order (``lma_core.skeleton.smpl.BODY_NAMES``), w-first, relative to
the parent and expressed in the simulation's Z-up axes, so identity everywhere is the humanoid's
rest pose (standing, facing +x). ``root_pos`` is the pelvis joint's world position in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lma_core.errors import InputFileError
from lma_core.motion.source import MAX_FPS, MIN_FPS

NUM_BODIES = 24


@dataclass(frozen=True, kw_only=True, eq=False)
class SmplClip:
    """A clip on the SMPL skeleton in the project's conventions (see module docstring)."""

    name: str
    """Unique clip name inside a library."""
    fps: float
    """Frames per second."""
    local_rot: np.ndarray
    """(F, 24, 4) local rotations, body order, w-first, Z-up axes; [:, 0] is the pelvis's world rotation."""
    root_pos: np.ndarray
    """(F, 3) pelvis joint position in the world, metres, Z-up, floor at z = 0."""
    source: str = ""
    """File the clip came from."""
    warnings: tuple[str, ...] = ()
    """Non-fatal problems met while importing or retargeting."""
    meta: dict[str, Any] = field(default_factory=dict)
    """JSON-able facts: format, joint map, units, up axis, scale, flags (e.g. 'unphysical')."""

    def __post_init__(self) -> None:
        f = self.local_rot.shape[0] if self.local_rot.ndim == 3 else -1
        if self.local_rot.shape != (f, NUM_BODIES, 4) or self.root_pos.shape != (f, 3):
            raise InputFileError(self.source or self.name, f"clip arrays have shapes {self.local_rot.shape} and "
                                                           f"{self.root_pos.shape}, expected (F, 24, 4) and (F, 3)")
        if f < 1:
            raise InputFileError(self.source or self.name, "clip has no frames")
        if not (MIN_FPS <= self.fps <= MAX_FPS):
            raise InputFileError(self.source or self.name, f"frame rate {self.fps:g} is outside [{MIN_FPS:g}, {MAX_FPS:g}]")
        for what, a in (("rotations", self.local_rot), ("root positions", self.root_pos)):
            if not np.all(np.isfinite(a)):
                raise InputFileError(self.source or self.name, f"clip {what} contain NaN or infinite values")
        norms = np.linalg.norm(self.local_rot, axis=-1)
        if np.any(np.abs(norms - 1.0) > 1e-3):
            raise InputFileError(self.source or self.name, "clip rotations are not unit quaternions")

    @property
    def num_frames(self) -> int:
        """Number of frames."""
        return int(self.local_rot.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps


def continuous_quats(q: np.ndarray) -> np.ndarray:
    """Flip signs along time (axis 0) so consecutive quaternions lie in the same hemisphere."""
    q = np.array(q, dtype=np.float64, copy=True)
    if q.shape[0] < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q[1:] *= flips[..., None]
    return q


def snap_fps(fps: float) -> float:
    """Round frame rates that files store inexactly (1/0.016667 = 59.9988 -> 60); 29.97 stays 29.97."""
    r = round(fps)
    return float(r) if r > 0 and abs(fps - r) <= 2e-4 * r else float(fps)
