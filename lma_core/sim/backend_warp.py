"""MuJoCo Warp: N worlds of one scene in one batched ``mujoco_warp`` model, on a GPU (or on Warp's
CPU device for tests), with the ``WorldState`` shared with torch.

Same seam and same behaviour as :class:`lma_core.sim.backend_mujoco.MujocoBackend`: the model is
the scene's compiled ``MjModel``; a control step is ``index.n_substeps`` physics steps; ball
contacts are classified into ``CONTACT_KINDS`` after every physics step (first contact of the
step per kind: substep and position); non-foot ground contacts per player; unstable worlds are
frozen until ``write_state``/``reset_worlds``. The fast-ball refinement is the same rule too:
before each physics step a kernel computes, per world, how many pieces the ball needs
(``PhysicsConfig.ball_refine_*``); the batch runs ``max`` pieces, every world with its own
timestep ``dt / pieces`` and timestep 0 (a no-op step) once its own pieces are done, in a
device-side ``wp.capture_while`` loop, so no value comes back to the host.

Everything runs on the device: ctrl is copied into MJWarp's ``ctrl`` array, the whole control
step (substeps, ball pieces, contact classification) is captured once as a graph and replayed
(a CUDA graph on GPU; Warp's C++ replay on CPU, which also removes most Python launch
overhead), and the state is gathered with torch ops on ``wp.to_torch`` views. Differences that
remain: MJWarp computes in float32 (MuJoCo C in float64), so tensors are float32, and the
contact order inside one physics step may differ (the first of two contacts of the same kind in
the same physics step may be another one).
"""

from __future__ import annotations

import copy
import gc
import math
import warnings
from dataclasses import dataclass

import mujoco
import mujoco_warp as mjw
import numpy as np
import torch
import warp as wp

from lma_core.errors import SimulationError
from lma_core.sim.backend import CONTACT_KINDS, WorldState, ball_contact_codes
from lma_core.sim.scene import Scene

_K = len(CONTACT_KINDS)
_NO_HIT = 1 << 30
_BAD = 1e10  # MuJoCo's mjMAXVAL: |qpos| or |qvel| beyond it is a bad-state warning in C
# Overflows that make a world's physics wrong (contacts or constraints dropped); the solver's
# iteration-limit bits are not instabilities.
_RACKET_SPEED_CAP = 100.0  # m/s, as MujocoBackend: rackets farther than this can reach are skipped
_BODY_REACH = 1.5  # m, as MujocoBackend: farthest a body geom reaches from the pelvis (+ margin)
_OVERFLOW_BITS = (1 << 0) | (1 << 1) | (1 << 2) | (1 << 3) | (1 << 4)


@dataclass(frozen=True, kw_only=True)
class WarpConfig:
    """Sizes and switches of the MuJoCo Warp backend (defaults fit the sport scenes)."""

    nconmax: int | None = None
    """Contacts per world (pooled over worlds); None: 32 + 64 per humanoid."""
    njmax: int | None = None
    """Constraint rows per world; None: 4 rows per contact plus 64 (active joint limits)."""
    graph: bool = True
    """Capture the control step once and replay it (CUDA graph / Warp CPU replay)."""
    log_compile: bool = False
    """Print Warp's per-module compile/load lines (off: only warnings)."""


def _warp_compatible(m: mujoco.MjModel) -> mujoco.MjModel:
    """The model with the flags MJWarp rejects cleared: AUTORESET is disabled by our scenes so
    NaNs surface as ``unstable``, and MJWarp never auto-resets anyway."""
    flag = int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    if not m.opt.disableflags & flag:
        return m
    m = copy.deepcopy(m)
    m.opt.disableflags &= ~flag
    return m


