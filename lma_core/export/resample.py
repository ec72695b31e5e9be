"""Rally motion at the frame rate an exporter asks for (24, 25, 30, 60 fps, ...).

The Rally is recorded at the 30 Hz control rate. Exporters sample it at ``t_k = k / fps`` for
every ``t_k`` inside the recording: positions are interpolated linearly, rotations by slerp of
the *local* joint rotations (so the skeleton stays rigid); frames that fall exactly on a
recorded frame are copied bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from lma_core.errors import LmaError
from lma_core.skeleton.rotations import quat_slerp

if TYPE_CHECKING:
    from lma_core.rally.format import Rally

MIN_FPS, MAX_FPS = 1.0, 240.0
"""Export frame rates outside this range are refused (a typo rather than a wish)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class Motion:
    """The time-varying part of a Rally on an export time grid (shapes as in the Rally, T' frames)."""

    fps: float
    """Frames per second of this grid."""
    times: np.ndarray
    """(T',) seconds of each frame from the start of the rally."""
    root_pos: np.ndarray
    local_quat: np.ndarray
    ball_pos: np.ndarray
    ball_quat: np.ndarray
    racket_pos: np.ndarray
    racket_quat: np.ndarray

    @property
    def num_frames(self) -> int:
        """T', the number of frames on this grid."""
        return int(self.times.shape[0])


def sample_points(num_frames: int, src_fps: float, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, i0, frac): each output frame lies ``frac`` of the way from source frame i0 to i0+1."""
    if not (MIN_FPS <= fps <= MAX_FPS):
        raise LmaError(f"export fps must lie in [{MIN_FPS:g}, {MAX_FPS:g}], found {fps:g}")
    duration = (num_frames - 1) / src_fps
    n = int(np.floor(duration * fps + 1e-9)) + 1
    times = np.arange(n) / fps
    src = times * src_fps
    i0 = np.floor(src + 1e-9).astype(np.int64)
    frac = src - i0
    frac[np.abs(frac) < 1e-9] = 0.0
    i0 = np.minimum(i0, num_frames - 1)
    frac[i0 == num_frames - 1] = 0.0
    return times, i0, frac


def _lerp(a: np.ndarray, i0: np.ndarray, frac: np.ndarray) -> np.ndarray:
    i1 = np.minimum(i0 + 1, a.shape[0] - 1)
    f = frac.reshape(-1, *([1] * (a.ndim - 1)))
    out = a[i0] * (1.0 - f) + a[i1] * f
    exact = frac == 0.0
    out[exact] = a[i0[exact]]
    return out


def _slerp(q: np.ndarray, i0: np.ndarray, frac: np.ndarray) -> np.ndarray:
    i1 = np.minimum(i0 + 1, q.shape[0] - 1)
    f = torch.from_numpy(frac.reshape(-1, *([1] * (q.ndim - 1))).copy())
    out = quat_slerp(torch.from_numpy(q[i0]), torch.from_numpy(q[i1]), f).numpy()
    exact = frac == 0.0
    out[exact] = q[i0[exact]]
    return out


def resample(rally: "Rally", fps: float | None = None) -> Motion:
    """The Rally's motion sampled at ``fps`` (default: its own rate, an exact copy)."""
    fps = float(rally.fps if fps is None else fps)
    times, i0, frac = sample_points(rally.num_frames, rally.fps, fps)
    return Motion(
        fps=fps, times=times,
        root_pos=_lerp(rally.root_pos, i0, frac), local_quat=_slerp(rally.local_quat, i0, frac),
        ball_pos=_lerp(rally.ball_pos, i0, frac), ball_quat=_slerp(rally.ball_quat, i0, frac),
        racket_pos=_lerp(rally.racket_pos, i0, frac), racket_quat=_slerp(rally.racket_quat, i0, frac),
    )
