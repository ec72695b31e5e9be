"""Ball flight helpers against closed forms, scipy's ODE solver and hand arithmetic."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from lma_core.sim.ball import (
    Court, aim, flattest_landing_x, home_target, in_half, mirror, predict_crossing, predict_landing,
    sample_ball_target, sample_launch, self_target, simulate,
)
from lma_core.sim.env_config import EpisodeConfig, LaunchConfig

TT = Court(half_length=1.37, half_width=0.7625, surface_z=0.76, net_top=0.9125, ball_radius=0.02)
TENNIS = Court(half_length=11.885, half_width=4.115, surface_z=0.0, net_top=1.0, ball_radius=0.032)
TENNIS_LAUNCH = LaunchConfig(first="aimed", origin_lo=(12.5, -3.0, 1.2), origin_hi=(12.5, 3.0, 1.2),
                             speed=(12.0, 18.0), land_y=(-3.0, 3.0), land_x_min=5.0, land_end_margin=0.3)


def _scipy_landing(court: Court, p0, v0):
    k, g = court.drag, court.gravity

    def f(_, y):
        v = y[3:]
        return np.concatenate([v, -k * np.linalg.norm(v) * v + [0, 0, -g]])

    def hit(_, y):
        return y[2] - court.land_z
    hit.terminal, hit.direction = True, -1
    sol = solve_ivp(f, (0, 5), np.concatenate([p0, v0]), events=hit, rtol=1e-10, atol=1e-12)
    return sol.y_events[0][0]


def test_closed_form_landing_matches_fine_integration():
    pos = torch.tensor([[1.2, 0.1, 1.3], [-0.5, -0.3, 0.9]], dtype=torch.float64)
    vel = torch.tensor([[-4.0, 0.5, 1.0], [3.0, 0.0, -1.0]], dtype=torch.float64)
    land = predict_landing(TT, pos, vel)
    ps, _ = simulate(TT, pos, vel, 1.0, 4000, bounce=False)
    for i in range(2):
        below = (ps[:, i, 2] < TT.land_z).nonzero()[0, 0]
        np.testing.assert_allclose(land[i, :2].numpy(), ps[below, i, :2].numpy(), atol=1.5e-3)
    # hand check, ball 1: z(t) = 0.9 - t - 4.905 t^2 = 0.78 -> t = (-1 + sqrt(1 + 4*4.905*0.12)) / (2*4.905)
    t = (-1 + (1 + 4 * 4.905 * 0.12) ** 0.5) / (2 * 4.905)
    assert abs(land[1, 0].item() - (-0.5 + 3.0 * t)) < 1e-9 and land[1, 2].item() == 0.76


def test_drag_landing_matches_scipy():
    court = Court(half_length=1.37, half_width=0.7625, surface_z=0.76, net_top=0.9125, ball_radius=0.02, drag=0.14)
    p0, v0 = np.array([1.3, 0.2, 1.4]), np.array([-5.0, -0.4, 0.5])
    ref = _scipy_landing(court, p0, v0)
    got = predict_landing(court, torch.tensor(p0), torch.tensor(v0), horizon_s=2.0, steps=400)
    np.testing.assert_allclose(got[:2].numpy(), ref[:2], atol=2e-3)
    free = predict_landing(TT, torch.tensor(p0), torch.tensor(v0))
    assert abs(free[0].item() - ref[0]) > 0.05  # drag matters at this speed: the test could fail


def test_aim_hits_target_with_and_without_drag():
    origin = torch.tensor([[1.37, 0.3, 1.4], [1.37, -0.6, 1.5]], dtype=torch.float64)
    target = torch.tensor([[-0.8, -0.2], [-1.2, 0.5]], dtype=torch.float64)
    speed = torch.tensor([4.0, 5.0], dtype=torch.float64)
    for court, tol in ((TT, 1e-9), (Court(**{**TT.__dict__, "drag": 0.14}), 1e-2)):
        v = aim(court, origin, target, speed)
        assert torch.allclose(v[:, 0], -speed)
        land = torch.stack([torch.tensor(_scipy_landing(court, origin[i].numpy(), v[i].numpy())) for i in range(2)])
        np.testing.assert_allclose(land[:, :2].numpy(), target.numpy(), atol=tol)


def test_flattest_ball_clears_the_net():
    origin = torch.tensor([[1.37, 0.0, 1.3]], dtype=torch.float64)
    speed = torch.tensor([4.0], dtype=torch.float64)
    x_land = flattest_landing_x(TT, origin, speed, 0.03)
    v = aim(TT, origin, torch.stack([x_land, torch.zeros(1, dtype=torch.float64)], -1), speed)
    t = 1.37 / 4.0
    z_net = 1.3 + v[0, 2].item() * t - 0.5 * 9.81 * t * t
    assert abs(z_net - (0.9125 + 0.02 + 0.03)) < 1e-9  # the ball's bottom passes 3 cm over the net top


def test_machine_launches_land_in_the_receivers_half():
    g = torch.Generator().manual_seed(7)
    n = 4000
    receiver = torch.randint(0, 2, (n,), generator=g)
    for court, cfg in ((TT, LaunchConfig()), (TENNIS, TENNIS_LAUNCH)):
        pos, vel = sample_launch(court, cfg, receiver, torch.zeros(n, dtype=torch.bool), g)
        land = predict_landing(court, pos, vel)
        assert in_half(court, land, receiver).all()
        t_net = -pos[:, 0] / vel[:, 0]
        z_net = pos[:, 2] + vel[:, 2] * t_net - 0.5 * court.gravity * t_net ** 2
        assert (z_net > court.net_top + court.ball_radius).all()
        assert (vel[:, 0] * (2 * receiver - 1) > 0).all()  # toward the receiver's side (x < 0 for player 0)
        s = cfg.speed
        assert (vel[:, 0].abs() >= s[0] - 1e-5).all() and (vel[:, 0].abs() <= s[1] + 1e-5).all()
        depth = land[:, 0].abs()
        assert depth.max() <= court.half_length - cfg.land_end_margin + 1e-5 and depth.min() >= cfg.land_x_min
    pos, vel = sample_launch(TT, LaunchConfig(), receiver, torch.ones(n, dtype=torch.bool), g)
    assert torch.allclose(pos[:, 2], torch.full((n,), 1.4)) and (pos[:, 0] == 0).all()
    speed = -vel[:, 0] * (1 - 2 * receiver)
    assert (speed >= 2.0).all() and (speed <= 3.0).all() and (vel[:, 2] == 0).all()


def test_return_like_launches_share_origin_speed_and_landing():
    g = torch.Generator().manual_seed(11)
    n = 4000
    receiver = torch.randint(0, 2, (n,), generator=g)
    cfg = LaunchConfig(return_share=0.5)
    pos, vel = sample_launch(TT, cfg, receiver, torch.zeros(n, dtype=torch.bool), g)
    own = mirror(pos, receiver)  # the launch box as written, for player 0
    like = own[:, 2] < cfg.origin_lo[2]  # the return box lies below the machine's (0.85-1.3 vs 1.3-1.6)
    share = like.double().mean().item()
    assert 0.46 < share < 0.54
    land = mirror(predict_landing(TT, pos, vel), receiver)
    assert torch.allclose((-land[like, 0]).min(), torch.tensor(cfg.return_land_x[0], dtype=land.dtype), atol=0.02)
    assert (-land[like, 0] <= cfg.return_land_x[1] + 0.02).all() and (-land[like, 0] >= cfg.return_land_x[0] - 0.02).all()
    assert (land[like, 1].abs() <= cfg.return_land_y[1] + 0.02).all()
    speed = vel[:, 0].abs()
    assert (speed[like] >= cfg.return_speed[0] - 1e-5).all() and (speed[like] <= cfg.return_speed[1] + 1e-5).all()
    assert (own[like, 0] >= cfg.return_origin_lo[0] - 1e-6).all() and (own[like, 0] <= cfg.return_origin_hi[0] + 1e-6).all()
    t_net = -pos[:, 0] / vel[:, 0]
    z_net = pos[:, 2] + vel[:, 2] * t_net - 0.5 * TT.gravity * t_net ** 2
    assert (z_net > TT.net_top + TT.ball_radius).all()
    assert in_half(TT, mirror(land, receiver), receiver).all()
    # share 0 keeps the machine's random stream exactly
    a = sample_launch(TT, LaunchConfig(), receiver, torch.zeros(n, dtype=torch.bool), torch.Generator().manual_seed(3))
    b = sample_launch(TT, LaunchConfig(return_share=0.0, return_speed=(1.0, 2.0)), receiver,
                      torch.zeros(n, dtype=torch.bool), torch.Generator().manual_seed(3))
    assert torch.equal(a[1], b[1])
    with pytest.raises(ValueError, match="return_share"):
        LaunchConfig(return_share=1.5)


def test_first_toss_share_opens_the_other_episodes_with_aimed_balls():
    g = torch.Generator().manual_seed(5)
    n = 4000
    receiver = torch.zeros(n, dtype=torch.long)
    pos, vel = sample_launch(TT, LaunchConfig(first_toss_share=0.3), receiver, torch.ones(n, dtype=torch.bool), g)
    tossed = (pos[:, 0] == 0) & (pos[:, 2] == 1.4)
    assert 0.27 < tossed.double().mean().item() < 0.33
    assert (pos[~tossed, 0] >= 1.37 - 1e-6).all()  # the rest start in the machine's box
    later, _ = sample_launch(TT, LaunchConfig(first_toss_share=0.3), receiver, torch.zeros(n, dtype=torch.bool), g)
    assert (later[:, 0] != 0).all()  # later balls are never tossed
    with pytest.raises(ValueError, match="first_toss_share"):
        LaunchConfig(first_toss_share=-0.1)


def test_first_away_share_tosses_the_opening_ball_into_the_other_half():
    n = 4000
    receiver = torch.zeros(n, dtype=torch.long)
    cfg = LaunchConfig(first_toss_share=0.3, first_away_share=0.5)
    pos, vel, away = sample_launch(TT, cfg, receiver, torch.ones(n, dtype=torch.bool),
                                   torch.Generator().manual_seed(5), with_away=True)
    tossed = (pos[:, 0] == 0) & (pos[:, 2] == 1.4)
    assert 0.47 < away.double().mean().item() < 0.53
    assert (tossed[away]).all() and (vel[away, 0] > 0).all()  # from the toss box, away from player 0 (x < 0)
    assert (vel[tossed & ~away, 0] < 0).all()
    assert 0.27 < (tossed & ~away).double().mean().item() < 0.33
    # the same uniform decides: without away balls the toss/aimed split is the old one, ball for ball
    old_pos, old_vel = sample_launch(TT, LaunchConfig(first_toss_share=0.3), receiver, torch.ones(n, dtype=torch.bool),
                                     torch.Generator().manual_seed(5))
    assert torch.equal(old_pos[~away], pos[~away]) and torch.equal(old_vel[~away], vel[~away])
    # mirrored for a receiver on the other side; later balls are never tossed away
    _, vel1, away1 = sample_launch(TT, cfg, torch.ones(n, dtype=torch.long), torch.ones(n, dtype=torch.bool),
                                   torch.Generator().manual_seed(5), with_away=True)
    assert torch.equal(away1, away) and (vel1[away1, 0] < 0).all()
    _, _, later = sample_launch(TT, cfg, receiver, torch.zeros(n, dtype=torch.bool), torch.Generator().manual_seed(5),
                                with_away=True)
    assert not later.any()
    with pytest.raises(ValueError, match="first_away_share"):
        LaunchConfig(first_toss_share=0.6, first_away_share=0.5)


def test_launch_stream_is_seeded():
    r = torch.tensor([0, 1, 0])
    f = torch.tensor([True, False, False])
    a = sample_launch(TT, LaunchConfig(), r, f, torch.Generator().manual_seed(3))
    b = sample_launch(TT, LaunchConfig(), r, f, torch.Generator().manual_seed(3))
    c = sample_launch(TT, LaunchConfig(), r, f, torch.Generator().manual_seed(4))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]) and not torch.equal(a[1], c[1])


def test_predict_crossing_and_direction():
    pos = torch.tensor([[1.0, 0.2, 1.0], [1.0, 0.2, 1.0]])
    vel = torch.tensor([[-4.0, 0.8, 0.0], [4.0, 0.8, 0.0]])
    point, valid = predict_crossing(TT, pos, vel, torch.tensor([-1.37, -1.37]))
    # ball 0: t = 2.37 / 4 = 0.5925 s, y = 0.2 + 0.8 * 0.5925 = 0.674
    assert valid.tolist() == [True, False]
    assert abs(point[0, 1].item() - 0.674) < 1e-6 and abs(point[0, 0].item() + 1.37) < 1e-6


def test_self_target_forehand_backhand_and_hold():
    ep = EpisodeConfig(self_target_x=2.0, self_target_z=0.75, forehand_offset=0.6, backhand_offset=0.0)
    players = torch.tensor([0, 1])
    prev = home_target(ep, players, (2,), torch.float32, "cpu")
    assert prev[0].tolist() == [[-2.0, 0.0, 0.75], [2.0, 0.0, 0.75]]
    # world 0: ball flying to player 0 (vx < 0), crossing x = -1.37 at y = 0.2 + 0.8*0.5925 = 0.674
    # world 1: ball flying to player 1 (vx > 0) from x = -1, crossing x = 1.37 at y = -0.3 + 0.5*0.5925 = -0.00375
    ball_pos = torch.tensor([[1.0, 0.2, 1.0], [-1.0, -0.3, 1.0]])
    ball_vel = torch.tensor([[-4.0, 0.8, 0.0], [4.0, 0.5, 0.0]])
    pelvis = torch.tensor([[[-2.0, 1.0, 0.9], [2.0, 0.0, 0.9]], [[-2.0, 0.0, 0.9], [2.0, 0.5, 0.9]]])
    tgt = self_target(TT, ep, ball_pos, ball_vel, pelvis, players, prev)
    # world 0, player 0 faces +x, right side = -y: ball y 0.674 < pelvis y 1.0 -> forehand,
    # pelvis goes to the left of the ball: y = 0.674 + 0.6 = 1.274
    torch.testing.assert_close(tgt[0, 0], torch.tensor([-2.0, 1.274, 0.75]))
    torch.testing.assert_close(tgt[0, 1], prev[0, 1])  # ball not heading to player 1: held
    # world 1, player 1 faces -x, right side = +y: ball y -0.00375 < pelvis y 0.5 -> its left: backhand (offset 0)
    torch.testing.assert_close(tgt[1, 1], torch.tensor([2.0, -0.00375, 0.75]))
    torch.testing.assert_close(tgt[1, 0], prev[1, 0])
    # player 1 forehand: ball at y = +1.0 (its right): pelvis to its left, i.e. -y: 1.0 - 0.6 = 0.4
    ball_pos2 = torch.tensor([[-1.0, 1.0 - 0.5 * 0.5925, 1.0]])
    t2 = self_target(TT, ep, ball_pos2, ball_vel[1:], pelvis[1:], players, prev[1:])
    torch.testing.assert_close(t2[0, 1], torch.tensor([2.0, 0.4, 0.75]))


def test_ball_targets_in_opponents_half_and_mirror():
    g = torch.Generator().manual_seed(1)
    hitter = torch.randint(0, 2, (1000,), generator=g)
    tgt = sample_ball_target(TT, EpisodeConfig(), hitter, g)
    assert in_half(TT, tgt, 1 - hitter).all() and (tgt[:, 2] == 0.76).all()
    assert (tgt[:, 0].abs() >= 0.3).all() and (tgt[:, 0].abs() <= 1.2).all()
    v = torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    assert mirror(v, torch.tensor([0, 1])).tolist() == [[1.0, 2.0, 3.0], [-1.0, -2.0, 3.0]]


def test_predictions_follow_the_simulators_semi_implicit_euler():
    """MuJoCo moves a free ball with v += g dt; x += v dt: the landing shifts; the prediction knows."""
    dt = 1 / 90
    court = Court(**{**TT.__dict__, "step_dt": dt})
    pos = torch.tensor([1.3, 0.0, 1.2], dtype=torch.float64)
    vel = torch.tensor([-4.0, 0.3, 1.5], dtype=torch.float64)
    p, v = pos.clone(), vel.clone()
    while True:  # the integrator itself, step by step
        v_next = v + torch.tensor([0.0, 0.0, -9.81 * dt], dtype=torch.float64)
        p_next = p + v_next * dt
        if p_next[2] < court.land_z:
            frac = (p[2] - court.land_z) / (p[2] - p_next[2])
            truth = p + frac * (p_next - p)
            break
        p, v = p_next, v_next
    lagged = predict_landing(court, pos, vel)
    exact = predict_landing(TT, pos, vel)
    assert (lagged[:2] - truth[:2]).norm() < 2e-3  # within the linear interpolation of one step
    assert (exact[:2] - truth[:2]).norm() > 1e-2  # ignoring the lag is off by centimetres
    # an aimed launch lands where it was aimed on the simulator's discrete flight
    target = torch.tensor([-0.9, 0.2], dtype=torch.float64)
    v0 = aim(court, pos, target, torch.tensor(4.0, dtype=torch.float64))
    assert (predict_landing(court, pos, v0)[:2] - target).norm() < 1e-9


def test_bounced_crossing_closed_form_matches_a_fine_integration():
    import dataclasses

    from lma_core.sim.ball import predict_crossing_bounced

    court = dataclasses.replace(TT, restitution=0.87, tangential_restitution=0.6)
    g = torch.Generator().manual_seed(0)
    n = 500
    pos = torch.stack([torch.rand(n, generator=g) + 0.3, torch.rand(n, generator=g) * 1.2 - 0.6,
                       torch.rand(n, generator=g) * 0.5 + 0.9], -1).double()
    vel = torch.stack([-(torch.rand(n, generator=g) * 1.5 + 3.5), torch.rand(n, generator=g) - 0.5,
                       torch.rand(n, generator=g) * 2 - 1], -1).double()
    x = torch.full((n,), -1.7, dtype=torch.float64)
    a, ok_a = predict_crossing_bounced(court, pos, vel, x)
    # reference: the bounce-aware integrator at a fine step, crossing interpolated between samples
    ps, _ = simulate(court, pos, vel, 1.5, 20000, bounce=True)
    after = ps[..., 0] <= x  # the balls fly toward -x
    ok_b = after.any(dim=0)
    i = torch.argmax(after.to(torch.int8), dim=0).clamp_min(1)
    p0, p1 = ps[i - 1, torch.arange(n)], ps[i, torch.arange(n)]
    b = p0 + (p1 - p0) * ((x - p0[:, 0]) / (p1[:, 0] - p0[:, 0])).unsqueeze(-1)
    ok = ok_a & ok_b
    assert ok.sum() > 150  # the rest fly away or bounce twice before the plane (both say so)
    assert not (ok_a & ~ok_b).any()  # the integration finds every crossing the closed form does
    assert (a - b)[ok].norm(dim=-1).max() < 2e-3  # within 2 mm of the integrated flight, bounce included
    # the bounce slows the ball: it crosses later, so lower than a frictionless bounce would put it
    free, _ = predict_crossing_bounced(dataclasses.replace(court, tangential_restitution=1.0), pos, vel, x)
    assert not torch.allclose(free[ok], a[ok])
    with pytest.raises(ValueError, match="drag-free"):
        predict_crossing_bounced(dataclasses.replace(court, drag=0.1), pos, vel, x)
