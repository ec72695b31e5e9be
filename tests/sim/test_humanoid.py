"""The SMPL humanoid: structure, rest pose, hinge convention, masses, racket, PD mapping."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lma_core.errors import ConfigError
from lma_core.sim import constants as C
from lma_core.sim.config import HumanoidConfig
from lma_core.sim.humanoid import rest_pelvis_height
from lma_core.sim.pd import action_scale_vector, action_to_target, target_to_action
from lma_core.sim.scene import build_scene
from lma_core.sim.sport import SportPreset, load_sport
from lma_core.skeleton.smpl import BODY_NAMES, BODY_PARENTS, NEUTRAL_OFFSETS_ZUP_BODY


@pytest.fixture(scope="module")
def tt():
    return build_scene(load_sport("table_tennis"), num_players=2)


def _rest_positions(offsets):
    pos = np.zeros((24, 3))
    for i in range(1, 24):
        pos[i] = pos[BODY_PARENTS[i]] + offsets[i]
    return pos


def test_sizes_and_body_order(tt):
    m = tt.model
    for p, pl in enumerate(tt.index.players):
        assert [m.body(int(b)).name for b in pl.body_ids] == [f"p{p}_{n}" for n in BODY_NAMES]
        assert pl.qpos.stop - pl.qpos.start == 76 and pl.qvel.stop - pl.qvel.start == 75
        assert pl.actuators.stop - pl.actuators.start == 69
        hinges = [m.joint(j).name for j in range(m.njnt) if m.joint(j).name.startswith(f"p{p}_") and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        assert hinges == [f"p{p}_{n}" for n in C.dof_names()]
    assert m.nu == 138


def test_rest_pose_is_identity_and_faces_each_other(tt):
    d = tt.make_data()
    want = _rest_positions(NEUTRAL_OFFSETS_ZUP_BODY)
    p0, p1 = tt.index.players
    root0 = d.xpos[p0.body_ids[0]]
    np.testing.assert_allclose(d.xpos[p0.body_ids] - root0, want, atol=1e-9)
    np.testing.assert_allclose(d.xquat[p0.body_ids], np.tile([1, 0, 0, 0], (24, 1)), atol=1e-12)
    # player 1 is turned 180 deg about z: x and y of every offset flip
    root1 = d.xpos[p1.body_ids[0]]
    np.testing.assert_allclose(d.xpos[p1.body_ids] - root1, want * [-1, -1, 1], atol=1e-9)
    assert root0[0] < 0 < root1[0]
    np.testing.assert_allclose(d.xmat[p1.body_ids[0]].reshape(3, 3)[:, 0], [-1, 0, 0], atol=1e-12)


def test_feet_rest_on_the_floor(tt):
    d = tt.make_data()
    m = tt.model
    pl = tt.index.players[0]
    lowest = min(d.geom_xpos[g, 2] - m.geom_size[g, 2] for g in pl.foot_geoms)  # boxes, axis-aligned at rest
    assert lowest == pytest.approx(HumanoidConfig().start_clearance, abs=1e-6)


@pytest.mark.parametrize("body", ["L_Knee", "R_Shoulder", "Chest", "R_Hand"])
def test_three_hinges_compose_as_intrinsic_xyz(tt, body):
    """child = parent * Rx(a) * Ry(b) * Rz(c), checked against scipy's intrinsic 'XYZ' Euler."""
    m, d = tt.model, tt.make_data()
    pl = tt.index.players[0]
    i = BODY_NAMES.index(body)
    abc = np.array([0.4, -0.7, 1.1])
    d.qpos[pl.qpos.start + 7 + 3 * (i - 1): pl.qpos.start + 7 + 3 * i] = abc
    mujoco.mj_forward(m, d)
    parent = d.xmat[pl.body_ids[BODY_PARENTS[i]]].reshape(3, 3)
    child = d.xmat[pl.body_ids[i]].reshape(3, 3)
    np.testing.assert_allclose(parent.T @ child, Rotation.from_euler("XYZ", abc).as_matrix(), atol=1e-12)


def test_masses_follow_reference(tt):
    m = tt.model
    ids = tt.index.players[0].body_ids
    mass = {n: m.body_mass[b] for n, b in zip(BODY_NAMES, ids)}
    for name, kg in {"Pelvis": 16.2, "L_Hip": 7.5, "L_Knee": 3.6, "Chest": 9.6, "Torso": 4.4, "Spine": 3.9,
                     "Head": 4.3, "L_Shoulder": 1.9, "L_Elbow": 1.1, "L_Wrist": 0.31, "L_Hand": 0.16, "R_Hand": 0.16}.items():
        assert mass[name] == pytest.approx(kg, abs=0.06), name
    assert 72.0 < sum(mass.values()) < 75.0


