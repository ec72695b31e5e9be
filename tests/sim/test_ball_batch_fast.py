"""The batched ball world's fast stepping (rackets integrated outside ``qpos``, unreachable
obstacles left out of a control step's contact tests) against the plain stepping it replaced:
equal bit for bit, at one world (the rally) and many, with balls near and far from everything."""

from __future__ import annotations

import math

import pytest
import torch

from lma_core.sim.ball_batch import BatchedBallBackend
from lma_core.sim.scene import build_scene
from lma_core.sim.sport import load_sport
from tests.sim.ball_batch_reference import ReferenceBallBackend


def _random_worlds(be, gen: torch.Generator, sport: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Balls over the whole play area (some at a racket, some in flight, some rolling), rackets
    swinging with random linear and angular velocities."""
    n, ix = be.num_worlds, be.index
    st = be.state()
    q, v = st.qpos.clone(), st.qvel.clone()
    half = be.hl + (1.0 if sport == "table_tennis" else 4.0)
    u = lambda *s: torch.rand(*s, generator=gen, dtype=torch.float64)  # noqa: E731
    ball = torch.stack([(2 * u(n) - 1) * half, (2 * u(n) - 1) * be.hw, be.r + u(n) * 2.0], -1)
    speed = 30.0 if sport == "tennis" else 12.0
    for k, pl in enumerate(ix.players):
        rp = torch.stack([(2 * u(n) - 1) * half, (2 * u(n) - 1) * be.hw, 0.3 + u(n) * 1.5], -1)
        rq = torch.randn(n, 4, generator=gen, dtype=torch.float64)
        q[:, pl.qpos] = torch.cat([rp, rq / rq.norm(dim=-1, keepdim=True)], -1)
        v[:, pl.qvel] = torch.cat([(2 * u(n, 3) - 1) * 8.0, (2 * u(n, 3) - 1) * 30.0], -1)
        if k == 0:  # a third of the balls start right at player 0's racket, flying at it
            at = u(n) < 1 / 3
            ball = torch.where(at.unsqueeze(-1), rp + 0.05 * torch.randn(n, 3, generator=gen, dtype=torch.float64), ball)
    vel = (2 * u(n, 3) - 1) * speed
    q[:, ix.ball_qpos] = torch.cat([ball, torch.tensor([[1.0, 0, 0, 0]], dtype=q.dtype).expand(n, 4)], -1)
    v[:, ix.ball_qvel] = torch.cat([vel, torch.zeros(n, 3, dtype=v.dtype)], -1)
    return q, v


@pytest.mark.parametrize("sport,worlds", [("table_tennis", 1), ("table_tennis", 64), ("tennis", 1), ("tennis", 64)])
def test_fast_stepping_equals_the_plain_stepping_bit_for_bit(sport, worlds):
    scene = build_scene(load_sport(sport), 2, players="kinematic_racket", with_ball=True)
    fast, ref = BatchedBallBackend(scene, worlds), ReferenceBallBackend(scene, worlds)
    gen = torch.Generator().manual_seed(7)
    contacts = 0
    for episode in range(12 if worlds == 1 else 3):
        q, v = _random_worlds(fast, gen, sport)
        for be in (fast, ref):
            be.write_state(torch.arange(worlds), q, v)
        for _ in range(30):
            fast.step(None)
            ref.step(None)
            a, b = fast.state(), ref.state()
            for k in ("qpos", "qvel", "ball_contact", "ball_contact_pos", "ball_contact_substep", "time", "unstable"):
                assert torch.equal(getattr(a, k), getattr(b, k)), (episode, k)
            contacts += int(a.ball_contact.sum())
    assert contacts > 0  # the cases did touch things


def test_an_unreachable_step_skips_every_contact_test():
    scene = build_scene(load_sport("table_tennis"), 2, players="kinematic_racket", with_ball=True)
    be = BatchedBallBackend(scene, 1)
    st = be.state()
    q, v = st.qpos.clone(), st.qvel.clone()
    q[0, be.index.ball_qpos] = torch.tensor([0.9, 0.0, 1.6, 1, 0, 0, 0], dtype=q.dtype)  # high above the far half
    v[0, be.index.ball_qvel] = torch.tensor([1.0, 0.0, 0.0, 0, 0, 0], dtype=v.dtype)
    be.write_state(torch.arange(1), q, v)
    st = be.state()
    assert be._reach(st.racket_pos, st.racket_linvel) == (False, False, False, False)
    q[0, be.index.ball_qpos.start + 0] = 0.0  # over the net: the net may be touched, the rest not
    q[0, be.index.ball_qpos.start + 2] = be.top + be.net_h
    be.write_state(torch.arange(1), q, v)
    assert be._reach(st.racket_pos, st.racket_linvel)[2]
    q[0, be.index.ball_qpos.start + 2] = math.nan  # a non-finite ball: nothing is skipped
    be.write_state(torch.arange(1), q, v)
    assert all(be._reach(st.racket_pos, st.racket_linvel))
