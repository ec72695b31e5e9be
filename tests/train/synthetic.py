"""A tiny motion library computed analytically (FK of smooth hinge-angle curves), so tracking
tests need neither the motion importers nor shared data. Same ``sample`` contract as
``lma_core.motion.library``: world body poses and velocities, root pose, dof_pos / dof_vel."""

from __future__ import annotations

import math

import torch

from lma_core.sim.humanoid import rest_pelvis_height
from lma_core.skeleton.fk import dof_to_local_quat, forward_kinematics
from lma_core.skeleton.rotations import quat_angular_velocity, quat_normalize, quat_rotate_inv


def _dofs(kind: str, t: torch.Tensor) -> torch.Tensor:
    d = torch.zeros(*t.shape, 69, dtype=torch.float64)
    if kind == "wave":  # both shoulders swing, elbows bend: a standing arm wave
        for body, axis, amp in ((15, 2, 0.8), (20, 2, -0.8), (16, 1, 0.6), (21, 1, -0.6)):
            d[..., 3 * (body - 1) + axis] = amp * torch.sin(2 * math.pi * 0.5 * t)
    return d


class SyntheticLibrary:
    """Clips ``kinds`` ("stand", "wave") of ``duration`` seconds at 30 Hz, pelvis at rest height."""

    def __init__(self, kinds=("wave",), duration: float = 2.0, fps: float = 30.0, table_hz: float = 240.0):
        self.fps, self.kinds = fps, tuple(kinds)
        self.num_clips = len(self.kinds)
        self.names = [f"{k}_{i}" for i, k in enumerate(self.kinds)]
        self.durations = torch.full((len(kinds),), float(duration), dtype=torch.float64)
        self.height = rest_pelvis_height(None, 0.002)
        # Tabulate on a fine grid once; sample() interpolates linearly (quaternions: nlerp).
        self.hz = table_hz
        n = int(round(duration * table_hz)) + 1
        t = torch.arange(n, dtype=torch.float64) / table_hz
        per_clip = [self._exact(torch.full((n,), c, dtype=torch.long), t) for c in range(len(kinds))]
        self.table = {k: torch.stack([p[k] for p in per_clip]) for k in per_clip[0]}  # [C, n, ...]

    def _pose(self, clip: torch.Tensor, t: torch.Tensor):
        dof = torch.stack([_dofs(self.kinds[int(c)], tt) for c, tt in zip(clip, t)])
        local = torch.cat([torch.tensor([1.0, 0, 0, 0], dtype=torch.float64).expand(len(t), 1, 4),
                           dof_to_local_quat(dof)], 1)
        root = torch.zeros(len(t), 3, dtype=torch.float64)
        root[:, 2] = self.height
        pos, quat = forward_kinematics(local, root)
        return dof, pos, quat_normalize(quat), root

    def sample(self, clip_ids: torch.Tensor, times: torch.Tensor, *, check_ids: bool = True,
               keys=None) -> dict[str, torch.Tensor]:
        """Reference at ``times`` (s) of ``clip_ids``, interpolated from the table (``keys``: a
        subset, as ``MotionLibrary.sample``)."""
        n = self.table["dof_pos"].shape[1]
        x = (times.to(torch.float64) * self.hz).clamp(0, n - 1)
        i0 = x.floor().long().clamp(max=n - 2)
        w = x - i0
        out = {}
        for k, tab in self.table.items():
            a, b = tab[clip_ids, i0], tab[clip_ids, i0 + 1]
            ww = w.view(-1, *([1] * (a.dim() - 1)))
            v = a + (b - a) * ww
            if k == "body_rot":
                v = quat_normalize(v)
            elif k == "qpos":
                v = torch.cat([v[:, :3], quat_normalize(v[:, 3:7]), v[:, 7:]], -1)
            out[k] = v
        return out if keys is None else {k: out[k] for k in keys}

    def clip_index(self, name: str) -> int:
        """Index of a clip by name (``<kind>_<i>``)."""
        return self.names.index(name)

    def clip_duration(self):
        """(C,) seconds per clip."""
        return self.durations.numpy()

    def _exact(self, clip_ids: torch.Tensor, times: torch.Tensor) -> dict[str, torch.Tensor]:
        """Reference at ``times`` (s) of ``clip_ids``; velocities by central differences."""
        h = 1e-3
        t = times.to(torch.float64)
        dof, pos, quat, root = self._pose(clip_ids, t)
        dof1, pos1, quat1, _ = self._pose(clip_ids, t + h)
        dof0, pos0, quat0, _ = self._pose(clip_ids, t - h)
        ang = quat_angular_velocity(quat0, quat1, 2 * h)
        vel = (pos1 - pos0) / (2 * h)
        dof_vel = (dof1 - dof0) / (2 * h)
        qpos = torch.cat([root, quat[:, 0], dof], -1)
        qvel = torch.cat([vel[:, 0], quat_rotate_inv(quat[:, 0], ang[:, 0]), dof_vel], -1)
        return {"body_pos": pos, "body_rot": quat, "body_vel": vel, "body_ang_vel": ang, "dof_pos": dof,
                "dof_vel": dof_vel, "qpos": qpos, "qvel": qvel}


def write_library_npz(path, kinds=("wave", "stand"), duration: float = 2.0, fps: float = 30.0):
    """The same synthetic clips as a real motion-library file (``lma_core.motion.library``)."""
    from lma_core.motion.clip import SmplClip
    from lma_core.motion.library import build_library

    clips = []
    n = int(round(duration * fps)) + 1
    t = torch.arange(n, dtype=torch.float64) / fps
    for i, kind in enumerate(kinds):
        local = torch.cat([torch.tensor([1.0, 0, 0, 0], dtype=torch.float64).expand(n, 1, 4),
                           dof_to_local_quat(_dofs(kind, t))], 1)
        root = torch.zeros(n, 3, dtype=torch.float64)
        root[:, 2] = rest_pelvis_height(None, 0.002)
        clips.append(SmplClip(name=f"{kind}_{i}", fps=fps, local_rot=local.numpy(), root_pos=root.numpy()))
    return build_library(clips).save(path)
