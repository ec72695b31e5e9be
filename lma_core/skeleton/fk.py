"""Forward kinematics of the 24-joint SMPL tree, batched, in torch and numpy.

A pose is the root (pelvis) position plus one local rotation per joint: joint 0's rotation is its
world orientation, every other one is relative to its parent, in the Z-up body axes of the rest
pose (identity = standing upright, facing +x). Offsets are child-minus-parent rest positions in
the parent's frame; row 0 is ignored because ``root_trans`` already places the pelvis.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch
from torch import Tensor

from lma_core.skeleton import smpl
from lma_core.skeleton.rotations import hinge_xyz_to_quat, quat_mul, quat_rotate, quat_to_hinge_xyz

Order = Literal["body", "smpl"]

NUM_HINGE_JOINTS = smpl.NUM_JOINTS - 1
"""Bodies 1..23 (all but the pelvis) carry three hinges each: ``dof_pos`` has 69 entries."""


def parents_for(order: Order) -> tuple[int, ...]:
    """Parent table of the given joint order; both orders list every parent before its children."""
    if order == "body":
        return smpl.BODY_PARENTS
    if order == "smpl":
        return smpl.SMPL_PARENTS
    raise ValueError(f"joint order must be 'body' or 'smpl', got {order!r}")


def neutral_offsets_zup(order: Order = "body") -> np.ndarray:
    """Neutral (beta = 0) offsets in Z-up axes, in the given joint order, (24, 3) metres."""
    if order == "body":
        return smpl.NEUTRAL_OFFSETS_ZUP_BODY.copy()
    parents_for(order)
    return smpl.yup_to_zup(smpl.NEUTRAL_OFFSETS_YUP_SMPL).copy()


def forward_kinematics(
    local_quats: Tensor,
    root_trans: Tensor,
    offsets: Tensor | np.ndarray | None = None,
    order: Order = "body",
) -> tuple[Tensor, Tensor]:
    """Global joint positions ``(..., 24, 3)`` and rotations ``(..., 24, 4)`` from a local pose.

    ``local_quats (..., 24, 4)`` w-first, ``root_trans (..., 3)`` the pelvis joint in the world,
    ``offsets`` (24, 3) or batched ``(..., 24, 3)`` in the same joint order (default: the neutral
    shape, :func:`neutral_offsets_zup`); pass ``SMPLModel.offsets_zup_body(betas)`` for a user's
    body shape. Differentiable; works on any device and floating dtype.
    """
    parents = parents_for(order)
    if local_quats.shape[-2:] != (smpl.NUM_JOINTS, 4):
        raise ValueError(f"local_quats must be (..., 24, 4), got {tuple(local_quats.shape)}")
    if offsets is None:
        offsets = neutral_offsets_zup(order)
    off = torch.as_tensor(offsets, dtype=local_quats.dtype, device=local_quats.device)
    if off.shape[-2:] != (smpl.NUM_JOINTS, 3):
        raise ValueError(f"offsets must be (..., 24, 3), got {tuple(off.shape)}")
    root_trans = torch.as_tensor(root_trans, dtype=local_quats.dtype, device=local_quats.device)
    # numpy's shape rule is torch's; torch.broadcast_shapes imports torch._refs (+sympy, ~0.5 s) on first use
    batch = np.broadcast_shapes(tuple(local_quats.shape[:-2]), tuple(root_trans.shape[:-1]), tuple(off.shape[:-2]))
    local_quats = local_quats.expand(*batch, smpl.NUM_JOINTS, 4)
    # one tree level at a time (all joints of a depth at once): the same operations on the same
    # values as joint by joint (bit for bit, tested), in 8 batched rounds instead of 23
    levels, order_back = _levels(order, local_quats.device)
    glob_q: list[Tensor] = [local_quats[..., :1, :]]
    glob_p: list[Tensor] = [root_trans.expand(*batch, 3).unsqueeze(-2)]
    for joints, up in levels:
        qp = glob_q[-1].index_select(-2, up)
        glob_q.append(quat_mul(qp, local_quats.index_select(-2, joints)))
        glob_p.append(glob_p[-1].index_select(-2, up) + quat_rotate(qp, off.index_select(-2, joints)))
    return torch.cat(glob_p, -2).index_select(-2, order_back), torch.cat(glob_q, -2).index_select(-2, order_back)


_LEVELS: dict[tuple[str, str], tuple[list[tuple[Tensor, Tensor]], Tensor]] = {}


def _levels(order: Order, device: torch.device) -> tuple[list[tuple[Tensor, Tensor]], Tensor]:
    """The tree by depth: per level below the root ``(joints, parent's place in the level above)``,
    and where each joint lands in the levels laid end to end (to put them back in joint order)."""
    key = (order, str(device))
    if key not in _LEVELS:
        with torch.inference_mode(False):  # a cache made inside inference mode must still serve autograd later
            _LEVELS[key] = _make_levels(order, device)
    return _LEVELS[key]


def _make_levels(order: Order, device: torch.device) -> tuple[list[tuple[Tensor, Tensor]], Tensor]:
    parents = parents_for(order)
    depth: list[int] = []
    for p in parents:
        depth.append(0 if p < 0 else depth[p] + 1)
    by_depth = [[j for j in range(len(parents)) if depth[j] == d] for d in range(max(depth) + 1)]
    levels = [(torch.tensor(js, device=device), torch.tensor([by_depth[d - 1].index(parents[j]) for j in js], device=device))
              for d, js in enumerate(by_depth) if d > 0]
    laid = [j for js in by_depth for j in js]
    return levels, torch.tensor([laid.index(j) for j in range(len(parents))], device=device)


def forward_kinematics_np(
    local_quats: np.ndarray,
    root_trans: np.ndarray,
    offsets: np.ndarray | None = None,
    order: Order = "body",
) -> tuple[np.ndarray, np.ndarray]:
    """Numpy front end of :func:`forward_kinematics` (float64), for exporters and tools."""
    pos, rot = forward_kinematics(
        torch.tensor(np.asarray(local_quats, dtype=np.float64)),
        torch.tensor(np.asarray(root_trans, dtype=np.float64)),
        None if offsets is None else np.asarray(offsets, dtype=np.float64),
        order,
    )
    return pos.numpy(), rot.numpy()


def rest_joint_positions(offsets: np.ndarray | None = None, order: Order = "body") -> np.ndarray:
    """Joint positions (24, 3) of the identity pose relative to the pelvis: the rest skeleton.

    With identity rotations every offset stays in world axes, so this is the running sum of
    offsets along the tree; the humanoid builder uses it to place bodies.
    """
    off = neutral_offsets_zup(order) if offsets is None else np.asarray(offsets, dtype=np.float64)
    if off.shape != (smpl.NUM_JOINTS, 3):
        raise ValueError(f"offsets must be (24, 3), got {off.shape}")
    pos = np.zeros((smpl.NUM_JOINTS, 3))
    for j, p in enumerate(parents_for(order)):
        if p >= 0:
            pos[j] = pos[p] + off[j]
    return pos


def dof_to_local_quat(dof_pos: Tensor) -> Tensor:
    """Hinge angles ``(..., 69)`` (bodies 1..23, x/y/z each) -> local rotations ``(..., 23, 4)``."""
    if dof_pos.shape[-1] != 3 * NUM_HINGE_JOINTS:
        raise ValueError(f"dof_pos must be (..., 69), got {tuple(dof_pos.shape)}")
    return hinge_xyz_to_quat(dof_pos.reshape(*dof_pos.shape[:-1], NUM_HINGE_JOINTS, 3))


def local_quat_to_dof(local_quats: Tensor) -> Tensor:
    """Local rotations of bodies 1..23 ``(..., 23, 4)`` -> hinge angles ``(..., 69)``.

    A full ``(..., 24, 4)`` pose is accepted too; its root rotation (free joint, not hinges) is
    dropped. Used to turn retargeted mocap into simulator joint targets.
    """
    if local_quats.shape[-2] == smpl.NUM_JOINTS:
        local_quats = local_quats[..., 1:, :]
    if local_quats.shape[-2:] != (NUM_HINGE_JOINTS, 4):
        raise ValueError(f"local_quats must be (..., 23, 4) or (..., 24, 4), got {tuple(local_quats.shape)}")
    return quat_to_hinge_xyz(local_quats).reshape(*local_quats.shape[:-2], 3 * NUM_HINGE_JOINTS)
