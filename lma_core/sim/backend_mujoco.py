"""MuJoCo on CPU threads: N MjData stepped on a persistent thread pool (MuJoCo releases the GIL
inside ``mj_step``), state gathered into preallocated numpy buffers that the ``WorldState``
tensors share (``torch.from_numpy``, zero copy).

Contacts are classified in C: the backend compiles its own copy of the scene with MuJoCo
contact sensors (ball vs each category, and each player's whole body vs the ground minus its
two feet); after every physics step a few list lookups turn the sensor data into "ball
touched category k" and "player p touched the ground with a non-foot part". Python only
looks closer in the rare step where something was found.

Fast-ball handling: the ball is small and fast, the physics step (1/90 s) long. When the ball
is touching, or closing on, the table, net, floor or a racket within ``ball_lookahead`` steps of
travel, that physics step is split into pieces short enough that (a) the ball moves at most
``ball_refine_travel`` radii per piece relative to the obstacle and (b) pieces are no longer
than ``ball_contact_dt``, so the stiff ball contacts resolve every bounce and hit instead of
tunnelling. Near a player's body parts the step is split just enough that the ball moves less
than its radius per piece, so a touch of a hand or arm (the fault rule) is not stepped over.
Pieces keep the same ctrl; each thread owns a copy of the model so it can change the timestep.
"""

from __future__ import annotations

import copy
import logging
import math
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np
import torch

from lma_core.errors import SimulationError
from lma_core.sim.backend import CONTACT_KINDS, WorldState, ball_contact_codes
from lma_core.sim.scene import Scene, SceneIndex

_K = len(CONTACT_KINDS)
_log = logging.getLogger("lma_core.sim.mujoco")
_FOUND = 1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)
_POS = 1 << int(mujoco.mjtConDataField.mjCONDATA_POS)
_NEXT, _AFTER = np.array([1, 2, 0]), np.array([2, 0, 1])
"""Axis permutations of the cross product's terms (x -> y, z; y -> z, x; z -> x, y)."""


def _as_slice(idx: np.ndarray) -> slice | np.ndarray:
    """A contiguous ascending index array as a slice (a view instead of a gathered copy)."""
    idx = np.asarray(idx)
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


