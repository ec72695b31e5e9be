"""A vectorised ball world: the ball, table or court, net, floor and free rackets of a
``kinematic_racket`` scene, stepped in torch over all N worlds at once.

Why: the latent tier's rollouts must be ~50x cheaper than the physics tier's. MuJoCo steps a
ball-only world in ~3 us, but the CPU backend's per-world Python (contact sub-stepping, state
gathering) costs ~100x that; here one control step of 1,024 worlds is a few dozen tensor ops.

What it models, and how it stays equal to MuJoCo (tested on the ``lma check physics`` cases):
- **Flight**: MuJoCo's own integrator at the preset's physics timestep (semi-implicit Euler:
  ``v += a dt; p += v dt``, gravity and the preset's quadratic drag), so free flight is MuJoCo's
  to float rounding and the env's landing predictions (which model that integrator) hold.
- **Contacts**: continuous collision detection along each physics step's straight segment
  against the table top (a rectangle), the floor or court plane, both faces of the net slab and
  every racket's face disc (moving: its velocity over the step), so no ball tunnels at any speed.
  The earliest contact of a step is resolved with an impulse: normal restitution ``e`` of that
  kind of contact and Coulomb friction with a rolling limit for a hollow sphere (tangential
  speed at most reduced to 3/5), relative to the racket's velocity at the contact point.
- **Restitution is measured, not tuned**: :func:`calibrate` fires the ball at each obstacle in the
  preset's own MuJoCo scene (the physics tier) and reads ``e`` off the result, so both tiers share
  the preset's contact parameters. Spin is not modelled (the ball's quaternion stays identity).

The rackets are free bodies as in MuJoCo's scene: each step they move along the linear and
(body-frame) angular velocity written into ``qvel``; the ball does not push them (a racket has
~60x the table-tennis ball's mass, and it is rewritten every control step anyway).

The class is a :class:`~lma_core.sim.backend.PhysicsBackend` over the same ``SceneIndex`` (qpos /
qvel layout) as ``MujocoBackend`` on that scene, so it drops in wherever that one is used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from lma_core.errors import ConfigError
from lma_core.sim.backend import CONTACT_KINDS, WorldState, contact_kind
from lma_core.sim.scene import Scene
from lma_core.skeleton.rotations import axis_angle_to_quat, quat_mul, quat_normalize, quat_rotate

SHELL_ROLL = 3.0 / 5.0
"""Tangential speed ratio once a hollow sphere (I = 2/3 m r^2) rolls without slipping: 1 / (1 + m r^2 / I)."""


@dataclass(frozen=True)
class ContactModel:
    """Impulse coefficients of each kind of ball contact."""

    speeds: tuple[float, ...]
    """Normal impact speeds (m/s) at which the restitution was measured (ascending)."""
    restitution: dict[str, tuple[float, ...]]
    """Normal restitution per kind (``surface``, ``floor``, ``net``, ``racket``) at each of ``speeds``:
    MuJoCo's soft contacts lose more at some speeds than others, so ``e`` is interpolated in speed."""
    friction: dict[str, float]
    """Coulomb friction coefficient per kind (the preset's pair friction)."""

    def table(self, kind: str, dtype=torch.float64) -> tuple[Tensor, Tensor]:
        """``(speeds, e)`` tensors of one kind, for :func:`interp`."""
        return torch.tensor(self.speeds, dtype=dtype), torch.tensor(self.restitution[kind], dtype=dtype)


REACH_MARGIN = 0.05
"""Slack (m) added to the distance a ball can travel in a control step before an obstacle is
left out of that step's contact tests (:meth:`BatchedBallBackend._reach`): far above rounding."""

SPEED_FRACTIONS = (0.05, 0.15, 0.3, 0.6, 1.0, 1.6)
"""Calibration impact speeds as fractions of the sport's fastest launch (1.6: a swing meeting the ball)."""


