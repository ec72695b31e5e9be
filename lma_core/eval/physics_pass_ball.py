"""The ball world of a physics pass: the latent tier's own ball, table, net and free rackets, with
the rackets held by given bodies (the simulated humanoids).

A latent rally's ball was simulated by the latent tier's ball world
(:func:`lma_core.sim.backend_kinematic.make_kinematic_backend`, the batched ball by default), not
by the humanoid scene's MuJoCo ball, and the two disagree at the table bounce (measured on the
10 s table-tennis rally: the recorded ball leaves the table ~0.8 m/s slower along x than MuJoCo's
ball does), so a ball re-simulated in the humanoid scene misses the recorded hits even with
perfect bodies. Re-simulating in the same ball world, with the rackets placed at the simulated
hands' grip poses exactly as the latent tier places them at the kinematic hands, leaves the bodies
as the only difference: driven by the rally's own poses it reproduces the recorded ball.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from lma_core.skeleton import fk
from lma_core.skeleton.rotations import quat_angular_velocity, quat_conj, quat_mul
from lma_core.skeleton.smpl import BODY_PARENTS, NUM_JOINTS

POSE_DIM = 3 + NUM_JOINTS * 4
"""A given pose as the backend's 'features': root position, then the 24 local rotations."""


def local_from_world(body_quat: Tensor) -> Tensor:
    """Local rotations ``(..., 24, 4)`` (root: world) from world body rotations ``(..., 24, 4)``."""
    parents = torch.tensor([max(p, 0) for p in BODY_PARENTS])
    local = quat_mul(quat_conj(body_quat[..., parents, :]), body_quat)
    local[..., 0, :] = body_quat[..., 0, :]
    return local


class GivenPoses:
    """The kinematic backend's body model (duck-typed, see ``backend_kinematic``) whose next pose is
    handed in whole as the control: ``(root_pos, local_quat)`` flattened to ``POSE_DIM``."""

    feature_dim = POSE_DIM

    def start_pose(self, n: int) -> dict[str, Tensor]:
        """Identity poses at the origin (every point sets its own poses before stepping)."""
        lq = torch.zeros(n, NUM_JOINTS, 4)
        lq[..., 0] = 1.0
        return {"root_pos": torch.zeros(n, 3), "root_quat": lq[:, 0].clone(), "local_quat": lq}

    def integrate(self, pose: dict[str, Tensor], a: Tensor) -> dict[str, Tensor]:
        """The handed-in pose (``pose`` is ignored: the bodies are simulated elsewhere)."""
        lq = a[:, 3:].reshape(-1, NUM_JOINTS, 4)
        return {"root_pos": a[:, :3], "root_quat": lq[:, 0], "local_quat": lq}

    def body_state(self, pose: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """World body positions and rotations (forward kinematics, neutral bones like the humanoid)."""
        return fk.forward_kinematics(pose["local_quat"], pose["root_pos"])

    def kinematic_state(self, prev, pose, dt: float):
        """Body state of ``pose`` with velocities by backward differences from ``prev``."""
        p0, q0 = self.body_state(prev)
        p1, q1 = self.body_state(pose)
        return p1, q1, (p1 - p0) / dt, quat_angular_velocity(q0, q1, dt)


def pose_vector(root_pos: Tensor, local_quat: Tensor) -> Tensor:
    """``(P, POSE_DIM)`` controls of the ball world from ``(P, 3)`` roots and ``(P, 24, 4)`` local rotations."""
    return torch.cat([root_pos.reshape(-1, 3), local_quat.reshape(-1, NUM_JOINTS * 4)], -1).float()


class BallWorld:
    """One world of the latent tier's ball world whose rackets follow given bodies."""

    def __init__(self, sport, ball: str = "batched"):
        from lma_core.sim.backend_kinematic import make_kinematic_backend

        self.backend = make_kinematic_backend(sport, 1, 2, GivenPoses(), ball=ball)
        self.index = self.backend.index
        self.dt = float(self.index.control_dt)

    def start(self, poses: Tensor, ball_pos: np.ndarray, ball_next: np.ndarray) -> None:
        """Bodies at ``poses (2, POSE_DIM)`` with rackets at rest; the ball at ``ball_pos`` moving
        so that one free step takes it to ``ball_next`` (fitted on the world's own integrator:
        two probe steps, exact for a drag-free flight)."""
        pose = GivenPoses().integrate({}, poses)
        self.backend.set_poses(torch.zeros(1, dtype=torch.long), pose, pose)
        ix, one = self.index, torch.zeros(1, dtype=torch.long)
        vel = torch.as_tensor((ball_next - ball_pos) / self.dt, dtype=torch.float64)
        keep = self.backend.state()
        keep_q, keep_v = keep.qpos[:1].clone(), keep.qvel[:1].clone()

        def put(v_lin: Tensor) -> None:
            q, v = keep_q.clone(), keep_v.clone()
            q[0, ix.ball_qpos] = torch.tensor([*ball_pos, 1.0, 0.0, 0.0, 0.0], dtype=q.dtype)
            v[0, ix.ball_qvel] = torch.cat([v_lin, torch.zeros(3, dtype=torch.float64)]).to(v)
            self.backend.write_state(one, q, v)

        for _ in range(2):  # the flight is linear in the start velocity: a step's miss corrects it
            put(vel)
            self.backend.step(poses.unsqueeze(0))
            vel = vel + (torch.as_tensor(ball_next, dtype=torch.float64) - self.backend.state().ball_pos[0].double()) / self.dt
            self.backend.set_poses(one, pose, pose)
        put(vel)

    def step(self, poses: Tensor) -> None:
        """Move the rackets with the bodies to ``poses (2, POSE_DIM)`` and step the ball."""
        self.backend.step(poses.unsqueeze(0))

    def state(self):
        """The world's state (ball, rackets, ``ball_contact``)."""
        return self.backend.state()

    def close(self) -> None:
        """Release the inner world."""
        self.backend.close()
