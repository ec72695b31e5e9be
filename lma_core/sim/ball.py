"""Ball flight: the machine's launches, ballistic prediction, p_self* and the landing point.

Everything is batched torch over the worlds' leading dimension, so the episode logic runs on
whatever device the physics backend uses. Without drag the flight is a parabola and every
prediction is closed form. With drag (``Court.drag > 0``: acceleration ``-drag * |v| * v``,
quadratic air resistance) predictions integrate the flight numerically (midpoint rule, bounces
on the playing surface with ``Court.restitution``) and aimed launches correct their velocity by
a few shooting iterations.

Side conventions (see TEAM.md): player 0 owns the half x < 0, player 1 the half x > 0.
``side_sign(p)`` is -1 for player 0 and +1 for player 1. Configuration ranges are written for
player 0 and mirrored for player 1 by ``(x, y) -> (-x, -y)`` (:func:`mirror`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from lma_core.sim.env_config import EpisodeConfig, LaunchConfig

if TYPE_CHECKING:
    from lma_core.sim.sport import SportPreset


@dataclass(frozen=True, kw_only=True)
class Court:
    """The few numbers of a sport's geometry and ball physics that the episode logic needs."""

    half_length: float
    """Distance (m) from the net to each end line (table 1.37, court 11.885)."""
    half_width: float
    """Distance (m) from the centre line to each side line (table 0.7625, singles court 4.115)."""
    surface_z: float
    """Height (m) of the playing surface (table top 0.76, court 0)."""
    net_top: float
    """Height (m) of the top of the net (world z)."""
    ball_radius: float
    """Ball radius (m)."""
    gravity: float = 9.81
    """Magnitude of gravity (m/s^2)."""
    drag: float = 0.0
    """Quadratic drag constant k (1/m): acceleration ``-k |v| v``; 0 = no air resistance."""
    restitution: float = 0.8
    """Vertical restitution of a ball bounce on the surface (the drag integrator and
    :func:`predict_crossing_bounced`)."""
    tangential_restitution: float = 1.0
    """Horizontal speed kept through such a bounce (1 = a frictionless surface)."""
    control_dt: float = 1.0 / 30.0
    """Duration (s) of one control step (paper A.1: 30 Hz)."""
    step_dt: float = 0.0
    """Physics timestep (s). The simulator's semi-implicit Euler moves a free ball along the
    parabola of a vertical velocity ``0.5 g step_dt`` lower than its own (positions lag the
    exact flight by ``0.5 g step_dt t``); predictions and aims include that. 0 = exact flight."""

    @property
    def land_z(self) -> float:
        """Height of the ball centre when it touches the playing surface."""
        return self.surface_z + self.ball_radius

    @property
    def vz_lag(self) -> float:
        """How much lower (m/s) the vertical velocity of the simulated parabola is than the ball's."""
        return 0.5 * self.gravity * self.step_dt


def court_from_preset(preset: "SportPreset") -> Court:
    """The :class:`Court` of a sport preset (the one place that reads the preset's geometry).

    Drag is ``preset.scene.ball.drag`` (0 unless the preset gives the ball a drag coefficient,
    in which case the simulated ball feels the same air).
    """
    sc, ph = preset.scene, preset.physics
    return Court(
        half_length=sc.length / 2.0,
        half_width=sc.width / 2.0,
        surface_z=sc.surface_height,
        net_top=sc.surface_height + sc.net_height,
        ball_radius=sc.ball.radius,
        drag=float(sc.ball.drag),
        control_dt=ph.control_dt,
        step_dt=ph.timestep,
    )


def side_sign(player: Tensor | int) -> Tensor | int:
    """-1 for player 0 (half x < 0), +1 for player 1 (half x > 0)."""
    return 2 * player - 1


