"""Observations of the paper (§4.1): proprioception s_t, task state s_g, opponent state s_mi.

All three are egocentric: expressed in the agent's **heading frame** (world rotated about z by
minus the pelvis yaw, the yaw being that of the pelvis x axis projected on the ground) and, for
positions, relative to the pelvis. A rotation or translation of the whole scene about / along
world z therefore leaves them unchanged (tested).

Block order of s_t (358): PHC's code order ``[h, p, theta, v, omega]``, not the paper's listing
``[h, p, v, theta, omega]``: the motion prior and tracker follow PHC/PULSE, whose networks read
this order.

- h      (1)   pelvis height (world z)
- p      (69)  positions of bodies 1..23 minus the pelvis position
- theta  (144) rotations of all 24 bodies in the heading frame, 6D (first and third matrix columns)
- v      (72)  linear velocities of the 24 bodies
- omega  (72)  angular velocities of the 24 bodies

s_g (15), paper order: ball position, ball velocity, racket position, p_self*, p_ball*
(positions relative to the pelvis; the velocity only rotated).

s_mi (6 per history entry): opponent pelvis position and opponent racket position relative to
the agent's pelvis, in the agent's *current* heading frame. With a history of H entries the
newest comes first; older entries are the opponent's past world positions seen from the agent's
current frame, so the policy sees how the opponent moved relative to itself now.
"""

from __future__ import annotations

import torch
from torch import Tensor

from lma_core.skeleton.rotations import quat_to_matrix

NUM_BODIES = 24
PROPRIO_DIM = 1 + 3 * (NUM_BODIES - 1) + 6 * NUM_BODIES + 3 * NUM_BODIES + 3 * NUM_BODIES
"""Size of s_t: 1 + 69 + 144 + 72 + 72 = 358."""
TASK_DIM = 15
"""Size of s_g."""
OPPONENT_DIM = 6
"""Size of one entry of s_mi."""


def _yaw_frame(root_quat: Tensor) -> tuple[Tensor, Tensor]:
    """cos and sin of the heading (yaw of the pelvis x axis on the ground), shapes ``(...)``."""
    w, x, y, z = root_quat.unbind(-1)
    # first column of the rotation matrix, x and y components
    hx = 1 - 2 * (y * y + z * z)
    hy = 2 * (x * y + w * z)
    norm = torch.sqrt(hx * hx + hy * hy).clamp_min(1e-9)
    return hx / norm, hy / norm


def _unyaw(v: Tensor, c: Tensor, s: Tensor) -> Tensor:
    """Rotate vectors ``(..., k, 3)`` about z by minus the yaw given as ``c, s (...)``."""
    c, s = c[..., None], s[..., None]
    x, y = v[..., 0], v[..., 1]
    return torch.stack([c * x + s * y, c * y - s * x, v[..., 2]], dim=-1)


def proprio_obs(body_pos: Tensor, body_quat: Tensor, body_linvel: Tensor, body_angvel: Tensor) -> Tensor:
    """s_t ``(..., 358)`` from world body states ``(..., 24, 3|4)`` (pelvis = body 0).

    Heading-frame rotations are computed as a yaw applied to the body matrices' first and third
    columns (what the 6D encoding keeps), which is the same as ``quat_to_6d(heading_inv * q)``.
    """
    root_pos = body_pos[..., 0, :]
    c, s = _yaw_frame(body_quat[..., 0, :])
    m = quat_to_matrix(body_quat)  # (..., 24, 3, 3): columns are the body axes
    nb = body_pos.shape[-2]
    vecs = torch.cat([body_pos[..., 1:, :] - root_pos.unsqueeze(-2), m[..., :, 0], m[..., :, 2],
                      body_linvel, body_angvel], dim=-2)
    local = _unyaw(vecs, c, s)
    lead = body_pos.shape[:-2]
    rel = local[..., : nb - 1, :]
    col0 = local[..., nb - 1: 2 * nb - 1, :]
    col2 = local[..., 2 * nb - 1: 3 * nb - 1, :]
    vel = local[..., 3 * nb - 1: 4 * nb - 1, :]
    ang = local[..., 4 * nb - 1:, :]
    rot = torch.cat([col0, col2], dim=-1)
    return torch.cat([root_pos[..., 2:3], rel.reshape(*lead, -1), rot.reshape(*lead, -1),
                      vel.reshape(*lead, -1), ang.reshape(*lead, -1)], dim=-1)


def task_obs(root_pos: Tensor, root_quat: Tensor, ball_pos: Tensor, ball_vel: Tensor,
             racket_pos: Tensor, self_target: Tensor, ball_target: Tensor) -> Tensor:
    """s_g ``(..., 15)``: [p_ball, v_ball, p_racket, p_self*, p_ball*] seen from the pelvis."""
    c, s = _yaw_frame(root_quat)
    pts = torch.stack([ball_pos - root_pos, ball_vel, racket_pos - root_pos, self_target - root_pos,
                       ball_target - root_pos], dim=-2)
    return _unyaw(pts, c, s).flatten(-2)


def opponent_obs(root_pos: Tensor, root_quat: Tensor, opp_history: Tensor) -> Tensor:
    """s_mi ``(..., 6H)`` from the opponent's world positions ``opp_history (..., H, 6)``.

    Each entry is [opponent pelvis (3), opponent racket (3)] in world coordinates.
    """
    c, s = _yaw_frame(root_quat)
    h = opp_history.shape[-2]
    pts = opp_history.reshape(*opp_history.shape[:-2], 2 * h, 3) - root_pos.unsqueeze(-2)
    return _unyaw(pts, c, s).reshape(*opp_history.shape[:-2], 6 * h)


class OpponentHistory:
    """Ring of the last H opponent states per (world, player): s_mi needs memory when H > 1.

    ``buf (N, P, H, 6)`` holds, for each player, its opponent's [pelvis, racket] world positions,
    newest first. ``push`` shifts by one; ``fill`` (after a reset) repeats the current state so a
    fresh episode never sees the previous one's opponent.
    """

    def __init__(self, num_worlds: int, num_players: int, length: int, dtype: torch.dtype, device: torch.device):
        if length < 1:
            raise ValueError(f"opponent history length must be >= 1, got {length}")
        self.length = length
        self.buf = torch.zeros(num_worlds, num_players, length, OPPONENT_DIM, dtype=dtype, device=device)

    @staticmethod
    def current(pelvis_pos: Tensor, racket_pos: Tensor) -> Tensor:
        """Each player's opponent state ``(N, 2, 6)``: player p sees player 1-p (two players only)."""
        return torch.cat([pelvis_pos, racket_pos], dim=-1).flip(1)

    def push(self, state: Tensor) -> None:
        """Append the newest opponent states ``(N, P, 6)``."""
        if self.length > 1:
            self.buf = torch.cat([state.unsqueeze(2), self.buf[:, :, :-1]], dim=2)
        else:
            self.buf = state.unsqueeze(2).clone()

    def fill(self, state: Tensor, worlds: Tensor) -> None:
        """Set every history entry of the worlds in the bool mask ``worlds (N,)`` to ``state``."""
        rep = state.unsqueeze(2).expand_as(self.buf)
        self.buf = torch.where(worlds.view(-1, 1, 1, 1), rep, self.buf)