@wp.kernel(enable_backward=False)
def ball_pieces(qpos: wp.array2d(dtype=float), qvel: wp.array2d(dtype=float), xpos: wp.array2d(dtype=wp.vec3),
                cvel: wp.array2d(dtype=wp.spatial_vector), subtree_com: wp.array2d(dtype=wp.vec3),
                body_rootid: wp.array(dtype=int), bq: int, bv: int, radius: float,
                planes: wp.array(dtype=float), box_c: wp.array(dtype=wp.vec3), box_h: wp.array(dtype=wp.vec3),
                racket_body: wp.array(dtype=int), racket_radius: float, racket_speed_cap: float, look: float,
                gdt: float, travel: float, dt: float, min_pieces: int, max_pieces: int,
                geom_xpos: wp.array2d(dtype=wp.vec3), geom_rbound: wp.array(dtype=float),
                pelvis: wp.array(dtype=int), geom_start: wp.array(dtype=int), body_geoms: wp.array(dtype=int),
                body_reach: float, pieces: wp.array(dtype=int), max_out: wp.array(dtype=int)):
    # MujocoBackend._pieces, per world: closing speed along the shortest gap to planes and boxes
    # (plus one step of gravity), ball + face speed towards rackets; _body_pieces near body parts
    w = wp.tid()
    b = wp.vec3(qpos[w, bq], qpos[w, bq + 1], qpos[w, bq + 2])
    v = wp.vec3(qvel[w, bv], qvel[w, bv + 1], qvel[w, bv + 2])
    speed = wp.length(v)
    closing = float(0.0)
    for i in range(planes.shape[0]):
        gap = b[2] - radius - planes[i]
        c = gdt - v[2]
        if gap < 0.0:  # touching: stay fine until it has left
            closing = wp.max(closing, speed + gdt)
        elif c > 0.0 and gap < look * c:
            closing = wp.max(closing, c)
    for i in range(box_c.shape[0]):
        e = b - box_c[i]
        h = box_h[i]
        out = wp.vec3(wp.sign(e[0]) * wp.max(wp.abs(e[0]) - h[0], 0.0), wp.sign(e[1]) * wp.max(wp.abs(e[1]) - h[1], 0.0),
                      wp.sign(e[2]) * wp.max(wp.abs(e[2]) - h[2], 0.0))
        gap = wp.length(out)
        if gap - radius < 0.0:
            closing = wp.max(closing, speed + gdt)
        else:
            c = gdt - wp.dot(v, out) / gap
            if c > 0.0 and gap - radius < look * c:
                closing = wp.max(closing, c)
    for i in range(racket_body.shape[0]):
        body = racket_body[i]
        rp = xpos[w, body]
        gap = wp.length(b - rp) - radius - racket_radius
        if gap <= look * (speed + racket_speed_cap):
            cv = cvel[w, body]
            omega = wp.vec3(cv[0], cv[1], cv[2])
            lin = wp.vec3(cv[3], cv[4], cv[5]) + wp.cross(omega, rp - subtree_com[w, body_rootid[body]])
            rel = speed + wp.length(lin) + racket_radius * wp.length(omega)
            if gap < look * rel:
                closing = wp.max(closing, rel)
    reach = look * speed
    body = int(1)
    for p in range(pelvis.shape[0]):
        if wp.length(b - xpos[w, pelvis[p]]) - radius <= body_reach + reach:
            near = float(1e30)
            for i in range(geom_start[p], geom_start[p + 1]):
                g = body_geoms[i]
                near = wp.min(near, wp.length(geom_xpos[w, g] - b) - geom_rbound[g] - radius)
            if near < reach:
                body = wp.max(body, wp.min(max_pieces, int(wp.ceil(speed * dt / radius))))
    k = body
    if closing > 0.0:
        k = wp.min(max_pieces, wp.max(body, wp.max(min_pieces, int(wp.ceil(closing * dt / travel)))))
    pieces[w] = k
    wp.atomic_max(max_out, 0, k)


@wp.kernel(enable_backward=False)
def piece_setup(j: wp.array(dtype=int), max_pieces: wp.array(dtype=int), pieces: wp.array(dtype=int),
                unstable: wp.array(dtype=int), dt: float, timestep: wp.array(dtype=float),
                active: wp.array(dtype=int)):
    # World w idles (timestep 0) for the first max - pieces[w] iterations, then takes its pieces of
    # dt / pieces[w]: its last iteration is always a real piece, so the kinematics left behind are
    # those of that piece's start, as in MuJoCo C after mj_step.
    w = wp.tid()
    k = pieces[w]
    if j[0] >= max_pieces[0] - k and unstable[w] == 0:
        timestep[w] = dt / float(k)
        active[w] = 1
    else:
        timestep[w] = 0.0
        active[w] = 0


