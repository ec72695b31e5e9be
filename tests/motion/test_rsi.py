"""Library states put into the simulated humanoid (MuJoCo): qpos rebuilds the library's body
positions, qvel its body velocities, and the feet start on, not in, the floor."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from lma_core.motion.clip import SmplClip
from lma_core.motion.floor import FloorConfig, place_on_floor
from lma_core.motion.library import LibraryConfig, build_library
from lma_core.sim.config import HumanoidConfig
from lma_core.sim.humanoid import Collision, add_humanoid
from tests.motion.synth import smpl_motion


@pytest.fixture(scope="module")
def model():
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[20, 20, 0.1])
    names = add_humanoid(spec, prefix="p_", cfg=HumanoidConfig(), collision=Collision(1, 1))
    m = spec.compile()
    bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in names.bodies]
    return m, bodies, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")


def test_qpos_qvel_match_the_library_in_mujoco(model) -> None:
    m, bodies, floor = model
    q, root = smpl_motion(90, 30.0, seed=5, amp=0.5)
    root, _, _ = place_on_floor(q, root, 30.0, FloorConfig())
    lib = build_library([SmplClip(name="s", fps=30.0, local_rot=q, root_pos=root)])
    n = lib.clip_frames[0]
    s = lib.sample(torch.zeros(n, dtype=torch.long), torch.arange(n) / 30.0, dtype=torch.float64)
    d = mujoco.MjData(m)
    v6 = np.zeros(6)
    worst_p = worst_v = worst_w = 0.0
    deepest = 0.0
    for k in range(n):
        d.qpos[:], d.qvel[:] = s["qpos"][k].numpy(), s["qvel"][k].numpy()
        mujoco.mj_forward(m, d)
        worst_p = max(worst_p, np.abs(d.xpos[bodies] - s["body_pos"][k].numpy()).max())
        for i, b in enumerate(bodies):
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, b, v6, 0)  # (angular, linear), world axes
            worst_w = max(worst_w, np.abs(v6[:3] - s["body_ang_vel"][k, i].numpy()).max())
            worst_v = max(worst_v, np.abs(v6[3:] - s["body_vel"][k, i].numpy()).max())
        for c in d.contact[: d.ncon]:
            if floor in (c.geom1, c.geom2):
                deepest = min(deepest, c.dist)
    assert worst_p < 1e-5  # float32 storage
    assert worst_v < 1e-4 and worst_w < 1e-4
    assert deepest > -0.011  # FloorConfig.max_foot_penetration = 1 cm


def test_body_velocities_agree_with_finite_differences() -> None:
    """Velocity kinematics of smoothed rates vs central differences of the positions themselves."""
    q, root = smpl_motion(240, 120.0, seed=6, amp=0.3)  # slow, smooth: 120 Hz source, 30 Hz library
    lib = build_library([SmplClip(name="s", fps=120.0, local_rot=q, root_pos=root)], LibraryConfig(smooth_frames=1))
    c = lib.clip(0)
    fd = np.gradient(c["body_pos"].astype(np.float64), 1 / 30.0, axis=0)
    inner = slice(1, -1)  # one-sided differences at the ends
    top = np.linalg.norm(fd, axis=-1).max()  # ~4 m/s at the hands
    # both are O(dt^2) central differences of the same motion (angles vs positions), chords on arcs
    assert np.abs(c["body_vel"][inner] - fd[inner]).max() < 0.02 * top  # a wrong frame or Jacobian: ~100%
