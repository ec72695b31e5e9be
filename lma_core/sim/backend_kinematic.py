"""The latent tier's world: kinematic bodies driven by a motion prior, a simulated ball.

A :class:`PhysicsBackend` whose players are **kinematic** SMPL bodies: each control step the
action is the motion prior's decoder output ``a = pi_l(s_t, z)`` (pose features of the next
frame), which the body model integrates into the next pose; the racket is held by the right hand
through the same grip transform as the physics tier's humanoid (:func:`lma_core.sim.humanoid.racket_grip`).
The ball, table/court, net and rackets are the physics tier's own MuJoCo scene with the players
replaced by free gravity-compensated rackets (``build_scene(..., players="kinematic_racket")``,
~3 us per physics step): the racket is written at its current pose with the velocity that carries
it to the hand's next grip pose over the control step, so racket-ball contacts, restitution and
the ball sub-stepping against tunnelling are exactly MuJoCo's (the physics checks hold
unchanged, tested).

Bodies do not collide physically. What the rules need from them is computed here:
- ball-body touches (the ``body`` fault): the ball against the humanoid's own collision shapes
  (:func:`lma_core.sim.humanoid.body_geom_shapes`, capsules and boxes) at the end of the step;
- ground contact of a non-foot body (the fall rule): its shape's lowest point below
  ``floor_margin``.

Because :class:`lma_core.sim.vec_env.SportVecEnv` reads everything through this seam, the episode
logic, events, faults, targets and rewards are the one implementation both tiers share.

The body model is duck-typed (``lma_core.sim`` does not import the models): it provides
``feature_dim``, ``start_pose(n) -> pose`` (standing at the origin facing +x),
``integrate(pose, a) -> pose``, ``body_state(pose) -> (body_pos, body_quat)`` (forward
kinematics) and ``kinematic_state(prev, pose, dt) -> (body_pos, body_quat, body_linvel,
body_angvel)`` (velocities by backward differences), a pose being a dict of ``root_pos (M,3)``, ``root_quat (M,4)``
(w-first) and ``local_quat (M,24,4)``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor

from lma_core.errors import ConfigError
from lma_core.sim.backend import WorldState, contact_kind
from lma_core.sim.constants import BODY_NAMES, FOOT_BODIES
from lma_core.sim.humanoid import body_geom_shapes, racket_grip
from lma_core.sim.scene import RACKET_HAND
from lma_core.skeleton.rotations import quat_angular_velocity, quat_mul, quat_normalize, quat_rotate, quat_rotate_inv

NEAR_BALL = 1.5
"""A ball farther than this (m) from a player's pelvis cannot touch any of its shapes (the SMPL
body's farthest point, a fingertip with the arm raised, is ~0.9 m from the pelvis): those
worlds skip the ball-shape distances."""
NEAR_GROUND = 0.45
"""A non-foot shape can reach the ground only if its joint is lower than this (m; the largest
non-foot shape extends less than 0.3 m from its joint): other worlds skip the ground check."""

_FRESH = ("racket_pos", "racket_quat", "racket_linvel", "ball_pos", "ball_vel", "ball_contact", "ball_contact_pos",
          "ball_contact_substep", "nonfoot_floor_contact", "time", "unstable")
"""The :class:`WorldState` fields an uncached :meth:`KinematicBodyBackend.state` built afresh:
the cached state hands out copies of these (the others were shared views before too)."""

Pose = dict[str, Tensor]
"""``root_pos (M,3)``, ``root_quat (M,4)`` w-first, ``local_quat (M,24,4)`` (root entry = world rotation)."""


@dataclass(frozen=True)
class BodyShapes:
    """The humanoid's collision shapes as tensors, for ball-body distances and ground checks."""

    cap_body: Tensor
    """(C,) body index of each capsule."""
    cap_p0: Tensor
    """(C, 3) capsule segment start in its body frame."""
    cap_p1: Tensor
    """(C, 3) capsule segment end."""
    cap_r: Tensor
    """(C,) capsule radius."""
    box_body: Tensor
    """(B,) body index of each box."""
    box_c: Tensor
    """(B, 3) box centre in its body frame."""
    box_h: Tensor
    """(B, 3) half sizes."""

    @property
    def cap_ends(self) -> Tensor:
        """(C, 2, 3) both segment ends of each capsule."""
        return torch.stack([self.cap_p0, self.cap_p1], -2)

    @property
    def box_c_axes(self) -> Tensor:
        """(B, 4, 3) each box's centre, then the body frame's x, y and z axes."""
        eye = torch.eye(3, dtype=self.box_c.dtype).expand(len(self.box_c), 3, 3)
        return torch.cat([self.box_c.unsqueeze(-2), eye], -2)

    @classmethod
    def neutral(cls, ball_contacts: bool = False, dtype=torch.float32) -> "BodyShapes":
        """The neutral body's shapes; for ``ball_contacts`` without the racket hand's: the face
        overlaps the hand box, so the physics scene gives that geom no ball contact either
        (``scene.RACKET_HAND``)."""
        shapes = {k: v for k, v in body_geom_shapes().items() if not (ball_contacts and k == RACKET_HAND)}
        caps = [(BODY_NAMES.index(n), s) for n, s in shapes.items() if s[0] == "capsule"]
        boxes = [(BODY_NAMES.index(n), s) for n, s in shapes.items() if s[0] == "box"]
        t = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=dtype)  # noqa: E731
        return cls(
            cap_body=torch.tensor([i for i, _ in caps]), cap_p0=t([s[2] for _, s in caps]),
            cap_p1=t([s[3] for _, s in caps]), cap_r=t([s[1] for _, s in caps]),
            box_body=torch.tensor([i for i, _ in boxes]), box_c=t([s[1] for _, s in boxes]),
            box_h=t([s[2] for _, s in boxes]),
        )


