"""The physics backend seam: what the environment reads (``WorldState``) and calls
(``PhysicsBackend``), independent of whether MuJoCo runs on CPU threads or MuJoCo Warp on a GPU.

All tensors have a leading world dimension N; player tensors a second dimension P (0, 1 or 2).
Quaternions are w-first; positions and velocities are in the world frame. Body velocities are
those of the body frame's origin (the joint), not of its centre of mass.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from lma_core.sim.constants import CONTACT_KINDS
from lma_core.sim.scene import SceneIndex

__all__ = ["CONTACT_KINDS", "WorldState", "PhysicsBackend", "contact_kind"]


def contact_kind(name: str) -> int:
    """Index of a ball-contact category in ``WorldState.ball_contact`` (e.g. ``"net"`` -> 3)."""
    return CONTACT_KINDS.index(name)



def ball_contact_codes(index: SceneIndex, ngeom: int, dtype=np.int16) -> np.ndarray:
    """Geom-pair table ``(ngeom, ngeom)``: ``k + 1`` where a contact is ball kind ``CONTACT_KINDS[k]``, else 0.

    One table for every backend, so that they classify contacts identically.
    """
    code = np.zeros((ngeom, ngeom), dtype)
    if index.ball_geom < 0:
        return code
    kinds = {"surface": index.surface_geoms, "net": index.net_geoms, "floor": index.floor_geoms}
    for p, pl in enumerate(index.players):
        kinds[f"racket_{p}"] = np.array([pl.racket_geom])
        kinds[f"body_{p}"] = pl.body_geoms
    for name, geoms in kinds.items():
        for g in geoms:
            code[index.ball_geom, g] = code[g, index.ball_geom] = CONTACT_KINDS.index(name) + 1
    return code

@dataclass
class WorldState:
    """State of N worlds after the last control step.

    The MuJoCo backend hands out views of its own buffers: they change on the next ``step`` /
    ``write_state`` / ``reset_worlds``. ``clone()`` what must be kept.
    """

    qpos: torch.Tensor
    """[N, nq] generalised positions (free joints: position then w-first quaternion)."""
    qvel: torch.Tensor
    """[N, nv] generalised velocities (free joints: world linear, then local angular)."""
    body_pos: torch.Tensor
    """[N, P, 24, 3] world position of each body frame (the joint), body order."""
    body_quat: torch.Tensor
    """[N, P, 24, 4] world orientation (w, x, y, z) of each body frame."""
    body_linvel: torch.Tensor
    """[N, P, 24, 3] world linear velocity of each body frame's origin."""
    body_angvel: torch.Tensor
    """[N, P, 24, 3] world angular velocity of each body."""
    racket_pos: torch.Tensor
    """[N, P, 3] racket face centre."""
    racket_quat: torch.Tensor
    """[N, P, 4] racket frame; its local z axis is the face normal."""
    racket_linvel: torch.Tensor
    """[N, P, 3] linear velocity of the face centre."""
    ball_pos: torch.Tensor
    """[N, 3] ball centre (zeros without a ball)."""
    ball_vel: torch.Tensor
    """[N, 3] ball linear velocity."""
    ball_contact: torch.Tensor
    """[N, K] bool: the ball touched category k (``CONTACT_KINDS``) during the last control step."""
    ball_contact_pos: torch.Tensor
    """[N, K, 3] where the first such contact of the step was (zeros if none)."""
    ball_contact_substep: torch.Tensor
    """[N, K] int: physics substep (0 .. n_substeps-1) of that first contact, -1 if none."""
    nonfoot_floor_contact: torch.Tensor
    """[N, P] bool: a body geom other than ankles/toes touched the ground during the last step."""
    time: torch.Tensor
    """[N] simulated time (s) of each world."""
    unstable: torch.Tensor
    """[N] bool: NaN/inf state or a MuJoCo warning during the last step (reset these worlds)."""


@runtime_checkable
class PhysicsBackend(Protocol):
    """N independent worlds of one compiled scene, stepped together at the control rate."""

    num_worlds: int
    num_players: int
    device: torch.device
    index: SceneIndex

    def step(self, ctrl: torch.Tensor | None) -> None:
        """Set PD targets ``ctrl [N, P, 69]`` (rad; ``[N, P, 0]`` or None without actuators) and
        advance every world by one control step (``index.n_substeps`` physics steps)."""
        ...

    def state(self) -> WorldState:
        """The state after the last step/write/reset."""
        ...

    def write_state(self, world_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """Overwrite qpos/qvel of some worlds ([M], [M, nq], [M, nv]) and recompute derived state."""
        ...

    def reset_worlds(self, world_ids: torch.Tensor) -> None:
        """Put some worlds back to the model's initial keyframe (time 0, contacts cleared)."""
        ...
