"""The threaded MuJoCo backend: shapes, determinism, state round trip against MuJoCo's own
functions, reset, ball-contact classification on constructed throws, instability flags."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from lma_core.errors import SimulationError
from lma_core.sim.backend import CONTACT_KINDS, PhysicsBackend, contact_kind
from lma_core.sim.backend_mujoco import MujocoBackend
from lma_core.sim.pd import action_to_target
from lma_core.sim.scene import build_scene
from lma_core.sim.sport import SportPreset, load_sport

TT = load_sport("table_tennis")


@pytest.fixture(scope="module")
def tt2():
    return build_scene(TT, num_players=2)


@pytest.fixture(scope="module")
def rackets():
    return build_scene(TT, num_players=2, players="kinematic_racket")


def _throw(be, pos, vel, steps, hold_rackets=False):
    """Put the ball at pos with vel, step; returns the per-step contact flags [steps, K]."""
    st = be.state()
    qpos, qvel = st.qpos.clone(), st.qvel.clone()
    ix = be.index
    qpos[:, ix.ball_qpos] = torch.tensor([*pos, 1, 0, 0, 0], dtype=torch.float64)
    qvel[:, ix.ball_qvel] = torch.tensor([*vel, 0, 0, 0], dtype=torch.float64)
    be.write_state(torch.arange(be.num_worlds), qpos, qvel)
    flags, where, sub = [], [], []
    for _ in range(steps):
        be.step(None if ix.actuators_per_player == 0 else torch.zeros(be.num_worlds, ix.num_players, 69, dtype=torch.float64))
        s = be.state()
        flags.append(s.ball_contact[0].clone())
        where.append(s.ball_contact_pos[0].clone())
        sub.append(s.ball_contact_substep[0].clone())
    return torch.stack(flags), torch.stack(where), torch.stack(sub)


def test_shapes_and_protocol(tt2):
    be = MujocoBackend(tt2, 3, threads=1)
    assert isinstance(be, PhysicsBackend)
    s = be.state()
    N, P, m = 3, 2, tt2.model
    shapes = {"qpos": (N, m.nq), "qvel": (N, m.nv), "body_pos": (N, P, 24, 3), "body_quat": (N, P, 24, 4),
              "body_linvel": (N, P, 24, 3), "body_angvel": (N, P, 24, 3), "racket_pos": (N, P, 3),
              "racket_quat": (N, P, 4), "racket_linvel": (N, P, 3), "ball_pos": (N, 3), "ball_vel": (N, 3),
              "ball_contact": (N, len(CONTACT_KINDS)), "ball_contact_pos": (N, 7, 3), "ball_contact_substep": (N, 7),
              "nonfoot_floor_contact": (N, P), "time": (N,), "unstable": (N,)}
    for k, shape in shapes.items():
        assert tuple(getattr(s, k).shape) == shape, k
    assert s.ball_contact.dtype == torch.bool and s.unstable.dtype == torch.bool
    assert s.ball_contact_substep.dtype == torch.int64
    be.step(torch.zeros(N, P, 69))
    assert s.time[0] == pytest.approx(1 / 30)  # the same tensors, updated in place
    assert s.body_pos.data_ptr() == be.state().body_pos.data_ptr()
    be.close()


def test_shapes_without_players_ball_or_humanoids(rackets):
    ground = MujocoBackend(build_scene(SportPreset(), num_players=1, sport="ground"), 2, threads=1)
    s = ground.state()
    assert tuple(s.racket_pos.shape) == (2, 1, 3) and not s.racket_pos.any() and not s.ball_pos.any()
    be = MujocoBackend(rackets, 2, threads=1)
    s = be.state()
    assert tuple(s.body_pos.shape) == (2, 2, 0, 3) and tuple(s.racket_pos.shape) == (2, 2, 3)
    be.step(None)
    be.step(torch.zeros(2, 2, 0))
    with pytest.raises(SimulationError, match="no actuators"):
        be.step(torch.zeros(2, 2, 69))
    with pytest.raises(SimulationError, match="ctrl must have shape"):
        ground.step(torch.zeros(2, 69))
    none = MujocoBackend(build_scene(TT, num_players=0, with_ball=True), 1, threads=1)
    assert tuple(none.state().racket_pos.shape) == (1, 0, 3) and none.state().ball_pos[0, 2] > 1.0
    for b in (ground, be, none):
        b.close()


def _random_ctrl(gen, n, p, cfg):
    return action_to_target(torch.rand(n, p, 69, generator=gen, dtype=torch.float64) * 2 - 1, cfg)


def test_deterministic_across_runs_and_threads(tt2):
    runs = []
    for threads in (1, 2, 2):
        be = MujocoBackend(tt2, 4, threads=threads)
        g = torch.Generator().manual_seed(3)
        for _ in range(8):
            be.step(_random_ctrl(g, 4, 2, TT.humanoid))
        runs.append(be.state().qpos.clone())
        be.close()
    assert torch.equal(runs[0], runs[1]) and torch.equal(runs[1], runs[2])
    assert not torch.equal(runs[0][0], runs[0][1])  # different ctrl per world -> different states


def test_write_state_round_trip_against_mujoco(tt2):
    be = MujocoBackend(tt2, 2, threads=1)
    m = tt2.model
    g = torch.Generator().manual_seed(0)
    qpos, qvel = be.state().qpos.clone(), be.state().qvel.clone()
    for pl in be.index.players:
        qpos[:, pl.qpos.start + 7: pl.qpos.stop] += 0.4 * torch.randn(2, 69, generator=g, dtype=torch.float64)
    qvel += torch.randn(qvel.shape, generator=g, dtype=torch.float64)
    be.write_state(torch.tensor([0, 1]), qpos, qvel)
    s = be.state()
    assert torch.equal(s.qpos, qpos) and torch.equal(s.qvel, qvel)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos[1].numpy(), qvel[1].numpy()
    mujoco.mj_forward(m, d)
    res = np.zeros(6)
    for p, pl in enumerate(be.index.players):
        np.testing.assert_allclose(s.body_pos[1, p].numpy(), d.xpos[pl.body_ids], atol=1e-12)
        np.testing.assert_allclose(s.body_quat[1, p].numpy(), d.xquat[pl.body_ids], atol=1e-12)
        for j, b in enumerate(pl.body_ids):
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, int(b), res, 0)
            np.testing.assert_allclose(s.body_angvel[1, p, j].numpy(), res[:3], atol=1e-9)
            np.testing.assert_allclose(s.body_linvel[1, p, j].numpy(), res[3:], atol=1e-9)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, pl.racket_body, res, 0)
        np.testing.assert_allclose(s.racket_linvel[1, p].numpy(), res[3:], atol=1e-9)
        np.testing.assert_allclose(s.racket_pos[1, p].numpy(), d.site_xpos[pl.racket_site], atol=1e-12)
    assert np.abs(s.body_linvel[1].numpy()).max() > 0.5  # the velocities were really non-trivial
    np.testing.assert_allclose(s.ball_vel[1].numpy(), qvel[1, be.index.ball_qvel][:3].numpy())
    be.close()


def test_reset_worlds(tt2):
    be = MujocoBackend(tt2, 2, threads=1)
    g = torch.Generator().manual_seed(1)
    for _ in range(3):
        be.step(_random_ctrl(g, 2, 2, TT.humanoid))
    moved = be.state().qpos[0].clone()
    be.reset_worlds(torch.tensor([1]))
    s = be.state()
    np.testing.assert_array_equal(s.qpos[1].numpy(), tt2.model.key_qpos[0])
    assert s.time[1] == 0.0 and not s.qvel[1].any() and torch.equal(s.qpos[0], moved)
    be.close()


def test_ball_drop_is_a_surface_contact(rackets):
    be = MujocoBackend(rackets, 1, threads=1)
    flags, where, sub = _throw(be, (-0.5, 0.1, 0.76 + 0.02 + 0.3), (0, 0, 0), 12)
    k = contact_kind("surface")
    steps = torch.nonzero(flags.any(1)).flatten()
    assert len(steps) >= 1 and flags[steps[0]].nonzero().flatten().tolist() == [k]
    np.testing.assert_allclose(where[steps[0], k].numpy(), [-0.5, 0.1, 0.76], atol=0.01)
    assert 0 <= int(sub[steps[0], k]) < be.index.n_substeps
    # 30 cm free fall takes 0.247 s: the bounce is in control step 7 (0.233-0.267 s)
    assert int(steps[0]) == 7
    be.close()


def test_ball_at_the_net_and_at_a_racket(rackets):
    be = MujocoBackend(rackets, 1, threads=1)
    flags, _, _ = _throw(be, (-0.4, 0.0, 0.76 + 0.08), (6.0, 0, 0), 6)
    first = int(torch.nonzero(flags.any(1))[0, 0])
    assert flags[first].nonzero().flatten().tolist() == [contact_kind("net")]  # then it drops onto the table
    assert be.state().ball_pos[0, 0] < 0  # bounced back
    be.reset_worlds(torch.arange(1))
    face = be.state().racket_pos[0, 1].numpy()  # player 1's racket faces -x
    flags, where, _ = _throw(be, face + [-0.3, 0, 0], (6.0, 0, 0), 4)
    hit = flags[:, contact_kind("racket_1")]
    assert hit.any() and not flags[:, contact_kind("racket_0")].any()
    assert abs(where[hit.nonzero()[0, 0], contact_kind("racket_1"), 0] - face[0]) < 0.02
    be.close()


def test_ball_on_a_player_is_a_body_contact(tt2):
    be = MujocoBackend(tt2, 1, threads=1)
    head = be.state().body_pos[0, 0, 13].numpy()
    flags, _, _ = _throw(be, head + [0, 0, 0.5], (0, 0, 0), 12)
    assert flags[:, contact_kind("body_0")].any()
    assert not flags[:, contact_kind("body_1")].any() and not flags[:, contact_kind("surface")].any()
    be.close()


def test_lying_humanoid_touches_the_floor_with_non_feet():
    sc = build_scene(SportPreset(), num_players=1, sport="ground")
    be = MujocoBackend(sc, 2, threads=1)
    be.step(torch.zeros(2, 1, 69))
    assert not be.state().nonfoot_floor_contact.any()  # standing: feet only
    qpos, qvel = be.state().qpos.clone(), be.state().qvel.clone()
    qpos[1, 2] = 0.07  # pelvis 7 cm above the floor, pitched forward 90 degrees (lying face down)
    qpos[1, 3:7] = torch.tensor([np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0], dtype=torch.float64)
    be.write_state(torch.tensor([1]), qpos[1:], qvel[1:])
    be.step(torch.zeros(2, 1, 69))
    assert be.state().nonfoot_floor_contact.tolist() == [[False], [True]]
    be.close()


def test_nan_world_is_flagged_and_others_go_on(tt2):
    be = MujocoBackend(tt2, 3, threads=2)
    qpos, qvel = be.state().qpos.clone(), be.state().qvel.clone()
    qvel[1, 10] = float("nan")
    be.write_state(torch.tensor([1]), qpos[1:2], qvel[1:2])
    be.step(torch.zeros(3, 2, 69))
    s = be.state()
    assert s.unstable.tolist() == [False, True, False]
    assert torch.isfinite(s.qpos[0]).all() and torch.isfinite(s.qpos[2]).all()
    be.reset_worlds(torch.tensor([1]))
    be.step(torch.zeros(3, 2, 69))
    assert not be.state().unstable.any()
    be.close()


def test_bad_world_ids_and_state_shapes(tt2):
    be = MujocoBackend(tt2, 2, threads=1)
    with pytest.raises(SimulationError, match="world ids"):
        be.reset_worlds(torch.tensor([2]))
    with pytest.raises(SimulationError, match="write_state needs"):
        be.write_state(torch.tensor([0]), torch.zeros(1, 5), torch.zeros(1, 5))
    be.close()


def test_bench_smoke():
    from lma_core.sim import bench_sim

    prof = bench_sim.mj_step_profile("table_tennis", 1, steps=20)
    assert prof["us_per_step_cpu"] > 0 and 0 < prof["timer_share_of_step"]["constraint"] < 1
    rate = bench_sim.control_step_rate("tennis", 2, threads=2, worlds=2, seconds=0.05, ball="in_play")
    assert rate["control_steps_per_s"] > 0 and rate["unstable_worlds"] == 0


def _fire_at_hand(preset, speed, phase):
    sc = build_scene(preset, num_players=1)
    be = MujocoBackend(sc, 1, threads=1)
    hand = be.datas[0].geom_xpos[sc.index.players[0].body_geoms[18]].copy()  # L_Hand box, arm stretched sideways
    flags, _, _ = _throw(be, hand + [0, 0, 0.5 + phase * speed * sc.index.timestep / 4], (0, 0, -speed), 4)
    be.close()
    return bool(flags[:, contact_kind("body_0")].any())


def test_fast_tennis_ball_cannot_step_over_a_hand():
    """25 m/s = 28 cm per physics step against a 3.3 cm thick hand: found only thanks to ball substeps."""
    tennis = load_sport("tennis")
    assert all(_fire_at_hand(tennis, 25.0, k) for k in range(4))
    coarse = load_sport("tennis", ["physics.ball_refine_max=1"])
    assert not all(_fire_at_hand(coarse, 25.0, k) for k in range(4))


@pytest.mark.parametrize("sport", ["table_tennis", "tennis"])
def test_ball_on_a_head_never_gains_speed(sport):
    """Ball-body contacts run at whatever step the ball gets there: they must stay stable."""
    sc = build_scene(load_sport(sport), num_players=1)
    be = MujocoBackend(sc, 1, threads=1)
    for drop, v0 in ((0.1, 0.0), (0.5, 0.0), (0.3, -5.0), (0.5, -12.0)):
        be.reset_worlds(torch.arange(1))
        top = be.state().body_pos[0, 0, 13].numpy() + [0, 0, 0.25]  # above the head box
        _throw(be, top + [0, 0, drop], (0, 0, v0), 1)  # one step of flight (the drop takes longer)
        impact = float(np.sqrt(v0**2 + 2 * 9.81 * drop))
        touched, fastest_up = False, 0.0
        for _ in range(12):
            be.step(torch.zeros(1, 1, 69, dtype=torch.float64))
            touched |= bool(be.state().ball_contact[0, contact_kind("body_0")])
            fastest_up = max(fastest_up, float(be.state().ball_vel[0, 2]))
        assert touched and fastest_up < 0.5 * impact
    be.close()


@pytest.mark.parametrize("sport", ["table_tennis", "tennis"])
def test_ball_on_the_racket_face_centre_is_a_hit_not_a_fault(sport):
    """The paddle face overlaps the hand box; the racket hand must not steal the hit as a body fault."""
    sc = build_scene(load_sport(sport), num_players=1)
    be = MujocoBackend(sc, 1, threads=1)
    st = be.state()
    face = st.racket_pos[0, 0].numpy()
    d = be.datas[0]
    normal = d.site_xmat[sc.index.players[0].racket_site].reshape(3, 3)[:, 2]
    for side in (1.0, -1.0):  # either side of the face
        flags, _, _ = _throw(be, face + side * 0.15 * normal, -side * 3.0 * normal, 3)
        assert flags[:, contact_kind("racket_0")].any(), side
        assert not flags[:, contact_kind("body_0")].any(), side
        be.reset_worlds(torch.arange(1))
    be.close()


def test_numpy_write_state_and_numpy_state_share_the_tensor_path(tt2):
    """write_state with numpy arrays is write_state with tensors; numpy_state() views state()'s buffers."""
    a, b = MujocoBackend(tt2, 2, 1), MujocoBackend(tt2, 2, 1)
    st = a.state()
    qpos, qvel = st.qpos.clone(), st.qvel.clone()
    qvel += 0.3 * torch.randn(qvel.shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    a.write_state(torch.tensor([1]), qpos[1:], qvel[1:])
    b.write_state(np.array([1]), qpos[1:].numpy(), qvel[1:].numpy())
    ctrl = torch.zeros(2, 2, 69, dtype=torch.float64)
    for _ in range(3):
        a.step(ctrl)
        b.step(ctrl)
    for name in ("qpos", "qvel", "body_pos", "body_linvel", "body_angvel", "racket_linvel", "ball_vel"):
        assert torch.equal(getattr(a.state(), name), getattr(b.state(), name)), name
    arrays = b.numpy_state()
    assert np.shares_memory(arrays["qpos"], b.state().qpos.numpy())
    assert np.shares_memory(arrays["body_linvel"], b.state().body_linvel.numpy())
    a.close()
    b.close()
