"""The rally generator's environment: one world, two players, no tiny tensors on the hot path.

:class:`~lma_core.sim.vec_env.SportVecEnv` batches the episode logic over thousands of worlds in
torch; for the single world of a rally that costs hundreds of ~5 us tensor ops per control step,
several times the physics itself. :class:`RallyEnv` runs the same logic (events, rules,
targets p_self* / p_ball*, opponent history, resets and machine launches) in plain Python
floats, rounding to float32 exactly where ``SportVecEnv`` computes in float32, so that it is a
drop-in for ``SportVecEnv(preset, 1, 2, "rally" | "match")`` with the same random stream and the
same states, observations and events bit for bit (``tests/rally/test_rally_env.py``). The rare
parts (machine launches, random targets) and the observations call the very same torch
functions. Not computed: rewards (a rally needs none); not supported: ball drag, style rewards,
target queues, GPU backends (use :class:`VecRallyEnv`, the same interface over ``SportVecEnv``).

Both classes step with ``step(actions (1, 2, A)) -> (obs | None, StepInfo)``; ``StepInfo``
holds world 0's events and episode flags as Python values. With ``observe=False`` (players that
read the physics state directly, like the scripted rackets) observations and p_self* are skipped.
"""

from __future__ import annotations

import math
from array import array
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor

from lma_core.errors import ConfigError
from lma_core.sim.ball import court_from_preset, home_target, sample_ball_target, sample_launch
from lma_core.sim.constants import BODY_NAMES, CONTACT_KINDS
from lma_core.sim.events import BODY, FLOOR, MACHINE, NET, RACKET, REASON, SURFACE
from lma_core.sim.pd import action_scale_vector, action_to_target
from lma_core.sim.sport import SportPreset, load_sport

_F32 = array("f", [0.0])
_WORLD0 = np.zeros(1, dtype=np.int64)


def f32(x: float) -> float:
    """``x`` rounded to float32 (returned as a Python float). For one +, -, *, / or sqrt of
    float32 inputs, rounding the double result gives exactly the float32 operation's result."""
    _F32[0] = x
    return _F32[0]


def _f32_list(a: np.ndarray) -> list:
    return a.astype(np.float32).tolist()


@dataclass
class StepEvents:
    """World 0's :class:`lma_core.sim.events.StepEvents` as Python values (positions float32)."""

    hit: list[bool] = field(default_factory=lambda: [False, False])
    stroke: list[bool] = field(default_factory=lambda: [False, False])
    hit_pos: list[list[float]] = field(default_factory=lambda: [[0.0] * 3, [0.0] * 3])
    hit_time: list[float] = field(default_factory=lambda: [math.nan, math.nan])
    returned: list[bool] = field(default_factory=lambda: [False, False])
    landed: list[bool] = field(default_factory=lambda: [False, False])
    land_pos: list[float] = field(default_factory=lambda: [0.0] * 3)
    net: bool = False
    out: bool = False
    second_bounce: bool = False
    body: list[bool] = field(default_factory=lambda: [False, False])
    dropped: int = 0


@dataclass
class StepInfo:
    """What one control step did to world 0 (``SportVecEnv``'s ``info`` without rewards)."""

    events: StepEvents
    done: bool
    terminated: bool
    truncated: bool
    winner: int
    """The player not at fault when exactly one is, else -1."""
    reason: int
    """Index into ``lma_core.sim.events.REASONS``."""
    unstable: bool
    relaunch: bool
    rally_hits: int
    n_c: list[int]
    n_l: list[int]
    n_o: list[int]
    unstable_resets: int


