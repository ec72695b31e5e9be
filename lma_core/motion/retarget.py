"""Retarget a :class:`SourceMotion` on any skeleton to the neutral SMPL skeleton.

Rotation transfer with per-joint rest alignment. For each mapped SMPL joint j with source joint
S(j) the SMPL world rotation is ``G_j(t) = C Gs_S(j)(t) A_j``: C turns the source world Z-up, A_j
is constant. A_j is found from a rest pose in which both skeletons are compared: in the
source's rest pose, the SMPL joint frame that would put SMPL's bone j -> child along the
source's bone (and keep a body axis fixed, for the twist) is ``X_j``; then ``A_j = R0_S(j)^T X_j``.
A source in the SMPL T-pose gives A_j = R0^T, so its rest maps to identity locals.

Some rigs (the Character Creator clips) export a zero pose that is no pose at all: every bone
points along its parent's +Y. There the bone direction still fixes A_j up to a twist about the
bone, and the twist is chosen to make the joint's SMPL local rotation smallest on average over
the clip (the mocap actor stands mostly near a neutral pose). Which path ran is in the warnings.

Root motion: horizontal displacement scales by SMPL leg length / source leg length; the height
is set per frame so that SMPL's lowest sole point is as high above the floor as the source's
(scaled), which puts the feet on the floor without flattening jumps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from lma_core.errors import InputFileError
from lma_core.motion import axes
from lma_core.motion.alignment import (SMPL_INDEX, SMPL_PARENTS, SMPL_REST, UPPER, RestAligner, axis_rot,
                                       leg_length, unit)
from lma_core.motion.clip import SmplClip, continuous_quats
from lma_core.motion.joint_maps import JointMap
from lma_core.motion.quality import FOOT_BODIES, sole_offsets
from lma_core.motion.source import SourceMotion
from lma_core.skeleton import fk, smpl
from lma_core.skeleton.rotations import matrix_to_quat


@dataclass(frozen=True, kw_only=True)
class RetargetConfig:
    """How a source clip becomes an SMPL clip."""

    scale_to_smpl: bool = True
    """Scale root motion by SMPL leg length / source leg length (False: keep the source's metres)."""
    floor_follows_contacts: bool = True
    """Let the floor follow the stance feet (mocap floors drift); False: one constant floor per clip."""
    contact_speed: float = 0.25
    """A foot point moving slower than this over the ground (m/s) is standing on the floor."""
    contact_height: float = 0.04
    """...and is at most this much (m) above the lowest foot height nearby in time."""
    contact_smooth_s: float = 0.05
    """Foot positions are box-smoothed over this many seconds before measuring their speed."""
    floor_window_s: float = 0.5
    """The floor height is a running median of contact heights over this window (seconds)."""
    floor_percentile: float = 2.0
    """Constant-floor fallback: this percentile of the per-frame lowest sole height."""
    canonical_start: bool = True
    """Rotate about z and shift so the first frame faces +x with the pelvis above the origin."""
    rest_tolerance_deg: float = 60.0
    """A rest pose whose legs or spine deviate more than this from SMPL's is not a usable T-pose."""
    twist_frames: int = 240
    """Frames (evenly spread) used to estimate bone twists when the rest pose is unusable."""
    twist_steps: int = 360
    """Candidate twist angles tried per joint (a full turn)."""
    max_joint_speed: float = 25.0
    """A source joint faster than this (m/s, scaled) is a glitch: trimmed at the clip ends, warned inside."""
    max_trim_fraction: float = 0.05
    """At most this fraction of frames is trimmed from each end as glitches."""


class _Retarget:
    """One retargeting run; holds the intermediate quantities its steps share."""

    def __init__(self, src: SourceMotion, jmap: JointMap, cfg: RetargetConfig,
                 units: str | float | None, up_axis: str | None):
        self.src, self.jmap, self.cfg = src, jmap, cfg
        jmap.check_against(src.joint_names, src.path)
        self.S = {j: src.index(n) for j, n in jmap.joints.items()}
        self.warnings: list[str] = list(src.warnings)
        self.meta: dict = {"format": src.fmt, "joint_map": jmap.name, "source_fps": src.fps,
                           "source_frames": src.num_frames}
        self.R0, self.P0 = src.rest_transforms()
        self.Gs, self.Ps = src.global_transforms()
        self.top = next(u for u in UPPER if u in self.S)
        self._scale(units if units is not None else (jmap.units if jmap.units is not None else src.unit_scale))
        self._trim_glitches()
        self._up(up_axis or jmap.up_axis or src.up_axis)

    def _scale(self, units) -> None:
        src_leg = leg_length({j: self.P0[i] for j, i in self.S.items()})
        smpl_leg = leg_length({j: SMPL_REST[SMPL_INDEX[j]] for j in smpl.SMPL_JOINTS})
        if not src_leg > 0:
            raise InputFileError(self.src.path, "the mapped legs have zero length in the rest pose")
        if units is None:
            name, mpu = axes.snap_units(smpl_leg / src_leg)
            if name is None:
                self.warnings.append(f"units not recognised (about {mpu:.4g} m per unit from the leg length); "
                                     "give --units to be exact")
            self.meta["units"] = name or mpu
        else:
            try:
                mpu = axes.parse_units(units)
            except ValueError as e:
                raise InputFileError(self.src.path, str(e)) from None
            self.meta["units"] = units
        self.mpu = mpu
        self.meta["source_leg_m"] = src_leg * mpu
        self.s = smpl_leg / src_leg if self.cfg.scale_to_smpl else mpu
        self.meta["scale"] = self.s

    def _trim_glitches(self) -> None:
        """Drop leading/trailing frames that jump (CMU files often start with a calibration pose)."""
        mapped = list(self.S.values())
        speed = np.linalg.norm(np.diff(self.Ps[:, mapped], axis=0), axis=-1).max(axis=1) * self.src.fps * self.s
        bad = speed > self.cfg.max_joint_speed
        n = len(self.Ps)
        limit = max(1, int(self.cfg.max_trim_fraction * n))
        first = int(np.argmin(bad)) if bad.any() else 0
        last = n - 1 - (int(np.argmin(bad[::-1])) if bad.any() else 0)
        if not bad.any() or first > limit or n - 1 - last > limit or first >= last:
            first, last = 0, n - 1
        if first or last < n - 1:
            self.warnings.append(f"dropped {first} leading and {n - 1 - last} trailing frames that jump "
                                 f"faster than {self.cfg.max_joint_speed:g} m/s")
            self.Gs, self.Ps = self.Gs[first:last + 1], self.Ps[first:last + 1]
        interior = bad[first:last]
        if interior.any():
            self.warnings.append(f"{int(interior.sum())} frame steps jump faster than {self.cfg.max_joint_speed:g} m/s "
                                 f"(first at frame {first + int(np.argmax(interior))})")
        self.meta["trimmed_frames"] = [first, n - 1 - last]

    def _up(self, up: str | None) -> None:
        if up is None:
            v = unit(self.Ps[:, self.S[self.top]] - self.Ps[:, self.S["pelvis"]]).mean(0)
            k = int(np.argmax(np.abs(v)))
            if abs(v[k]) < 0.5:
                up = "+y"
                self.warnings.append("could not detect the up axis (the body is rarely upright); assumed +y")
            else:
                up = axes.axis_name(k, float(np.sign(v[k])))
        try:
            self.C = axes.up_to_zup_matrix(up)
        except ValueError as e:
            raise InputFileError(self.src.path, str(e)) from None
        self.meta["up_axis"] = up

    # -- motion -----------------------------------------------------------------------------
    def run(self) -> SmplClip:
        aligner = RestAligner(self.src, self.S, self.Gs, self.Ps, self.C, self.s, self.cfg)
        A = aligner.align()
        self.warnings += aligner.warnings
        self.meta.update(aligner.meta)
        F = len(self.Gs)
        glob = np.empty((F, 24, 3, 3))
        for j, name in enumerate(smpl.SMPL_JOINTS):
            if name in A:
                glob[:, j] = self.C @ self.Gs[:, self.S[name]] @ A[name]
            else:
                glob[:, j] = glob[:, SMPL_PARENTS[j]]
        local = glob.copy()
        for j in range(1, 24):
            local[:, j] = np.swapaxes(glob[:, SMPL_PARENTS[j]], -1, -2) @ glob[:, j]
        root = self.s * (self.Ps[:, self.S["pelvis"]] @ self.C.T)
        if self.cfg.canonical_start:
            fwd = glob[0, 0, :, 0]
            yaw = math.atan2(fwd[1], fwd[0])
            rz = axis_rot(np.array([0.0, 0.0, 1.0]), np.array([-yaw]))[0]
            local[:, 0] = rz @ local[:, 0]
            root = root @ rz.T
            root[:, :2] -= root[0, :2]
        q_smpl = matrix_to_quat(torch.from_numpy(local)).numpy()
        q_body = continuous_quats(q_smpl[:, list(smpl.BODY_TO_SMPL)])
        root = self._floor(q_body, root)
        return SmplClip(name=self.src.name, fps=self.src.fps, local_rot=q_body, root_pos=root,
                        source=self.src.path, warnings=tuple(self.warnings), meta=self.meta)

    def _floor(self, q_body: np.ndarray, root: np.ndarray) -> np.ndarray:
        """Shift the pelvis height per frame so SMPL's feet stand on the floor where they rest.

        The scaled source root height is a first guess; SMPL's own feet (from FK) then show where
        the floor is under every stance (see :func:`floor_height`), whatever the source rig's
        feet look like. Between stances (flights, jumps) the floor is interpolated.
        """
        pos, _ = fk.forward_kinematics_np(q_body, root)
        idx = [smpl.BODY_NAMES.index(b) for b in FOOT_BODIES]
        h_pts = pos[:, idx, 2] - sole_offsets()
        floor, n_contact = floor_height(h_pts, pos[:, idx, :2], self.src.fps, self.cfg)
        if n_contact == 0:
            self.warnings.append("no foot contact found; the floor is a low percentile of the foot heights")
        out = root.copy()
        out[:, 2] -= floor
        self.meta["contact_frames"] = n_contact
        self.meta["floor_drift_m"] = round(float(floor.max() - floor.min()), 4)
        return out


def floor_height(h_pts: np.ndarray, xy_pts: np.ndarray, fps: float, cfg: RetargetConfig) -> tuple[np.ndarray, int]:
    """Per-frame floor height under a clip: where the lowest foot point stands still, the floor is there.

    ``h_pts (F, K)`` sole heights of the foot points, ``xy_pts (F, K, 2)`` their ground positions.
    A frame is a contact frame when its lowest point moves slower than ``cfg.contact_speed`` and
    is within ``cfg.contact_height`` of the lowest height in the surrounding window; the
    floor follows those frames' heights (a running median over ``cfg.floor_window_s``), is
    interpolated across flights and held at the ends. Mocap floors drift by centimetres, and a
    constant floor would leave stance feet hovering or sinking. Without contacts (or with
    ``cfg.floor_follows_contacts`` off) it is a low percentile of the lowest-point height.
    """
    F = h_pts.shape[0]
    low = h_pts.min(axis=1)
    k = h_pts.argmin(axis=1)
    if F < 3 or not cfg.floor_follows_contacts:
        return np.full(F, np.percentile(low, cfg.floor_percentile)), 0
    half = max(1, int(round(cfg.contact_smooth_s * fps / 2)))
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    xy = np.stack([np.convolve(np.pad(xy_pts[:, j, c], half, mode="edge"), kernel, mode="valid")
                   for j in range(xy_pts.shape[1]) for c in range(2)], axis=1).reshape(F, -1, 2)
    vel = np.linalg.norm(np.gradient(xy, axis=0), axis=-1) * fps  # (F, K)
    w = max(1, int(round(cfg.floor_window_s * fps / 2)))
    padded = np.pad(low, w, mode="edge")
    running_min = np.lib.stride_tricks.sliding_window_view(padded, 2 * w + 1).min(axis=1)
    contact = np.flatnonzero((vel[np.arange(F), k] < cfg.contact_speed) & (low - running_min < cfg.contact_height))
    if len(contact) == 0:
        return np.full(F, np.percentile(low, cfg.floor_percentile)), 0
    samples = low[contact]
    lo_idx = np.searchsorted(contact, contact - w, side="left")
    hi_idx = np.searchsorted(contact, contact + w, side="right")
    smooth = np.array([np.median(samples[a:b]) for a, b in zip(lo_idx, hi_idx)])
    return np.interp(np.arange(F), contact, smooth), len(contact)


def retarget(src: SourceMotion, jmap: JointMap, cfg: RetargetConfig | None = None, *,
             units: str | float | None = None, up_axis: str | None = None) -> SmplClip:
    """Retarget a source clip onto the neutral SMPL skeleton (see the module docstring)."""
    return _Retarget(src, jmap, cfg or RetargetConfig(), units, up_axis).run()