def mirror(v: Tensor, player: Tensor) -> Tensor:
    """Map a point or vector written for player 0 into the frame of ``player`` ((x,y) -> (-x,-y) for 1)."""
    m = (1 - 2 * player).to(v.dtype).unsqueeze(-1)
    return torch.cat([v[..., :2] * m, v[..., 2:]], dim=-1)


def uniform(lo: Any, hi: Any, shape: tuple[int, ...], gen: torch.Generator, device: Any,
            dtype: torch.dtype = torch.float32) -> Tensor:
    """Uniform samples in [lo, hi] (scalars or per-component tuples broadcast over ``shape``)."""
    lo_t = torch.as_tensor(lo, dtype=dtype, device=device)
    hi_t = torch.as_tensor(hi, dtype=dtype, device=device)
    u = torch.rand(shape + tuple(lo_t.shape), generator=gen, device=device, dtype=dtype)
    return lo_t + u * (hi_t - lo_t)


# --------------------------------------------------------------------------- flight prediction

def simulate(court: Court, pos: Tensor, vel: Tensor, horizon_s: float, steps: int,
             bounce: bool = True) -> tuple[Tensor, Tensor]:
    """Integrate the flight (gravity, drag, bounces on the infinite surface plane).

    Returns positions and velocities ``(steps + 1, ..., 3)``, index 0 being the input. The
    midpoint rule is second order; bounces reflect vz with ``court.restitution``.
    """
    dt = horizon_s / steps
    g = torch.tensor([0.0, 0.0, -court.gravity], dtype=pos.dtype, device=pos.device)

    def acc(v: Tensor) -> Tensor:
        return g - court.drag * v.norm(dim=-1, keepdim=True) * v

    ps, vs = [pos], [vel]
    p, v = pos, vel
    for _ in range(steps):
        vm = v + 0.5 * dt * acc(v)
        p_new = p + dt * vm
        v_new = v + dt * acc(vm)
        if bounce:
            hit = (p_new[..., 2] < court.land_z) & (v_new[..., 2] < 0)
            z = torch.where(hit, 2 * court.land_z - p_new[..., 2], p_new[..., 2])
            vz = torch.where(hit, -court.restitution * v_new[..., 2], v_new[..., 2])
            vxy = v_new[..., :2]
            if court.tangential_restitution != 1.0:
                vxy = torch.where(hit.unsqueeze(-1), court.tangential_restitution * vxy, vxy)
            p_new = torch.cat([p_new[..., :2], z.unsqueeze(-1)], dim=-1)
            v_new = torch.cat([vxy, vz.unsqueeze(-1)], dim=-1)
        p, v = p_new, v_new
        ps.append(p)
        vs.append(v)
    return torch.stack(ps), torch.stack(vs)


def _first_crossing(values: Tensor, level: Tensor | float, direction: float) -> tuple[Tensor, Tensor, Tensor]:
    """Index i and fraction f of the first step where ``direction * (values - level)`` turns >= 0.

    ``values (S+1, ...)``. Returns (i, f, found): the crossing lies between samples i and i+1.
    """
    d = direction * (values - level)
    after = d[1:] >= 0
    before = d[:-1] < 0
    cross = after & before
    found = cross.any(dim=0)
    idx = torch.argmax(cross.to(torch.int8), dim=0)
    d0 = torch.gather(d[:-1], 0, idx.unsqueeze(0)).squeeze(0)
    d1 = torch.gather(d[1:], 0, idx.unsqueeze(0)).squeeze(0)
    frac = (-d0 / (d1 - d0).clamp_min(1e-12)).clamp(0, 1)
    return idx, frac, found


def _interp(traj: Tensor, idx: Tensor, frac: Tensor) -> Tensor:
    i = idx.unsqueeze(0).unsqueeze(-1).expand(1, *idx.shape, traj.shape[-1])
    a = torch.gather(traj[:-1], 0, i).squeeze(0)
    b = torch.gather(traj[1:], 0, i).squeeze(0)
    return a + frac.unsqueeze(-1) * (b - a)


