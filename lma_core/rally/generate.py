"""Generate a Rally: two players in one simulated world, recorded at the 30 Hz control rate.

    players (scripted or trained) -> RallyEnv (1 world, 2 players) -> per-frame record
    -> events + shot-plan bookkeeping -> bodies (simulated: from the physics; scripted: posed
    kinematically around the racket) -> Rally

``RallyEnv`` is ``SportVecEnv``'s episode logic for one world in plain Python floats, the same
rally bit for bit and several times faster; ``fast = false`` (or ball drag) runs the batched
``SportVecEnv`` itself through :class:`~lma_core.rally.rally_env.VecRallyEnv`.

Shot plans: while a player has a planned shot still to play, its p_ball* is held at that
shot's target (set before every step, so neither resets nor the opponent's faults lose it); its
next racket hit is the planned shot, and the first landing after it is where the shot went.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal, Sequence

import numpy as np
import torch

from lma_core.config.loader import PRESETS_DIR, load_preset, to_dict
from lma_core.errors import ConfigError, LmaError, SimulationError
from lma_core.rally import verdict_cache
from lma_core.rally.bench import BenchConfig
from lma_core.rally.format import Events, Rally, Shots
from lma_core.rally.kinematic_body import KinematicBodyConfig, pose_body, racket_from_hand, standing_height
from lma_core.rally.players import Player, file_sha256, load_player, method_for_checkpoint
from lma_core.rally.rally_env import RallyEnv, StepInfo, VecRallyEnv, supports
from lma_core.rally.shots import ShotPlan, check_plan, parse_shots, plan_from
from lma_core.sim.ball import predict_landing
from lma_core.sim.events import REASONS
from lma_core.sim.sport import SportPreset, load_sport
from lma_core.skeleton.fk import dof_to_local_quat, forward_kinematics_np
from lma_core.skeleton.smpl import BODY_NAMES, NEUTRAL_OFFSETS_ZUP_BODY

Mode = Literal["rally", "match"]


@dataclass(frozen=True, kw_only=True)
class TrainedPlayers:
    """Trained players that become a sport's default once their weights ship and they rally."""

    method: str = "task_policy"
    """Player method of both seats."""
    checkpoints: tuple[str, ...] = ()
    """Checkpoint per seat (one entry: both seats), relative to the repository root."""
    note: str = ""
    """Shown next to the players in summaries when they are the default."""
    modes: tuple[Literal["rally", "match"], ...] = ("rally", "match")
    """Rally modes these players are the default for: interaction-stage players trained on the
    cooperative task serve ``rally``, those trained on the competitive one ``match``."""


@dataclass(frozen=True, kw_only=True)
class SportPlayers:
    """Default players of one sport (``[players.<sport>]`` in presets/rally.toml)."""

    method: str = "scripted"
    """Player method of both seats when no ``prefer`` entry qualifies."""
    checkpoints: tuple[str, ...] = ()
    """Checkpoint per seat (one entry: both seats), relative to the repository root."""
    note: str = "fallback: scripted rackets until a shipped trained preset qualifies"
    """Shown next to the players in summaries (why these players are the default)."""
    prefer: tuple[TrainedPlayers, ...] = ()
    """Trained players to use instead, first that qualifies: its checkpoints exist and a
    qualifying rally (``[qualify]``) with them really rallies."""


@dataclass(frozen=True, kw_only=True)
class QualifyConfig:
    """When shipped trained players are good enough to be the default: one short rally with them."""

    seconds: float = 10.0
    """Length of the qualifying rally (s)."""
    seed: int = 0
    """Its seed (the verdict is deterministic)."""
    min_longest_rally: int = 2
    """Hits in the longest exchange without a fault (2: the machine's ball returned and returned back)."""
    min_hits_per_player: int = 1
    """Both players must hit at least this often."""