def ball_body_distance(shapes: BodyShapes, body_pos: Tensor, body_quat: Tensor, ball: Tensor) -> Tensor:
    """Signed distance ``(N, P, C + B)`` from the ball centre ``(N, 3)`` to each shape's surface."""
    b = ball[:, None, None, :]
    # capsules: closest point on the segment (world frame)
    q = body_quat[:, :, shapes.cap_body]
    p = body_pos[:, :, shapes.cap_body]
    ends = p.unsqueeze(-2) + quat_rotate(q.unsqueeze(-2), shapes.cap_ends)  # both ends in one call: the same numbers
    a, e = ends[..., 0, :], ends[..., 1, :]
    ab = e - a
    t = ((b - a) * ab).sum(-1) / ab.pow(2).sum(-1).clamp_min(1e-12)
    closest = a + t.clamp(0, 1).unsqueeze(-1) * ab
    d_cap = (b - closest).norm(dim=-1) - shapes.cap_r
    # boxes: distance in the box frame
    qb = body_quat[:, :, shapes.box_body]
    pb = body_pos[:, :, shapes.box_body]
    local = quat_rotate_inv(qb, b.expand_as(pb) - pb) - shapes.box_c
    out = (local.abs() - shapes.box_h)
    d_box = out.clamp_min(0).norm(dim=-1) + out.max(-1).values.clamp_max(0)
    return torch.cat([d_cap, d_box], -1)


def lowest_point(shapes: BodyShapes, body_pos: Tensor, body_quat: Tensor) -> Tensor:
    """Lowest world z ``(N, P, 24)`` of each body's collision shape."""
    n, p = body_pos.shape[:2]
    low = torch.full((n, p, len(BODY_NAMES)), float("inf"), dtype=body_pos.dtype, device=body_pos.device)
    q = body_quat[:, :, shapes.cap_body]
    pc = body_pos[:, :, shapes.cap_body]
    z01 = (pc.unsqueeze(-2) + quat_rotate(q.unsqueeze(-2), shapes.cap_ends))[..., 2]
    low[:, :, shapes.cap_body] = torch.minimum(z01[..., 0], z01[..., 1]) - shapes.cap_r
    qb = body_quat[:, :, shapes.box_body]
    pb = body_pos[:, :, shapes.box_body]
    # the centre and the three box axes in one call (per-element operations: the numbers of four calls)
    rot = quat_rotate(qb.unsqueeze(-2), shapes.box_c_axes)
    centre_z = (pb + rot[..., 0, :])[..., 2]
    # half extent along world z of a rotated box: sum_i |R_zi| h_i
    ez = rot[..., 1:, 2]
    low[:, :, shapes.box_body] = centre_z - (ez.abs() * shapes.box_h).sum(-1)
    return low