@wp.kernel(enable_backward=False)
def loop_start(j: wp.array(dtype=int), cond: wp.array(dtype=wp.int32)):
    j[0] = 0
    cond[0] = 1

@wp.kernel(enable_backward=False)
def loop_next(j: wp.array(dtype=int), max_pieces: wp.array(dtype=int), cond: wp.array(dtype=wp.int32)):
    j[0] = j[0] + 1
    cond[0] = wp.where(j[0] < max_pieces[0], 1, 0)

@wp.kernel(enable_backward=False)
def classify(nacon: wp.array(dtype=int), naconmax: int, geom: wp.array(dtype=wp.vec2i),
             worldid: wp.array(dtype=int), pos: wp.array(dtype=wp.vec3), code: wp.array2d(dtype=int),
             active: wp.array(dtype=int), substep: int, nkind: int, hit_sub: wp.array2d(dtype=int),
             hit_pos: wp.array2d(dtype=wp.vec3), nonfoot: wp.array2d(dtype=int)):
    # MujocoBackend._contacts over the pooled contact array: code 1..K ball kind, K+1+p fall of p
    i = wp.tid()
    if i >= wp.min(nacon[0], naconmax):
        return
    w = worldid[i]
    if active[w] == 0:
        return
    g = geom[i]
    if g[0] < 0 or g[1] < 0:
        return
    c = code[g[0], g[1]]
    if c == 0:
        return
    if c <= nkind:
        k = c - 1
        # atomic_min returns the old value: only the first contact of the first substep writes
        if wp.atomic_min(hit_sub, w, k, substep) > substep:
            hit_pos[w, k] = pos[i]
    else:
        nonfoot[w, c - nkind - 1] = 1


