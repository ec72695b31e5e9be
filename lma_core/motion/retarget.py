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

Root motion: SMPL's hip centre follows the source's, scaled by SMPL leg length / source leg
length; then :mod:`lma_core.motion.floor` puts the feet on the floor where they stand still.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from lma_core.errors import InputFileError
from lma_core.motion import axes
from lma_core.motion.alignment import SMPL_INDEX, SMPL_PARENTS, SMPL_REST, UPPER, RestAligner, leg_length, unit
from lma_core.motion.clip import SmplClip, continuous_quats
from lma_core.motion.joint_maps import JointMap
from lma_core.motion.floor import FloorConfig, face_plus_x, place_on_floor
from lma_core.motion.source import SourceMotion
from lma_core.skeleton import smpl
from lma_core.skeleton.rotations import matrix_to_quat


@dataclass(frozen=True, kw_only=True)
class RetargetConfig:
    """How a source clip becomes an SMPL clip."""

    scale_to_smpl: bool = True
    """Scale root motion by SMPL leg length / source leg length (False: keep the source's metres)."""
    floor: FloorConfig = FloorConfig()
    """Floor placement and facing (shared with the SMPL-file importers)."""
    use_source_floor: bool = True
    """When the format knows its feet and floor (DeepMimic), keep the source's foot heights exactly."""
    rest_tolerance_deg: float = 60.0
    """A rest pose whose legs or spine deviate more than this from SMPL's is not a usable T-pose."""
    upright_rest_deg: float = 30.0
    """A rest pose whose spine is within this of the world up counts as standing upright."""
    twist_frames: int = 240
    """Frames (evenly spread) used to estimate bone twists when the rest pose is unusable."""
    twist_steps: int = 72
    """Coarse grid of twist angles tried per joint over a full turn (then refined 10x around the best)."""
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
    def _source_sole_height(self) -> np.ndarray | None:
        """(F,) scaled height of the source's lowest foot point above its floor, if the format knows both."""
        if not self.src.foot_points or self.src.floor is None or not self.cfg.use_source_floor:
            return None
        z = []
        for i, pts in self.src.foot_points.items():
            world = self.Ps[:, i, None, :] + np.einsum("fab,kb->fka", self.Gs[:, i], pts)
            z.append((world @ self.C.T)[..., 2].min(axis=1))
        return self.s * (np.min(z, axis=0) - self.src.floor)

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
        # Place SMPL's hip centre on the source's (scaled): pelvis joints sit at different heights
        # above the hips in different rigs (SMPL's 9 cm, cgspeed's and DeepMimic's none).
        hips_src = 0.5 * (self.Ps[:, self.S["left_hip"]] + self.Ps[:, self.S["right_hip"]])
        hip_offset = 0.5 * (SMPL_REST[SMPL_INDEX["left_hip"]] + SMPL_REST[SMPL_INDEX["right_hip"]])
        root = self.s * (hips_src @ self.C.T) - glob[:, 0] @ hip_offset
        q_smpl = matrix_to_quat(torch.from_numpy(local)).numpy()
        q_body = continuous_quats(q_smpl[:, list(smpl.BODY_TO_SMPL)])
        if self.cfg.floor.canonical_start:
            q_body, root = face_plus_x(q_body, root)
        root, info, warns = place_on_floor(q_body, root, self.src.fps, self.cfg.floor, self._source_sole_height())
        self.meta.update(info)
        self.warnings += warns
        return SmplClip(name=self.src.name, fps=self.src.fps, local_rot=q_body, root_pos=root,
                        source=self.src.path, warnings=tuple(self.warnings), meta=self.meta)


def retarget(src: SourceMotion, jmap: JointMap, cfg: RetargetConfig | None = None, *,
             units: str | float | None = None, up_axis: str | None = None) -> SmplClip:
    """Retarget a source clip onto the neutral SMPL skeleton (see the module docstring)."""
    return _Retarget(src, jmap, cfg or RetargetConfig(), units, up_axis).run()