class _Rules:
    """:class:`lma_core.sim.events.Rally` and ``terminations.py`` for one world (same rules, same order)."""

    def __init__(self, env: "RallyEnv"):
        c, ep = env.court, env.ep
        self.ep, self.env = ep, env
        self.sub_dt = f32(env.index.timestep)
        self.t_dt = f32(env.dt)
        self.in_x_lo, self.in_x_hi = f32(-ep.in_bounds_margin), f32(c.half_length + ep.in_bounds_margin)
        self.in_y = f32(c.half_width + ep.in_bounds_margin)
        self.max_h, self.max_shot = f32(ep.ball_max_height), f32(ep.max_shot_s)
        self.out_x, self.out_y = f32(ep.out_of_play_x), f32(ep.out_of_play_y)
        self.below = f32(c.surface_z - ep.below_surface_margin)
        self.max_steps = max(1, round(ep.max_episode_s / c.control_dt))
        self.contact_prev = [False] * len(CONTACT_KINDS)
        self.new_episode(0)

    def new_episode(self, receiver: int) -> None:
        self.n_c, self.n_l, self.n_o = [0, 0], [0, 0], [0, 0]
        self.hits = 0
        self.episode_time = 0.0
        self.episode_steps = 0
        self.contact_prev = [False] * len(CONTACT_KINDS)
        self.new_ball(receiver)

    def new_ball(self, receiver: int) -> None:
        self.striker, self.target_side = MACHINE, receiver
        self.bounced = False
        self.landing_pos = [math.nan] * 3
        self.shot_time = self.land_time = 0.0
        self.n_c[receiver] = self.n_l[receiver] = 0
        self.over = self.relaunch = False
        self.fault = [False, False]
        self.reason = 0

    def live(self) -> bool:
        return not self.over and not self.relaunch

    def receiver(self) -> int:
        return self.target_side if self.target_side < 2 else MACHINE

    def end_point(self, who: int, reason: str) -> None:
        if self.over or self.relaunch:
            return
        if who == MACHINE:
            self.relaunch = True
        else:
            self.over = True
            self.fault[who] = True
            self.reason = REASON[reason]

    def missed_or_out(self, reason_if_out: str) -> None:
        if self.bounced:
            self.end_point(self.receiver(), "missed")
        else:
            self.end_point(self.striker, reason_if_out)

    def in_half(self, pos: list[float], side: int) -> bool:
        x = pos[0] * (2 * side - 1)
        return self.in_x_lo <= x <= self.in_x_hi and abs(pos[1]) <= self.in_y

    def process(self, contact: list[bool], pos: list[list[float]], sub: list[int]) -> StepEvents:
        """``Rally.process``: the step's new contacts in time order."""
        ev = StepEvents()
        active = [c and not (p and s == 0) for c, p, s in zip(contact, self.contact_prev, sub)]
        self.contact_prev = list(contact)
        order = sorted((s, k) for k, (a, s) in enumerate(zip(active, sub)) if a)
        slots = min(self.ep.max_events_per_step, len(active))
        ev.dropped = max(len(order) - slots, 0)
        for s, kind in order[:slots]:
            if self.live():
                self._apply(kind, pos[kind], f32(float(s) * self.sub_dt), ev)
        return ev

    def _apply(self, kind: int, pos: list[float], t: float, ev: StepEvents) -> None:
        if kind in RACKET:
            q = RACKET.index(kind)
            ev.hit[q] = True
            ev.hit_pos[q] = pos
            ev.hit_time[q] = f32(self.episode_time + t)
            self.n_c[q] += 1
            mine = self.target_side == q
            if not mine and self.striker != q:
                self.end_point(q, "wrong_player")
            if self.ep.volley_is_fault and mine and not self.bounced:
                self.end_point(q, "volley")
            if mine and self.live():
                ev.stroke[q] = True
                self.striker, self.target_side = q, 1 - q
                self.bounced = False
                self.landing_pos = [math.nan] * 3
                self.shot_time = -t
                self.hits += 1
                self.n_c[1 - q] = self.n_l[1 - q] = 0
        elif kind == SURFACE or kind == FLOOR:
            side = 1 if pos[0] > 0 else 0
            if not (ev.landed[0] or ev.landed[1]):
                ev.land_pos = pos
            ev.landed[side] = True
            inside = kind == SURFACE and self.in_half(pos, side)
            good = inside and side == self.target_side
            legal, second = good and not self.bounced, good and self.bounced
            own = inside and side != self.target_side
            outside = not inside
            if self.striker >= 0 and (legal or second):
                self.n_l[self.striker] += 1
                if legal:
                    self.n_o[self.striker] += 1
                    ev.returned[self.striker] = True
            if legal:
                self.landing_pos = pos
                self.land_time = -t
                self.bounced = True
            ev.second_bounce |= second
            ev.out |= outside and not self.bounced
            if second:
                self.end_point(self.receiver(), "missed")
            if own and self.bounced:
                self.end_point(self.receiver(), "missed")
            if own and not self.bounced:
                self.end_point(self.striker, "own_side")
            if outside:
                self.missed_or_out("out")
        elif kind == NET:
            ev.net = True
        elif kind in BODY:
            q = BODY.index(kind)
            ev.body[q] = True
            self.end_point(q, "body")

    def advance_clocks(self) -> None:
        self.episode_time = f32(self.episode_time + self.t_dt)
        self.episode_steps += 1
        self.shot_time = f32(self.shot_time + self.t_dt)
        self.land_time = f32(self.land_time + self.t_dt)

    def check_ball(self, bp: list[float]) -> None:
        """``terminations.check_ball``."""
        if self.live() and self.striker >= 0 and bp[2] > self.max_h:
            self.end_point(self.striker, "too_high")
        if self.live() and (abs(bp[0]) > self.out_x or abs(bp[1]) > self.out_y or bp[2] < self.below):
            self.missed_or_out("out_of_play")
        if self.live() and self.shot_time > self.max_shot:
            self.missed_or_out("stalled")

    def check_falls(self, fell: list[bool]) -> None:
        """``terminations.check_falls`` (``fell`` already masked by the grace period)."""
        m = [f and not self.over for f in fell]
        if any(m):
            self.relaunch = False
            self.over = True
            self.fault = [a or b for a, b in zip(self.fault, m)]
            self.reason = REASON["fall"]

    def outcome(self) -> tuple[bool, bool, int]:
        """``terminations.outcome``: (terminated, truncated, winner)."""
        terminated = self.over and any(self.fault)
        truncated = not terminated and self.episode_steps >= self.max_steps
        winner = (1 if self.fault[0] else 0) if terminated and sum(self.fault) == 1 else -1
        return terminated, truncated, winner