class KinematicBodyBackend:
    """N worlds of one sport with P kinematic players over an inner ball-and-racket MuJoCo backend."""

    body_driven = True
    """Tells :class:`SportVecEnv` that actions are pose features and bodies come from here."""

    def __init__(self, inner: Any, body_model: Any, preset: Any, floor_margin: float = 0.02):
        ix = inner.index
        if not ix.kinematic:
            raise ConfigError("KinematicBodyBackend", "inner", "needs a scene built with players='kinematic_racket'")
        for attr in ("feature_dim", "start_pose", "integrate", "body_state", "kinematic_state"):
            if not hasattr(body_model, attr):
                raise ConfigError("KinematicBodyBackend", "body_model", f"missing {attr!r} (see the module docstring)")
        self.inner, self.model, self.preset = inner, body_model, preset
        self.num_worlds, self.num_players, self.device, self.index = inner.num_worlds, inner.num_players, inner.device, ix
        self.action_dim = int(body_model.feature_dim)
        self.dt = float(ix.control_dt)
        self.floor_margin = float(floor_margin)
        n, p = self.num_worlds, self.num_players
        grip_pos, grip_quat = racket_grip(preset.scene.racket)
        self._grip_pos = torch.as_tensor(grip_pos, dtype=torch.float32)
        self._grip_quat = torch.as_tensor(grip_quat, dtype=torch.float32)
        self._hand = BODY_NAMES.index("R_Hand")
        self.shapes = BodyShapes.neutral()
        self.ball_shapes = BodyShapes.neutral(ball_contacts=True)
        self._foot = torch.tensor([b in FOOT_BODIES for b in BODY_NAMES])
        self._body_kind = torch.tensor([contact_kind(f"body_{q}") for q in range(p)])
        starts = torch.tensor([list(s) for s in preset.scene.player_start[:p]], dtype=torch.float32)
        self._start_xy = starts
        self._start_yaw = torch.tensor([0.0, np.pi][:p], dtype=torch.float32)
        self.pose: Pose = self._start(torch.arange(n))
        self.prev: Pose = {k: v.clone() for k, v in self.pose.items()}
        self._body = None
        self._body = self._kin()
        self._place_rackets(torch.arange(n), moving=False)
        self._extra_unstable = torch.zeros(n, dtype=torch.bool)
        self._cached: WorldState | None = None
        """The last :meth:`state`, until the next change of either world (the env, the rally
        recorder and the players read it several times per control step; the rule contacts
        are the costly part)."""

    # ------------------------------------------------------------------ PhysicsBackend

    def step(self, ctrl: Tensor | None) -> None:
        """``ctrl (N, P, feature_dim)``: integrate the poses, move the rackets, step the ball world."""
        n, p = self.num_worlds, self.num_players
        if ctrl is None or tuple(ctrl.shape) != (n, p, self.action_dim):
            raise ConfigError("KinematicBodyBackend.step", "ctrl",
                              f"expected pose features {(n, p, self.action_dim)}, found {None if ctrl is None else tuple(ctrl.shape)}")
        flat = {k: v for k, v in self.pose.items()}
        nxt = self.model.integrate(flat, ctrl.reshape(n * p, -1).to(torch.float32))
        self.prev, self.pose = self.pose, {k: v.detach() for k, v in nxt.items()}
        self._body = self._kin()
        self._place_rackets(torch.arange(n), moving=True)
        self.inner.step(None)
        self._cached = None
        bad = ~torch.isfinite(self.pose["root_pos"]).all(-1).view(n, p).all(-1)
        self._extra_unstable = bad

    def state(self) -> WorldState:
        """The inner world's ball and rackets plus the kinematic bodies and their rule contacts.

        Computed once per change of the worlds; each call hands out fresh copies of the
        per-step arrays (contacts, time, flags), as an uncached call would, and the inner
        world's live ``qpos`` / ``qvel`` views."""
        if self._cached is None:
            self._cached = self._state()
        c = self._cached
        return replace(c, **{k: getattr(c, k).clone() for k in _FRESH})

    def _state(self) -> WorldState:
        st = self.inner.state()
        bp, bq, bl, ba = self._body
        contact = st.ball_contact.clone()
        cpos = st.ball_contact_pos.clone()
        csub = st.ball_contact_substep.clone()
        ball = st.ball_pos.to(torch.float32)
        # only worlds whose ball is within reach of a body need the shape distances
        touch = torch.zeros(bp.shape[:2], dtype=torch.bool)
        near = ((ball.unsqueeze(1) - bp[:, :, 0]).norm(dim=-1) < NEAR_BALL).any(-1).nonzero().squeeze(-1)
        if near.numel():
            d = ball_body_distance(self.ball_shapes, bp[near], bq[near], ball[near])
            touch[near] = (d <= self.preset.scene.ball.radius).any(-1)
        for q in range(self.num_players):
            k = int(self._body_kind[q])
            new = touch[:, q] & ~contact[:, k]
            contact[:, k] |= touch[:, q]
            cpos[:, k] = torch.where(new.unsqueeze(-1), ball.to(cpos), cpos[:, k])
            csub[:, k] = torch.where(new, self.index.n_substeps - 1, csub[:, k])
        # and only worlds with a non-foot joint near the ground can touch it with a non-foot shape
        nonfoot = torch.zeros(bp.shape[:2], dtype=torch.bool)
        low_w = ((bp[..., 2] < NEAR_GROUND) & ~self._foot).any(-1).any(-1).nonzero().squeeze(-1)
        if low_w.numel():
            low = lowest_point(self.shapes, bp[low_w], bq[low_w])
            nonfoot[low_w] = ((low < self.floor_margin) & ~self._foot).any(-1)
        return WorldState(
            qpos=st.qpos, qvel=st.qvel, body_pos=bp, body_quat=bq, body_linvel=bl, body_angvel=ba,
            racket_pos=st.racket_pos, racket_quat=st.racket_quat, racket_linvel=st.racket_linvel,
            ball_pos=st.ball_pos, ball_vel=st.ball_vel, ball_contact=contact, ball_contact_pos=cpos,
            ball_contact_substep=csub, nonfoot_floor_contact=nonfoot, time=st.time,
            unstable=st.unstable | self._extra_unstable,
        )

    def write_state(self, world_ids: Tensor, qpos: Tensor, qvel: Tensor) -> None:
        """Ball and racket state of the inner world (bodies are set by :meth:`set_poses`)."""
        self._cached = None
        self.inner.write_state(world_ids, qpos, qvel)

    def reset_worlds(self, world_ids: Tensor) -> None:
        """Inner world to its keyframe; bodies to the model's start pose at each player's start, at rest."""
        ids = torch.as_tensor(world_ids, dtype=torch.long).reshape(-1)
        if ids.numel() == 0:
            return
        self._cached = None
        self.inner.reset_worlds(ids)
        fresh = self._start(ids)
        self.set_poses(ids, fresh, fresh)
        self._extra_unstable[ids] = False

    def close(self) -> None:
        close = getattr(self.inner, "close", None)
        if close is not None:
            close()

    # ------------------------------------------------------------------ bodies

    def set_poses(self, world_ids: Tensor, pose: Pose, prev: Pose | None = None) -> None:
        """Put the bodies of some worlds in ``pose`` (``(M*P, ...)`` per key, worlds major), with
        ``prev`` the pose one control step earlier (velocities); rackets follow at rest."""
        ids = torch.as_tensor(world_ids, dtype=torch.long).reshape(-1)
        p = self.num_players
        rows = (ids.unsqueeze(-1) * p + torch.arange(p)).reshape(-1)
        prev = prev if prev is not None else pose
        for k in self.pose:
            self.pose[k][rows] = pose[k].to(self.pose[k])
            self.prev[k][rows] = prev[k].to(self.prev[k])
        self._cached = None
        self._body = self._kin(rows)
        self._place_rackets(ids, moving=False)

    def _start(self, ids: Tensor) -> Pose:
        """Start poses ``(len(ids)*P, ...)``: the model's start pose turned and moved to each seat."""
        m, p = len(ids), self.num_players
        base = self.model.start_pose(m * p)
        yaw = self._start_yaw.repeat(m)
        half = yaw / 2
        qz = torch.stack([half.cos(), torch.zeros_like(half), torch.zeros_like(half), half.sin()], -1)
        xy = self._start_xy.repeat(m, 1)
        root_pos = base["root_pos"].clone()
        root_pos[:, :2] = quat_rotate(qz, root_pos)[:, :2] + xy
        root_quat = quat_normalize(quat_mul(qz, base["root_quat"]))
        local = base["local_quat"].clone()
        local[:, 0] = root_quat
        return {"root_pos": root_pos, "root_quat": root_quat, "local_quat": local}

    def _kin(self, rows: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Body state of the current poses; velocities by backward differences from ``prev``.

        After a step (``rows`` None) the previous frame's body poses are the last state's, so
        only the new pose goes through forward kinematics (half the cost of
        ``body_model.kinematic_state``, the same numbers: tested). ``rows`` = pose rows whose
        ``prev`` was just set (resets): those take the model's own two-frame state."""
        n, p = self.num_worlds, self.num_players
        shape = lambda t: t.detach().to(torch.float32).reshape(n, p, *t.shape[1:])  # noqa: E731
        if rows is None and getattr(self, "_body", None) is not None:
            p0, q0 = self._body[0].reshape(n * p, -1, 3), self._body[1].reshape(n * p, -1, 4)
            p1, q1 = self.model.body_state(self.pose)
            lin = (p1 - p0) / self.dt
            ang = quat_angular_velocity(q0, q1, self.dt)
            return shape(p1), shape(q1), shape(lin), shape(ang)
        out = tuple(shape(t) for t in self.model.kinematic_state(self.prev, self.pose, self.dt))
        if rows is None or getattr(self, "_body", None) is None:
            return out  # type: ignore[return-value]
        keep = torch.ones(n * p, dtype=torch.bool)
        keep[rows] = False
        keep = keep.view(n, p)
        return tuple(torch.where(keep.view(n, p, *([1] * (o.dim() - 2))), old, o)  # type: ignore[return-value]
                     for old, o in zip(self._body, out))

    def grip_pose(self) -> tuple[Tensor, Tensor]:
        """Racket face centre ``(N,P,3)`` and frame ``(N,P,4)`` held by each player's right hand now."""
        bp, bq = self._body[0], self._body[1]
        hp, hq = bp[:, :, self._hand], bq[:, :, self._hand]
        pos = hp + quat_rotate(hq, self._grip_pos.expand_as(hp))
        quat = quat_normalize(quat_mul(hq, self._grip_quat.expand_as(hq)))
        return pos, quat

    def _place_rackets(self, ids: Tensor, moving: bool) -> None:
        """Write each racket of worlds ``ids`` into the inner world.

        ``moving``: at the grip pose of the previous frame with the velocities that take it to
        the current frame's grip pose over one control step (MuJoCo integrates the free,
        gravity-compensated racket along them, so the ball sees a moving racket); otherwise at
        the current grip pose at rest (resets)."""
        pos1, quat1 = self.grip_pose()
        st = self.inner.state()
        qpos, qvel = st.qpos[ids].clone(), st.qvel[ids].clone()
        cols_q, cols_v = torch.arange(qpos.shape[1]), torch.arange(qvel.shape[1])
        for q, pl in enumerate(self.index.players):
            p1, r1 = pos1[ids, q].to(qpos), quat1[ids, q].to(qpos)
            if moving:
                iq = cols_q[pl.qpos]
                p0, r0 = qpos[:, iq[:3]], qpos[:, iq[3:7]]
                lin = (p1 - p0) / self.dt
                ang_world = quat_angular_velocity(r0, r1, self.dt)
                qvel[:, pl.qvel] = torch.cat([lin, quat_rotate_inv(r0, ang_world)], -1)
            else:
                qpos[:, pl.qpos] = torch.cat([p1, r1], -1)
                qvel[:, pl.qvel] = 0.0
        self.inner.write_state(ids, qpos, qvel)





def make_kinematic_backend(preset: Any, num_worlds: int, num_players: int, body_model: Any,
                           ball: str = "batched", threads: int | None = None,
                           floor_margin: float = 0.02) -> KinematicBodyBackend:
    """The latent tier's backend: kinematic bodies over the preset's ball world (players as free rackets).

    ``ball="batched"``: the vectorised ball world (:mod:`lma_core.sim.ball_batch`, the fast default);
    ``"mujoco"``: MuJoCo itself on CPU threads (the reference it is tested against).
    """
    from lma_core.sim.scene import build_scene

    scene = build_scene(preset, num_players, players="kinematic_racket", with_ball=True)
    if ball == "batched":
        from lma_core.sim.ball_batch import BatchedBallBackend

        inner = BatchedBallBackend(scene, num_worlds)
    elif ball == "mujoco":
        from lma_core.sim.backend_mujoco import MujocoBackend

        inner = MujocoBackend(scene, num_worlds, threads=threads)
    else:
        raise ConfigError("make_kinematic_backend", "ball", f"expected 'batched' or 'mujoco', found {ball!r}")
    return KinematicBodyBackend(inner, body_model, preset, floor_margin)

__all__ = ["KinematicBodyBackend", "BodyShapes", "ball_body_distance", "lowest_point", "make_kinematic_backend", "Pose"]
