"""Policy action -> PD target, the one mapping every controller (tracker, prior, task policy) uses.

PHC convention: ``target = scale * clip(a, -1, 1)`` per hinge, with scale pi (knee flexion 5),
offset 0 because the hinge ranges are symmetric. The target is the ``ctrl`` of MuJoCo position
actuators, whose force is ``kp * (target - q) - kd * qdot`` clamped to the force limit.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch

from lma_core.sim.config import HumanoidConfig
from lma_core.sim.constants import dof_names

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


def action_scale_vector(cfg: HumanoidConfig | None = None) -> np.ndarray:
    """The (69,) PD-target scale per hinge, in body order (x, y, z per body)."""
    scale = (cfg or HumanoidConfig()).action_scale()
    return np.array([scale[n] for n in dof_names()], dtype=np.float64)


def damping_lag_vector(cfg: HumanoidConfig | None = None) -> np.ndarray:
    """The (69,) ratio (kd + joint damping) / kp per hinge, in body order: the seconds by which a
    PD whose damping opposes the joint velocity lags a target moving at constant speed."""
    cfg = cfg or HumanoidConfig()
    gains = cfg.gains()
    kp_kd = [gains[n.rsplit("_", 1)[0]][:2] for n in dof_names()]  # hinge "L_Hip_x" -> body "L_Hip"
    return np.array([(kd + cfg.joint_damping) / kp for kp, kd in kp_kd], dtype=np.float64)


def action_to_target(a: ArrayT, cfg: HumanoidConfig | None = None, scale: ArrayT | None = None) -> ArrayT:
    """Map actions (..., 69) in [-1, 1] to PD targets (rad); numpy or torch, any leading dims.

    ``scale``: :func:`action_scale_vector` of ``cfg`` computed once by a caller on a hot path.
    """
    cfg = cfg or HumanoidConfig()
    scale = action_scale_vector(cfg) if scale is None else scale
    if isinstance(a, torch.Tensor):
        s = torch.as_tensor(scale, dtype=a.dtype, device=a.device)
        return (a.clamp(-1.0, 1.0) if cfg.clip_actions else a) * s
    a = np.asarray(a)
    return (np.clip(a, -1.0, 1.0) if cfg.clip_actions else a) * scale.astype(a.dtype, copy=False)


def target_to_action(target: ArrayT, cfg: HumanoidConfig | None = None) -> ArrayT:
    """Inverse of :func:`action_to_target` (no clipping): the action that asks for ``target``."""
    scale = action_scale_vector(cfg)
    if isinstance(target, torch.Tensor):
        return target / torch.as_tensor(scale, dtype=target.dtype, device=target.device)
    return np.asarray(target) / scale