def landing_time(court: Court, pos: Tensor, vel: Tensor) -> Tensor:
    """Drag-free time until the ball centre next reaches the surface height going down (>= 0)."""
    g = court.gravity
    h = pos[..., 2] - court.land_z
    vz = vel[..., 2] - court.vz_lag
    return ((vz + torch.sqrt((vz * vz + 2 * g * h).clamp_min(0))) / g).clamp_min(0)


def predict_landing(court: Court, pos: Tensor, vel: Tensor, horizon_s: float = 3.0,
                    steps: int = 90) -> Tensor:
    """Where the ball will next touch the playing surface plane: ``(..., 3)`` (z = surface height).

    Closed form without drag; with drag the flight is integrated over ``horizon_s`` (if it
    does not land by then, the last integrated point is returned).
    """
    if court.drag == 0.0:
        t = landing_time(court, pos, vel).unsqueeze(-1)
        xy = pos[..., :2] + vel[..., :2] * t
    else:
        ps, _ = simulate(court, pos, vel, horizon_s, steps, bounce=False)
        idx, frac, found = _first_crossing(ps[..., 2], court.land_z, -1.0)
        hit = _interp(ps, idx, frac)
        xy = torch.where(found.unsqueeze(-1), hit[..., :2], ps[-1, ..., :2])
    z = torch.full_like(xy[..., :1], court.surface_z)
    return torch.cat([xy, z], dim=-1)


def predict_crossing(court: Court, pos: Tensor, vel: Tensor, x_plane: Tensor,
                     horizon_s: float = 3.0, steps: int = 90) -> tuple[Tensor, Tensor]:
    """Where the ball's predicted path crosses the plane ``x = x_plane``: ``(point (...,3), valid)``.

    ``valid`` is False where the ball moves away from the plane (or will not reach it within
    ``horizon_s`` with drag). Without drag the lateral motion is linear, bounces included, and the
    height ignores bounces (:func:`predict_crossing_bounced` has them).
    """
    dx = x_plane - pos[..., 0]
    vx = vel[..., 0]
    toward = (dx * vx) > 0
    if court.drag == 0.0:
        t = torch.where(toward, dx / torch.where(vx.abs() > 1e-9, vx, torch.ones_like(vx)), torch.zeros_like(vx))
        y = pos[..., 1] + vel[..., 1] * t
        # height on the (bounce-free) parabola; informative only, p_self* uses the lateral part
        z = pos[..., 2] + (vel[..., 2] - court.vz_lag) * t - 0.5 * court.gravity * t * t
        return torch.stack([torch.full_like(y, 0) + x_plane, y, z], dim=-1), toward
    ps, _ = simulate(court, pos, vel, horizon_s, steps, bounce=True)
    direction = torch.sign(vx)
    idx, frac, found = _first_crossing(ps[..., 0] * direction, x_plane * direction, 1.0)
    point = _interp(ps, idx, frac)
    return point, toward & found


