"""The sport environments: N worlds of table tennis or tennis, episode logic batched in torch.

Modes (paper §4): ``"task"`` one player against the ball machine (task stage), ``"rally"`` and
``"match"`` two players (interaction stage; rally reward r_g, match reward r_g + r_match).

One ``step`` = one control step (30 Hz) of every world::

    actions (N,P,69) -> PD targets -> backend.step -> contacts replayed by Rally (events.py)
    -> end-of-step checks (terminations.py) -> targets p_self*, p_ball* (ball.py)
    -> rewards (rewards.py) -> relaunches and auto-resets -> observations (observations.py)

Everything after the physics is torch over the world dimension (no per-world Python loop), so the
same code runs on a GPU backend. Worlds that finish are reset in the same step (same-step
auto-reset): the returned observation is the new episode's first one and the last observation of
the finished episode is in ``info["final_obs"]``. A world whose physics went unstable is reset,
counted in ``info["unstable_resets"]``, reported as truncated with reward 0 and flagged in
``info["unstable"]`` so learners can drop that transition.

``info`` (tensors over the worlds): ``events`` (:class:`~lma_core.sim.events.StepEvents`: hits
with time and place, returns, landings per side, net, out, second bounce, body touches),
``reason`` (why a point ended, index into ``REASONS``), ``winner``, ``rally_hits``, ``n_c``,
``n_l``, ``n_o``, ``reward_terms`` (r_g, its distances, r_match, r_style), ``relaunch``,
``unstable``, ``unstable_resets`` (count so far), ``done`` and, when a world ended, ``final_obs``.

Threads: MuJoCo steps the worlds on ``num_threads`` threads (default: torch's thread count).
The episode logic works on tiny tensors; torch intra-op threads beside the MuJoCo pool only
spin against it (on a 2-core machine, 64 two-player worlds: 18 ms of env overhead per step with
one torch thread, 120 ms with two), so run the env with ``torch.set_num_threads(1)`` and pass
``num_threads`` explicitly.

Players may be humanoids (actions are the 69 PD-target actions in [-1, 1]) or scripted
kinematic rackets (``players="kinematic_racket"``; actions ``(N,P,13)`` = racket position (3),
quaternion wxyz (4), linear velocity (3), world angular velocity (3), written every step; see
:mod:`lma_core.sim.scripted`). Kinematic players have no proprioception (``s_t`` is ``(N,P,0)``)
and their s_g/s_mi are seen from a fixed frame at their start position facing the net.
"""

from __future__ import annotations

import dataclasses

from typing import Any, Literal

import torch
from torch import Tensor

from lma_core.errors import ConfigError
from lma_core.sim.backend import PhysicsBackend, WorldState
from lma_core.sim.ball import (
    court_from_preset, home_target, predict_crossing_bounced, predict_landing, sample_ball_target, sample_launch, self_target,
)
from lma_core.sim.constants import BODY_NAMES
from lma_core.sim.events import MACHINE, REASONS, Rally
from lma_core.sim.observations import OpponentHistory, opponent_obs, proprio_obs, task_obs
from lma_core.sim.pd import action_scale_vector, action_to_target
from lma_core.sim.rewards import StyleReward, combine, match_reward, racket_normal_z, task_reward
from lma_core.sim.scripted import ScriptedPlayer
from lma_core.sim.sport import SportPreset, load_sport
from lma_core.sim.terminations import advance_clocks, check_ball, check_falls, due_relaunch, outcome, player_fell

Mode = Literal["task", "rally", "match"]
KINEMATIC_ACTION_DIM = 13
"""Scripted racket action: position (3), quaternion wxyz (4), linear velocity (3), angular velocity (3, world)."""


