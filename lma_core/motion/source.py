"""A motion on its own skeleton, as a file describes it: what every non-SMPL importer produces.

BVH and DeepMimic clips arrive on skeletons of any shape and size, in their own world axes and
units. ``SourceMotion`` keeps them exactly so (rotation matrices per joint and frame, offsets in
file units) and :mod:`lma_core.motion.retarget` turns one into an SMPL clip. Keeping the raw form
separate lets the retargeter look at the whole clip (rest pose, up axis, floor) at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lma_core.errors import InputFileError

MIN_FPS = 1.0
"""Slowest frame rate accepted from a file (frames per second); below it the header is corrupt."""

MAX_FPS = 1000.0
"""Fastest frame rate accepted from a file; mocap tops out near 480 Hz."""


@dataclass(frozen=True, kw_only=True, eq=False)
class SourceMotion:
    """A clip on the file's own skeleton: tree, rest offsets and per-frame local transforms."""

    name: str
    """Clip name (the file stem unless the format names it)."""
    path: str
    """File it came from (for error messages and the library's metadata)."""
    fmt: str
    """Format tag: 'bvh', 'deepmimic', ..."""
    joint_names: tuple[str, ...]
    """Joint names, parents before children."""
    parents: tuple[int, ...]
    """Parent index per joint, -1 for the root(s)."""
    offsets: np.ndarray
    """(J, 3) rest translation of each joint in its parent's frame, file units."""
    local_rot: np.ndarray
    """(F, J, 3, 3) rotation of each joint relative to its parent, per frame."""
    local_pos: np.ndarray
    """(F, J, 3) translation of each joint in its parent's frame per frame (offset + position channels)."""
    fps: float
    """Frames per second of the file."""
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    """Extra leaf points per joint (J index -> local offset), e.g. BVH End Sites: give leaf bones a direction."""
    rest_local_rot: np.ndarray | None = None
    """(J, 3, 3) local rotations of the rest pose; None = identity (the BVH zero pose)."""
    up_axis: str | None = None
    """World up axis if the format fixes it ('+y', '+z', ...); None = detect from the motion."""
    unit_scale: float | None = None
    """Metres per file unit if the format fixes it; None = detect from the skeleton's size."""
    foot_points: dict[int, np.ndarray] = field(default_factory=dict)
    """Joint index -> (k, 3) local points bounding that foot's sole, when the format knows its feet."""
    floor: float | None = None
    """Height of the floor along the up axis (file units) when the format fixes it; None = find it."""
    warnings: tuple[str, ...] = ()
    """Non-fatal problems found while reading."""

    def __post_init__(self) -> None:
        j = len(self.joint_names)
        f = self.local_rot.shape[0] if self.local_rot.ndim == 4 else -1
        if len(self.parents) != j or any(p >= i for i, p in enumerate(self.parents)):
            raise InputFileError(self.path, "joint tree is not ordered parents-first")
        if self.offsets.shape != (j, 3) or self.local_rot.shape != (f, j, 3, 3) or self.local_pos.shape != (f, j, 3):
            raise InputFileError(self.path, f"inconsistent array shapes for {j} joints")
        if f < 1:
            raise InputFileError(self.path, "clip has no frames")
        if not (MIN_FPS <= self.fps <= MAX_FPS):
            raise InputFileError(self.path, f"frame rate {self.fps:g} fps is outside [{MIN_FPS:g}, {MAX_FPS:g}]")

    @property
    def num_frames(self) -> int:
        """Number of frames."""
        return int(self.local_rot.shape[0])

    def index(self, name: str) -> int:
        """Index of a joint by exact name (KeyError if absent)."""
        return self.joint_names.index(name)

    def rest_rotations(self) -> np.ndarray:
        """(J, 3, 3) rest-pose local rotations (identity unless the format says otherwise)."""
        if self.rest_local_rot is None:
            return np.broadcast_to(np.eye(3), (len(self.joint_names), 3, 3)).copy()
        return self.rest_local_rot

    def global_transforms(self, frames: slice | np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (F, J, 3, 3) and positions (F, J, 3) of every joint, file units."""
        lr = self.local_rot if frames is None else self.local_rot[frames]
        lp = self.local_pos if frames is None else self.local_pos[frames]
        return tree_fk(lr, lp, self.parents)

    def rest_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (J, 3, 3) and positions (J, 3) of the rest pose with the root at the origin."""
        rot, pos = tree_fk(self.rest_rotations()[None], self.offsets[None], self.parents)
        return rot[0], pos[0] - pos[0, 0]


def tree_fk(local_rot: np.ndarray, local_pos: np.ndarray, parents: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics for any tree: G_j = G_p L_j, p_j = p_p + G_p t_j (roots use L, t as world)."""
    g_rot = np.empty_like(local_rot)
    g_pos = np.empty_like(local_pos)
    for j, p in enumerate(parents):
        if p < 0:
            g_rot[:, j] = local_rot[:, j]
            g_pos[:, j] = local_pos[:, j]
        else:
            g_rot[:, j] = g_rot[:, p] @ local_rot[:, j]
            g_pos[:, j] = g_pos[:, p] + np.einsum("fab,fb->fa", g_rot[:, p], local_pos[:, j])
    return g_rot, g_pos


def check_finite(path: str | Path, what: str, a: np.ndarray) -> None:
    """Raise InputFileError naming the first frame with a NaN or infinite value."""
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise InputFileError(path, f"{what} has a NaN or infinite value (first at index {tuple(int(i) for i in idx)})")