def interp(x: Tensor, xs: Tensor, ys: Tensor) -> Tensor:
    """Piecewise-linear ``y(x)`` through ``(xs, ys)``, constant beyond the ends."""
    i = torch.searchsorted(xs, x.contiguous()).clamp(1, len(xs) - 1)
    x0, x1, y0, y1 = xs[i - 1], xs[i], ys[i - 1], ys[i]
    t = ((x - x0) / (x1 - x0)).clamp(0, 1)
    return y0 + t * (y1 - y0)


def _restitution(be, ix, start, vel, normal, kind: str, seconds: float = 0.6) -> float:
    """Normal speed ratio after/before the first ``kind`` contact of a ball fired from ``start``
    in a weightless copy of the scene (gravity would change the normal speed on the way)."""
    be.reset_worlds(torch.arange(1))
    st = be.state()
    qpos, qvel = st.qpos.clone(), st.qvel.clone()
    qpos[:, ix.ball_qpos] = torch.tensor([*start, 1.0, 0.0, 0.0, 0.0], dtype=qpos.dtype)
    qvel[:, ix.ball_qvel] = torch.tensor([*vel, 0.0, 0.0, 0.0], dtype=qvel.dtype)
    be.write_state(torch.arange(1), qpos, qvel)
    n = torch.tensor(normal, dtype=torch.float64)
    before = None
    k = contact_kind(kind)
    for _ in range(int(seconds / ix.control_dt) + 1):
        v = be.state().ball_vel[0].to(torch.float64).clone()  # a view of the backend buffer otherwise
        be.step(None)
        st = be.state()
        if bool(st.ball_contact[0, k]):
            if before is None:
                before = float(v @ n)
        elif before is not None:  # a whole control step clear of the obstacle: free flight again
            return -float(st.ball_vel[0].to(torch.float64) @ n) / before
    raise ConfigError("calibrate", kind, "the calibration ball never touched it (scene geometry?)")


class _HeldRacket:
    """A MuJoCo backend whose player-0 racket is pinned at its start pose before every step."""

    def __init__(self, be, ix):
        self.be, self.index = be, ix
        self.pl = ix.players[0]
        self.hold = be.state().qpos[0, self.pl.qpos].clone()

    def state(self):
        return self.be.state()

    def write_state(self, ids, qpos, qvel):
        self.be.write_state(ids, qpos, qvel)

    def reset_worlds(self, ids):
        self.be.reset_worlds(ids)

    def step(self, ctrl):
        st = self.be.state()
        qpos, qvel = st.qpos.clone(), st.qvel.clone()
        qpos[0, self.pl.qpos], qvel[0, self.pl.qvel] = self.hold, 0.0
        self.be.write_state(torch.arange(1), qpos, qvel)
        self.be.step(ctrl)


