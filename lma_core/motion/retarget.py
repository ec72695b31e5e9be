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
from lma_core.motion.source import SourceMotion, tree_fk
from lma_core.skeleton import smpl
from lma_core.skeleton.rotations import matrix_to_quat, quat_slerp, quat_to_matrix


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
    max_joint_turn_rate: float = 40.0
    """A local rotation turning faster than this (rad/s) and back within ``max_flip_s`` is a glitch."""
    max_flip_s: float = 0.25
    """Longest rotation flip (s) that is repaired; longer ones are taken as real motion."""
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
        keep = self._trim_glitches()
        local, n_fixed = repair_rotation_spikes(src.local_rot[keep], src.fps, cfg.max_joint_turn_rate, cfg.max_flip_s)
        if n_fixed:
            self.warnings.append(f"repaired {n_fixed} rotation flip(s) (a joint turning faster than "
                                 f"{cfg.max_joint_turn_rate:g} rad/s and back within {cfg.max_flip_s:g} s)")
            self.Gs, self.Ps = tree_fk(local, src.local_pos[keep], src.parents)
        self.meta["repaired_rotation_spikes"] = n_fixed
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

    def _trim_glitches(self) -> slice:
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
        return slice(first, last + 1)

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


def repair_rotation_spikes(local_rot: np.ndarray, fps: float, max_rate: float, max_flip_s: float) -> tuple[np.ndarray, int]:
    """Undo short rotation flips of any joint: (F, J, 3, 3) local rotations -> repaired copy, count.

    Mocap exports sometimes flip a joint by ~180 degrees for a few frames (a CC hand in CMU
    06_15, a toe in 06_08): the rotation jumps faster than ``max_rate`` and, at most
    ``max_flip_s`` later, jumps back to where it was. The frames in between get the slerp of the
    frames around them. A flip that has not come back when the clip ends (or that started with
    it) within that time keeps the rotation from the other side. Real fast motion, which does not
    come back, is left alone.
    """
    n = len(local_rot)
    if n < 3:
        return local_rot, 0
    lim, w = max_rate / fps, max(1, int(round(max_flip_s * fps)))
    q = matrix_to_quat(torch.from_numpy(local_rot)).numpy()  # (F, J, 4)

    def ang(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return 2 * np.arccos(np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0))

    steps = ang(q[:-1], q[1:])  # (F-1, J): step t goes from frame t to t+1

    def calm(j: int, t: int, a: int, b: int) -> bool:
        """Steps a..b-1 of joint j are small next to the jump at step t (and there is a side at all)."""
        return b > a and bool(np.all(steps[a:b, j] < 0.5 * steps[t, j]))
    out, fixed = local_rot, 0
    for j in np.flatnonzero((steps > lim).any(axis=0)):
        jumps = list(np.flatnonzero(steps[:, j] > lim))
        first = jumps[0]
        while jumps:
            t1 = jumps.pop(0)
            # a flip: jump out, a plateau (small steps), jump back to near where it left
            partner = next((t2 for t2 in jumps if t2 - t1 <= w and
                            ang(q[t1, j], q[t2 + 1, j]) < 0.75 * min(steps[t1, j], steps[t2, j]) and
                            np.all(steps[t1 + 1:t2, j] < 0.5 * min(steps[t1, j], steps[t2, j]))), None)
            if partner is not None:
                lo, hi, ends = t1, partner + 1, (q[t1, j], q[partner + 1, j])
                jumps = [t for t in jumps if t > partner]
            elif n - 1 - t1 <= w and not jumps and calm(j, t1, max(0, t1 - w), t1) and calm(j, t1, t1 + 1, n - 1):
                # flipped until the end: hold the frame before
                lo, hi, ends = t1, n, (q[t1, j], q[t1, j])
            elif t1 == first and t1 + 1 <= w and calm(j, t1, 0, t1) and calm(j, t1, t1 + 1, t1 + 1 + w):
                lo, hi, ends = -1, t1 + 1, (q[t1 + 1, j], q[t1 + 1, j])  # flipped from the start
            else:
                continue
            if out is local_rot:
                out = local_rot.copy()
            ks = np.arange(lo + 1, hi)
            u = torch.from_numpy((ks - lo) / (hi - lo))[:, None]
            mid = quat_slerp(torch.from_numpy(ends[0]).expand(len(ks), 4), torch.from_numpy(ends[1]).expand(len(ks), 4), u)
            q[ks, j] = mid.numpy()
            out[ks, j] = quat_to_matrix(mid).numpy()
            fixed += 1
    return out, fixed


def retarget(src: SourceMotion, jmap: JointMap, cfg: RetargetConfig | None = None, *,
             units: str | float | None = None, up_axis: str | None = None) -> SmplClip:
    """Retarget a source clip onto the neutral SMPL skeleton (see the module docstring)."""
    return _Retarget(src, jmap, cfg or RetargetConfig(), units, up_axis).run()