def predict_crossing_bounced(court: Court, pos: Tensor, vel: Tensor, x_plane: Tensor) -> tuple[Tensor, Tensor]:
    """Closed form of :func:`predict_crossing` for a drag-free court with the first surface bounce
    in it (vertical ``court.restitution``, horizontal ``court.tangential_restitution``): ``(point, valid)``.

    The integrator needs a fine step to place a bounce (45 steps over 1.5 s put the crossing 10 cm
    off, median); a parabola to the bounce and one after it are exact. ``valid`` is False where the
    ball moves away from the plane or bounces a second time before it.
    """
    if court.drag != 0.0:
        raise ValueError("predict_crossing_bounced is the drag-free closed form; integrate with predict_crossing")
    g = court.gravity
    dx = x_plane - pos[..., 0]
    vx = vel[..., 0]
    toward = (dx * vx) > 0
    safe_vx = torch.where(vx.abs() > 1e-9, vx, torch.ones_like(vx))
    vz = vel[..., 2] - court.vz_lag
    h = (pos[..., 2] - court.land_z).clamp_min(0.0)
    t_b = (vz + torch.sqrt(vz * vz + 2 * g * h)) / g  # first touch of the surface plane
    t_x = torch.where(toward, dx / safe_vx, torch.zeros_like(vx))
    before = t_x <= t_b
    k = court.tangential_restitution
    x_b = pos[..., 0] + vx * t_b
    y_b = pos[..., 1] + vel[..., 1] * t_b
    vz_b = -court.restitution * (vz - g * t_b)
    t2 = ((x_plane - x_b) / (k * safe_vx)).clamp_min(0.0)
    y = torch.where(before, pos[..., 1] + vel[..., 1] * t_x, y_b + k * vel[..., 1] * t2)
    z = torch.where(before, pos[..., 2] + vz * t_x - 0.5 * g * t_x * t_x, court.land_z + vz_b * t2 - 0.5 * g * t2 * t2)
    return torch.stack([x_plane.expand_as(y).to(y.dtype), y, z], dim=-1), toward & (z >= court.land_z)


# --------------------------------------------------------------------------- targets

def self_target(court: Court, ep: EpisodeConfig, ball_pos: Tensor, ball_vel: Tensor,
                pelvis_pos: Tensor, player: Tensor, previous: Tensor) -> Tensor:
    """p_self*: where the agent should stand to meet the ball (paper A.1).

    The ball's predicted path is intersected with the player's end line; the target lies on the
    player's target line (``ep.self_target_x`` from the net) at height ``ep.self_target_z``,
    shifted laterally by ``forehand_offset`` away from the racket side when the ball comes on the
    racket (right-hand) side of the pelvis, else by ``backhand_offset`` toward it, so that the
    racket, not the body, meets the ball. Where the ball is not heading for the player the
    previous target is kept. Shapes: ``ball_* (N,3)``, ``pelvis_pos (N,P,3)``, ``player (P,)``,
    ``previous (N,P,3)``.
    """
    s = side_sign(player).to(ball_pos.dtype)  # (P,)
    end_x = s * court.half_length
    bp = ball_pos.unsqueeze(1).expand_as(previous)
    bv = ball_vel.unsqueeze(1).expand_as(previous)
    cross, valid = predict_crossing(court, bp, bv, end_x.expand(previous.shape[:-1]))
    facing = -s  # player 0 faces +x: its left is +y; player 1 faces -x: its left is -y
    lateral = facing * (cross[..., 1] - pelvis_pos[..., 1])  # > 0: ball on the player's left
    forehand = lateral < 0
    shift = torch.where(forehand, ep.forehand_offset, -ep.backhand_offset) * facing
    y = cross[..., 1] + shift
    x = (s * ep.self_target_x).expand_as(y)
    z = torch.full_like(y, ep.self_target_z)
    target = torch.stack([x, y, z], dim=-1)
    return torch.where(valid.unsqueeze(-1), target, previous)


def home_target(ep: EpisodeConfig, player: Tensor, shape: tuple[int, ...], dtype: torch.dtype,
                device: Any) -> Tensor:
    """p_self* before any ball heads for the player: the middle of its target line, ``shape + (P, 3)``."""
    s = side_sign(player).to(dtype).to(device)
    t = torch.stack([s * ep.self_target_x, torch.zeros_like(s), torch.full_like(s, ep.self_target_z)], dim=-1)
    return t.expand(*shape, *t.shape).clone()


def sample_ball_target(court: Court, ep: EpisodeConfig, hitter: Tensor, gen: torch.Generator) -> Tensor:
    """p_ball*: a random landing target in the half opposite to ``hitter (...)``, on the surface."""
    shape = tuple(hitter.shape)
    x = uniform(*ep.target_x, shape, gen, hitter.device)
    y = uniform(*ep.target_y, shape, gen, hitter.device)
    z = torch.full_like(x, court.surface_z)
    return mirror(torch.stack([x, y, z], dim=-1), hitter)