def _measure(preset) -> ContactModel:
    from lma_core.sim.backend_mujoco import MujocoBackend
    from lma_core.sim.physics_checks import LIMITS
    from lma_core.sim.scene import build_scene

    sc = preset.scene
    scene = build_scene(preset, 1, players="kinematic_racket", with_ball=True)
    scene.spec.option.gravity = [0.0, 0.0, 0.0]  # weightless: the normal speed changes only in the contact
    be = MujocoBackend(scene, 1, threads=1)
    ix = scene.index
    top, r = sc.surface_height, sc.ball.radius
    speeds = tuple(f * LIMITS[preset.sport].launch_speed for f in SPEED_FRACTIONS)
    phases = (0.3, 0.63, 0.97)
    """Where within a physics step the ball first touches changes MuJoCo's bounce at high speed:
    each speed is measured from three start distances spread over one physics step, averaged."""
    x_surf = -0.6 if sc.kind == "table" else -5.0
    st = be.state()
    rpos, rq = st.racket_pos[0, 0].to(torch.float64).clone(), st.racket_quat[0, 0].to(torch.float64).clone()
    nrm = quat_rotate(rq, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
    held = _HeldRacket(be, ix)
    e: dict[str, list[float]] = {"surface": [], "floor": [], "net": [], "racket": []}
    for v in speeds:
        vals: dict[str, list[float]] = {k: [] for k in e}
        for f in phases:
            lead = r + v * ix.control_dt * 0.3 + f * v * ix.timestep
            vals["surface"].append(_restitution(be, ix, (x_surf, 0.1, top + lead), (0, 0, -v), (0, 0, 1), "surface"))
            if sc.kind == "table":
                vals["floor"].append(_restitution(be, ix, (-sc.length, 0.1, lead), (0, 0, -v), (0, 0, 1), "floor"))
            vals["net"].append(_restitution(be, ix, (-(sc.net_half_thickness + lead), 0.0, top + sc.net_height / 2),
                                            (v, 0, 0), (-1, 0, 0), "net"))
            start = (rpos + (lead + sc.racket.head_half_thickness) * nrm).tolist()
            vals["racket"].append(_restitution(held, ix, start, (-v * nrm).tolist(), (-nrm).tolist(), "racket_0"))
        for k, xs in vals.items():
            if xs:
                e[k].append(sum(xs) / len(xs))
    be.close()
    if sc.kind != "table":
        e["floor"] = list(e["surface"])
    fr = {"surface": sc.ball_surface.friction, "floor": sc.ball_floor.friction if sc.kind == "table" else sc.ball_surface.friction,
          "net": sc.ball_net.friction, "racket": sc.ball_racket.friction}
    return ContactModel(speeds=speeds, restitution={k: tuple(v) for k, v in e.items()}, friction=fr)


_CACHE: dict[str, ContactModel] = {}
"""Calibrations by the repr of the preset's scene and physics (presets hold dicts: not hashable)."""


def calibrate(preset) -> ContactModel:
    """Restitution of each contact kind measured in the preset's MuJoCo scene (cached per preset)."""
    key = repr(preset.scene) + repr(preset.physics)
    if key not in _CACHE:
        _CACHE[key] = _measure(preset)
    return _CACHE[key]


def _bounce(v_rel: Tensor, n: Tensor, e: float | Tensor, mu: float | Tensor) -> Tensor:
    """Relative velocity after an impulse on the plane with unit normal ``n`` (both ``(M, 3)``)."""
    vn = (v_rel * n).sum(-1, keepdim=True)
    vt = v_rel - vn * n
    jn = (1 + e) * vn.abs()  # normal impulse per unit mass
    speed_t = vt.norm(dim=-1, keepdim=True)
    slip = torch.minimum(mu * jn, (1 - SHELL_ROLL) * speed_t)
    vt_new = vt - slip * vt / speed_t.clamp_min(1e-9)
    return -e * vn * n + vt_new


class BatchedBallBackend:
    """N worlds of a ``kinematic_racket`` scene stepped in torch (see the module docstring)."""

    def __init__(self, scene: Scene, num_worlds: int, contacts: ContactModel | None = None):
        ix = scene.index
        if not ix.kinematic or ix.ball_geom < 0:
            raise ConfigError("BatchedBallBackend", "scene", "needs a kinematic_racket scene with a ball")
        self.index, self.num_worlds, self.num_players = ix, num_worlds, len(ix.players)
        self.device = torch.device("cpu")
        self.preset = sc = scene.preset
        self.contacts = contacts or calibrate(scene.preset)
        m = scene.model
        self.dt = float(m.opt.timestep)
        self.gravity = torch.tensor(m.opt.gravity, dtype=torch.float64)
        self.drag = float(sc.scene.ball.drag)
        geo = sc.scene
        self.r = geo.ball.radius
        self.table = geo.kind == "table"
        self.top, self.hl, self.hw = geo.surface_height, geo.length / 2, geo.width / 2
        self.net_h, self.net_t, self.net_w = geo.net_height, geo.net_half_thickness, geo.width / 2 + geo.net_overhang
        self.face_r, self.face_t = geo.racket.head_radius, geo.racket.head_half_thickness
        self._qpos0 = torch.as_tensor(m.qpos0, dtype=torch.float64).clone()
        self.qpos = self._qpos0.repeat(num_worlds, 1)
        self.qvel = torch.zeros(num_worlds, m.nv, dtype=torch.float64)
        self.time = torch.zeros(num_worlds, dtype=torch.float64)
        self._cols_q, self._cols_v = torch.arange(m.nq), torch.arange(m.nv)
        self._bq, self._bv = self._cols_q[ix.ball_qpos], self._cols_v[ix.ball_qvel]
        self._bp_sl = slice(ix.ball_qpos.start, ix.ball_qpos.start + 3)
        self._bv_sl = slice(ix.ball_qvel.start, ix.ball_qvel.start + 3)
        """The ball's position and linear velocity columns as slices: views for the stepping's reads and writes."""
        self._rq = [self._cols_q[p.qpos] for p in ix.players]
        self._rv = [self._cols_v[p.qvel] for p in ix.players]
        k = len(CONTACT_KINDS)
        self._contact = torch.zeros(num_worlds, k, dtype=torch.bool)
        self._cpos = torch.zeros(num_worlds, k, 3, dtype=torch.float64)
        self._csub = torch.full((num_worlds, k), -1, dtype=torch.long)
        self._unstable = torch.zeros(num_worlds, dtype=torch.bool)
        self._kind = {name: contact_kind(name) for name in ("surface", "floor", "net")}
        self._tables = {k: self.contacts.table(k) for k in self.contacts.restitution}
        # constants of the stepping, made once (at one world, making them each physics step cost as much as the physics)
        f = torch.float64
        self._kind_t = {name: torch.as_tensor(k) for name, k in self._kind.items()}
        self._racket_kind = [torch.as_tensor(contact_kind(f"racket_{q}")) for q in range(self.num_players)]
        self._up = torch.tensor([0.0, 0.0, 1.0], dtype=f)
        self._net_n = (torch.tensor([-1.0, 0.0, 0.0], dtype=f), torch.tensor([1.0, 0.0, 0.0], dtype=f))
        self._plane_h = (self.top + self.r, self.r) if self.table else (self.r,)
        """Heights of the ball centre at contact with the horizontal planes (table top, floor; or court)."""
        self._rpos = torch.stack([c[:3] for c in self._rq]) if self._rq else torch.zeros(0, 3, dtype=torch.long)
        self._rquat = torch.stack([c[3:7] for c in self._rq]) if self._rq else torch.zeros(0, 4, dtype=torch.long)
        self._rlin = torch.stack([c[:3] for c in self._rv]) if self._rv else torch.zeros(0, 3, dtype=torch.long)
        self._rang = torch.stack([c[3:6] for c in self._rv]) if self._rv else torch.zeros(0, 3, dtype=torch.long)
        """(P, 3|4) qpos / qvel columns of every racket's position, quaternion, linear and angular velocity."""
        self._g_norm = float(self.gravity.norm())
        self._e_max = max(1.0, *(max(e) for e in self.contacts.restitution.values()))
        self._racket_reach = math.hypot(self.face_r, self.r + self.face_t)
        self.trace: list | None = None
        """When a list: ``[time, x, y, z]`` of world 0's ball after every physics step (the physics checks)."""

    # ------------------------------------------------------------------ PhysicsBackend

    def step(self, ctrl: Tensor | None) -> None:
        """One control step: ``index.n_substeps`` physics steps of every world.

        The rackets are integrated in local tensors (their turn per physics step is the same all
        step long: computed once) and written back at the end; obstacles that no world's ball can
        reach within the step (:meth:`_reach`) are not tested. Both give the same numbers as
        testing everything every physics step (the same operations on the same values, tested
        bit for bit against that reference); at one world they are most of the cost otherwise."""
        del ctrl
        self._contact.zero_()
        self._cpos.zero_()
        self._csub.fill_(-1)
        dt, p = self.dt, self.num_players
        rpos, rquat = self.qpos[:, self._rpos], self.qpos[:, self._rquat]
        lin, ang = self.qvel[:, self._rlin], self.qvel[:, self._rang]
        turn = axis_angle_to_quat(ang * dt) if p else None  # each racket's turn per physics step
        near = self._reach(rpos, lin)
        for s in range(self.index.n_substeps):
            self._substep(s, near, rpos, rquat, lin, ang)
            if p:  # rackets move along their own velocities (free bodies, gravity compensated)
                rpos = rpos + lin * dt
                rquat = quat_normalize(quat_mul(rquat, turn))
            if self.trace is not None:
                self.trace.append([float(self.time[0]) + (s + 1) * self.dt, *self.qpos[0, self._bq[:3]].tolist()])
        if p:
            self.qpos[:, self._rpos] = rpos
            self.qpos[:, self._rquat] = rquat
        self.time += self.dt * self.index.n_substeps
        self._unstable = ~torch.isfinite(self.qpos).all(-1) | ~torch.isfinite(self.qvel).all(-1)

    def _reach(self, rpos: Tensor, lin: Tensor) -> tuple[bool, bool, bool, bool]:
        """Whether any world's ball may touch ``(table top or court, floor, net, a racket)`` during
        the coming control step (conservative: False only where no contact can happen).

        Over the step the ball's speed stays below ``(|v| + |g| T) * e_max ** n_substeps`` (drag
        only slows it, each physics step has at most one contact and a still obstacle's impulse
        scales the speed by at most ``max(1, e)``; a racket's can add any: where a racket may be
        touched nothing is skipped), so it moves less than that times ``T``; a racket's face
        centre moves ``|lin| T``. A contact needs the ball centre on the obstacle's contact plane
        (``r`` off its face) inside its bounds: the table top's rectangle, the net's span in y and
        z; within ``sqrt(face_r^2 + (r + face_t)^2)`` of a racket's face centre. The drag bound needs
        ``drag |v| dt <= 1`` (then a physics step's drag factor ``1 - drag |v| dt`` is in [0, 1]);
        beyond it, and for a non-finite ball, nothing is skipped."""
        n_sub = self.index.n_substeps
        big = self.dt * n_sub
        p = self.qpos[:, self._bp_sl]
        v = self.qvel[:, self._bv_sl]
        speed = (v.norm(dim=-1) + self._g_norm * big) * (self._e_max ** n_sub)
        if not bool((self.drag * self.dt * speed <= 1.0).all()):  # drag could flip and grow v: no bound
            return True, True, True, True
        path = speed * big + REACH_MARGIN
        if self.num_players:
            gap = (p.unsqueeze(1) - rpos).norm(dim=-1) - self._racket_reach - lin.norm(dim=-1) * big
            if not bool((gap > path.unsqueeze(1)).all()):
                return True, True, True, True
        x, y, z = p.unbind(-1)
        off_top = (z - self._plane_h[0]).abs() > path
        if self.table:  # the table top is a rectangle: the ball must come over it too
            off_top = off_top | (x.abs() - self.hl > path) | (y.abs() - self.hw > path)
        off_net = (x.abs() - (self.net_t + self.r) > path) | (y.abs() - self.net_w > path) \
            | (z - (self.top + self.net_h + self.r) > path) | (self.top - z > path)
        far = torch.stack([off_top.all(), ((z - self.r).abs() > path).all(), off_net.all()]).tolist()
        return not far[0], not far[1], not far[2], False

    def state(self) -> WorldState:
        n, p = self.num_worlds, self.num_players
        f = torch.float64
        rpos = torch.stack([self.qpos[:, c[:3]] for c in self._rq], 1) if p else torch.zeros(n, 0, 3, dtype=f)
        rquat = torch.stack([self.qpos[:, c[3:7]] for c in self._rq], 1) if p else torch.zeros(n, 0, 4, dtype=f)
        rvel = torch.stack([self.qvel[:, c[:3]] for c in self._rv], 1) if p else torch.zeros(n, 0, 3, dtype=f)
        empty3 = torch.zeros(n, p, 0, 3, dtype=f)
        return WorldState(
            qpos=self.qpos, qvel=self.qvel, body_pos=empty3, body_quat=torch.zeros(n, p, 0, 4, dtype=f),
            body_linvel=empty3, body_angvel=empty3, racket_pos=rpos, racket_quat=rquat, racket_linvel=rvel,
            ball_pos=self.qpos[:, self._bq[:3]], ball_vel=self.qvel[:, self._bv[:3]], ball_contact=self._contact.clone(),
            ball_contact_pos=self._cpos.clone(), ball_contact_substep=self._csub.clone(),
            nonfoot_floor_contact=torch.zeros(n, p, dtype=torch.bool), time=self.time.clone(), unstable=self._unstable.clone(),
        )

    def write_state(self, world_ids: Tensor, qpos: Tensor, qvel: Tensor) -> None:
        ids = torch.as_tensor(world_ids, dtype=torch.long).reshape(-1)
        self.qpos[ids] = qpos.to(self.qpos)
        self.qvel[ids] = qvel.to(self.qvel)

    def reset_worlds(self, world_ids: Tensor) -> None:
        ids = torch.as_tensor(world_ids, dtype=torch.long).reshape(-1)
        self.qpos[ids] = self._qpos0
        self.qvel[ids] = 0.0
        self.time[ids] = 0.0
        self._unstable[ids] = False

    def close(self) -> None:
        """Nothing to release (kept for the backend interface)."""

    # ------------------------------------------------------------------ one physics step

    def _substep(self, s: int, near: tuple[bool, bool, bool, bool], rpos: Tensor, rquat: Tensor, lin: Tensor,
                 ang: Tensor) -> None:
        """One physics step of the ball against the obstacles that ``near`` says it may touch
        (table top or court, floor, net, rackets), the rackets at ``rpos, rquat (N, P, .)`` moving
        with ``lin, ang (N, P, 3)``."""
        dt, r = self.dt, self.r
        p = self.qpos[:, self._bp_sl]  # views: read before the writes at the end
        v = self.qvel[:, self._bv_sl]
        acc = self.gravity - self.drag * v.norm(dim=-1, keepdim=True) * v
        v = v + acc * dt
        seg = v * dt
        if not any(near):  # free flight: nothing within reach this step
            self.qpos[:, self._bp_sl] = p + seg
            self.qvel[:, self._bv_sl] = v
            return
        inf = torch.full_like(p[:, 0], math.inf)
        best_t, best_kind = inf.clone(), torch.full_like(inf, -1, dtype=torch.long)
        best_n = torch.zeros_like(p)
        best_vobs = torch.zeros_like(p)

        def consider(t: Tensor, ok: Tensor, kind: Tensor, normal: Tensor, v_obs: Tensor | None = None) -> None:
            nonlocal best_t, best_kind, best_n, best_vobs
            better = ok & (t < best_t)
            best_t = torch.where(better, t, best_t)
            best_kind = torch.where(better, kind, best_kind)
            best_n = torch.where(better.unsqueeze(-1), normal, best_n)
            if v_obs is not None:
                best_vobs = torch.where(better.unsqueeze(-1), v_obs, best_vobs)
            else:
                best_vobs = torch.where(better.unsqueeze(-1), 0.0, best_vobs)

        up = self._up.expand_as(p)
        # horizontal planes: the table top (bounded) and the floor/court (unbounded)
        planes = (((self._plane_h[0], "surface", True), near[0]), ((self._plane_h[1], "floor", False), near[1])) if self.table \
            else (((self._plane_h[0], "surface", False), near[0]),)
        for (height, kind, bounded), reach in planes:
            if not reach:
                continue
            t = (p[:, 2] - height) / (-seg[:, 2]).clamp_min(1e-12)
            ok = (p[:, 2] >= height - 1e-9) & (seg[:, 2] < 0) & (t <= 1)
            if bounded:
                at = p + t.clamp(0, 1).unsqueeze(-1) * seg
                ok &= (at[:, 0].abs() <= self.hl) & (at[:, 1].abs() <= self.hw)
            consider(t.clamp_min(0), ok, self._kind_t[kind], up)
        # the net: two vertical faces x = +-(half thickness + r), bounded in y and z
        for side, nrm0 in zip((-1.0, 1.0), self._net_n) if near[2] else ():
            face = side * (self.net_t + r)
            t = (face - p[:, 0]) / seg[:, 0].where(seg[:, 0].abs() > 1e-12, torch.full_like(seg[:, 0], 1e-12))
            ok = (side * (p[:, 0] - face) >= -1e-9) & (side * seg[:, 0] < 0) & (t <= 1)
            at = p + t.clamp(0, 1).unsqueeze(-1) * seg
            ok &= (at[:, 1].abs() <= self.net_w) & (at[:, 2] >= self.top) & (at[:, 2] <= self.top + self.net_h + r)
            consider(t.clamp_min(0), ok, self._kind_t["net"], nrm0.expand_as(p))
        # rackets: the face disc of each, moving with its own velocity over the step
        for q in range(self.num_players) if near[3] else ():
            c = rpos[:, q]
            rq = rquat[:, q]
            lin_q = lin[:, q]
            ang_b = ang[:, q]
            n = quat_rotate(rq, up)
            rel0 = p - c
            rel_seg = seg - lin_q * dt
            d0 = (rel0 * n).sum(-1)
            d1 = d0 + (rel_seg * n).sum(-1)
            reach = r + self.face_t
            side = torch.where(d0 >= 0, 1.0, -1.0).to(p.dtype)
            closing = side * (d1 - d0) < 0
            inside = d0.abs() < reach
            t = torch.where(inside, torch.zeros_like(d0), (d0 - side * reach) / (d0 - d1).where((d0 - d1).abs() > 1e-12, torch.full_like(d0, 1e-12)))
            ok = closing & (t >= 0) & (t <= 1)
            at = rel0 + t.clamp(0, 1).unsqueeze(-1) * rel_seg
            radial = at - (at * n).sum(-1, keepdim=True) * n
            ok &= radial.norm(dim=-1) <= self.face_r
            w_world = quat_rotate(rq, ang_b)
            v_point = lin_q + torch.cross(w_world, at - (at * n).sum(-1, keepdim=True) * n, dim=-1)
            consider(t, ok, self._racket_kind[q], side.unsqueeze(-1) * n, v_point)

        hit = best_kind >= 0
        t = torch.where(hit, best_t, torch.ones_like(best_t)).clamp(0, 1).unsqueeze(-1)
        p_c = p + t * seg
        v_new = v
        if bool(hit.any()):
            v_rel = v - best_vobs
            speed_n = (v_rel * best_n).sum(-1).abs()
            e = torch.zeros_like(best_t)
            mu = torch.zeros_like(best_t)
            is_racket = torch.zeros_like(hit)
            for q in range(self.num_players):
                is_racket |= best_kind == self._racket_kind[q]
            for name, mask in [(nm, best_kind == k) for nm, k in self._kind.items()] + [("racket", is_racket)]:
                if bool(mask.any()):
                    e = torch.where(mask, interp(speed_n, *self._tables[name]), e)
                    mu = torch.where(mask, self.contacts.friction[name], mu)
            approaching = (v_rel * best_n).sum(-1) < 0
            bounced = best_vobs + _bounce(v_rel, best_n, e.unsqueeze(-1), mu.unsqueeze(-1))
            use = hit & approaching
            v_new = torch.where(use.unsqueeze(-1), bounced, v)
            kinds = best_kind.clamp_min(0)
            rows = hit.nonzero().squeeze(-1)
            first = self._csub[rows, kinds[rows]] < 0
            rows = rows[first]
            self._contact[rows, kinds[rows]] = True
            self._cpos[rows, kinds[rows]] = p_c[rows]
            self._csub[rows, kinds[rows]] = s
        p_end = torch.where(hit.unsqueeze(-1), p_c + v_new * dt * (1 - t), p + seg)
        self.qpos[:, self._bp_sl] = p_end
        self.qvel[:, self._bv_sl] = v_new

__all__ = ["BatchedBallBackend", "ContactModel", "calibrate", "interp", "SHELL_ROLL", "SPEED_FRACTIONS"]
