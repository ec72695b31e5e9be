"""One motion clip as a USD stage: a single skinned SMPL player with no ball, racket or court.

Animators look at imported mocap with this (``lma motion preview CLIP --out clip.usd``). It reuses
the Rally writer's per-prim builders, so a clip and a rally player are the same UsdSkel layout.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pxr import Usd, UsdSkel

from lma_core.atomic import atomic_path
from lma_core.export.proxy import proxy_mesh
from lma_core.export.resample import Motion
from lma_core.export.usd import PLAYER_COLORS, build_animation, build_skeleton, build_skinned_mesh, setup_stage


def write_clip_usd(local_quat: np.ndarray, root_pos: np.ndarray, offsets: np.ndarray, fps: float,
                   path: str | Path) -> Path:
    """Write ``local_quat (F,24,4)`` (wxyz, body order) + ``root_pos (F,3)`` with ``offsets (24,3)`` at ``fps``."""
    local_quat, root_pos = np.asarray(local_quat, np.float64), np.asarray(root_pos, np.float64)
    F = local_quat.shape[0]
    if local_quat.shape != (F, 24, 4) or root_pos.shape != (F, 3) or F == 0:
        raise ValueError(f"expected local_quat (F,24,4) and root_pos (F,3), got {local_quat.shape} and {root_pos.shape}")
    path = Path(path)
    zeros = np.zeros((F, 1, 3))
    motion = Motion(fps=fps, times=np.arange(F) / fps, root_pos=root_pos[:, None], local_quat=local_quat[:, None],
                    ball_pos=np.zeros((F, 3)), ball_quat=np.tile([1.0, 0, 0, 0], (F, 1)),
                    racket_pos=zeros, racket_quat=np.tile([1.0, 0, 0, 0], (F, 1, 1)))
    with atomic_path(path) as tmp:  # the previous file survives a failed or killed export
        _write_clip(Usd.Stage.CreateNew(str(tmp)), motion, offsets, fps, F)
    return path


def _write_clip(stage: Usd.Stage, motion: Motion, offsets, fps: float, F: int) -> None:
    root = setup_stage(stage, fps, F).GetPath()
    player = root.AppendChild("Player0")
    UsdSkel.Root.Define(stage, player)
    skel = build_skeleton(stage, player.AppendChild("Skeleton"), offsets)
    anim = build_animation(stage, player.AppendChild("Animation"), motion, 0, offsets)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    build_skinned_mesh(stage, player.AppendChild("Body"), skel, proxy_mesh(offsets), PLAYER_COLORS[0])
    stage.GetRootLayer().Save()


__all__ = ["write_clip_usd"]