@dataclass(frozen=True, kw_only=True)
class RallyConfig:
    """Rally generation and export defaults (presets/rally.toml)."""

    seconds: float = 10.0
    """Length of a rally when neither seconds nor a shot plan is given (s)."""
    max_seconds: float = 120.0
    """Longest rally generated for a shot plan or a shot count (s)."""
    tail_seconds: float = 1.0
    """Keep simulating this long after the last planned shot landed (s)."""
    fps: float = 30.0
    """Frame rate of exported USD/BVH (the Rally itself is always recorded at 30 Hz)."""
    num_threads: int = 1
    """MuJoCo threads (one world: more threads do not help)."""
    torch_threads: int = 1
    """Torch intra-op threads while generating (restored after): policy inference on a
    two-player batch gains little from more, and on a busy machine extra threads only spin."""
    fast: bool = True
    """Generate with the one-world :class:`~lma_core.rally.rally_env.RallyEnv` and the scripted
    players' scalar twin (bit-identical to, and several times faster than, the batched
    ``SportVecEnv`` path that ``fast = false`` runs; ball drag always takes the batched path)."""
    preview: bool = True
    """``lma rally`` writes a PNG preview beside the USD."""
    bvh: bool = True
    """``lma rally`` writes one BVH per player beside the USD."""
    kinematic_body: KinematicBodyConfig = field(default_factory=KinematicBodyConfig)
    """How scripted players' bodies are posed."""
    players: dict[str, SportPlayers] = field(default_factory=lambda: {"table_tennis": SportPlayers(),
                                                                      "tennis": SportPlayers()})
    """Default players per sport."""
    qualify: QualifyConfig = field(default_factory=QualifyConfig)
    """The test shipped trained players pass before they become the default."""
    bench: BenchConfig = field(default_factory=BenchConfig)
    """Network sizes for ``lma bench rally`` that no training preset holds yet."""

    def __post_init__(self) -> None:
        if self.seconds <= 0 or self.max_seconds <= 0 or self.tail_seconds < 0:
            raise ValueError("seconds and max_seconds must be positive, tail_seconds not negative")


def load_rally_config(preset: str | Path | None = None, overrides: list[str] | None = None) -> RallyConfig:
    """presets/rally.toml (or another rally preset) with ``a.b=value`` overrides."""
    return load_preset(preset or "rally", RallyConfig, overrides)


