"""The latent tier's world: kinematic bodies over the ball world, behind the PhysicsBackend seam."""

from __future__ import annotations

import math

import pytest
import torch

from lma_core.sim.backend import contact_kind
from lma_core.sim.backend_kinematic import BodyShapes, ball_body_distance, lowest_point, make_kinematic_backend
from lma_core.sim.constants import BODY_NAMES
from lma_core.sim.events import REASON
from lma_core.sim.humanoid import racket_grip
from lma_core.sim.sport import load_sport
from lma_core.sim.vec_env import SportVecEnv
from lma_core.skeleton.rotations import quat_mul, quat_rotate
from tests.sim.kinematic_models import IncrementModel

HAND = BODY_NAMES.index("R_Hand")


def _backend(sport="table_tennis", worlds=3, players=1, ball="batched"):
    pre = load_sport(sport)
    return pre, make_kinematic_backend(pre, worlds, players, IncrementModel(), ball=ball, threads=1)


def _wiggle(n, p, gen, scale=0.02):
    a = torch.randn(n, p, IncrementModel.feature_dim, generator=gen) * scale
    a[..., :3] *= 0.5
    return a


@pytest.mark.parametrize("players", [1, 2])
def test_racket_is_held_at_the_grip_every_step(players):
    pre, be = _backend(players=players)
    gpos, gquat = (torch.as_tensor(x, dtype=torch.float32) for x in racket_grip(pre.scene.racket))
    gen = torch.Generator().manual_seed(0)
    for _ in range(10):
        be.step(_wiggle(3, players, gen))
        st = be.state()
        hp, hq = st.body_pos[:, :, HAND], st.body_quat[:, :, HAND]
        want_p = hp + quat_rotate(hq, gpos.expand_as(hp))
        want_q = quat_mul(hq, gquat.expand_as(hq))
        torch.testing.assert_close(st.racket_pos.float(), want_p, atol=2e-5, rtol=0)
        dots = (st.racket_quat.float() * want_q).sum(-1).abs()
        assert float(dots.min()) > 1 - 1e-5


def test_body_state_is_the_models_two_frame_state():
    _, be = _backend()
    gen = torch.Generator().manual_seed(1)
    for _ in range(4):
        be.step(_wiggle(3, 1, gen))
    ref = be.model.kinematic_state(be.prev, be.pose, be.dt)
    st = be.state()
    for got, want in zip((st.body_pos, st.body_quat, st.body_linvel, st.body_angvel), ref):
        torch.testing.assert_close(got, want.reshape(got.shape), atol=1e-5, rtol=1e-5)


def test_the_ball_touching_a_hand_is_a_body_contact_and_ends_the_point():
    pre = load_sport("table_tennis")
    be = make_kinematic_backend(pre, 2, 1, IncrementModel(), threads=1)
    env = SportVecEnv(pre, 2, 1, mode="task", backend=be, seed=0)
    env.reset()
    st = be.state()
    q, v = st.qpos.clone(), st.qvel.clone()
    elbow = st.body_pos[0, 0, BODY_NAMES.index("L_Elbow")].to(q)
    q[0, be.index.ball_qpos] = torch.cat([elbow, torch.tensor([1.0, 0, 0, 0], dtype=q.dtype)])
    v[0, be.index.ball_qvel] = 0.0
    be.write_state(torch.arange(2), q, v)
    _, _, term, _, info = env.step(torch.zeros(2, 1, IncrementModel.feature_dim))
    assert bool(info["events"].body[0, 0]) and not bool(info["events"].body[1, 0])
    assert bool(term[0]) and int(info["reason"][0]) == REASON["body"]


def test_ball_body_distance_on_a_capsule_and_a_box():
    shapes = BodyShapes.neutral()
    pos = torch.zeros(1, 1, 24, 3)
    quat = torch.zeros(1, 1, 24, 4)
    quat[..., 0] = 1.0
    d = ball_body_distance(shapes, pos, quat, torch.tensor([[0.0, 0.0, 5.0]]))
    # every shape sits within a metre of the origin: the ball 5 m up is 4+ m from all of them
    assert float(d.min()) > 3.5
    # a ball at the centre of body 0's box is inside it
    i = int((shapes.box_body == 0).nonzero()[0])
    c = shapes.box_c[i]
    inside = ball_body_distance(shapes, pos, quat, c.view(1, 3))
    assert float(inside[0, 0, len(shapes.cap_body) + i]) < 0


def test_lowest_point_marks_a_lying_body_as_ground_contact():
    _, be = _backend(worlds=1)
    st = be.state()
    assert not bool(st.nonfoot_floor_contact.any())  # standing in the start pose
    low = lowest_point(be.shapes, st.body_pos, st.body_quat)
    feet = [BODY_NAMES.index(b) for b in ("L_Toe", "R_Toe", "L_Ankle", "R_Ankle")]
    assert float(low[0, 0, feet].min()) == pytest.approx(0.0, abs=0.03)  # IncrementModel stands near the floor
    a = torch.zeros(1, 1, IncrementModel.feature_dim)
    a[0, 0, 3] = math.pi / 2  # tip over: 90 degrees about world x
    a[0, 0, 2] = -0.7
    be.step(a)
    assert bool(be.state().nonfoot_floor_contact[0, 0])