class SportVecEnv:
    """``num_worlds`` parallel worlds of one sport with ``num_players`` players (see module docstring)."""

    def __init__(self, preset: SportPreset | str, num_worlds: int, num_players: int, mode: Mode = "task",
                 backend: PhysicsBackend | Literal["mujoco", "warp"] = "mujoco", seed: int = 0, opp_history: int = 1,
                 device: str | torch.device = "cpu", players: Literal["humanoid", "kinematic_racket"] = "humanoid",
                 style_reward: StyleReward | None = None, num_threads: int | None = None,
                 target_queue_size: int = 32, rewards: bool = True):
        self.rewards = bool(rewards)
        """False: :meth:`step` hands out zero rewards and no reward terms (a rally needs none;
        the terms are a good part of a one-world step). The episode logic is unchanged."""
        self.preset = load_sport(preset) if isinstance(preset, str) else preset
        if mode not in ("task", "rally", "match"):
            raise ConfigError("SportVecEnv", "mode", f"expected 'task', 'rally' or 'match', found {mode!r}")
        want = 1 if mode == "task" else 2
        if num_players != want:
            raise ConfigError("SportVecEnv", "num_players", f"mode {mode!r} needs {want} player(s), found {num_players}")
        if opp_history < 1:
            raise ConfigError("SportVecEnv", "opp_history", f"expected a positive length (paper: 1, 4, 8), found {opp_history}")
        self.mode, self.num_worlds, self.num_players = mode, num_worlds, num_players
        self.device = torch.device(device)
        if isinstance(backend, str):
            from lma_core.sim.backend_factory import make_backend
            from lma_core.sim.scene import build_scene

            scene = build_scene(self.preset, num_players, players=players, with_ball=True)
            backend = make_backend(scene, num_worlds, backend, str(self.device), threads=num_threads)
        if not isinstance(backend, PhysicsBackend):
            raise ConfigError("SportVecEnv", "backend", f"expected 'mujoco', 'warp' or a PhysicsBackend, found {type(backend).__name__}")
        if backend.num_worlds != num_worlds or backend.num_players != num_players:
            raise ConfigError("SportVecEnv", "backend",
                              f"backend has {backend.num_worlds} worlds x {backend.num_players} players, "
                              f"env asked for {num_worlds} x {num_players}")
        self.backend = backend
        self.index = ix = backend.index
        self.body_driven = bool(getattr(backend, "body_driven", False))
        """Latent tier: kinematic bodies driven by pose features (``backend_kinematic``), a simulated ball."""
        self.kinematic = bool(ix.kinematic) and not self.body_driven
        self.court = court_from_preset(self.preset)
        self.ep, self.launch_cfg, self.reward_cfg = self.preset.episode, self.preset.launch, self.preset.reward
        if mode != "task" and self.launch_cfg.first_away_share > 0.0:  # two-player points open with the serve
            self.launch_cfg = dataclasses.replace(self.launch_cfg, first_away_share=0.0)
        sh = self.reward_cfg.shaping
        self._intercept_court = (dataclasses.replace(self.court, restitution=sh.intercept_restitution,
                                                     tangential_restitution=sh.intercept_tangential)
                                 if self.reward_cfg.formula == "return" and sh.intercept_weight > 0 else None)
        if self._intercept_court is not None and self.court.drag != 0.0:
            raise ConfigError("SportVecEnv", "reward.shaping.intercept_weight",
                              "the intercept term predicts a drag-free flight; the ball's drag_coefficient must be 0")
        self.style_reward = style_reward
        self.dt = float(ix.control_dt)
        self.gen = torch.Generator(device=self.device).manual_seed(seed)
        n, p, dev = num_worlds, num_players, self.device
        self.players = torch.arange(p, device=dev)
        self.rally = Rally(n, p, self.court, self.ep, dev, float(ix.timestep))
        self.history = OpponentHistory(n, p, opp_history, torch.float32, dev)
        self.ball_target = torch.zeros(n, p, 3, device=dev)
        self.self_target = home_target(self.ep, self.players, (n,), torch.float32, dev)
        self.queue = torch.zeros(n, p, target_queue_size, 2, device=dev)
        self.queue_len = torch.zeros(n, p, dtype=torch.long, device=dev)
        self.steps = torch.zeros(n, dtype=torch.long, device=dev)
        self.exempt = torch.tensor([b in self.ep.fall_exempt_bodies for b in BODY_NAMES], device=dev)
        starts = torch.tensor(self.preset.scene.player_start[:p], dtype=torch.float32, device=dev)
        self.home_pos = torch.cat([starts, torch.full((p, 1), self.ep.self_target_z, device=dev)], -1)
        self.home_quat = torch.tensor([[1.0, 0, 0, 0], [0, 0, 0, 1.0]][:p], device=dev)
        self.unstable_resets = 0
        self.shot_solid = torch.zeros(n, p, dtype=torch.bool, device=dev)
        """Whether each player's latest hit was a solid face contact (the "return" reward)."""
        self.action_dim = (backend.action_dim if self.body_driven
                           else KINEMATIC_ACTION_DIM if self.kinematic else ix.actuators_per_player)
        self._action_scale = torch.as_tensor(action_scale_vector(self.preset.humanoid), device=dev)
        """PD-target scale per hinge (pd.py's mapping, precomputed: ``target = scale * clip(a)``)."""
        self._all = torch.ones(n, dtype=torch.bool, device=dev)
        self._state: dict[str, Tensor] = {}

    # ------------------------------------------------------------------ public API

    def reset(self, seed: int | None = None) -> dict[str, Tensor]:
        """Start a new episode in every world; returns the observation dict."""
        if seed is not None:
            self.gen.manual_seed(seed)
        self.unstable_resets = 0
        self.queue_len.zero_()
        self._reset_worlds(self._all)
        return self._observe()

    def step(self, actions: Tensor) -> tuple[dict[str, Tensor], Tensor, Tensor, Tensor, dict[str, Any]]:
        """Advance one control step: ``(obs, reward (N,P), terminated (N,), truncated (N,), info)``."""
        n, p = self.num_worlds, self.num_players
        actions = torch.as_tensor(actions, device=self.device)
        if tuple(actions.shape) != (n, p, self.action_dim):
            raise ConfigError("SportVecEnv.step", "actions", f"expected shape {(n, p, self.action_dim)}, found {tuple(actions.shape)}")
        if self.kinematic:
            self._write_rackets(actions)
            self.backend.step(None)
        elif self.body_driven:
            self.backend.step(actions.to(torch.float32))
        else:
            a = actions.to(self._action_scale.dtype)
            self.backend.step(action_to_target(a, self.preset.humanoid, scale=self._action_scale))
        s = self._read(self.backend.state())
        rally = self.rally
        unstable = s["unstable"]
        contact = s["ball_contact"] & ~unstable.unsqueeze(-1)
        ev = rally.process(contact, s["ball_contact_pos"], s["ball_contact_substep"])
        self._note_hits(ev.hit, s)
        advance_clocks(rally, self.dt)
        self.steps += 1
        check_ball(rally, s["ball_pos"], self.court, self.ep)
        if not self.kinematic:
            fell = player_fell(s["body_pos"], s["nonfoot_floor_contact"], self.exempt, self.ep.fall_height)
            check_falls(rally, fell & (self.steps > self.ep.fall_grace_steps).unsqueeze(-1) & ~unstable.unsqueeze(-1))
        if self.mode == "task":
            due_relaunch(rally, self.ep)

        # p_ball*: a player whose opponent returned the ball gets its next target
        if p == 2:
            self._next_ball_target(ev.stroke.flip(1))
        self.self_target = self_target(self.court, self.ep, s["ball_pos"], s["ball_vel"], self._root_pos(s),
                                       self.players, self.self_target)
        reward, terms = self._reward(s) if self.rewards else (torch.zeros(n, p, device=self.device), {})
        terminated, truncated, winner = outcome(rally, self.ep)
        if self.mode == "match":
            r_match = match_reward(self.reward_cfg, winner, p)
            reward = reward + r_match
            terms["match"] = r_match
        truncated = truncated | unstable
        terminated = terminated & ~unstable
        reward = torch.where(unstable.unsqueeze(-1), 0.0, reward)
        done = terminated | truncated
        info: dict[str, Any] = {
            "events": ev, "reward_terms": terms, "winner": winner, "reason": rally.reason.clone(),
            "rally_hits": rally.hits.clone(), "n_c": rally.n_c.clone(), "n_l": rally.n_l.clone(),
            "n_o": rally.n_o.clone(), "unstable": unstable.clone(), "relaunch": rally.relaunch & ~done,
        }
        relaunch = rally.relaunch & ~done
        if p == 2:
            self.history.push(OpponentHistory.current(self._root_pos(s), s["racket_pos"]))
        final_obs = None
        if bool(done.any()):
            final_obs = self._observe(s)
            self.unstable_resets += int(unstable.sum())
            self._reset_worlds(done)
        if bool(relaunch.any()):
            receiver = torch.where(rally.striker == MACHINE, rally.target_side, 0) if p == 2 else torch.zeros_like(rally.striker)
            self._launch(relaunch, receiver, first=False)
        info["unstable_resets"] = self.unstable_resets
        info["done"] = done
        obs = self._observe()
        if final_obs is not None:
            # an unstable world's last state is garbage: hand out its fresh first observation instead
            bad = unstable.view(-1, 1, 1)
            info["final_obs"] = {k: torch.where(bad, obs[k], v) for k, v in final_obs.items()}
        return obs, reward, terminated, truncated, info

    def set_ball_target(self, world_ids: Tensor | list[int], player: int, xy: Tensor) -> None:
        """Replace player's current p_ball* (landing target on the opponent's half) in some worlds now.

        ``xy (M, 2)`` or ``(2,)`` world coordinates; z is the playing surface.
        """
        ids = torch.as_tensor(world_ids, dtype=torch.long, device=self.device).reshape(-1)
        xy = torch.as_tensor(xy, dtype=torch.float32, device=self.device).expand(len(ids), 2)
        self.ball_target[ids, player, :2] = xy
        self.ball_target[ids, player, 2] = self.court.surface_z

    def queue_ball_targets(self, world_ids: Tensor | list[int], player: int, xy: Tensor) -> None:
        """Append landing targets ``xy (M, K, 2)`` for player's next K shots (shot-directed rallies).

        Each time the player gets a new target (the opponent returned the ball, or a new machine
        ball) the oldest queued target is used instead of a random one.
        """
        ids = torch.as_tensor(world_ids, dtype=torch.long, device=self.device).reshape(-1)
        xy = torch.as_tensor(xy, dtype=torch.float32, device=self.device).reshape(len(ids), -1, 2)
        cap = self.queue.shape[2]
        for k in range(xy.shape[1]):
            slot = self.queue_len[ids, player]
            if bool((slot >= cap).any()):
                raise ConfigError("SportVecEnv.queue_ball_targets", "xy", f"queue full ({cap} targets per player)")
            self.queue[ids, player, slot] = xy[:, k]
            self.queue_len[ids, player] = slot + 1

    def close(self) -> None:
        """Release the backend's threads."""
        close = getattr(self.backend, "close", None)
        if close is not None:
            close()

    # ------------------------------------------------------------------ internals

    def _read(self, st: WorldState) -> dict[str, Tensor]:
        """Float32 copies on the env device (the backend's views change on the next step)."""
        f = torch.float32
        d = {k: getattr(st, k).to(self.device, f) for k in
             ("ball_pos", "ball_vel", "racket_pos", "racket_quat", "racket_linvel", "ball_contact_pos")}
        d["ball_contact"] = st.ball_contact.to(self.device).clone()
        d["ball_contact_substep"] = st.ball_contact_substep.to(self.device).clone()
        d["unstable"] = st.unstable.to(self.device).clone()
        if not self.kinematic:
            for k in ("body_pos", "body_quat", "body_linvel", "body_angvel"):
                d[k] = getattr(st, k).to(self.device, f)
            d["nonfoot_floor_contact"] = st.nonfoot_floor_contact.to(self.device).clone()
        self._state = d
        return d

    def _root_pos(self, s: dict[str, Tensor]) -> Tensor:
        return self.home_pos.expand(self.num_worlds, -1, -1) if self.kinematic else s["body_pos"][:, :, 0]

    def _root_quat(self, s: dict[str, Tensor]) -> Tensor:
        return self.home_quat.expand(self.num_worlds, -1, -1) if self.kinematic else s["body_quat"][:, :, 0]

    def _observe(self, s: dict[str, Tensor] | None = None) -> dict[str, Tensor]:
        s = s if s is not None else self._state
        n, p = self.num_worlds, self.num_players
        root_p, root_q = self._root_pos(s), self._root_quat(s)
        if self.kinematic:
            s_t = torch.zeros(n, p, 0, device=self.device)
        else:
            s_t = proprio_obs(s["body_pos"], s["body_quat"], s["body_linvel"], s["body_angvel"])
        s_g = task_obs(root_p, root_q, s["ball_pos"].unsqueeze(1).expand(n, p, 3), s["ball_vel"].unsqueeze(1).expand(n, p, 3),
                       s["racket_pos"], self.self_target, self.ball_target)
        if p == 2:
            s_mi = opponent_obs(root_p, root_q, self.history.buf)
        else:
            s_mi = torch.zeros(n, p, 6 * self.history.length, device=self.device)
        return {"s_t": s_t, "s_g": s_g, "s_mi": s_mi}

    def _path_distance(self, s: dict[str, Tensor], d_br: Tensor) -> Tensor:
        """d_bp ``(N,P)``: each racket's distance from where the ball's predicted flight (bounces
        included, ``ReturnShaping.intercept_*``'s bounce) crosses that racket's x plane; d_br where
        the ball flies away from the plane or will not reach it within the prediction horizon."""
        n, p = self.num_worlds, self.num_players
        racket = s["racket_pos"]
        pos = s["ball_pos"].unsqueeze(1).expand(n, p, 3)
        vel = s["ball_vel"].unsqueeze(1).expand(n, p, 3)
        cross, ok = predict_crossing_bounced(self._intercept_court, pos, vel, racket[..., 0])
        return torch.where(ok, (cross - racket).norm(dim=-1), d_br)

    def _reward(self, s: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        rally, n, p = self.rally, self.num_worlds, self.num_players
        ball = s["ball_pos"].unsqueeze(1)
        d_br = (ball - s["racket_pos"]).norm(dim=-1)
        d_st = (self._root_pos(s) - self.self_target).norm(dim=-1)
        predicted = predict_landing(self.court, s["ball_pos"], s["ball_vel"])
        mine = (rally.striker.unsqueeze(-1) == self.players) & rally.bounced.unsqueeze(-1)
        landing = torch.where(mine.unsqueeze(-1), rally.landing_pos.unsqueeze(1), predicted.unsqueeze(1))
        d_lt = (landing[..., :2] - self.ball_target[..., :2]).norm(dim=-1)
        n_z = racket_normal_z(s["racket_quat"])
        z_b = s["ball_pos"][:, 2:3].expand(n, p)
        valid = self._shot_valid(s) if self.reward_cfg.formula == "return" else None
        d_bp = self._path_distance(s, d_br) if self._intercept_court is not None else None
        r_g = task_reward(self.reward_cfg, n_c=rally.n_c, n_l=rally.n_l, n_o=rally.n_o, d_br=d_br, d_st=d_st,
                          d_lt=d_lt, n_z=n_z, z_b=z_b, valid=valid, d_bp=d_bp)
        terms = {"task": r_g, "d_br": d_br, "d_st": d_st, "d_lt": d_lt, "n_z": n_z}
        if d_bp is not None:
            terms["d_bp"] = d_bp
        r_style = None
        if self.style_reward is not None:
            r_style = self.style_reward(state=self.backend.state(), obs=self._observe(s))
            terms["style"] = r_style
        return combine(self.reward_cfg, r_g, r_style=r_style), terms

    def _note_hits(self, hit: Tensor, s: dict[str, Tensor]) -> None:
        """Remember, per player, whether its latest hit was a solid face contact: |cos| between
        the face normal and the ball's velocity relative to the racket after the hit above
        ``shaping.solid_cos`` (SMPLOlympics' test; a rim or handle touch fails it)."""
        if self.reward_cfg.formula != "return" or not bool(hit.any()):
            return
        w, x, y, z = s["racket_quat"].unbind(-1)
        normal = torch.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], -1)
        rel = s["ball_vel"].unsqueeze(1) - s["racket_linvel"]
        cos = (normal * rel).sum(-1).abs() / rel.norm(dim=-1).clamp_min(1e-6)
        self.shot_solid = torch.where(hit, cos > self.reward_cfg.shaping.solid_cos, self.shot_solid)

    def _shot_valid(self, s: dict[str, Tensor]) -> Tensor:
        """(N,P) bool: the player's shot can still become a return: its latest hit was solid and
        the ball moves toward the opponent's half or is already over it."""
        facing = (1 - 2 * self.players).to(s["ball_pos"].dtype)  # +1: player 0 plays from x < 0
        toward = (s["ball_vel"][:, None, 0] * facing > 0) | (s["ball_pos"][:, None, 0] * facing > 0)
        return self.shot_solid & toward

    def _next_ball_target(self, mask: Tensor) -> None:
        """New p_ball* for the masked (world, player) pairs: the next queued target, else random."""
        if not bool(mask.any()):
            return
        rnd = sample_ball_target(self.court, self.ep, self.players.expand(self.num_worlds, -1), self.gen)
        has = mask & (self.queue_len > 0)
        queued = torch.cat([self.queue[:, :, 0], torch.full_like(self.queue[:, :, 0, :1], self.court.surface_z)], -1)
        new = torch.where(has.unsqueeze(-1), queued, rnd)
        self.ball_target = torch.where(mask.unsqueeze(-1), new, self.ball_target)
        self.queue = torch.where(has.view(*has.shape, 1, 1), self.queue.roll(-1, dims=2), self.queue)
        self.queue_len = self.queue_len - has.long()

    def _launch(self, worlds: Tensor, receiver: Tensor, first: bool) -> None:
        """Machine ball toward ``receiver (N,)`` in the masked worlds; the receiver gets a new p_ball*."""
        pos, vel, away = sample_launch(self.court, self.launch_cfg, receiver, torch.full_like(worlds, first), self.gen,
                                       with_away=True)
        ids = worlds.nonzero().squeeze(-1)
        st = self.backend.state()
        qpos = st.qpos[ids.to(st.qpos.device)].clone()
        qvel = st.qvel[ids.to(st.qvel.device)].clone()
        bq, bv = self.index.ball_qpos, self.index.ball_qvel
        qpos[:, bq] = torch.cat([pos[ids], torch.tensor([[1.0, 0, 0, 0]]).expand(len(ids), 4)], -1).to(qpos)
        qvel[:, bv] = torch.cat([vel[ids], torch.zeros(len(ids), 3)], -1).to(qvel)
        self.backend.write_state(ids, qpos, qvel)
        self.rally.new_ball(worlds, receiver)
        if bool(away.any()):
            self.rally.fly_away(worlds & away)
        self._next_ball_target((self.players == receiver.unsqueeze(-1)) & worlds.unsqueeze(-1))
        self._read(self.backend.state())

    def _reset_worlds(self, worlds: Tensor) -> None:
        ids = worlds.nonzero().squeeze(-1)
        self.backend.reset_worlds(ids)
        n = self.num_worlds
        if self.num_players == 1:
            receiver = torch.zeros(n, dtype=torch.long, device=self.device)
        elif self.ep.first_receiver == "random":
            receiver = torch.randint(0, 2, (n,), generator=self.gen, device=self.device)
        else:
            receiver = torch.full((n,), int(self.ep.first_receiver[-1]), dtype=torch.long, device=self.device)
        self.rally.new_episode(worlds, receiver)
        self.steps = torch.where(worlds, 0, self.steps)
        wp = worlds.unsqueeze(-1).unsqueeze(-1)
        self.self_target = torch.where(wp, home_target(self.ep, self.players, (n,), torch.float32, self.device), self.self_target)
        # the receiver's target is drawn by the launch; the other player's here
        self._next_ball_target(worlds.unsqueeze(-1) & (self.players != receiver.unsqueeze(-1)))
        self._launch(worlds, receiver, first=True)
        s = self._state
        if self.num_players == 2:
            self.history.fill(OpponentHistory.current(self._root_pos(s), s["racket_pos"]), worlds)

    def _write_rackets(self, actions: Tensor) -> None:
        st = self.backend.state()
        qpos, qvel = st.qpos.clone(), st.qvel.clone()
        a = actions.to(qpos)
        for q, pl in enumerate(self.index.players):
            qpos[:, pl.qpos], qvel[:, pl.qvel] = ScriptedPlayer.to_qpos_qvel(a[:, q])
        self.backend.write_state(torch.arange(self.num_worlds), qpos, qvel)


__all__ = ["SportVecEnv", "Mode", "KINEMATIC_ACTION_DIM", "REASONS"]