@functools.lru_cache(maxsize=1)
def _software() -> dict[str, str]:
    import importlib.metadata as md

    out = {}
    for pkg in ("lma", "numpy", "torch", "mujoco"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def _seat_checkpoints(raw: Any) -> list[Any]:
    """One checkpoint per seat from None, one path (both seats) or a list of one or two."""
    if raw is None or (isinstance(raw, (list, tuple)) and len(raw) == 0):
        return [None, None]
    if isinstance(raw, (str, Path)):
        return [raw, raw]
    raw = list(raw)
    if len(raw) not in (1, 2):
        raise ConfigError("generate_rally", "checkpoints", f"expected 1 or 2 checkpoints, found {len(raw)}")
    return raw * 2 if len(raw) == 1 else raw


_QUALIFIED: dict[tuple, tuple[bool, str]] = {}
"""Verdicts of qualifying rallies in this process, by (verdict cache folder, the cache's key)."""


def _qualifies(cfg: RallyConfig, sp: SportPreset, sport: str | Path, sport_overrides: list[str] | None,
               preset: str | Path | None, overrides: list[str] | None, method: str, ckpts: list[str]) -> tuple[bool, str]:
    """Whether ``method`` with ``ckpts`` really rallies: one ``cfg.qualify`` rally, judged by its
    longest exchange and both players' hits (a broken file or an unstable simulation fails).
    Verdicts are kept per process and on disk (:mod:`lma_core.rally.verdict_cache`), under one
    key of everything the rally depends on (the resolved presets ``cfg`` and ``sp``, the
    checkpoints' bytes, versions, code), so a new ``lma rally`` process does not replay it."""
    q = cfg.qualify
    key = verdict_cache.verdict_key({"rally": to_dict(cfg), "sport": to_dict(sp), "method": method,
                                     "checkpoints_sha256": [file_sha256(c) for c in ckpts], "software": _software()})
    mem = (verdict_cache.cache_dir(), key)  # the process's copy of that cache's entry
    if mem in _QUALIFIED:
        return _QUALIFIED[mem]
    cached = verdict_cache.lookup(key)
    if cached is not None:
        _QUALIFIED[mem] = cached
        return cached
    try:
        r = generate_rally(sport, preset=preset, overrides=overrides, sport_overrides=sport_overrides,
                           method=method, checkpoints=ckpts, seconds=q.seconds, seed=q.seed)
    except LmaError as e:
        _QUALIFIED[mem] = (False, f"failed: {e}")  # not cached on disk: a broken file may be mended in place
        return _QUALIFIED[mem]
    s = r.summary()
    ok = s["longest_rally"] >= q.min_longest_rally and min(s["hits_per_player"]) >= q.min_hits_per_player
    _QUALIFIED[mem] = (ok, f"longest rally {s['longest_rally']} hits, hits per player {s['hits_per_player']} "
                           f"in a {q.seconds:g} s qualifying rally (seed {q.seed})")
    verdict_cache.store(key, *_QUALIFIED[mem])
    return _QUALIFIED[mem]


def _default_players(cfg: RallyConfig, sp: SportPreset, qualify_args: tuple,
                     mode: str = "rally") -> tuple[str, list[Any], str]:
    """Method, checkpoints and note of a sport's default players in ``mode``: the first ``prefer``
    entry for that mode whose checkpoints ship and that qualifies, else the configured fallback (with why)."""
    d = cfg.players.get(sp.sport, SportPlayers())
    root = PRESETS_DIR.parent
    why = []
    for cand in d.prefer:
        if mode not in cand.modes:
            continue
        paths = [str(root / c) for c in cand.checkpoints]
        if not paths or not all(Path(p).is_file() for p in paths):
            continue  # not shipped yet
        ok, verdict = _qualifies(cfg, sp, *qualify_args, cand.method, paths)
        if ok:
            return cand.method, _seat_checkpoints(paths), "; ".join(x for x in (cand.note, f"qualified: {verdict}") if x)
        why.append(f"{cand.method} {', '.join(sorted({Path(p).name for p in paths}))} did not qualify ({verdict})")
    return d.method, _seat_checkpoints([str(root / c) for c in d.checkpoints]), "; ".join([d.note, *why])


def _shipped_checkpoints(cfg: RallyConfig, sp: SportPreset, method: str, mode: str = "rally") -> list[Any]:
    """A method named without checkpoints uses the sport's shipped ones for it (``prefer``), if
    any: an entry for ``mode`` first, else any."""
    root = PRESETS_DIR.parent
    prefer = cfg.players.get(sp.sport, SportPlayers()).prefer
    for cand in sorted(prefer, key=lambda c: mode not in c.modes):  # stable: the file's order within each group
        paths = [str(root / c) for c in cand.checkpoints]
        if cand.method == method and paths and all(Path(p).is_file() for p in paths):
            return _seat_checkpoints(paths)
    return [None, None]


def _resolve_players(cfg: RallyConfig, sport: SportPreset, method: str | None, checkpoints: Any,
                     players: Sequence[Player | str] | None,
                     qualify_args: tuple = (), mode: str = "rally") -> tuple[list[Player], list[dict[str, Any]]]:
    """Two Player objects and their metadata, from explicit players, a method (inferred from the
    checkpoint's kind when only checkpoints are given), or the sport's defaults."""
    note = None
    if isinstance(checkpoints, (list, tuple)) and len(checkpoints) == 0:
        checkpoints = None
    if players is not None:
        if len(players) != 2:
            raise ConfigError("generate_rally", "players", f"expected 2 players, found {len(players)}")
        specs = list(players)
        ckpts: list[Any] = [None, None]
    elif method is None and checkpoints is None:
        m, ckpts, note = _default_players(cfg, sport, qualify_args, mode)
        specs = [m, m]
    elif checkpoints is None:
        ckpts = _shipped_checkpoints(cfg, sport, method, mode)
        specs = [method, method]
    else:
        ckpts = _seat_checkpoints(checkpoints)
        m = method or method_for_checkpoint(ckpts[0])
        specs = [m, m]
    out, meta = [], []
    for seat, (spec, ckpt) in enumerate(zip(specs, ckpts)):
        if (seat == 1 and isinstance(spec, str) and spec == specs[0] and str(ckpt) == str(ckpts[0])
                and hasattr(out[0], "for_seat")):
            player = out[0].for_seat(1)  # one checkpoint for both seats: load it once
        elif isinstance(spec, str):
            player = load_player(spec, preset=sport, seat=seat, checkpoint=ckpt)
        else:
            player = spec
        path = getattr(player, "checkpoint_path", None) or ckpt
        info = {"name": player.name, "method": spec if isinstance(spec, str) else type(spec).__name__,
                "kind": getattr(player, "kind", "scripted" if player.body == "kinematic" else "trained"),
                "body": player.body,
                "checkpoint": None if path is None else str(path),
                "checkpoint_sha256": None if path is None else file_sha256(path)}
        info.update(getattr(player, "info", None) or {})
        if note:
            info["note"] = note
        if player.body == "kinematic":
            info["note"] = "; ".join(x for x in (info.get("note"), "kinematic body, no simulated humanoid") if x)
        out.append(player)
        meta.append(info)
    if out[0].body != out[1].body:
        raise ConfigError("generate_rally", "players", "both players must be scripted or both simulated (one scene)")
    return out, meta


def _joint_act(pls: list[Player]) -> Callable[[dict[str, Any]], Any] | None:
    """One call for both seats when both players compute the same function (same ``share_key``)."""
    k0, k1 = (getattr(p, "share_key", None) for p in pls)
    if k0 is not None and k0 == k1 and hasattr(pls[0], "act_seats"):
        return pls[0].act_seats
    return None


def _as_plan(shot_plan: Any) -> ShotPlan | None:
    if shot_plan is None:
        return None
    if isinstance(shot_plan, ShotPlan):
        return shot_plan
    if isinstance(shot_plan, str):
        return parse_shots(shot_plan, source="shot_plan")
    return plan_from(shot_plan)


class _Recorder:
    """Per-frame buffers and events of the one simulated world."""

    def __init__(self, env: Any):
        self.env, self.ix = env, env.index
        self.kinematic = env.kinematic
        self.latent = bool(getattr(env, "body_driven", False))
        self.frames: dict[str, list[np.ndarray]] = {k: [] for k in (
            "ball_pos", "ball_quat", "racket_pos", "racket_quat", "qpos", "root_pos", "local_quat")}
        self.events: list[tuple[int, str, int, np.ndarray]] = []

    def frame(self) -> None:
        qpos = self.env.backend.state().qpos[0].detach().cpu().numpy().astype(np.float64)
        bq = self.ix.ball_qpos
        self.frames["ball_pos"].append(qpos[bq][:3].copy())
        self.frames["ball_quat"].append(qpos[bq][3:7].copy())
        self.frames["qpos"].append(qpos)
        if self.latent:  # the kinematic prior's poses (the bodies) and the rackets they hold
            pose = self.env.backend.pose
            self.frames["root_pos"].append(pose["root_pos"].detach().cpu().numpy().astype(np.float64).copy())
            self.frames["local_quat"].append(pose["local_quat"].detach().cpu().numpy().astype(np.float64).copy())
        if self.kinematic or self.latent:  # the free rackets' own joints (exact; derived body poses lag a substep)
            self.frames["racket_pos"].append(np.stack([qpos[pl.qpos][:3] for pl in self.ix.players]))
            self.frames["racket_quat"].append(np.stack([qpos[pl.qpos][3:7] for pl in self.ix.players]))

    def step_events(self, f: int, info: StepInfo, ball_pos: np.ndarray) -> None:
        ev = info.events
        for p in range(2):
            if ev.hit[p]:
                self.events.append((f, "hit", p, ev.hit_pos[p]))
        for half in range(2):
            if ev.landed[half]:
                self.events.append((f, "bounce", half, ev.land_pos))
        if ev.net:
            self.events.append((f, "net", -1, ball_pos))
        if info.done:
            winner = info.winner
            reason = REASONS[info.reason]
            if winner >= 0 or reason != "none":
                self.events.append((f, reason, 1 - winner if winner >= 0 else -1, ball_pos))
            else:
                self.events.append((f, "timeout", -1, ball_pos))
            self.events.append((f, "reset", -1, ball_pos))


@dataclass(frozen=True, kw_only=True)
class Branch:
    """A change applied while (re)simulating: from Rally frame ``frame`` on, the shots not yet hit
    follow ``shot_plan`` and/or the random streams restart from ``seed``. Frames 0..frame are
    the unchanged run's (:mod:`lma_core.rally.branch` replays it and checks that)."""

    frame: int
    """Last kept frame: the change acts on the step that produces frame + 1."""
    shot_plan: ShotPlan | None = None
    """The plan from here on (shots already hit keep their targets; see ``_branch_plan``)."""
    seed: int | None = None
    """Re-seed the env's and torch's random streams here (None: keep them)."""

    def as_dict(self) -> dict[str, Any]:
        """JSON form kept in ``meta.request.branches`` (a branch of a branch replays it)."""
        return {"frame": int(self.frame), "shot_plan": _plan_json(self.shot_plan), "seed": self.seed}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> "Branch":
        plan = d.get("shot_plan")
        return Branch(frame=int(d["frame"]), seed=d.get("seed"),
                      shot_plan=None if plan is None else plan_from(plan["targets"], plan["players"]))


def _plan_json(plan: ShotPlan | None) -> dict[str, list] | None:
    return None if plan is None else {"targets": plan.targets.tolist(), "players": plan.players.tolist()}


def generate_rally(sport: str | Path = "table_tennis", *, preset: str | Path | None = None,
                   checkpoints: str | Path | Sequence[str | Path] | None = None, method: str | None = None,
                   seconds: float | None = None, shots: int | None = None, seed: int = 0, mode: Mode = "rally",
                   players: Sequence[Player | str] | None = None, shot_plan: Any = None,
                   overrides: list[str] | None = None, sport_overrides: list[str] | None = None,
                   progress: Callable[[int, int], None] | None = None,
                   timings: dict[str, float] | None = None, branches: Sequence[Branch] = ()) -> Rally:
    """Simulate a two-player rally and return it as a :class:`Rally` (see ``lma_core.api``).

    ``progress(step, max_steps)`` is called after every control step (progress bars); a
    ``timings`` dict receives seconds spent in players, physics/env, and body posing (benches).
    ``branches`` change the plan or seed at given frames (:func:`lma_core.rally.branch.branch_rally`).
    The inputs are kept in ``meta.request`` so that a branch can replay them.
    """
    timings = {} if timings is None else timings
    t_start = time.perf_counter()
    if mode not in ("rally", "match"):
        raise ConfigError("generate_rally", "mode", f"expected 'rally' or 'match', found {mode!r}")
    cfg = load_rally_config(preset, overrides)
    sp = load_sport(sport, sport_overrides)
    plan = _as_plan(shot_plan)
    if plan is not None:
        check_plan(plan, sp.scene.length, sp.scene.width)
    for b in branches:
        if b.frame < 0:
            raise ConfigError("generate_rally", "branches", f"a branch frame must be >= 0, found {b.frame}")
        if b.shot_plan is not None:
            check_plan(b.shot_plan, sp.scene.length, sp.scene.width)
    if shots is not None and shots < 1:
        raise ConfigError("generate_rally", "shots", f"expected a positive number of hits, found {shots}")
    if seconds is not None and not (0 < seconds <= cfg.max_seconds):
        raise ConfigError("generate_rally", "seconds", f"expected 0 < seconds <= {cfg.max_seconds:g}, found {seconds:g}")
    pls, player_meta = _resolve_players(cfg, sp, method, checkpoints, players,
                                        (sport, sport_overrides, preset, overrides), mode)

    latent = pls[0].body == "latent"
    fast = cfg.fast and supports(sp) and not latent
    for p in pls:
        if hasattr(p, "fast"):  # scripted and trained players: scalar / plain-call twins, bit-identical
            p.fast = cfg.fast if latent else fast  # a latent player's plain calls do not need the scalar env
    Env = RallyEnv if fast else VecRallyEnv
    prev_threads = torch.get_num_threads()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        torch.set_num_threads(cfg.torch_threads)
        kind = {"kinematic": "kinematic_racket", "latent": "latent_body"}.get(pls[0].body, "humanoid")
        env = Env(sp, mode=mode, seed=seed, players=kind,
                  num_threads=cfg.num_threads, observe=any(getattr(p, "needs_obs", True) for p in pls),
                  opp_history=max(getattr(p, "opp_history", 1) for p in pls))
        timings["setup_s"] = time.perf_counter() - t_start  # presets, players (weights), scene, backend
        try:
            # no gradients anywhere in a rally of the built-in players (they act in inference mode
            # anyway): the env's hundreds of small tensor ops per step skip autograd's bookkeeping.
            # A caller's own Player objects may use autograd: their rallies run as before.
            builtin = players is None or all(isinstance(p, str) for p in players)
            with torch.inference_mode(builtin):
                rec, shot_out = _run(env, pls, cfg, plan, seconds, shots, seed, progress, timings, branches)
        finally:
            env.close()
            torch.set_num_threads(prev_threads)
    t0 = time.perf_counter()
    rally = _assemble(rec, sp, cfg, pls, player_meta, shot_out[2], shot_out, mode, seed,
                      sport=str(sport), preset=str(preset or "rally"), method=method, unstable=env.unstable_resets)
    rally.meta["request"] = {
        "replayable": players is None, "sport": str(sport), "preset": None if preset is None else str(preset),
        "overrides": list(overrides or []), "sport_overrides": list(sport_overrides or []), "method": method,
        "checkpoints": None if checkpoints is None else [str(c) for c in _seat_checkpoints(checkpoints)],
        "seconds": seconds, "shots": shots, "seed": seed, "mode": mode,
        "shot_plan": _plan_json(plan),
        "branches": [b.as_dict() for b in branches]}
    timings["assemble_s"] = time.perf_counter() - t0
    return rally


def _reseed(env: Any, seed: int) -> None:
    """Restart torch's and the env's random streams (RallyEnv.gen, or the batched env's)."""
    torch.manual_seed(seed)
    for holder in (env, getattr(env, "vec", None)):
        gen = getattr(holder, "gen", None)
        if isinstance(gen, torch.Generator):
            gen.manual_seed(seed)


def _branch_plan(plan: ShotPlan | None, new: ShotPlan, queue: list[list[int]], landing: np.ndarray,
                 outcome: np.ndarray) -> tuple[ShotPlan, list[list[int]], np.ndarray, np.ndarray]:
    """The plan after a branch: shots already hit (not in a queue) keep their target and result,
    the others take ``new``'s (which may add or drop shots)."""
    n_old = 0 if plan is None else len(plan)
    waiting = set(queue[0]) | set(queue[1])
    played = [k for k in range(n_old) if k not in waiting]
    n = max(len(new), played[-1] + 1 if played else 0)
    targets, players = np.zeros((n, 2)), np.zeros(n, np.int64)
    for k in range(n):
        src = plan if (k in played or k >= len(new)) else new
        targets[k], players[k] = src.targets[k], src.players[k]
    land = np.full((n, 3), np.nan)
    out = np.array(["not_played"] * n, dtype="<U12")
    keep = min(n, n_old)
    land[:keep], out[:keep] = landing[:keep], outcome[:keep]
    queue = [[k for k in range(n) if k not in played and players[k] == s] for s in (0, 1)]
    return ShotPlan(targets=targets, players=players), queue, land, out


def _run(env: Any, pls: list[Player], cfg: RallyConfig, plan: ShotPlan | None, seconds: float | None,
         shots: int | None, seed: int, progress: Callable[[int, int], None] | None, timings: dict[str, float],
         branches: Sequence[Branch] = ()):
    fps = 1.0 / env.dt
    limit = seconds if seconds is not None else (cfg.max_seconds if (plan is not None or shots) else cfg.seconds)
    max_steps = int(round(limit * fps))
    obs = env.reset(seed=seed)
    for seat, p in enumerate(pls):
        p.bind(env, seat)
    rec = _Recorder(env)
    rec.frame()
    joint = _joint_act(pls)
    n_shots = 0 if plan is None else len(plan)
    landing = np.full((n_shots, 3), np.nan)
    outcome = np.array(["not_played"] * n_shots, dtype="<U12")
    queue = [[k for k in range(n_shots) if plan.players[k] == s] for s in (0, 1)]
    flying: int | None = None  # planned shot hit, landing not yet seen
    resolved_at: int | None = None
    tail_from: int | None = None
    hits_total = 0
    pending = sorted(branches, key=lambda b: b.frame)
    for step in range(max_steps):
        while pending and pending[0].frame <= step:  # frame F is kept: change the step that makes F + 1
            b = pending.pop(0)
            if b.seed is not None:
                _reseed(env, b.seed)
            if b.shot_plan is not None:
                plan, queue, landing, outcome = _branch_plan(plan, b.shot_plan, queue, landing, outcome)
                resolved_at = None
        for s in (0, 1):
            if queue[s]:
                xy = tuple(torch.as_tensor(plan.targets[queue[s][0]], dtype=torch.float32).tolist())
                if env.ball_target_xy(s) != xy:
                    env.set_ball_target(s, xy)
                    if obs is not None:
                        obs = env.observe()  # p_ball* is part of s_g: the players must see the new target
        t0 = time.perf_counter()
        if obs is not None and joint is not None:
            actions = joint(obs)
        else:
            actions = torch.stack([p.act({} if obs is None else {k: v[:, s] for k, v in obs.items()})
                                   for s, p in enumerate(pls)], dim=1)
        t1 = time.perf_counter()
        pre_pos, pre_vel = env.ball_state()
        obs, info = env.step(actions)
        timings["players_s"] = timings.get("players_s", 0.0) + t1 - t0
        timings["env_step_s"] = timings.get("env_step_s", 0.0) + time.perf_counter() - t1
        if info.unstable:
            raise SimulationError(f"the simulation went unstable at t = {(step + 1) / fps:.2f} s (seed {seed})")
        f = step + 1
        ev = info.events
        ball_now = env.backend.state().qpos[0, env.index.ball_qpos][:3].cpu().numpy().astype(np.float64)
        if flying is not None and (ev.landed[0] or ev.landed[1]):
            landing[flying], outcome[flying] = ev.land_pos, "landed"
            flying = None
        for s in (0, 1):
            if ev.hit[s]:
                hits_total += 1
                if flying is not None and s != plan.players[flying]:  # taken out of the air
                    pre = torch.tensor([pre_pos, pre_vel], dtype=torch.float64).to(torch.float32)
                    landing[flying] = predict_landing(env.court, pre[:1], pre[1:])[0].numpy()
                    outcome[flying] = "volleyed"
                flying = None
                if queue[s]:
                    flying = queue[s].pop(0)
                    outcome[flying] = "fault"  # until it lands
        if flying is not None and info.done:
            flying = None  # the point ended before the planned shot landed (net, out of play)
        rec.step_events(f, info, ball_now)
        rec.frame()
        if progress is not None:
            progress(f, max_steps)
        if plan is not None and resolved_at is None and not queue[0] and not queue[1] and flying is None:
            resolved_at = f
        if seconds is None and (plan is not None or shots is not None):
            if (plan is None or resolved_at is not None) and (shots is None or hits_total >= shots):
                tail_from = f if tail_from is None else tail_from
                if f - tail_from >= cfg.tail_seconds * fps:
                    break
    return rec, (landing, outcome, plan)


def clean_rally_feet(root_pos: np.ndarray, local_quat: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """The latent tier's bodies with planted feet pinned (:mod:`lma_core.motion.foot_cleanup`):
    ``(T, P, ...)`` arrays in, the same out, plus per player how many frames each foot was planted.
    Only the legs change (the hands, and so the rackets and every hit, stay as simulated)."""
    from lma_core.motion.foot_cleanup import clean_feet

    out = clean_feet(root_pos.transpose(1, 0, 2), local_quat.transpose(1, 0, 2, 3), fps)
    info = [{f"planted_frames_{leg}": int(out["contacts"][leg][p].sum()) for leg in ("L", "R")}
            for p in range(root_pos.shape[1])]
    return out["root_pos"].transpose(1, 0, 2), out["local_quat"].transpose(1, 0, 2, 3), info


def _assemble(rec: _Recorder, sp: SportPreset, cfg: RallyConfig, pls: list[Player], player_meta: list[dict[str, Any]],
              plan: ShotPlan | None, shot_out: tuple[np.ndarray, np.ndarray], mode: str, seed: int, *, sport: str, preset: str,
              method: str | None, unstable: int) -> Rally:
    fr = {k: np.array(v) for k, v in rec.frames.items() if v}
    T = fr["ball_pos"].shape[0]
    fps = 1.0 / rec.env.dt
    offsets = np.repeat(NEUTRAL_OFFSETS_ZUP_BODY[None], 2, axis=0).copy()
    height = standing_height(NEUTRAL_OFFSETS_ZUP_BODY, sp.humanoid.start_clearance)
    offsets[:, 0] = (0.0, 0.0, height)
    if rec.kinematic:
        kb = dataclasses.replace(cfg.kinematic_body, clearance=sp.humanoid.start_clearance)
        net_distance = sp.scene.length / 2 + (0.2 if sp.scene.kind == "table" else 0.5)
        cuts = [f for f, kind, _, _ in rec.events if kind == "reset"]  # frames showing a new point
        parts = [pose_body(fr["racket_pos"][:, p], fr["racket_quat"][:, p], fr["ball_pos"], offsets[p],
                           1.0 if p == 0 else -1.0, sp.scene.racket.head_distance, fps, net_distance, kb, cuts=cuts)
                 for p in range(2)]
        root_pos = np.stack([q["root_pos"] for q in parts], 1)
        local_quat = np.stack([q["local_quat"] for q in parts], 1)
        body_pos = np.stack([q["body_pos"] for q in parts], 1)
        body_quat = np.stack([q["body_quat"] for q in parts], 1)
        for p in range(2):
            gap = parts[p]["racket_gap"]
            player_meta[p]["racket_gap_max_m"] = round(float(gap.max()), 5)
            player_meta[p]["racket_gap_mean_m"] = round(float(gap.mean()), 5)
    elif rec.latent:
        root_pos, local_quat = fr["root_pos"], fr["local_quat"]
        local_quat = local_quat / np.linalg.norm(local_quat, axis=-1, keepdims=True)
        offsets[:, 0] = root_pos[0]  # row 0: the rest position above the floor origin (here: the first frame's)
        root_pos, local_quat, cleanup = clean_rally_feet(root_pos, local_quat, fps)
        body_pos, body_quat = forward_kinematics_np(local_quat, root_pos, NEUTRAL_OFFSETS_ZUP_BODY[None, None])
        for p in range(2):
            player_meta[p]["foot_cleanup"] = cleanup[p]
    else:
        qpos = fr["qpos"]
        root_pos = np.stack([qpos[:, pl.qpos][:, :3] for pl in rec.ix.players], 1)
        root_q = np.stack([qpos[:, pl.qpos][:, 3:7] for pl in rec.ix.players], 1)
        dof = torch.from_numpy(np.stack([qpos[:, pl.qpos][:, 7:] for pl in rec.ix.players], 1))
        local_quat = np.concatenate([root_q[:, :, None], dof_to_local_quat(dof).numpy()], axis=2)
        local_quat /= np.linalg.norm(local_quat, axis=-1, keepdims=True)
        # world poses from qpos itself: the backend's derived body poses lag qpos by one physics step
        body_pos, body_quat = forward_kinematics_np(local_quat, root_pos, offsets[None])
        hand = BODY_NAMES.index("R_Hand")
        rackets = [racket_from_hand(torch.from_numpy(body_pos[:, p, hand]), torch.from_numpy(body_quat[:, p, hand]),
                                    offsets[p, hand], sp.scene.racket.head_distance) for p in range(2)]
        fr["racket_pos"] = np.stack([r[0].numpy() for r in rackets], 1)
        fr["racket_quat"] = np.stack([r[1].numpy() for r in rackets], 1)
    shots = Shots.empty() if plan is None else Shots(target=plan.targets, player=plan.players,
                                                      landing=shot_out[0], outcome=shot_out[1])
    meta = {
        "sport": sp.sport, "sport_preset": sport, "mode": mode, "preset": preset,
        "method": method or player_meta[0]["method"], "seed": seed, "fps": fps,
        "players": player_meta, "software": dict(_software()), "scene": to_dict(sp.scene),
        "body": "kinematic" if rec.kinematic else "latent" if rec.latent else "simulated", "unstable_resets": unstable,
        "tier": "latent" if rec.latent else ("physics" if not rec.kinematic else None),
        "notes": "Scripted players drive free rackets; their bodies are posed kinematically around "
                 "the racket (no physics)." if rec.kinematic else
                 "Latent tier: each body is the kinematic motion prior's next pose, driven by "
                 + " and ".join(sorted({str(m.get("latent") or m["name"]) for m in player_meta}))
                 + "; the ball, table/court, net and the rackets held in the hands are simulated." if rec.latent else
                 "Simulated humanoids: every pose is the physics state (MuJoCo), driven by "
                 + " and ".join(sorted({str(m.get("latent") or m["name"]) for m in player_meta})) + ".",
    }
    return Rally(root_pos=root_pos, local_quat=local_quat, body_pos=body_pos, body_quat=body_quat,
                 ball_pos=fr["ball_pos"], ball_quat=fr["ball_quat"], racket_pos=fr["racket_pos"],
                 racket_quat=fr["racket_quat"], offsets=offsets, betas=np.zeros((2, 10)),
                 events=Events.from_list(rec.events), shots=shots, meta=meta)

