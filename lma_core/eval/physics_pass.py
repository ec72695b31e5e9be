"""Physics pass over a latent-tier rally: can the physics tier's tracker play what the latent tier drew?

The latent tier's bodies come from a kinematic motion prior (no physics on them); only the ball is
simulated. This pass puts both players into the sport scene as MuJoCo humanoids (the physics
tier's own scene: table, net, floor, rackets held by the right hands), drives each with the
PHC-style tracker following that player's kinematic motion, and re-simulates the ball from the
rally's ball state against rackets that follow the simulated hands, in the latent tier's own ball
world (:mod:`lma_core.eval.physics_pass_ball`: driven by the rally's own poses it reproduces the
recorded ball, so the bodies are the only difference). It measures, per player and frame:

- MPJPE (mm) of the simulated bodies against the kinematic ones;
- falls, by the tracker's own two evaluation tests (``tracking_env.evaluate_tracking``): strict
  (any body farther than ``termination_distance``) and PHC-style (mean distance of the non-feet
  bodies above ``success_mean_distance``); the physics runs on after a fall, as the tracker plays on;
- which of the rally's racket hits survive: the re-simulated ball touches the same player's
  racket within ``hit_window_frames`` of the kinematic hit.

Points of a rally start with a ``reset`` event (bodies and ball jump to a new point), which no
body can follow: each point is its own tracking episode, started by reference-state
initialisation (as the tracker's evaluation starts every clip) with the ball written at the
point's first frame. Each player's tracker is a :class:`~lma_core.train.tracking_env.TrackingEnv`
over a one-clip-per-point motion library made from that player's frames and a one-player view of
the two-player physics, so observations, PD targets and error tests are the tracker's own code.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

from lma_core.errors import LmaError
from lma_core.rally.format import Rally
from lma_core.sim.backend import contact_kind

Progress = Callable[[int, int], None]


@dataclass(frozen=True, kw_only=True)
class PointSpan:
    """Frames ``[start, end)`` of one point of the rally (between ``reset`` events)."""

    start: int
    end: int


def point_spans(rally: Rally) -> list[PointSpan]:
    """The rally's points: it is cut at every ``reset`` event (the first frame of a new point)."""
    cuts = sorted({int(f) for f in rally.events.frame[rally.events.of_kind("reset")]} - {0})
    edges = [0, *[c for c in cuts if 0 < c < rally.num_frames], rally.num_frames]
    return [PointSpan(start=a, end=b) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def player_library(rally: Rally, player: int, spans: list[PointSpan]):
    """One player's kinematic motion as a motion library, one clip per point (the tracker's reference)."""
    from lma_core.motion.clip import SmplClip
    from lma_core.motion.library import LibraryConfig, build_library

    q = rally.local_quat[:, player]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    clips = [SmplClip(name=f"player{player}/point{i}", fps=rally.fps, local_rot=q[s.start:s.end],
                      root_pos=rally.root_pos[s.start:s.end, player]) for i, s in enumerate(spans)]
    return build_library(clips, LibraryConfig(fps=rally.fps))


class PlayerView:
    """One player of a two-player backend seen as the one-player backend a ``TrackingEnv`` drives:
    its state holds that player's bodies only; writes change that player's joints only. Stepping
    stays with the owner of the backend (both players step together)."""

    def __init__(self, backend, player: int):
        self.inner, self.player = backend, player
        self.num_worlds, self.num_players = backend.num_worlds, 1
        self.device = torch.device(getattr(backend, "device", "cpu"))
        self.index = dataclasses.replace(backend.index, players=(backend.index.players[player],))
        self._pl = backend.index.players[player]

    def state(self):
        """The backend's state with this player's bodies at player index 0."""
        st, p = self.inner.state(), self.player
        return dataclasses.replace(st, body_pos=st.body_pos[:, p:p + 1], body_quat=st.body_quat[:, p:p + 1],
                                   body_linvel=st.body_linvel[:, p:p + 1], body_angvel=st.body_angvel[:, p:p + 1])

    def write_state(self, world_ids, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """Set this player's joints (``qpos (M, 76)``, ``qvel (M, 75)``), leaving the rest of the world."""
        ids = torch.as_tensor(world_ids).long()
        st = self.inner.state()
        full_q, full_v = st.qpos[ids].clone(), st.qvel[ids].clone()
        full_q[:, self._pl.qpos], full_v[:, self._pl.qvel] = qpos.to(full_q), qvel.to(full_v)
        self.inner.write_state(ids, full_q, full_v)

    def step(self, ctrl) -> None:
        raise LmaError("a PlayerView does not step: the two-player backend steps both players together")


def kinematic_hits(rally: Rally) -> list[tuple[int, int]]:
    """(frame, player) of every racket hit the rally recorded."""
    e = rally.events
    return [(int(e.frame[i]), int(e.player[i])) for i in e.of_kind("hit")]


def contact_onsets(touching: np.ndarray) -> np.ndarray:
    """Frames where a per-frame bool series becomes true (a touch that lasts several steps is one hit)."""
    t = np.asarray(touching, dtype=bool)
    prev = np.concatenate([[False], t[:-1]])
    return np.flatnonzero(t & ~prev)


def match_hits(kinematic: list[tuple[int, int]], simulated: list[tuple[int, int]], window: int) -> list[int | None]:
    """For each kinematic hit (frame, player), the frame of the simulated hit by the same player
    within ``window`` frames that it is paired with, or None; each simulated hit pairs at most once
    (nearest first, earlier kinematic hits first)."""
    used: set[int] = set()
    out: list[int | None] = []
    for f, p in kinematic:
        cands = [(abs(g - f), i) for i, (g, q) in enumerate(simulated) if q == p and abs(g - f) <= window and i not in used]
        if cands:
            _, i = min(cands)
            used.add(i)
            out.append(simulated[i][0])
        else:
            out.append(None)
    return out


@dataclass
class PassResult:
    """Per-frame measurements of a physics pass (``T`` frames, 2 players) and what they add up to."""

    mpjpe_mm: np.ndarray
    """(T, 2) MPJPE of each player's simulated bodies against the kinematic ones."""
    fail_strict: np.ndarray
    """(T, 2) bool: the strict test fails at this frame (any body beyond the termination distance)."""
    fail_phc: np.ndarray
    """(T, 2) bool: the PHC-style test fails at this frame."""
    racket_pos: np.ndarray
    """(T, 2, 3) racket face centres in the ball world (held by the simulated hands)."""
    ball_pos: np.ndarray
    """(T, 3) re-simulated ball (the latent tier's ball world)."""
    racket_touch: np.ndarray
    """(T, 2) bool: the re-simulated ball touched that player's racket in the step that ends at this frame."""
    spans: list[PointSpan]
    """The rally's points, each tracked from its own reference-state start."""
    unstable_frames: list[int]
    """Frames where the physics went unstable (the rest of that point is left unmeasured)."""


def simulate(rally: Rally, policy, env_cfg, threads: int = 1, progress: Progress | None = None) -> PassResult:
    """Run the pass: both players tracked in the sport scene, the ball re-simulated, point by point."""
    from lma_core.sim.backend_factory import make_backend
    from lma_core.sim.scene import build_scene
    from lma_core.sim.sport import load_sport
    from lma_core.train.tracking_env import TrackingEnv

    from lma_core.eval.physics_pass_ball import BallWorld

    sport = load_sport(str(rally.meta.get("sport", "table_tennis")))
    scene = build_scene(sport, 2, players="humanoid", with_ball=False)
    dt = float(scene.index.control_dt)
    if abs(dt * rally.fps - 1.0) > 1e-6:
        raise LmaError(f"the rally runs at {rally.fps:g} fps but the scene's control rate is {1 / dt:g} Hz: resample it first")
    backend = make_backend(scene, 1, "mujoco", "cpu", threads=threads)
    ball = BallWorld(sport)
    spans = point_spans(rally)
    envs = [TrackingEnv(env_cfg, player_library(rally, p, spans), PlayerView(backend, p), dt, random_start=False)
            for p in range(2)]
    T = rally.num_frames
    res = PassResult(mpjpe_mm=np.full((T, 2), np.nan), fail_strict=np.zeros((T, 2), bool), fail_phc=np.zeros((T, 2), bool),
                     racket_pos=np.full((T, 2, 3), np.nan), ball_pos=np.full((T, 3), np.nan),
                     racket_touch=np.zeros((T, 2), bool), spans=spans, unstable_frames=[])
    steps = [0]

    def tick() -> None:
        steps[0] += 1
        if progress is not None:
            progress(steps[0], T)

    try:
        with torch.no_grad():
            for i, span in enumerate(spans):
                _play_point(rally, backend, ball, envs, i, span, policy, res, tick)
    finally:
        ball.close()
        close = getattr(backend, "close", None)
        if close is not None:
            close()
    return res


def _play_point(rally: Rally, backend, ball, envs, clip: int, span: PointSpan, policy,
                res: PassResult, tick: Callable[[], None]) -> None:
    """One point: reference-state start of both players and the ball, then tracker steps to its end;
    after each physics step the ball world's rackets move with the simulated hands."""
    one = torch.zeros(1, dtype=torch.long)
    for env in envs:
        env.start_at(one, torch.tensor([clip]), torch.zeros(1, dtype=torch.float64))
    nxt = min(span.start + 1, rally.num_frames - 1)
    ball.start(_poses(backend), rally.ball_pos[span.start], rally.ball_pos[nxt])
    _record(backend, ball, envs, span.start, res)
    tick()
    for f in range(span.start + 1, span.end):
        obs = [env._obs(env._sim_state()) for env in envs]
        backend.step(torch.stack([env.targets(policy(o)) for env, o in zip(envs, obs)], 1))
        for env in envs:
            env.steps += 1
        tick()
        unstable = bool(backend.state().unstable[0])
        if not unstable:
            ball.step(_poses(backend))
        if unstable or bool(ball.state().unstable[0]):
            res.unstable_frames.append(f)  # a broken world: the rest of the point stays unmeasured (NaN)
            for _ in range(f + 1, span.end):
                tick()
            return
        _record(backend, ball, envs, f, res)


def _poses(backend) -> torch.Tensor:
    """The simulated players' poses as the ball world's controls ``(2, POSE_DIM)``."""
    from lma_core.eval.physics_pass_ball import local_from_world, pose_vector

    st = backend.state()
    return pose_vector(st.body_pos[0, :, 0], local_from_world(st.body_quat[0].double()))


def _record(backend, ball, envs, f: int, res: PassResult) -> None:
    """Frame ``f``'s measurements: each player against its reference, rackets, ball, racket touches."""
    from lma_core.train.tracking import mean_distance, mpjpe_mm, too_far

    st = ball.state()
    for p, env in enumerate(envs):
        cur = env._sim_state()
        ref = env._ref_body(env.clip, env._time())
        pos = cur.pos.nan_to_num(1e3)
        res.mpjpe_mm[f, p] = float(mpjpe_mm(cur.pos.nan_to_num(0.0), ref.pos)[0])
        res.fail_strict[f, p] = bool(too_far(pos, ref.pos, env.cfg.termination_distance)[0])
        res.fail_phc[f, p] = bool((mean_distance(pos, ref.pos, env.success_checked) > env.cfg.success_mean_distance)[0])
    res.racket_pos[f] = st.racket_pos[0].double().numpy()
    res.ball_pos[f] = st.ball_pos[0].double().numpy()
    res.racket_touch[f] = [bool(st.ball_contact[0, contact_kind(f"racket_{p}")]) for p in range(len(envs))]


def first_true(mask: np.ndarray, span: PointSpan) -> int | None:
    """First frame of ``span`` where a per-frame bool series is true, or None."""
    hit = np.flatnonzero(mask[span.start:span.end])
    return int(span.start + hit[0]) if len(hit) else None


def _span_of(spans: list[PointSpan], frame: int) -> PointSpan:
    return next(s for s in spans if s.start <= frame < s.end)


def ball_flight_error_mm(rally: Rally, res: PassResult) -> float | None:
    """Largest distance (mm) between the re-simulated and the recorded ball over each point's frames
    before its first ball event (hit, bounce, net, ...): the check that the ball starts right."""
    errs = []
    ball_events = [int(f) for f, k in zip(rally.events.frame, rally.events.kind) if k != "reset"]
    for s in res.spans:
        first = min([f for f in ball_events if s.start <= f < s.end], default=s.end)
        d = np.linalg.norm(res.ball_pos[s.start:first] - rally.ball_pos[s.start:first], axis=-1)
        errs += list(d[np.isfinite(d)])
    return _r(1000.0 * max(errs)) if errs else None


def summarise(rally: Rally, res: PassResult, window: int) -> dict[str, Any]:
    """The JSON report: per player MPJPE, falls per point, and the kinematic hits that survive (the
    re-simulated ball touches that player's racket within ``window`` frames, the player not yet
    fallen by the PHC-style test in that point)."""
    fps = rally.fps
    sim_hits = sorted((int(f), p) for p in range(2) for f in contact_onsets(res.racket_touch[:, p]))
    kin = kinematic_hits(rally)
    paired = match_hits(kin, sim_hits, window)
    hits = []
    for (f, p), m in zip(kin, paired):
        fell = first_true(res.fail_phc[:, p], _span_of(res.spans, f))
        upright = fell is None or fell > f
        hits.append({"frame": f, "player": p, "survived": m is not None and upright, "simulated_frame": m,
                     "fallen_phc": not upright,
                     "sim_racket_to_kinematic_ball_m": _r(np.linalg.norm(res.racket_pos[f, p] - rally.ball_pos[f]), 4),
                     "kinematic_racket_to_ball_m": _r(np.linalg.norm(rally.racket_pos[f, p] - rally.ball_pos[f]), 4)})
    players = [_player_summary(res, p, fps) for p in range(2)]
    for p, doc in enumerate(players):
        mine = [h for h in hits if h["player"] == p]
        doc.update(hits_kinematic=len(mine), hits_surviving=sum(h["survived"] for h in mine),
                   racket_touches_simulated=sum(q == p for _, q in sim_hits))
    return {"frames": rally.num_frames, "fps": fps, "points": len(res.spans), "hit_window_frames": window,
            "players": players, "hits": hits, "simulated_hits": [{"frame": f, "player": p} for f, p in sim_hits],
            "ball_flight_error_mm": ball_flight_error_mm(rally, res), "unstable_frames": res.unstable_frames}


def _player_summary(res: PassResult, p: int, fps: float) -> dict[str, Any]:
    e = res.mpjpe_mm[:, p]
    points, before = [], []
    for i, s in enumerate(res.spans):
        fs, fp = first_true(res.fail_strict[:, p], s), first_true(res.fail_phc[:, p], s)
        before.append(e[s.start:fs if fs is not None else s.end])
        points.append({"point": i, "start_frame": s.start, "frames": s.end - s.start,
                       "fall_frame_strict": fs, "fall_frame_phc": fp,
                       "frames_tracked_strict": (fs if fs is not None else s.end) - s.start,
                       "frames_tracked_phc": (fp if fp is not None else s.end) - s.start})
    ok, pre = e[np.isfinite(e)], np.concatenate(before)
    pre = pre[np.isfinite(pre)]
    first = {t: next((q[f"fall_frame_{t}"] for q in points if q[f"fall_frame_{t}"] is not None), None) for t in ("strict", "phc")}
    out: dict[str, Any] = {"mpjpe_mm_mean": _r(ok.mean()) if len(ok) else None,
                           "mpjpe_mm_p95": _r(np.percentile(ok, 95)) if len(ok) else None,
                           "mpjpe_mm_mean_before_fall": _r(pre.mean()) if len(pre) else None}
    for t in ("strict", "phc"):
        out[f"falls_{t}"] = sum(q[f"fall_frame_{t}"] is not None for q in points)
        out[f"first_fall_frame_{t}"] = first[t]
        out[f"first_fall_s_{t}"] = _r(first[t] / fps, 3) if first[t] is not None else None
        out[f"frames_tracked_{t}"] = sum(q[f"frames_tracked_{t}"] for q in points)
    out["points"] = points
    return out


def _r(x: float, nd: int = 1) -> float:
    return round(float(x), nd)


def ground_baseline(rally: Rally, policy, env_cfg, seed: int = 1) -> list[list[dict[str, int]]]:
    """Each player's points followed in the tracker's own training scene (flat ground, one body,
    no racket, no ball) by the tracker's evaluation: frames tracked per point under both tests.
    Set beside the sport-scene numbers it tells what the scene (racket mass, table) changes."""
    from lma_core.train.tracker import make_env
    from lma_core.train.tracking_env import evaluate_tracking

    spans = point_spans(rally)
    out = []
    for p in range(rally.num_players):
        lib = player_library(rally, p, spans)
        env = make_env(env_cfg, lib.num_clips, lib, seed, random_start=False)
        rows = evaluate_tracking(env, policy, torch.arange(lib.num_clips), per_clip=True)["clips"]
        out.append([{"point": r["clip"], "frames_tracked_strict": r["strict_frames"], "frames_tracked_phc": r["phc_frames"]}
                    for r in rows])
        close = getattr(env.backend, "close", None)
        if close is not None:
            close()
    return out


def tracker_env_config(tracker_meta: dict[str, Any], tracker_preset: str, threads: int):
    """The checkpoint's env settings (what its actions mean) with the tracker preset's tests."""
    from lma_core.config.loader import load_preset, resolve_preset_path
    from lma_core.train.config import TrackerConfig
    from lma_core.train.tracker_eval import eval_env_config

    name = tracker_preset if tracker_preset.endswith(".toml") else f"train/{tracker_preset}"
    return eval_env_config(tracker_meta, load_preset(resolve_preset_path(name), TrackerConfig).env, threads)


def run_physics_pass(rally_path, tracker_path, cfg, out_dir, progress: Progress | None = None) -> dict[str, Any]:
    """``lma eval physics-pass``: the pass over one Rally file with one tracker checkpoint
    (``cfg``: :class:`lma_core.eval.config.PhysicsPassConfig`); writes ``physics_pass.json``
    (the report, per-frame MPJPE under ``samples``) and ``physics_pass.png`` into ``out_dir``."""
    import time
    from pathlib import Path

    from lma_core.eval.analyses import write_json
    from lma_core.eval.plots import physics_pass_mpjpe
    from lma_core.train.tracker import load_tracker

    torch.set_num_threads(1)
    rally = Rally.load(rally_path)
    if rally.num_players != 2 or rally.num_frames < 2:
        raise LmaError(f"{rally_path}: the physics pass needs a two-player rally of 2 frames or more, "
                       f"found {rally.num_players} players, {rally.num_frames} frames")
    policy, meta = load_tracker(tracker_path)
    env_cfg = tracker_env_config(meta, cfg.tracker_preset, cfg.physics_threads)
    t0 = time.perf_counter()
    res = simulate(rally, policy, env_cfg, cfg.physics_threads, progress)
    doc: dict[str, Any] = {"rally": str(rally_path), "tracker": str(tracker_path),
                           "tracker_env_steps": meta.get("env_steps"), "sport": rally.meta.get("sport"),
                           "tiers": [pl.get("tier") for pl in rally.meta.get("players", [])],
                           "fidelity": "both players simulated (MuJoCo humanoids, sport scene); the ball re-simulated in the "
                                       "latent tier's ball world against rackets held by the simulated hands",
                           "tests": {"termination_distance_m": env_cfg.termination_distance,
                                     "success_mean_distance_m": env_cfg.success_mean_distance,
                                     "success_exclude": list(env_cfg.success_exclude),
                                     "action_mode": env_cfg.action_mode, "velocity_feedforward": env_cfg.velocity_feedforward},
                           **summarise(rally, res, cfg.hit_window_frames)}
    doc["simulate_s"] = round(time.perf_counter() - t0, 2)
    if cfg.ground_baseline:
        doc["ground_baseline"] = ground_baseline(rally, policy, env_cfg)
    doc["samples"] = {"mpjpe_mm": [[None if not np.isfinite(v) else round(float(v), 1) for v in res.mpjpe_mm[:, p]]
                                   for p in range(2)]}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = physics_pass_mpjpe(doc, out / "physics_pass.png")
    doc["figures"] = [str(png)]
    write_json(doc, out / "physics_pass.json")
    return doc