def test_racket_face_site(tt):
    """Face centre 12 cm from the right wrist along the hand; face normal = palm normal (down at rest)."""
    m, d = tt.model, tt.make_data()
    for pl, sign in zip(tt.index.players, (1, -1)):
        wrist = d.xpos[pl.body_ids[BODY_NAMES.index("R_Wrist")]]
        site = d.site_xpos[pl.racket_site]
        assert np.linalg.norm(site - wrist) == pytest.approx(0.12, abs=1e-9)
        np.testing.assert_allclose(d.xpos[pl.racket_body], site, atol=1e-12)
        normal = d.site_xmat[pl.racket_site].reshape(3, 3)[:, 2]
        hand = NEUTRAL_OFFSETS_ZUP_BODY[BODY_NAMES.index("R_Hand")] * [sign, sign, 1]
        assert abs(normal @ hand) < 1e-9 and normal[2] < -0.99
        assert m.geom_size[pl.racket_geom, 0] == pytest.approx(0.08)


def test_tennis_racket_is_bigger_and_further():
    sc = build_scene(load_sport("tennis"), num_players=1)
    d, pl = sc.make_data(), sc.index.players[0]
    wrist = d.xpos[pl.body_ids[BODY_NAMES.index("R_Wrist")]]
    assert np.linalg.norm(d.site_xpos[pl.racket_site] - wrist) == pytest.approx(0.35, abs=1e-9)
    assert sc.model.geom_size[pl.racket_geom, 0] == pytest.approx(0.15)


def test_custom_offsets_change_the_skeleton():
    off = NEUTRAL_OFFSETS_ZUP_BODY * 1.1
    sc = build_scene(SportPreset(), num_players=1, sport="ground", offsets=[off])
    d, pl = sc.make_data(), sc.index.players[0]
    np.testing.assert_allclose(d.xpos[pl.body_ids] - d.xpos[pl.body_ids[0]], _rest_positions(off), atol=1e-9)
    assert rest_pelvis_height(off) > rest_pelvis_height(None) + 0.05


@pytest.mark.parametrize("bad, words", [(np.zeros((23, 3)), r"expected \(24, 3\)"),
                                        (np.full((24, 3), np.nan), "NaN"),
                                        (NEUTRAL_OFFSETS_ZUP_BODY * 100, "bone lengths")])
def test_bad_offsets_are_rejected(bad, words):
    with pytest.raises(ConfigError, match=words):
        build_scene(SportPreset(), num_players=1, sport="ground", offsets=[bad])


def test_pd_gains_and_force_limits_from_config():
    cfg = HumanoidConfig(gain_overrides={"L_Elbow": (123.0, 4.0, 56.0)})
    sc = build_scene(SportPreset(humanoid=cfg), num_players=1, sport="ground")
    m = sc.model
    j = list(C.dof_names()).index("L_Elbow_y")
    assert m.actuator_gainprm[j, 0] == 123.0 and m.actuator_biasprm[j, 1] == -123.0
    assert tuple(m.actuator_forcerange[j]) == (-56.0, 56.0)
    assert m.dof_damping[6 + j] == 4.0  # kd as passive joint damping (humanoid.damping = "joint")
    k = list(C.dof_names()).index("L_Knee_x")
    assert m.actuator_gainprm[k, 0] == 800.0 and m.dof_damping[6 + k] == 80.0
    with pytest.raises(ValueError, match="unknown body"):
        HumanoidConfig(gain_overrides={"Tail": (1.0, 1.0, 1.0)})


def test_pd_servo_reaches_its_target_within_force_limit():
    """Gravity and contacts off: one elbow hinge commanded to 0.3 rad settles there (kd = kp / 10)."""
    sc = build_scene(SportPreset(), num_players=1, sport="ground")
    m, d = sc.model, sc.make_data()
    m.opt.gravity[:] = 0
    j = list(C.dof_names()).index("L_Elbow_y")
    d.ctrl[j] = 0.3
    peak = 0.0
    for _ in range(270):  # 3 s
        mujoco.mj_step(m, d)
        peak = max(peak, abs(d.actuator_force[j]))
    assert d.qpos[7 + j] == pytest.approx(0.3, abs=2e-3)
    assert peak <= 150.0 + 1e-9


def test_action_to_target_scales_and_clips():
    scale = action_scale_vector()
    names = list(C.dof_names())
    assert scale[names.index("L_Knee_y")] == 5.0 and scale[names.index("R_Knee_y")] == 5.0
    assert scale[names.index("L_Knee_x")] == pytest.approx(np.pi)
    a = np.linspace(-2, 2, 69)
    t = action_to_target(a)
    np.testing.assert_allclose(t, np.clip(a, -1, 1) * scale)
    tt = action_to_target(torch.tensor(a, dtype=torch.float32).reshape(1, 1, 69))
    assert tt.shape == (1, 1, 69) and tt.dtype == torch.float32
    np.testing.assert_allclose(tt.reshape(-1).numpy(), t, rtol=1e-6)
    np.testing.assert_allclose(target_to_action(action_to_target(a * 0.3)), a * 0.3)
    cfg = HumanoidConfig(action_scale_overrides={"L_Elbow_y": 2.0}, clip_actions=False)
    assert action_to_target(np.full(69, 1.5), cfg)[names.index("L_Elbow_y")] == 3.0