class RallyEnv:
    """One world of ``SportVecEnv(preset, 1, 2, mode)`` in plain Python (see the module docstring)."""

    def __init__(self, preset: SportPreset | str, mode: Literal["rally", "match"] = "rally", seed: int = 0,
                 players: Literal["humanoid", "kinematic_racket"] = "humanoid", num_threads: int | None = 1,
                 opp_history: int = 1, observe: bool = True):
        from lma_core.sim.backend_factory import make_backend
        from lma_core.sim.scene import build_scene

        self.preset = load_sport(preset) if isinstance(preset, str) else preset
        if mode not in ("rally", "match"):
            raise ConfigError("RallyEnv", "mode", f"expected 'rally' or 'match', found {mode!r}")
        if not supports(self.preset):
            raise ConfigError("RallyEnv", "preset", "ball drag needs the batched SportVecEnv (VecRallyEnv)")
        if opp_history < 1:
            raise ConfigError("RallyEnv", "opp_history", f"expected a positive length, found {opp_history}")
        self.mode, self.observing = mode, observe
        scene = build_scene(self.preset, 2, players=players, with_ball=True)
        self.backend = make_backend(scene, 1, "mujoco", "cpu", threads=num_threads)
        self.index = ix = self.backend.index
        self.kinematic = bool(ix.kinematic)
        self.body_driven = False
        """Latent-tier bodies run only on the batched path (:class:`VecRallyEnv`)."""
        self.court = c = court_from_preset(self.preset)
        self.ep, self.launch_cfg = self.preset.episode, self.preset.launch
        self.dt = float(ix.control_dt)
        self.gen = torch.Generator().manual_seed(seed)
        self._players = torch.arange(2)
        self.ball_target = torch.zeros(1, 2, 3)
        """p_ball* per player ``(1, 2, 3)`` float32, as ``SportVecEnv.ball_target`` (read-only: use set_ball_target)."""
        self._bt = [[0.0] * 3, [0.0] * 3]
        self._home_target = home_target(self.ep, self._players, (1,), torch.float32, "cpu")[0].tolist()
        self.self_target = [list(t) for t in self._home_target]
        starts = self.preset.scene.player_start[:2]
        self._home_pos = [[f32(starts[p][0]), f32(starts[p][1]), f32(self.ep.self_target_z)] for p in range(2)]
        self._home_quat = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
        self.history = [deque(maxlen=opp_history), deque(maxlen=opp_history)]
        self.unstable_resets = 0
        self.steps = 0
        self.action_dim = 13 if self.kinematic else ix.actuators_per_player
        self._action_scale = torch.as_tensor(action_scale_vector(self.preset.humanoid))
        self._counts = np.array([b not in self.ep.fall_exempt_bodies for b in BODY_NAMES])
        """Bodies whose height counts for a fall (float32 z < fall height, as ``player_fell``)."""
        self._fall = np.float32(self.ep.fall_height)
        st = self.ep
        self._st_x, self._st_z = f32(st.self_target_x), f32(st.self_target_z)
        self._fore, self._back = f32(st.forehand_offset), f32(-st.backhand_offset)
        self._end_x, self._eps = f32(c.half_length), f32(1e-9)
        self._np = self.backend.numpy_state()
        self.rules = _Rules(self)
        self._s: dict[str, Any] = {}

    # ------------------------------------------------------------------ public API

    def reset(self, seed: int | None = None) -> dict[str, Tensor] | None:
        """``SportVecEnv.reset`` for the one world."""
        if seed is not None:
            self.gen.manual_seed(seed)
        self.unstable_resets = 0
        self._reset_world()
        return self.observe() if self.observing else None

    def step(self, actions: Tensor) -> tuple[dict[str, Tensor] | None, StepInfo]:
        """One control step of ``SportVecEnv.step`` (no rewards): ``(obs or None, info)``."""
        if tuple(actions.shape) != (1, 2, self.action_dim):
            raise ConfigError("RallyEnv.step", "actions", f"expected shape {(1, 2, self.action_dim)}, found {tuple(actions.shape)}")
        if self.kinematic:
            self._write_rackets(actions)
            self.backend.step(None)
        else:
            a = actions.to(self._action_scale.dtype)
            self.backend.step(action_to_target(a, self.preset.humanoid, scale=self._action_scale))
        s = self._read()
        r = self.rules
        unstable = s["unstable"]
        contact = [k and not unstable for k in s["contact"]]
        ev = r.process(contact, s["contact_pos"], s["substep"])
        r.advance_clocks()
        self.steps += 1
        r.check_ball(s["ball_pos"])
        if not self.kinematic:
            grace = self.steps > self.ep.fall_grace_steps and not unstable
            low = ((s["body_pos32"][0, :, :, 2] < self._fall) & self._counts).any(-1).tolist() if grace else [False, False]
            r.check_falls([grace and (s["nonfoot"][p] or low[p]) for p in range(2)])
        self._next_ball_target([ev.stroke[1], ev.stroke[0]])
        if self.observing:
            self._update_self_target(s)
        terminated, truncated, winner = r.outcome()
        truncated = truncated or unstable
        terminated = terminated and not unstable
        done = terminated or truncated
        relaunch = r.relaunch and not done
        info = StepInfo(events=ev, done=done, terminated=terminated, truncated=truncated, winner=winner,
                        reason=r.reason, unstable=unstable, relaunch=relaunch, rally_hits=r.hits,
                        n_c=list(r.n_c), n_l=list(r.n_l), n_o=list(r.n_o), unstable_resets=0)
        self._push_history(s)
        if done:
            self.unstable_resets += int(unstable)
            self._reset_world()
        if relaunch:
            self._launch(r.target_side if r.striker == MACHINE else 0, first=False)
        info.unstable_resets = self.unstable_resets
        return (self.observe() if self.observing else None), info

    def set_ball_target(self, player: int, xy: tuple[float, float]) -> None:
        """Replace player's p_ball* now (``SportVecEnv.set_ball_target`` for world 0)."""
        t = torch.tensor([float(xy[0]), float(xy[1]), self.court.surface_z], dtype=torch.float32)
        self.ball_target[0, player] = t
        self._bt[player] = t.tolist()

    def ball_target_xy(self, player: int) -> tuple[float, float]:
        """Player's current p_ball* (x, y) as float32 values."""
        return self._bt[player][0], self._bt[player][1]

    def ball_state(self) -> tuple[list[float], list[float]]:
        """The ball's position and velocity (float64) after the last step."""
        return self._np["ball_pos"][0].tolist(), self._np["ball_vel"][0].tolist()

    def observe(self) -> dict[str, Tensor]:
        """The observation dict of ``SportVecEnv`` (``s_t``, ``s_g``, ``s_mi``), ``(1, 2, dim)`` each.

        Every vector that ``lma_core.sim.observations`` turns into the heading frame goes into one
        array, rotated at once: proprioception (``_proprio``), then s_g's five, then s_mi's.
        """
        s = self._s
        h = len(self.history[0])
        nb = 0 if self.kinematic else s["body_pos32"].shape[-2]
        n_prop = 0 if self.kinematic else 5 * nb - 1
        v = np.empty((1, 2, n_prop + 5 + 2 * h, 3), np.float32)
        if self.kinematic:
            root_p, root_q = np.array([self._home_pos], np.float32), np.array([self._home_quat], np.float32)
        else:
            bp, bq = s["body_pos32"], s["body_quat32"]
            root_p, root_q = bp[:, :, 0], bq[:, :, 0]
            _proprio_vectors(v, bp, bq, s["body_linvel32"], s["body_angvel32"])
        c, sn = _yaw_frame(root_q)
        k = n_prop
        v[:, :, k] = np.array(s["ball_pos"], np.float32) - root_p
        v[:, :, k + 1] = np.array(s["ball_vel"], np.float32)
        v[:, :, k + 2] = np.array([s["racket_pos"]], np.float32) - root_p
        v[:, :, k + 3] = np.array([self.self_target], np.float32) - root_p
        v[:, :, k + 4] = self.ball_target.numpy() - root_p
        v[:, :, k + 5:] = np.array([[list(e) for e in self.history]], np.float32).reshape(1, 2, 2 * h, 3) - root_p[:, :, None]
        local = _unyaw(v, c, sn)
        if self.kinematic:
            s_t = np.zeros((1, 2, 0), np.float32)
        else:
            rot = np.concatenate([local[:, :, nb - 1:2 * nb - 1], local[:, :, 2 * nb - 1:3 * nb - 1]], axis=-1)
            s_t = np.concatenate([bp[:, :, 0, 2:3], local[:, :, :nb - 1].reshape(1, 2, -1), rot.reshape(1, 2, -1),
                                  local[:, :, 3 * nb - 1:n_prop].reshape(1, 2, -1)], axis=-1)
        return {"s_t": torch.from_numpy(s_t), "s_g": torch.from_numpy(local[:, :, k:k + 5].reshape(1, 2, -1)),
                "s_mi": torch.from_numpy(local[:, :, k + 5:].reshape(1, 2, -1))}

    def close(self) -> None:
        """Release the backend."""
        self.backend.close()

    # ------------------------------------------------------------------ internals

    def _read(self) -> dict[str, Any]:
        """The float32 view of the state that ``SportVecEnv._read`` makes, as Python values."""
        b = self._np
        s: dict[str, Any] = {
            "ball_pos": _f32_list(b["ball_pos"][0]), "ball_vel": _f32_list(b["ball_vel"][0]),
            "racket_pos": _f32_list(b["racket_pos"][0]), "contact": b["ball_contact"][0].tolist(),
            "contact_pos": _f32_list(b["ball_contact_pos"][0]), "substep": b["ball_contact_substep"][0].tolist(),
            "unstable": bool(b["unstable"][0]),
        }
        if not self.kinematic:
            for k in ("body_pos", "body_quat", "body_linvel", "body_angvel"):
                s[k + "32"] = b[k].astype(np.float32)
            s["root_pos"] = s["body_pos32"][0, :, 0].tolist()
            s["nonfoot"] = b["nonfoot_floor_contact"][0].tolist()
        else:
            s["root_pos"] = self._home_pos
        self._s = s
        return s

    def _update_self_target(self, s: dict[str, Any]) -> None:
        """``ball.self_target`` (drag-free ``predict_crossing``) in float32, both players."""
        bx, by, _ = s["ball_pos"]
        vx, vy, _ = s["ball_vel"]
        for p in range(2):
            sign = 2.0 * p - 1.0
            dx = f32(sign * self._end_x - bx)
            if not f32(dx * vx) > 0:
                continue
            t = f32(dx / (vx if abs(vx) > self._eps else 1.0))
            y = f32(by + f32(vy * t))
            lateral = -sign * f32(y - s["root_pos"][p][1])
            shift = (self._fore if lateral < 0 else self._back) * -sign
            self.self_target[p] = [sign * self._st_x, f32(y + shift), self._st_z]

    def _push_history(self, s: dict[str, Any]) -> None:
        """``OpponentHistory.push``: each player sees its opponent's [pelvis, racket]."""
        for p in range(2):
            self.history[p].appendleft(s["root_pos"][1 - p] + s["racket_pos"][1 - p])

    def _next_ball_target(self, mask: list[bool]) -> None:
        if not any(mask):
            return
        rnd = sample_ball_target(self.court, self.ep, self._players.expand(1, -1), self.gen)
        for p in range(2):
            if mask[p]:
                self.ball_target[0, p] = rnd[0, p]
                self._bt[p] = rnd[0, p].tolist()

    def _launch(self, receiver: int, first: bool) -> None:
        pos, vel = sample_launch(self.court, self.launch_cfg, torch.tensor([receiver]), torch.tensor([first]), self.gen)
        ix = self.index
        qpos, qvel = self._np["qpos"].copy(), self._np["qvel"].copy()
        qpos[0, ix.ball_qpos] = pos[0].tolist() + [1.0, 0.0, 0.0, 0.0]
        qvel[0, ix.ball_qvel] = vel[0].tolist() + [0.0, 0.0, 0.0]
        self.backend.write_state(_WORLD0, qpos, qvel)
        self.rules.new_ball(receiver)
        self._next_ball_target([p == receiver for p in range(2)])
        self._read()

    def _reset_world(self) -> None:
        self.backend.reset_worlds(torch.zeros(1, dtype=torch.long))
        if self.ep.first_receiver == "random":
            receiver = int(torch.randint(0, 2, (1,), generator=self.gen)[0])
        else:
            receiver = int(self.ep.first_receiver[-1])
        self.rules.new_episode(receiver)
        self.steps = 0
        self.self_target = [list(t) for t in self._home_target]
        self._next_ball_target([p != receiver for p in range(2)])
        self._launch(receiver, first=True)
        s = self._s
        for p in range(2):
            self.history[p].clear()
            self.history[p].extend([s["root_pos"][1 - p] + s["racket_pos"][1 - p]] * self.history[p].maxlen)

    def _write_rackets(self, actions: Tensor) -> None:
        """``SportVecEnv._write_rackets``: pose and velocity of each free racket (float32 actions)."""
        from lma_core.sim.scripted import racket_qpos_qvel1

        a = actions[0].tolist()
        qpos, qvel = self._np["qpos"].copy(), self._np["qvel"].copy()
        for q, pl in enumerate(self.index.players):
            qpos[0, pl.qpos], qvel[0, pl.qvel] = racket_qpos_qvel1(a[q])
        self.backend.write_state(_WORLD0, qpos, qvel)