class WarpBackend:
    """``PhysicsBackend`` over ``num_worlds`` worlds of one scene in MuJoCo Warp on ``device``."""

    def __init__(self, scene: Scene, num_worlds: int, device: str | torch.device = "cuda",
                 cfg: WarpConfig | None = None):
        if num_worlds < 1:
            raise SimulationError(f"num_worlds must be >= 1, found {num_worlds}")
        self.cfg = cfg = cfg or WarpConfig()
        if not cfg.log_compile:
            wp.config.log_level = wp.LOG_WARNING
        wp.init()
        self.device = torch.device(device)
        if self.device.type == "cuda":
            if not torch.cuda.is_available():
                raise SimulationError("device 'cuda' asked for, but this torch build has no CUDA (see README: GPU)")
            if self.device.index is None:
                self.device = torch.device("cuda", torch.cuda.current_device())
        self._wp_device = wp.device_from_torch(self.device)
        self.scene, self.index, self.model = scene, scene.index, scene.model
        ix, m = self.index, self.model
        self.num_worlds = N = num_worlds
        self.num_players = P = ix.num_players
        self._na = ix.actuators_per_player
        if m.nu != P * self._na:
            raise SimulationError(f"model has {m.nu} actuators, expected {P} x {self._na}")
        self._dt = float(scene.preset.physics.timestep)
        humanoids = 0 if ix.kinematic else P
        nconmax = cfg.nconmax or 32 + 64 * humanoids
        njmax = cfg.njmax or 4 * nconmax + 64
        d0 = scene.make_data()
        self._key_qpos = torch.tensor(m.key_qpos[0], dtype=torch.float32, device=self.device)
        self._key_qvel = torch.tensor(m.key_qvel[0], dtype=torch.float32, device=self.device)
        self._key_ctrl = torch.tensor(m.key_ctrl[0], dtype=torch.float32, device=self.device)
        with wp.ScopedDevice(self._wp_device):
            self._m = mjw.put_model(_warp_compatible(m))
            self._m.opt.warn_overflow = int(self._m.opt.warn_overflow) & _OVERFLOW_BITS
            self._d = mjw.put_data(m, d0, nworld=N, nconmax=nconmax, njmax=njmax)
            self._timestep = wp.full(N, self._dt, dtype=float)
            self._m.opt.timestep = self._timestep
            self._setup_tables()
            self._setup_buffers()
        self._graph_step = self._graph_fwd = None
        self._stream = wp.get_stream(self._wp_device) if self._wp_device.is_cuda else None
        self._torch_stream = wp.stream_to_torch(self._stream) if self._stream is not None else None
        wp.synchronize_device(self._wp_device)
        if cfg.graph:
            try:
                self._capture()
            except Exception as e:  # e.g. a CUDA driver without conditional graph nodes (< 12.4)
                warnings.warn(f"MuJoCo Warp: graph capture failed ({type(e).__name__}: {e}); launching eagerly",
                              RuntimeWarning, stacklevel=2)
                self._graph_step = self._graph_fwd = None
                self._run(None, self._forward)
        else:
            self._run(None, self._forward)
        self._derive_poses(None)

    # ---- setup ---------------------------------------------------------------------------------
    def _setup_tables(self) -> None:
        """Pair codes (as MujocoBackend) and the static obstacles of the ball-piece rule."""
        ix, m = self.index, self.model
        code = ball_contact_codes(ix, m.ngeom, np.int32)
        for p, pl in enumerate(ix.players):
            nonfoot = np.setdiff1d(pl.body_geoms, pl.foot_geoms)
            for g in ix.ground_geoms:
                code[nonfoot, g] = code[g, nonfoot] = _K + 1 + p
        self._code = wp.array(code, dtype=int)
        self._has_ball = ix.ball_body >= 0
        ph, sc = self.scene.preset.physics, self.scene.preset.scene
        planes, box_c, box_h = [], [], []
        if self._has_ball:
            for g in np.concatenate([ix.surface_geoms, ix.net_geoms, ix.floor_geoms]):
                if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
                    planes.append(float(m.geom_pos[g, 2]))
                else:
                    box_c.append(m.geom_pos[g].astype(np.float32))
                    box_h.append(m.geom_size[g].astype(np.float32))
            self._min_pieces = max(1, math.ceil(ph.timestep / ph.ball_contact_dt - 1e-9))
            self._max_pieces = int(ph.ball_refine_max)
            self._look = float(ph.ball_lookahead * ph.timestep)
            self._gdt = float(np.linalg.norm(m.opt.gravity) * ph.timestep)
            self._travel = float(ph.ball_refine_travel * sc.ball.radius)
            self._racket_radius = float(sc.racket.head_radius)
        self._refine = self._has_ball and self._max_pieces > 1
        self._planes = wp.array(np.array(planes, np.float32), dtype=float)
        self._box_c = wp.array(np.array(box_c, np.float32).reshape(-1, 3), dtype=wp.vec3)
        self._box_h = wp.array(np.array(box_h, np.float32).reshape(-1, 3), dtype=wp.vec3)
        rackets = [pl.racket_body for pl in ix.players if pl.racket_body >= 0]
        self._racket_bodies = wp.array(np.array(rackets, np.int32), dtype=int)
        self._rootid = wp.array(m.body_rootid.astype(np.int32), dtype=int)
        humans = [pl for pl in ix.players if pl.body_ids.size] if self._has_ball else []
        self._pelvis = wp.array(np.array([pl.body_ids[0] for pl in humans], np.int32), dtype=int)
        self._geom_start = wp.array(np.cumsum([0] + [pl.body_geoms.size for pl in humans]).astype(np.int32), dtype=int)
        geoms = np.concatenate([pl.body_geoms for pl in humans]) if humans else np.zeros(0)
        self._body_geoms = wp.array(geoms.astype(np.int32), dtype=int)
        self._rbound = wp.array(m.geom_rbound.astype(np.float32), dtype=float)

    def _setup_buffers(self) -> None:
        N, P, d, ix = self.num_worlds, self.num_players, self._d, self.index
        self._pieces = wp.ones(N, dtype=int)
        self._active = wp.ones(N, dtype=int)
        self._unstable_w = wp.zeros(N, dtype=int)
        self._max_p = wp.ones(1, dtype=int)
        self._j = wp.zeros(1, dtype=int)
        self._cond = wp.ones(1, dtype=wp.int32)
        self._hit_sub = wp.full((N, _K), _NO_HIT, dtype=int)
        self._hit_pos = wp.zeros((N, _K), dtype=wp.vec3)
        self._nonfoot = wp.zeros((N, max(P, 1)), dtype=int)
        t = wp.to_torch
        self._t = {name: t(getattr(d, name)) for name in ("qpos", "qvel", "ctrl", "time", "xpos", "xquat",
                                                         "cvel", "subtree_com", "qacc_warmstart", "overflow")}
        self._t_unstable = t(self._unstable_w)
        self._parked = {k: self._t[k].clone() for k in self._FROZEN}
        self._t_hit_sub, self._t_hit_pos, self._t_nonfoot = t(self._hit_sub), t(self._hit_pos), t(self._nonfoot)
        self._root_of = torch.as_tensor(self.model.body_rootid, dtype=torch.long, device=self.device)
        kin = ix.kinematic or not ix.players
        self._body_idx = (torch.as_tensor(np.concatenate([p.body_ids for p in ix.players]), dtype=torch.long,
                                          device=self.device) if not kin else None)
        rk = [p.racket_body for p in ix.players]
        self._racket_idx = (torch.as_tensor(rk, dtype=torch.long, device=self.device)
                            if rk and rk[0] >= 0 else None)
        nb = 0 if kin else 24
        f4, dev = torch.float32, self.device
        z = lambda *s, dt=f4: torch.zeros(*s, dtype=dt, device=dev)  # noqa: E731
        self._state = WorldState(
            qpos=self._t["qpos"], qvel=self._t["qvel"],
            body_pos=z(N, P, nb, 3), body_quat=z(N, P, nb, 4), body_linvel=z(N, P, nb, 3), body_angvel=z(N, P, nb, 3),
            racket_pos=z(N, P, 3), racket_quat=z(N, P, 4), racket_linvel=z(N, P, 3),
            ball_pos=z(N, 3), ball_vel=z(N, 3), ball_contact=z(N, _K, dt=torch.bool),
            ball_contact_pos=z(N, _K, 3), ball_contact_substep=torch.full((N, _K), -1, dtype=torch.long, device=dev),
            nonfoot_floor_contact=z(N, P, dt=torch.bool), time=self._t["time"], unstable=z(N, dt=torch.bool),
        )

    # ---- the control step on the device ----------------------------------------------------------
    def _piece(self, substep: int) -> None:
        m, d = self._m, self._d
        N = self.num_worlds
        wp.launch(piece_setup, dim=N, inputs=[self._j, self._max_p, self._pieces, self._unstable_w, self._dt],
                  outputs=[self._timestep, self._active])
        mjw.step(m, d)
        wp.launch(classify, dim=d.naconmax,
                  inputs=[d.nacon, d.naconmax, d.contact.geom, d.contact.worldid, d.contact.pos, self._code,
                          self._active, substep, _K],
                  outputs=[self._hit_sub, self._hit_pos, self._nonfoot])

    def _refined_piece(self, substep: int) -> None:
        self._piece(substep)
        wp.launch(loop_next, dim=1, inputs=[self._j, self._max_p], outputs=[self._cond])

    def _control_step(self) -> None:
        """All physics of one control step; issued eagerly or recorded once into a graph."""
        d = self._d
        self._hit_sub.fill_(_NO_HIT)
        self._hit_pos.zero_()
        self._nonfoot.zero_()
        d.overflow.zero_()
        ix = self.index
        for s in range(ix.n_substeps):
            if not self._refine:
                self._j.zero_()
                self._piece(s)
                continue
            self._max_p.zero_()
            wp.launch(ball_pieces, dim=self.num_worlds,
                      inputs=[d.qpos, d.qvel, d.xpos, d.cvel, d.subtree_com, self._rootid, ix.ball_qpos.start,
                              ix.ball_qvel.start, float(ix.ball_radius), self._planes, self._box_c, self._box_h,
                              self._racket_bodies, self._racket_radius, _RACKET_SPEED_CAP, self._look, self._gdt,
                              self._travel, self._dt, self._min_pieces, self._max_pieces, d.geom_xpos,
                              self._rbound, self._pelvis, self._geom_start, self._body_geoms, _BODY_REACH],
                      outputs=[self._pieces, self._max_p])
            wp.launch(loop_start, dim=1, inputs=[self._j], outputs=[self._cond])
            wp.capture_while(self._cond, self._refined_piece, substep=s)

    def _forward(self) -> None:
        self._timestep.fill_(self._dt)
        mjw.forward(self._m, self._d)

    def _capture(self) -> None:
        """Record the control step and forward as graphs (compiling every kernel first, eagerly).
        The garbage collector is paused meanwhile: a Warp object freed during a CUDA capture
        would record its release into the graph."""
        snap = {k: v.clone() for k, v in self._t.items()}
        gc_on = gc.isenabled()
        gc.disable()
        try:
            with wp.ScopedDevice(self._wp_device):
                self._control_step()  # loads (compiles) every module outside the capture
                self._forward()
                wp.synchronize_device(self._wp_device)
                with wp.ScopedCapture() as cap:
                    self._control_step()
                step = cap.graph
                with wp.ScopedCapture() as cap:
                    self._forward()
                self._graph_step, self._graph_fwd = step, cap.graph
        finally:
            if gc_on:
                gc.enable()
            wp.synchronize_device(self._wp_device)
            for k, v in snap.items():  # the warm-up step must leave no trace
                self._t[k].copy_(v)
        self._run(self._graph_fwd, self._forward)

    def _run(self, graph, fn) -> None:
        """Launch ``graph`` (or call ``fn``) ordered after and before the caller's torch stream."""
        ws = self._torch_stream
        if ws is not None:
            ts = torch.cuda.current_stream(self.device)
            ws.wait_stream(ts)
        with wp.ScopedDevice(self._wp_device):
            if graph is not None:
                wp.capture_launch(graph)
            else:
                fn()
        if ws is not None:
            ts.wait_stream(ws)

    # ---- the seam ------------------------------------------------------------------------------
    def step(self, ctrl: torch.Tensor | None) -> None:
        """Set PD targets ``[N, P, 69]`` and advance one control step (see ``PhysicsBackend``)."""
        N, P = self.num_worlds, self.num_players
        if self._na:
            if ctrl is None or tuple(ctrl.shape) != (N, P, self._na):
                raise SimulationError(f"ctrl must have shape {(N, P, self._na)}, found {None if ctrl is None else tuple(ctrl.shape)}")
            self._t["ctrl"].copy_(ctrl.detach().reshape(N, -1))
        elif ctrl is not None and ctrl.numel():
            raise SimulationError(f"this scene has no actuators; ctrl must be None or [N, P, 0], found {tuple(ctrl.shape)}")
        self._park_unstable()
        self._run(self._graph_step, self._control_step)
        self._unpark_unstable()
        self._derive_contacts()
        self._derive_poses(None)

    _FROZEN = ("qpos", "qvel", "time", "xpos", "xquat", "cvel", "subtree_com")

    def _park_unstable(self) -> None:
        """Unstable worlds are not stepped (as in MuJoCo C): keep their state aside and give the
        physics a finite stand-in (the keyframe at rest), so NaNs never reach the shared contact
        buffers; timestep 0 (``piece_setup``) keeps the stand-in still."""
        t, u = self._t, self._t_unstable.bool().unsqueeze(-1)
        for k in self._FROZEN:
            self._parked[k].copy_(t[k])
        t["qpos"].copy_(torch.where(u, self._key_qpos, t["qpos"]))
        t["qvel"].masked_fill_(u, 0.0)
        t["qacc_warmstart"].masked_fill_(u, 0.0)

    def _unpark_unstable(self) -> None:
        t, u = self._t, self._t_unstable.bool()
        for k in self._FROZEN:
            mask = u.reshape(-1, *([1] * (t[k].dim() - 1)))
            t[k].copy_(torch.where(mask, self._parked[k], t[k]))

    def state(self) -> WorldState:
        """The (shared, in-place updated) state after the last step/write/reset."""
        return self._state

    def _derive_contacts(self) -> None:
        st, hit = self._state, self._t_hit_sub
        st.ball_contact.copy_(hit < _NO_HIT)
        st.ball_contact_substep.copy_(torch.where(st.ball_contact, hit, -1))
        st.ball_contact_pos.copy_(self._t_hit_pos * st.ball_contact.unsqueeze(-1))
        if self.num_players:
            st.nonfoot_floor_contact.copy_(self._t_nonfoot[:, : self.num_players] != 0)

    def _derive_poses(self, rows: torch.Tensor | None) -> None:
        """Body/racket poses, origin velocities, ball, instability (all worlds, or ``rows`` only)."""
        t, st, P = self._t, self._state, self.num_players
        xpos, cvel = t["xpos"], t["cvel"]
        omega = cvel[..., :3]
        lin = cvel[..., 3:] + torch.cross(omega, xpos - t["subtree_com"][:, self._root_of], dim=-1)
        sel = slice(None) if rows is None else rows
        if self._body_idx is not None:
            idx = self._body_idx
            st.body_pos[sel] = xpos[sel][:, idx].reshape(-1, P, 24, 3)
            st.body_quat[sel] = t["xquat"][sel][:, idx].reshape(-1, P, 24, 4)
            st.body_linvel[sel] = lin[sel][:, idx].reshape(-1, P, 24, 3)
            st.body_angvel[sel] = omega[sel][:, idx].reshape(-1, P, 24, 3)
        if self._racket_idx is not None:
            r = self._racket_idx
            st.racket_pos[sel] = xpos[sel][:, r]
            st.racket_quat[sel] = t["xquat"][sel][:, r]
            st.racket_linvel[sel] = lin[sel][:, r]
        if self._has_ball:
            bq, bv = self.index.ball_qpos.start, self.index.ball_qvel.start
            st.ball_pos.copy_(t["qpos"][:, bq:bq + 3])
            st.ball_vel.copy_(t["qvel"][:, bv:bv + 3])
        q, v = t["qpos"], t["qvel"]
        bad = ~(torch.isfinite(q).all(1) & torch.isfinite(v).all(1))
        bad |= (q.abs() > _BAD).any(1) | (v.abs() > _BAD).any(1)
        bad |= (t["overflow"] & _OVERFLOW_BITS) != 0
        self._t_unstable.copy_((self._t_unstable != 0) | bad)
        st.unstable.copy_(self._t_unstable != 0)

    def _ids(self, world_ids) -> torch.Tensor:
        ids = torch.as_tensor(world_ids, device=self.device).reshape(-1).long()
        if ids.numel() and (int(ids.min()) < 0 or int(ids.max()) >= self.num_worlds):
            raise SimulationError(f"world ids must be in [0, {self.num_worlds}), found {int(ids.min())}..{int(ids.max())}")
        return ids

    def _refresh(self, ids: torch.Tensor) -> None:
        """mj_forward for ``ids`` only: run forward on the batch, then put back the other worlds'
        stale kinematics (MuJoCo C leaves them as of their last step's start)."""
        t = self._t
        keep = {k: t[k].clone() for k in ("xpos", "xquat", "cvel", "subtree_com")}
        self._run(self._graph_fwd, self._forward)
        mask = torch.ones(self.num_worlds, dtype=torch.bool, device=self.device)
        mask[ids] = False
        for k, old in keep.items():
            t[k][mask] = old[mask]
        st = self._state
        st.ball_contact[ids] = False
        st.ball_contact_pos[ids] = 0.0
        st.ball_contact_substep[ids] = -1
        st.nonfoot_floor_contact[ids] = False
        self._t_unstable[ids] = 0
        t["overflow"][ids] = 0
        self._derive_poses(ids)

    def write_state(self, world_ids, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """Overwrite qpos/qvel of some worlds, clear solver warm start and flags, forward."""
        ids = self._ids(world_ids)
        m, t = self.model, self._t
        qp = torch.as_tensor(qpos, device=self.device).detach().reshape(len(ids), -1)
        qv = torch.as_tensor(qvel, device=self.device).detach().reshape(len(ids), -1)
        if qp.shape[1] != m.nq or qv.shape[1] != m.nv:
            raise SimulationError(f"write_state needs qpos [M, {m.nq}] and qvel [M, {m.nv}], found {tuple(qp.shape)}, {tuple(qv.shape)}")
        t["qpos"][ids] = qp.to(torch.float32)
        t["qvel"][ids] = qv.to(torch.float32)
        t["qacc_warmstart"][ids] = 0.0
        self._refresh(ids)

    def reset_worlds(self, world_ids) -> None:
        """Back to the initial keyframe (time 0)."""
        ids = self._ids(world_ids)
        t = self._t
        t["qpos"][ids] = self._key_qpos
        t["qvel"][ids] = self._key_qvel
        if self.model.nu:
            t["ctrl"][ids] = self._key_ctrl
        t["time"][ids] = float(self.model.key_time[0])
        t["qacc_warmstart"][ids] = 0.0
        self._refresh(ids)

    def close(self) -> None:
        """Drop the graphs (device memory is freed with the backend)."""
        self._graph_step = self._graph_fwd = None