def test_resets_put_players_at_their_seats_facing_the_net():
    pre, be = _backend(players=2, worlds=2)
    gen = torch.Generator().manual_seed(2)
    for _ in range(5):
        be.step(_wiggle(2, 2, gen, 0.05))
    be.reset_worlds(torch.tensor([1]))
    st = be.state()
    for p, (x, y) in enumerate(pre.scene.player_start[:2]):
        assert st.body_pos[1, p, 0, :2].tolist() == pytest.approx([x, y], abs=1e-5)
        heading = quat_rotate(st.body_quat[1, p, 0], torch.tensor([1.0, 0, 0]))
        assert float(heading[0]) == pytest.approx(1.0 if p == 0 else -1.0, abs=1e-5)
    assert float(st.body_linvel[1].abs().max()) == 0.0  # at rest after a reset
    assert float(st.body_linvel[0].abs().max()) > 0.0   # the other world keeps moving


@pytest.mark.parametrize("sport", ["table_tennis", "tennis"])
def test_sport_env_runs_on_either_ball_engine_with_the_same_free_flight(sport):
    pre = load_sport(sport)
    envs = [SportVecEnv(pre, 4, 1, mode="task", backend=make_kinematic_backend(pre, 4, 1, IncrementModel(), ball=b, threads=1),
                        seed=3) for b in ("batched", "mujoco")]
    obs = [e.reset() for e in envs]
    torch.testing.assert_close(obs[0]["s_g"], obs[1]["s_g"])
    zero = torch.zeros(4, 1, IncrementModel.feature_dim)
    for _ in range(6):  # the machine's ball is in the air: identical flight, identical observations
        outs = [e.step(zero) for e in envs]
        torch.testing.assert_close(outs[0][0]["s_g"], outs[1][0]["s_g"], atol=1e-4, rtol=0)
        torch.testing.assert_close(outs[0][0]["s_t"], outs[1][0]["s_t"])
    for _ in range(60):
        o, r, term, trunc, info = envs[0].step(zero)
        assert torch.isfinite(r).all() and torch.isfinite(o["s_t"]).all()


def test_the_body_fault_needs_the_ball_not_the_racket():
    _, be = _backend(worlds=1)
    st = be.state()
    q, v = st.qpos.clone(), st.qvel.clone()
    q[0, be.index.ball_qpos] = torch.cat([st.racket_pos[0, 0].to(q) + torch.tensor([0, 0, 0.05], dtype=q.dtype),
                                          torch.tensor([1.0, 0, 0, 0], dtype=q.dtype)])
    v[0, be.index.ball_qvel] = torch.tensor([0, 0, -1.0, 0, 0, 0], dtype=v.dtype)
    be.write_state(torch.arange(1), q, v)
    be.step(torch.zeros(1, 1, IncrementModel.feature_dim))
    c = be.state().ball_contact[0]
    assert bool(c[contact_kind("racket_0")]) and not bool(c[contact_kind("body_0")])


def _shape_points_one_by_one(shapes, body_pos, body_quat, ball):
    """The shape distances and lowest points with one rotation per capsule end and box axis (as
    first written): the batched rotations must give these numbers bit for bit."""
    from lma_core.skeleton.rotations import quat_rotate_inv

    b = ball[:, None, None, :]
    q, p = body_quat[:, :, shapes.cap_body], body_pos[:, :, shapes.cap_body]
    a, e = p + quat_rotate(q, shapes.cap_p0.expand_as(p)), p + quat_rotate(q, shapes.cap_p1.expand_as(p))
    ab = e - a
    t = ((b - a) * ab).sum(-1) / ab.pow(2).sum(-1).clamp_min(1e-12)
    d_cap = (b - (a + t.clamp(0, 1).unsqueeze(-1) * ab)).norm(dim=-1) - shapes.cap_r
    qb, pb = body_quat[:, :, shapes.box_body], body_pos[:, :, shapes.box_body]
    out = quat_rotate_inv(qb, b.expand_as(pb) - pb) - shapes.box_c
    out = out.abs() - shapes.box_h
    dist = torch.cat([d_cap, out.clamp_min(0).norm(dim=-1) + out.max(-1).values.clamp_max(0)], -1)
    low = torch.full(body_pos.shape[:2] + (len(BODY_NAMES),), float("inf"))
    low[:, :, shapes.cap_body] = torch.minimum(a[..., 2], e[..., 2]) - shapes.cap_r
    centre_z = (pb + quat_rotate(qb, shapes.box_c.expand_as(pb)))[..., 2]
    ez = torch.stack([quat_rotate(qb, torch.eye(3)[i].expand_as(pb))[..., 2] for i in range(3)], -1)
    low[:, :, shapes.box_body] = centre_z - (ez.abs() * shapes.box_h).sum(-1)
    return dist, low


@pytest.mark.parametrize("n", [1, 3, 64])
def test_batched_shape_rotations_equal_one_by_one_bit_for_bit(n):
    from lma_core.skeleton.rotations import quat_normalize

    gen = torch.Generator().manual_seed(2)
    shapes = BodyShapes.neutral()
    body_pos = torch.randn(n, 2, 24, 3, generator=gen)
    body_quat = quat_normalize(torch.randn(n, 2, 24, 4, generator=gen))
    ball = torch.randn(n, 3, generator=gen)
    dist, low = _shape_points_one_by_one(shapes, body_pos, body_quat, ball)
    assert torch.equal(ball_body_distance(shapes, body_pos, body_quat, ball), dist)
    assert torch.equal(lowest_point(shapes, body_pos, body_quat), low)