# Observations (lma_core.sim.observations) in numpy float32, one elementwise operation per torch op
# in the same order; the quaternion norm (a reduction) and the square root (torch's CPU sqrt is not
# correctly rounded) are torch's own calls on the same shapes.

def _yaw_frame(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    hx = 1 - 2 * (y * y + z * z)
    hy = 2 * (x * y + w * z)
    norm = np.maximum(torch.sqrt(torch.from_numpy(hx * hx + hy * hy)).numpy(), np.float32(1e-9))  # torch's sqrt: not IEEE on CPU
    return hx / norm, hy / norm


def _unyaw(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    c, s = c[..., None], s[..., None]
    x, y = v[..., 0], v[..., 1]
    out = np.empty_like(v)
    out[..., 0] = c * x + s * y
    out[..., 1] = c * y - s * x
    out[..., 2] = v[..., 2]
    return out


_PROD_A, _PROD_B = np.array([2, 1, 1, 1, 0, 2, 3, 0, 0]), np.array([2, 1, 3, 2, 3, 3, 3, 2, 1])
"""Quaternion component products yy, xx, xz, xy, wz, yz, zz, wy, wx (w, x, y, z = 0..3)."""
_PLUS_A, _PLUS_B, _MINUS_A, _MINUS_B = np.array([0, 3, 2, 1]), np.array([6, 4, 7, 0]), np.array([2, 5]), np.array([7, 8])
"""quat_to_matrix's sums yy + zz, xy + wz, xz + wy, xx + yy and differences xz - wy, yz - wx."""


def _proprio_vectors(out: np.ndarray, body_pos: np.ndarray, body_quat: np.ndarray, linvel: np.ndarray,
                     angvel: np.ndarray) -> None:
    """The vectors ``proprio_obs`` rotates, into ``out[..., :5 nb - 1, :]``: bodies 1.. minus the
    pelvis, columns 0 and 2 of ``quat_to_matrix`` (the 6D rotation), linear and angular velocities.
    The matrix entries are computed as ``quat_to_matrix`` does (each product, sum and ``1 - 2 x``
    the same float32 operation), gathered into a few array operations."""
    nb = body_pos.shape[-2]
    q = body_quat / torch.linalg.vector_norm(torch.from_numpy(body_quat), dim=-1, keepdim=True).clamp_min(1e-12).numpy()
    prod = q[..., _PROD_A] * q[..., _PROD_B]
    plus = 2 * (prod[..., _PLUS_A] + prod[..., _PLUS_B])     # 2(yy+zz), 2(xy+wz), 2(xz+wy), 2(xx+yy)
    minus = 2 * (prod[..., _MINUS_A] - prod[..., _MINUS_B])  # 2(xz-wy), 2(yz-wx)
    out[..., :nb - 1, :] = body_pos[..., 1:, :] - body_pos[..., :1, :]
    c0, c2 = out[..., nb - 1:2 * nb - 1, :], out[..., 2 * nb - 1:3 * nb - 1, :]
    c0[..., 0], c0[..., 1], c0[..., 2] = 1 - plus[..., 0], plus[..., 1], minus[..., 0]
    c2[..., 0], c2[..., 1], c2[..., 2] = plus[..., 2], minus[..., 1], 1 - plus[..., 3]
    out[..., 3 * nb - 1:4 * nb - 1, :] = linvel
    out[..., 4 * nb - 1:5 * nb - 1, :] = angvel


def supports(preset: SportPreset) -> bool:
    """Whether :class:`RallyEnv` can stand in for ``SportVecEnv`` with this preset (no ball drag)."""
    return court_from_preset(preset).drag == 0.0


class VecRallyEnv:
    """:class:`RallyEnv`'s interface over a one-world ``SportVecEnv`` (the batched reference path;
    also what runs where ``RallyEnv`` does not apply: ball drag, GPU backends)."""

    def __init__(self, preset: SportPreset | str, mode: Literal["rally", "match"] = "rally", seed: int = 0,
                 players: Literal["humanoid", "kinematic_racket", "latent_body"] = "humanoid", num_threads: int | None = 1,
                 opp_history: int = 1, observe: bool = True, backend: Any = "mujoco", device: str = "cpu"):
        from lma_core.sim.vec_env import SportVecEnv

        if players == "latent_body":  # the latent tier: kinematic prior bodies over the ball world
            from lma_core.sim.sport import load_sport
            from lma_core.train.latent_world import make_latent_backend

            preset = load_sport(preset) if isinstance(preset, str) else preset
            backend, players = make_latent_backend(preset, 1, 2, threads=num_threads), "humanoid"
        self.vec = SportVecEnv(preset, 1, 2, mode, backend=backend, seed=seed, opp_history=opp_history,
                               device=device, players=players, num_threads=num_threads, rewards=False)
        v = self.vec
        self.body_driven = v.body_driven
        self.preset, self.mode, self.observing = v.preset, mode, observe
        self.backend, self.index, self.kinematic, self.court, self.dt = v.backend, v.index, v.kinematic, v.court, v.dt
        self.action_dim = v.action_dim

    @property
    def ball_target(self) -> Tensor:
        """p_ball* per player ``(1, 2, 3)``."""
        return self.vec.ball_target

    @property
    def unstable_resets(self) -> int:
        return self.vec.unstable_resets

    def reset(self, seed: int | None = None) -> dict[str, Tensor] | None:
        obs = self.vec.reset(seed)
        return obs if self.observing else None

    def step(self, actions: Tensor) -> tuple[dict[str, Tensor] | None, StepInfo]:
        obs, _, term, trunc, info = self.vec.step(actions)
        e = info["events"]
        ev = StepEvents(hit=e.hit[0].tolist(), stroke=e.stroke[0].tolist(), hit_pos=e.hit_pos[0].tolist(),
                        hit_time=e.hit_time[0].tolist(), returned=e.returned[0].tolist(), landed=e.landed[0].tolist(),
                        land_pos=e.land_pos[0].tolist(), net=bool(e.net[0]), out=bool(e.out[0]),
                        second_bounce=bool(e.second_bounce[0]), body=e.body[0].tolist(), dropped=int(e.dropped[0]))
        step = StepInfo(events=ev, done=bool(info["done"][0]), terminated=bool(term[0]), truncated=bool(trunc[0]),
                        winner=int(info["winner"][0]), reason=int(info["reason"][0]), unstable=bool(info["unstable"][0]),
                        relaunch=bool(info["relaunch"][0]), rally_hits=int(info["rally_hits"][0]),
                        n_c=info["n_c"][0].tolist(), n_l=info["n_l"][0].tolist(), n_o=info["n_o"][0].tolist(),
                        unstable_resets=int(info["unstable_resets"]))
        return (obs if self.observing else None), step

    def set_ball_target(self, player: int, xy: tuple[float, float]) -> None:
        self.vec.set_ball_target([0], player, torch.tensor([float(xy[0]), float(xy[1])]))

    def ball_target_xy(self, player: int) -> tuple[float, float]:
        x, y = self.vec.ball_target[0, player, :2].tolist()
        return x, y

    def ball_state(self) -> tuple[list[float], list[float]]:
        st = self.backend.state()
        return st.ball_pos[0].tolist(), st.ball_vel[0].tolist()

    def observe(self) -> dict[str, Tensor]:
        return self.vec._observe()

    def close(self) -> None:
        self.vec.close()