# --------------------------------------------------------------------------- launches

def aim(court: Court, origin: Tensor, target_xy: Tensor, speed_x: Tensor, iterations: int = 4) -> Tensor:
    """Launch velocity from ``origin (...,3)`` that lands on ``target_xy (...,2)`` with |vx| = ``speed_x``.

    Closed form for a parabola. With drag, the drag-free answer seeds a secant search on vz for
    the landing distance along x, and vy is rescaled by the lateral miss at each iteration.
    """
    dx = target_xy[..., 0] - origin[..., 0]
    vx = torch.sign(dx) * speed_x
    t = dx / vx
    vy = (target_xy[..., 1] - origin[..., 1]) / t
    vz = (court.land_z - origin[..., 2] + 0.5 * court.gravity * t * t) / t + court.vz_lag
    if court.drag == 0.0:
        return torch.stack([vx, vy, vz], dim=-1)
    horizon = float(t.max()) * 3.0 + 0.5

    def shoot(vy_: Tensor, vz_: Tensor) -> Tensor:
        return predict_landing(court, origin, torch.stack([vx, vy_, vz_], dim=-1), horizon, 150)

    def reach(land: Tensor) -> Tensor:  # signed distance flown along x, toward the target
        return (land[..., 0] - origin[..., 0]) * torch.sign(dx)

    want = dx.abs()
    vz0, vz1 = vz, vz + 1.0
    land0 = shoot(vy, vz0)
    r0 = reach(land0)
    for _ in range(iterations):
        land1 = shoot(vy, vz1)
        r1 = reach(land1)
        lateral = land1[..., 1] - origin[..., 1]
        ok = lateral.abs() > 1e-6
        vy = torch.where(ok, vy * (target_xy[..., 1] - origin[..., 1]) / torch.where(ok, lateral, 1.0), vy)
        slope = (r1 - r0) / (vz1 - vz0)
        step = torch.where(slope.abs() > 1e-6, (want - r1) / torch.where(slope.abs() > 1e-6, slope, 1.0), 0.0)
        vz0, r0, vz1 = vz1, r1, vz1 + step.clamp(-5.0, 5.0)
    return torch.stack([vx, vy, vz1], dim=-1)


def flattest_landing_x(court: Court, origin: Tensor, speed_x: Tensor, clearance: float) -> Tensor:
    """x where the lowest ball launched at ``speed_x`` toward x < 0 that still clears the net lands.

    The ball's bottom passes ``clearance`` above the net top: its centre at
    ``net_top + ball_radius + clearance`` when x = 0 (drag-free parabola).
    """
    g = court.gravity
    t_net = origin[..., 0] / speed_x
    z_net = court.net_top + court.ball_radius + clearance
    vz_min = (z_net - origin[..., 2] + 0.5 * g * t_net * t_net) / t_net
    h = origin[..., 2] - court.land_z
    t_land = (vz_min + torch.sqrt((vz_min * vz_min + 2 * g * h).clamp_min(0))) / g
    return origin[..., 0] - speed_x * t_land