def _quiet_mujoco_warnings() -> None:
    """Route MuJoCo's warnings to logging (DEBUG) instead of stdout + MUJOCO_LOG.TXT in the
    working directory: unstable worlds are expected during RL and are reported through
    ``WorldState.unstable``. Leaves a handler someone else installed alone."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(lambda msg: _log.debug("MuJoCo: %s", msg))


def _with_contact_sensors(scene: Scene) -> tuple[mujoco.MjModel, list, list]:
    """The scene recompiled with contact sensors, and where their data sits:
    ball: (kind, found column (position follows it), column to subtract or -1) and
    nonfoot: (player, columns to add, columns to subtract)."""
    ix, spec = scene.index, scene.spec.copy()
    G, XB = mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_XBODY
    rows: list[tuple[int, int, int]] = []  # (found column, row: ball kind k or K + player, sign)
    col = 0

    def sensor(objtype, obj, reftype, ref, data, row, sign=1):
        nonlocal col
        s = spec.add_sensor(type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=objtype, objname=obj, reftype=reftype, refname=ref)
        s.intprm[0], s.intprm[1], s.intprm[2] = data, 0, 1
        rows.append((col, row, sign))
        col += 1 + (3 if data & _POS else 0)

    m0 = scene.model
    name = lambda obj, i: mujoco.mj_id2name(m0, obj, int(i))  # noqa: E731
    kind = CONTACT_KINDS.index
    if ix.ball_geom >= 0:
        for role, geoms in (("surface", ix.surface_geoms), ("net", ix.net_geoms), ("floor", ix.floor_geoms)):
            for g in geoms:
                sensor(G, "ball", G, name(G, g), _FOUND | _POS, kind(role))
        for p, pl in enumerate(ix.players):
            sensor(G, "ball", G, name(G, pl.racket_geom), _FOUND | _POS, kind(f"racket_{p}"))
            if pl.body_ids.size:  # the pelvis subtree holds the racket too: subtract its count
                sensor(G, "ball", XB, name(mujoco.mjtObj.mjOBJ_BODY, pl.body_ids[0]), _FOUND | _POS, kind(f"body_{p}"))
                sensor(G, "ball", G, name(G, pl.racket_geom), _FOUND, kind(f"body_{p}"), -1)
    for p, pl in enumerate(ix.players):
        if not pl.body_ids.size:
            continue
        for g in ix.ground_geoms:
            for b, sign in ((0, 1), (3, -1), (7, -1)):  # Pelvis subtree minus L_Ankle, R_Ankle subtrees
                sensor(XB, name(mujoco.mjtObj.mjOBJ_BODY, pl.body_ids[b]), G, name(G, g), _FOUND, _K + p, sign)
    model = spec.compile()
    if (model.nq, model.nv, model.nu, model.nbody, model.ngeom) != (m0.nq, m0.nv, m0.nu, m0.nbody, m0.ngeom):
        raise SimulationError("adding contact sensors changed the model layout")
    ball, nonfoot = [], []
    for k in range(_K):
        plus = [c for c, row, sign in rows if row == k and sign > 0]
        minus = [c for c, row, sign in rows if row == k and sign < 0]
        for c in plus:  # one geom per kind (several surface geoms would each get an entry)
            ball.append((k, c, minus[0] if minus else -1))
    for p in range(ix.num_players):
        plus = [c for c, row, sign in rows if row == _K + p and sign > 0]
        minus = [c for c, row, sign in rows if row == _K + p and sign < 0]
        if plus:
            nonfoot.append((p, plus, minus))
    return model, ball, nonfoot


class _World:
    """Cached numpy views into one MjData (each attribute access otherwise builds a new array)."""

    __slots__ = ("d", "qpos", "qvel", "ctrl", "xpos", "xquat", "cvel", "subcom", "sd", "warn", "geom_xpos")

    def __init__(self, d: mujoco.MjData):
        self.d = d
        self.qpos, self.qvel, self.ctrl, self.xpos, self.xquat = d.qpos, d.qvel, d.ctrl, d.xpos, d.xquat
        self.cvel, self.subcom, self.sd, self.warn = d.cvel, d.subtree_com, d.sensordata, d.warning.number
        self.geom_xpos = d.geom_xpos


class MujocoBackend:
    """``PhysicsBackend`` over ``num_worlds`` MjData of one scene, on ``threads`` threads
    (default: ``torch.get_num_threads()``). Deterministic: same states and ctrl, same result,
    whatever the thread count."""

    def __init__(self, scene: Scene, num_worlds: int, threads: int | None = None):
        if num_worlds < 1:
            raise SimulationError(f"num_worlds must be >= 1, found {num_worlds}")
        _quiet_mujoco_warnings()
        self.scene = scene
        self.index: SceneIndex = scene.index
        ix = self.index
        self.model, self._ball_cols, self._nonfoot_cols = _with_contact_sensors(scene)
        m = self.model
        self.num_worlds = N = num_worlds
        self.num_players = P = ix.num_players
        self.device = torch.device("cpu")
        threads = max(1, min(threads or (torch.get_num_threads() or 1), N))
        self._models = [m] + [copy.deepcopy(m) for _ in range(threads - 1)]
        self._chunks = [range(t * N // threads, (t + 1) * N // threads) for t in range(threads)]
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="mjstep") if threads > 1 else None
        self.datas = [mujoco.MjData(m) for _ in range(N)]
        self._w = [_World(d) for d in self.datas]
        self._na = ix.actuators_per_player
        if m.nu != P * self._na:
            raise SimulationError(f"model has {m.nu} actuators, expected {P} x {self._na}")
        self._dt = scene.preset.physics.timestep
        self._setup_ball_refine()
        self._body_idx = np.concatenate([p.body_ids for p in ix.players]) if P and not ix.kinematic else np.zeros(0, np.int64)
        self._racket_idx = np.array([p.racket_body for p in ix.players if p.racket_body >= 0], dtype=np.int64)
        if self._racket_idx.size not in (0, P):
            raise SimulationError("either every player or none has a racket")
        self._sel = np.concatenate([self._body_idx, self._racket_idx]).astype(np.int64)
        self._sel_root = m.body_rootid[self._sel]
        self._contact_codes = self._pair_codes()

        f8 = np.float64
        self._ctrl = np.zeros((N, m.nu), f8)
        self._qpos, self._qvel = np.zeros((N, m.nq), f8), np.zeros((N, m.nv), f8)
        self._xpos, self._xquat = np.zeros((N, m.nbody, 3), f8), np.zeros((N, m.nbody, 4), f8)
        self._cvel, self._subcom = np.zeros((N, m.nbody, 6), f8), np.zeros((N, m.nbody, 3), f8)
        nb = 24 if (P and not ix.kinematic) else 0
        self._b = b = {
            "body_pos": np.zeros((N, P, nb, 3), f8), "body_quat": np.zeros((N, P, nb, 4), f8),
            "body_linvel": np.zeros((N, P, nb, 3), f8), "body_angvel": np.zeros((N, P, nb, 3), f8),
            "racket_pos": np.zeros((N, P, 3), f8), "racket_quat": np.zeros((N, P, 4), f8),
            "racket_linvel": np.zeros((N, P, 3), f8),
            "ball_pos": np.zeros((N, 3), f8), "ball_vel": np.zeros((N, 3), f8),
            "ball_contact": np.zeros((N, _K), bool), "ball_contact_pos": np.zeros((N, _K, 3), f8),
            "ball_contact_substep": np.full((N, _K), -1, np.int64),
            "nonfoot_floor_contact": np.zeros((N, P), bool),
            "time": np.zeros(N, f8), "unstable": np.zeros(N, bool),
        }
        self._hit, self._hit_pos, self._hit_sub = b["ball_contact"], b["ball_contact_pos"], b["ball_contact_substep"]
        self._nonfoot, self._unstable, self._time = b["nonfoot_floor_contact"], b["unstable"], b["time"]
        self._warned = np.zeros(N, bool)
        self.trace: list[np.ndarray] | None = None
        """Set to a list to record world 0's (time, ball x, y, z) after every physics step (diagnostics)."""
        self._state = WorldState(qpos=torch.from_numpy(self._qpos), qvel=torch.from_numpy(self._qvel),
                                 **{k: torch.from_numpy(v) for k, v in b.items()})
        for w in range(N):
            mujoco.mj_resetDataKeyframe(m, self.datas[w], 0)
            mujoco.mj_forward(m, self.datas[w])
            self._gather(w)
        self._derive()

    # ---- ball pieces -------------------------------------------------------------------------
    def _setup_ball_refine(self) -> None:
        ix, sc, ph, m = self.index, self.scene.preset.scene, self.scene.preset.physics, self.model
        self._has_ball = ix.ball_body >= 0
        if not self._has_ball:
            return
        self._bq, self._bv = ix.ball_qpos.start, ix.ball_qvel.start
        boxes, planes = [], []  # static obstacles: axis-aligned boxes (centre, half size), planes (z)
        for g in np.concatenate([ix.surface_geoms, ix.net_geoms, ix.floor_geoms]):
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
                planes.append(float(m.geom_pos[g, 2]))
            else:
                boxes.append((m.geom_pos[g].astype(float).tolist(), m.geom_size[g].astype(float).tolist()))
        self._boxes, self._planes = boxes, planes
        self._rackets = [(p.racket_body, sc.racket.head_radius) for p in ix.players]
        self._r = sc.ball.radius
        self._look = ph.ball_lookahead * ph.timestep
        self._gdt = float(np.linalg.norm(m.opt.gravity)) * ph.timestep
        self._travel = ph.ball_refine_travel * sc.ball.radius
        self._min_pieces = max(1, math.ceil(ph.timestep / ph.ball_contact_dt - 1e-9))
        self._max_pieces = ph.ball_refine_max
        self._racket_speed_cap = 100.0  # m/s; only skips the velocity query for far-away rackets
        self._bodies = [(int(p.body_ids[0]), _as_slice(p.body_geoms), m.geom_rbound[p.body_geoms].copy())
                        for p in ix.players if p.body_ids.size]
        # farthest a body geom's bounding sphere reaches from the pelvis, arms stretched (+ margin)
        self._body_reach = 1.5

    def _pieces(self, m: mujoco.MjModel, wv: _World, vel6: np.ndarray) -> int:
        """How many pieces the next physics step needs for the ball (1 = it cannot touch anything).

        Closing speed towards planes and boxes is the velocity component along the shortest gap
        (plus what gravity adds in one step); towards a racket, a bound: ball speed + face speed.
        """
        r = self._r
        # Python floats: the same IEEE arithmetic as numpy scalars, several times faster
        bx, by, bz = wv.qpos[self._bq:self._bq + 3].tolist()
        vx, vy, vz = wv.qvel[self._bv:self._bv + 3].tolist()
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        look, g = self._look, self._gdt
        closing = 0.0
        for z0 in self._planes:
            c = g - vz
            gap = bz - r - z0
            if gap < 0.0:  # touching: stay fine until it has left
                closing = max(closing, speed + g)
            elif c > 0.0 and gap < look * c:
                closing = max(closing, c)
        for (cx, cy, cz), (hx, hy, hz) in self._boxes:
            ex, ey, ez = bx - cx, by - cy, bz - cz
            dx = math.copysign(max(abs(ex) - hx, 0.0), ex)
            dy = math.copysign(max(abs(ey) - hy, 0.0), ey)
            dz = math.copysign(max(abs(ez) - hz, 0.0), ez)
            gap = math.sqrt(dx * dx + dy * dy + dz * dz)
            if gap - r < 0.0:  # touching (or inside): stay fine until it has left
                closing = max(closing, speed + g)
                continue
            c = g - (vx * dx + vy * dy + vz * dz) / gap
            if c > 0.0 and gap - r < look * c:
                closing = max(closing, c)
        xpos = wv.xpos
        for body, radius in self._rackets:
            rx, ry, rz = xpos[body].tolist()
            gap = math.sqrt((bx - rx) ** 2 + (by - ry) ** 2 + (bz - rz) ** 2) - r - radius
            if gap > look * (speed + self._racket_speed_cap):
                continue  # too far even for the fastest swing
            mujoco.mj_objectVelocity(m, wv.d, mujoco.mjtObj.mjOBJ_XBODY, body, vel6, 0)
            rel = speed + math.sqrt(vel6[3] ** 2 + vel6[4] ** 2 + vel6[5] ** 2) + radius * math.sqrt(vel6[0] ** 2 + vel6[1] ** 2 + vel6[2] ** 2)
            if gap < look * rel:
                closing = max(closing, rel)
        body = self._body_pieces(wv, bx, by, bz, speed) if self._bodies else 1
        if closing == 0.0:
            return body
        return min(self._max_pieces, max(body, self._min_pieces, math.ceil(closing * self._dt / self._travel)))

    def _body_pieces(self, wv: _World, bx: float, by: float, bz: float, speed: float) -> int:
        """Pieces so the ball cannot step over a body part (hands and forearms are thinner than
        one step of a fast ball): its travel per piece stays under its radius. Bodies are
        bounding spheres of their geoms; their own speed is ignored (a swinging hand is next to
        the racket, which is handled above)."""
        reach = self._look * speed
        xpos, pieces = wv.xpos, 1
        fine = min(self._max_pieces, math.ceil(speed * self._dt / self._r))
        for pelvis, geoms, rbound in self._bodies:
            if pieces >= fine:
                break  # another body already asked for as many pieces as a body can
            px, py, pz = xpos[pelvis].tolist()
            if math.sqrt((bx - px) ** 2 + (by - py) ** 2 + (bz - pz) ** 2) - self._r > self._body_reach + reach:
                continue
            gap = np.sqrt(((wv.geom_xpos[geoms] - (bx, by, bz)) ** 2).sum(1)) - rbound - self._r
            if gap.min() < reach:
                pieces = fine
        return pieces

    # ---- contacts ----------------------------------------------------------------------------
    def _pair_codes(self) -> np.ndarray:
        """Geom-pair lookup for the rare exact scan: 1..K ball kind k-1 (body kinds exclude the racket)."""
        return ball_contact_codes(self.index, self.model.ngeom)

    def _record(self, w: int, wv: _World, s: int) -> None:
        """After a physics step: note first ball contacts per kind and non-foot ground contacts.
        Plain Python on the sensor list: for a handful of numbers it beats numpy calls."""
        sd = wv.sd.tolist()
        for k, col, minus in self._ball_cols:
            if sd[col] - (sd[minus] if minus >= 0 else 0.0) > 0.5 and not self._hit[w, k]:
                self._record_ball(w, wv, s, k, col, minus >= 0 and sd[minus] > 0.5)
        for p, plus, minus in self._nonfoot_cols:
            if sum(sd[c] for c in plus) - sum(sd[c] for c in minus) > 0.5:
                self._nonfoot[w, p] = True

    def _record_ball(self, w: int, wv: _World, s: int, k: int, col: int, also_racket: bool) -> None:
        self._hit[w, k] = True
        self._hit_sub[w, k] = s
        if also_racket:  # racket and body at once: the subtree sensor's position may be the racket's
            self._hit_pos[w, k] = self._scan_pos(wv.d, k)
        else:
            self._hit_pos[w, k] = wv.sd[col + 1:col + 4]

    def _scan_pos(self, d: mujoco.MjData, k: int) -> np.ndarray:
        g = d.contact.geom
        i = np.flatnonzero(self._contact_codes[g[:, 0], g[:, 1]] == k + 1)
        return d.contact.pos[i[0]].copy()

    # ---- stepping ----------------------------------------------------------------------------
    def _step_chunk(self, t: int) -> None:
        m = self._models[t]
        dt, nsub, ball = self._dt, self.index.n_substeps, self._has_ball
        vel6 = np.zeros(6)
        trace = self.trace if ball else None
        step, record, unstable = mujoco.mj_step, self._record, self._unstable
        for w in self._chunks[t]:
            if unstable[w]:
                continue
            wv = self._w[w]
            d = wv.d
            wv.ctrl[:] = self._ctrl[w]
            for s in range(nsub):
                k = self._pieces(m, wv, vel6) if ball else 1
                if k > 1:
                    m.opt.timestep = dt / k
                for _ in range(k):
                    step(m, d)
                    record(w, wv, s)
                    if trace is not None and w == 0:
                        trace.append(np.r_[d.time, wv.qpos[self._bq:self._bq + 3]])
                if k > 1:
                    m.opt.timestep = dt
            self._gather(w)

    def step(self, ctrl: torch.Tensor | None) -> None:
        """Set PD targets ``[N, P, 69]`` and advance one control step (see ``PhysicsBackend``)."""
        N, P = self.num_worlds, self.num_players
        if self.model.nu:
            if ctrl is None or tuple(ctrl.shape) != (N, P, self._na):
                raise SimulationError(f"ctrl must have shape {(N, P, self._na)}, found {None if ctrl is None else tuple(ctrl.shape)}")
            np.copyto(self._ctrl, ctrl.detach().to("cpu", torch.float64).reshape(N, -1).numpy())
        elif ctrl is not None and ctrl.numel():
            raise SimulationError(f"this scene has no actuators; ctrl must be None or [N, P, 0], found {tuple(ctrl.shape)}")
        self._hit.fill(False)
        self._hit_pos.fill(0.0)
        self._hit_sub.fill(-1)
        self._nonfoot.fill(False)
        if self._pool is None:
            self._step_chunk(0)
        else:
            list(self._pool.map(self._step_chunk, range(len(self._chunks))))
        self._derive()

    # ---- state -------------------------------------------------------------------------------
    def _gather(self, w: int) -> None:
        wv = self._w[w]
        self._qpos[w] = wv.qpos
        self._qvel[w] = wv.qvel
        self._xpos[w] = wv.xpos
        self._xquat[w] = wv.xquat
        self._cvel[w] = wv.cvel
        self._subcom[w] = wv.subcom
        self._time[w] = wv.d.time
        if any(wv.warn.tolist()):
            self._warned[w] = True
            wv.warn[:] = 0

    def _derive(self) -> None:
        """Vectorised over worlds: body/racket poses and origin velocities, ball, instability."""
        b, sel = self._b, self._sel
        if sel.size:
            N = self.num_worlds
            # cvel = [omega, v] with v the velocity of the point at the root's subtree com;
            # origin velocity v + omega x arm, component i = v_i + w_j a_k - w_k a_j (j, k = i+1, i+2)
            cv = self._cvel[:, sel]
            xp, xq = self._xpos[:, sel], self._xquat[:, sel]
            w = cv[..., :3]
            arm = xp - self._subcom[:, self._sel_root]
            lin = cv[..., 3:] + w[..., _NEXT] * arm[..., _AFTER] - w[..., _AFTER] * arm[..., _NEXT]
            nb = self._body_idx.size
            if nb:
                b["body_pos"].reshape(N, nb, 3)[:] = xp[:, :nb]
                b["body_quat"].reshape(N, nb, 4)[:] = xq[:, :nb]
                b["body_linvel"].reshape(N, nb, 3)[:] = lin[:, :nb]
                b["body_angvel"].reshape(N, nb, 3)[:] = w[:, :nb]
            if self._racket_idx.size:
                b["racket_pos"][:] = xp[:, nb:]
                b["racket_quat"][:] = xq[:, nb:]
                b["racket_linvel"][:] = lin[:, nb:]
        if self._has_ball:
            b["ball_pos"][:] = self._qpos[:, self._bq:self._bq + 3]
            b["ball_vel"][:] = self._qvel[:, self._bv:self._bv + 3]
        finite = np.isfinite(self._qpos).all(1) & np.isfinite(self._qvel).all(1)
        np.logical_or(self._unstable, ~finite | self._warned, out=self._unstable)

    def state(self) -> WorldState:
        """The (shared, in-place updated) state after the last step/write/reset."""
        return self._state

    def numpy_state(self) -> dict[str, np.ndarray]:
        """The same shared buffers as :meth:`state` as numpy arrays (``qpos``, ``qvel`` and every
        ``WorldState`` field): callers that read a few numbers per step skip the tensor wrappers."""
        return {"qpos": self._qpos, "qvel": self._qvel, **self._b}

    def _ids(self, world_ids) -> np.ndarray:
        if isinstance(world_ids, torch.Tensor):
            world_ids = world_ids.reshape(-1).cpu().numpy()
        ids = np.asarray(world_ids, dtype=np.int64).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.num_worlds):
            raise SimulationError(f"world ids must be in [0, {self.num_worlds}), found {ids.min()}..{ids.max()}")
        return ids

    def _clear(self, w: int) -> None:
        self._hit[w] = False
        self._hit_pos[w] = 0.0
        self._hit_sub[w] = -1
        self._nonfoot[w] = False
        self._unstable[w] = False
        self._warned[w] = False

    def write_state(self, world_ids, qpos: torch.Tensor | np.ndarray, qvel: torch.Tensor | np.ndarray) -> None:
        """Overwrite qpos/qvel of some worlds, clear solver warm start and flags, mj_forward."""
        ids = self._ids(world_ids)
        qp, qv = (np.asarray(x, np.float64).reshape(len(ids), -1) if isinstance(x, np.ndarray)
                  else torch.as_tensor(x).detach().to("cpu", torch.float64).reshape(len(ids), -1).numpy() for x in (qpos, qvel))
        if qp.shape[1] != self.model.nq or qv.shape[1] != self.model.nv:
            raise SimulationError(f"write_state needs qpos [M, {self.model.nq}] and qvel [M, {self.model.nv}], found {qp.shape}, {qv.shape}")
        for j, w in enumerate(ids):
            d = self.datas[w]
            d.qpos[:] = qp[j]
            d.qvel[:] = qv[j]
            d.qacc_warmstart[:] = 0.0
            mujoco.mj_forward(self.model, d)
            self._clear(w)
            self._gather(w)
        self._derive()

    def reset_worlds(self, world_ids) -> None:
        """Back to the initial keyframe (time 0)."""
        for w in self._ids(world_ids):
            d = self.datas[w]
            mujoco.mj_resetDataKeyframe(self.model, d, 0)
            mujoco.mj_forward(self.model, d)
            self._clear(w)
            self._gather(w)
        self._derive()

    def close(self) -> None:
        """Stop the thread pool (also done when the backend is garbage collected)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass
