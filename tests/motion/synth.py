"""Synthetic motions with a known answer: an SMPL motion, and the same motion written as a BVH
file on an SMPL-shaped rig in other conventions (Y-up or Z-up, cm, any channel order, a T-pose,
arms-down or degenerate "every bone along +Y" rest pose, extra zero-length joints).

Writing rule, for a per-joint constant frame choice M_j (sim world <- BVH joint frame at rest):
BVH world rotation ``Gs_j = C^T G_j M_j`` and child offsets ``o_bvh = M_j^T o_smpl``, so BVH
forward kinematics lands every joint on ``C^T`` of the SMPL joint position.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from lma_core.motion.axes import up_to_zup_matrix
from lma_core.skeleton import fk, smpl
from lma_core.skeleton.rotations import axis_angle_to_quat

B = smpl.BODY_NAMES.index


def smpl_motion(frames: int = 90, fps: float = 30.0, seed: int = 0, amp: float = 0.35) -> tuple[np.ndarray, np.ndarray]:
    """Smooth random local rotations (F, 24, 4) and a walking pelvis track (F, 3), body order."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    freq = rng.uniform(0.3, 1.5, size=(24, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(24, 3))
    aa = amp * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])
    aa[:, 0] *= 0.5
    q = axis_angle_to_quat(torch.from_numpy(aa)).numpy()
    root = np.stack([1.0 * t, 0.1 * np.sin(t), 0.93 + 0.02 * np.sin(3 * t)], axis=1)
    return q, root


def _q2m(q: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(np.roll(q, -1, axis=-1)).as_matrix()


def write_smpl_bvh(path: Path, local_q: np.ndarray, root: np.ndarray, fps: float, *, rest: str = "tpose",
                   units_per_m: float = 100.0, up: str = "+y", order: str = "ZXY", extra_joints: bool = False,
                   prefix: str = "", seed: int = 0) -> None:
    """Write an SMPL-skeleton BVH of the motion (see module docstring for the frame rule)."""
    rng = np.random.default_rng(seed)
    F = len(local_q)
    C = up_to_zup_matrix(up)
    offsets = smpl.NEUTRAL_OFFSETS_ZUP_BODY
    parents = smpl.BODY_PARENTS
    pos, glob_q = fk.forward_kinematics_np(local_q, root)
    G = _q2m(glob_q)  # (F, 24, 3, 3)
    children = {j: [c for c, p in enumerate(parents) if p == j] for j in range(24)}
    primary = {j: (cs[0] if len(cs) == 1 else {0: B("Torso"), B("Chest"): B("Neck")}.get(j)) for j, cs in children.items() if cs}
    M = np.zeros((24, 3, 3))
    if rest == "tpose":
        M[:] = C
    elif rest == "arms_down":
        W = np.zeros((24, 3, 3))
        down = {B("L_Shoulder"): Rotation.from_euler("x", -80, degrees=True).as_matrix(),
                B("R_Shoulder"): Rotation.from_euler("x", 80, degrees=True).as_matrix()}
        for j in range(24):  # global rest rotations; body order lists parents first
            W[j] = down[j] if j in down else (W[parents[j]] if parents[j] >= 0 else np.eye(3))
        M[:] = np.swapaxes(W, -1, -2) @ C
    elif rest == "bones_along_y":
        for j in range(24):
            d = offsets[primary[j]] if j in primary else np.array([1.0, 0.0, 0.0])
            d = d / np.linalg.norm(d)
            # a frame whose +Y is the bone, with a random twist about it
            base = Rotation.align_vectors([d], [[0.0, 1.0, 0.0]])[0].as_matrix()
            M[j] = base @ Rotation.from_euler("y", rng.uniform(-np.pi, np.pi)).as_matrix()
    else:
        raise ValueError(rest)
    Gs = np.einsum("ab,fjbc,jcd->fjad", C.T, G, M)
    names = [prefix + n for n in smpl.BODY_NAMES]
    lines = ["HIERARCHY"]
    values: list[np.ndarray] = []
    extra_before = {B("L_Hip"), B("R_Hip"), B("L_Thorax"), B("R_Thorax")} if extra_joints else set()

    def rot_channels(rel: np.ndarray) -> np.ndarray:
        return Rotation.from_matrix(rel).as_euler(order, degrees=True)

    def emit(j: int, depth: int) -> None:
        if j not in extra_before:
            return emit_inner(j, depth)
        ind = "\t" * depth
        lines.extend([f"{ind}JOINT {names[j]}_Dummy", f"{ind}{{", f"{ind}\tOFFSET 0 0 0",
                      f"{ind}\tCHANNELS 3 {' '.join(a + 'rotation' for a in order)}"])
        values.append(np.zeros((F, 3)))
        emit_inner(j, depth + 1)
        lines.append(f"{ind}}}")

    def emit_inner(j: int, depth: int) -> None:
        ind = "\t" * depth
        p = parents[j]
        off = np.zeros(3) if p < 0 else M[p].T @ offsets[j] * units_per_m
        kw = "ROOT" if p < 0 else "JOINT"
        lines.append(f"{ind}{kw} {names[j]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        rc = " ".join(a + "rotation" for a in order)
        if p < 0:
            lines.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition {rc}")
            values.append((root @ C) * units_per_m)  # C^T p, row-vector form
            values.append(rot_channels(Gs[:, j]))
        else:
            lines.append(f"{ind}\tCHANNELS 3 {rc}")
            values.append(rot_channels(np.swapaxes(Gs[:, p], -1, -2) @ Gs[:, j]))
        if not children[j]:
            leaf = {"L_Toe": [0.05, 0, 0], "R_Toe": [0.05, 0, 0], "Head": [0, 0, 0.1]}.get(smpl.BODY_NAMES[j])
            leaf = np.array(leaf) if leaf is not None else offsets[j] / np.linalg.norm(offsets[j]) * 0.05
            e = M[j].T @ leaf * units_per_m
            lines.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}", f"{ind}\t}}"])
        for c in children[j]:
            emit(c, depth + 1)
        lines.append(f"{ind}}}")

    emit(0, 0)
    data = np.concatenate(values, axis=1)
    lines += ["MOTION", f"Frames: {F}", f"Frame Time: {1.0 / fps:.7f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in data]
    Path(path).write_text("\n".join(lines) + "\n")


def smpl_joint_map(prefix: str = "") -> dict[str, str]:
    """A joint map (SMPL name -> BVH joint) for rigs written by :func:`write_smpl_bvh`."""
    return {"joints": {s: prefix + b for b, s in zip(smpl.BODY_NAMES, (smpl.SMPL_JOINTS[i] for i in smpl.BODY_TO_SMPL))}}