def sample_launch(court: Court, cfg: LaunchConfig, receiver: Tensor, first: Tensor,
                  gen: torch.Generator, with_away: bool = False) -> tuple[Tensor, ...]:
    """A batch of machine launches toward ``receiver (N,)``: positions and velocities ``(N,3)``.

    ``first (N,)`` selects the episode's first ball (``cfg.first``: a "toss" from above the net,
    for a ``first_toss_share`` of the episodes, or an "aimed" ball). Aimed balls start in the
    far-side box, fly at ``cfg.speed`` along x and land at a random point of the receiver's half
    between the flattest net-clearing landing and ``land_end_margin`` inside the end line (paper A.1, SMPLOlympics); a ``return_share`` of them
    fly like an opponent's return instead (``LaunchConfig.return_*``). Samples are drawn for every
    world (so the random stream does not depend on which worlds launch) and mixed by ``first``.
    With ``with_away`` a third tensor ``(N,)`` says which first balls are tossed away from the
    receiver (``first_away_share``: the ball flies into the other half; the caller owns the rules).
    """
    n = receiver.shape[0]
    dev = receiver.device
    origin = uniform(cfg.origin_lo, cfg.origin_hi, (n,), gen, dev)
    speed = uniform(*cfg.speed, (n,), gen, dev)
    u_depth = torch.rand(n, generator=gen, device=dev)
    land_y = uniform(*cfg.land_y, (n,), gen, dev)
    near = torch.minimum(flattest_landing_x(court, origin, speed, cfg.net_clearance),
                         torch.full_like(speed, -cfg.land_x_min))
    far = torch.full_like(near, -(court.half_length - cfg.land_end_margin))
    land_x = torch.where(near > far, near + u_depth * (far - near), far)
    if cfg.return_share > 0.0:
        r_origin = uniform(cfg.return_origin_lo, cfg.return_origin_hi, (n,), gen, dev)
        r_speed = uniform(*cfg.return_speed, (n,), gen, dev)
        r_land_x = -uniform(*cfg.return_land_x, (n,), gen, dev)
        r_land_y = uniform(*cfg.return_land_y, (n,), gen, dev)
        like_return = torch.rand(n, generator=gen, device=dev) < cfg.return_share
        origin = torch.where(like_return.unsqueeze(-1), r_origin, origin)
        speed = torch.where(like_return, r_speed, speed)
        land_x = torch.where(like_return, r_land_x, land_x)
        land_y = torch.where(like_return, r_land_y, land_y)
    vel = aim(court, origin, torch.stack([land_x, land_y], dim=-1), speed)

    away = torch.zeros_like(first)
    if cfg.first == "toss":
        t_origin = uniform(cfg.first_origin_lo, cfg.first_origin_hi, (n,), gen, dev)
        t_vel = torch.stack([-uniform(*cfg.first_speed, (n,), gen, dev),
                             uniform(*cfg.first_vy, (n,), gen, dev),
                             uniform(*cfg.first_vz, (n,), gen, dev)], dim=-1)
        if cfg.first_toss_share < 1.0:
            u = torch.rand(n, generator=gen, device=dev)
            if cfg.first_away_share > 0.0:
                away = first & (u >= cfg.first_toss_share) & (u < cfg.first_toss_share + cfg.first_away_share)
            first = first & (u < cfg.first_toss_share)
        origin = torch.where((first | away).unsqueeze(-1), t_origin, origin)
        vel = torch.where(first.unsqueeze(-1), t_vel, vel)
        vel = torch.where(away.unsqueeze(-1), t_vel * torch.tensor([-1.0, 1.0, 1.0], device=dev), vel)
    if with_away:
        return mirror(origin, receiver), mirror(vel, receiver), away
    return mirror(origin, receiver), mirror(vel, receiver)


def in_half(court: Court, point: Tensor, player: Tensor, margin: float = 0.0) -> Tensor:
    """True where ``point (...,3)`` lies inside ``player``'s half (lines count as in, plus margin)."""
    s = side_sign(player).to(point.dtype)
    x = point[..., 0] * s
    return (x >= -margin) & (x <= court.half_length + margin) & (point[..., 1].abs() <= court.half_width + margin)


__all__ = [
    "Court", "court_from_preset", "side_sign", "mirror", "uniform", "simulate", "landing_time",
    "predict_landing", "predict_crossing", "predict_crossing_bounced", "self_target", "home_target", "sample_ball_target",
    "aim", "flattest_landing_x", "sample_launch", "in_half",
]
