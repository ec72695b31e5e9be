"""Rally and match trials of a *pairing* (two player specs) in batched worlds, for any method.

A player spec is what :func:`lma_core.rally.players.load_player` accepts: a method name and,
for learned methods, a checkpoint (``"scripted"``, ``"task_policy:presets/weights/task_table_tennis_cpu.json"``;
methods registered later, e.g. the adjuster's, work the same way). A pairing puts one spec on
each seat of a ``SportVecEnv`` in ``rally`` (cooperative) or ``match`` (competitive) mode and
records every episode that ends in a stable world:

    one episode = one point = one trial: its count is the legal strokes before the point ended
    (``info["rally_hits"]``, the paper's rally count), its winner the player not at fault.

Episodes cut by the time limit (``truncated``) are kept and flagged (their count is a lower
bound); worlds whose physics went unstable are dropped and counted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from lma_core.errors import ConfigError
from lma_core.sim.events import REASONS


@dataclass(frozen=True)
class PlayerSpec:
    """One seat's player: a registered method and its checkpoint (None for scripted players)."""

    method: str
    checkpoint: str | None = None

    @staticmethod
    def parse(text: str) -> "PlayerSpec":
        """``method`` or ``method:checkpoint`` (the checkpoint may itself contain ``:`` after the first)."""
        method, _, ckpt = text.strip().partition(":")
        if not method:
            raise ConfigError("player spec", text, "expected 'method' or 'method:checkpoint', e.g. task_policy:run/best.json")
        return PlayerSpec(method, ckpt or None)

    @property
    def label(self) -> str:
        """Short name for tables and plots: the method and the checkpoint's file stem, with its run
        folder's name where the stem alone says nothing (``final``, ``best``, ``step_*``, ``update_*``)."""
        if not self.checkpoint:
            return self.method
        p = Path(self.checkpoint)
        stem = p.stem
        if stem in ("final", "best") or stem.startswith(("step_", "update_")):
            run = p.parent.parent if p.parent.name in ("ckpt", "snapshots") else p.parent
            stem = f"{run.name}/{stem}"
        return f"{self.method}[{stem}]"

    def __str__(self) -> str:
        return self.method if not self.checkpoint else f"{self.method}:{self.checkpoint}"


def parse_pairing(text: str) -> tuple[PlayerSpec, PlayerSpec]:
    """``specA`` (both seats) or ``specA+specB`` (seat 0, seat 1)."""
    parts = [p for p in text.split("+") if p.strip()]
    if len(parts) not in (1, 2):
        raise ConfigError("pairing", text, "expected 'spec' or 'spec+spec'")
    specs = [PlayerSpec.parse(p) for p in parts]
    return (specs[0], specs[-1])


def pairing_label(pair: tuple[PlayerSpec, PlayerSpec]) -> str:
    """``a`` when both seats play the same spec, else ``a vs b``."""
    return pair[0].label if pair[0] == pair[1] else f"{pair[0].label} vs {pair[1].label}"


class PlayerEnvView:
    """A batched ``SportVecEnv`` as players see their env when they bind: every attribute is the
    env's, plus ``vec`` (the rally generator's ``VecRallyEnv`` exposes its ``SportVecEnv`` so, and
    interaction-stage players read the opponent-history length through it)."""

    def __init__(self, vec: Any):
        self.vec = vec

    def __getattr__(self, name: str) -> Any:
        return getattr(self.vec, name)


@dataclass
class Trials:
    """Per-episode records of one pairing (arrays of equal length, one entry per trial)."""

    rally_hits: np.ndarray
    """Legal strokes before the point ended."""
    winner: np.ndarray
    """Seat not at fault (-1: both / nobody / time limit)."""
    truncated: np.ndarray
    """The time limit ended the episode (rally_hits is a lower bound)."""
    steps: int
    """Control steps run."""
    unstable: int
    """Episodes dropped because the physics went unstable."""
    wall_s: float
    """Wall time of the play."""
    ending: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U16"))
    """How each trial's point ended (``lma_core.sim.events.REASONS``: "missed", "body", "out", ...;
    "none" at the time limit), the first thing to read when rallies are short."""


def load_pair(pair: tuple[PlayerSpec, PlayerSpec], sport_preset: Any) -> list[Any]:
    """Both seats' players (one load when both seats play the same checkpoint and it can share)."""
    from lma_core.rally.players import load_player

    a = load_player(pair[0].method, preset=sport_preset, seat=0, checkpoint=pair[0].checkpoint)
    if pair[1] == pair[0] and hasattr(a, "for_seat"):
        return [a, a.for_seat(1)]
    return [a, load_player(pair[1].method, preset=sport_preset, seat=1, checkpoint=pair[1].checkpoint)]


def make_env(preset: Any, players: list[Any], worlds: int, mode: str, seed: int, physics_threads: int) -> Any:
    """The batched world the players' body kind needs: scripted rackets (``kinematic``), MuJoCo
    humanoids (``simulated``, the physics tier) or the kinematic prior's bodies over the ball world
    (``latent``, the latent tier), keeping as many opponent states as the players read."""
    from lma_core.sim.vec_env import SportVecEnv

    body = players[0].body
    if any(p.body != body for p in players):
        raise ConfigError("pairing", "players", "both players must have the same body kind (one scene): "
                                                f"found {', '.join(p.body for p in players)}")
    history = max(int(getattr(p, "opp_history", 1)) for p in players)
    if body == "latent":
        from lma_core.train.latent_world import make_latent_backend

        backend = make_latent_backend(preset, worlds, 2, threads=physics_threads)
        return SportVecEnv(preset, worlds, 2, mode, backend=backend, seed=seed, opp_history=history,
                           num_threads=physics_threads)
    return SportVecEnv(preset, worlds, 2, mode, seed=seed, num_threads=physics_threads, opp_history=history,
                       players="kinematic_racket" if body == "kinematic" else "humanoid")


def play(pair: tuple[PlayerSpec, PlayerSpec], *, sport: str, mode: str, episodes: int, worlds: int,
         max_steps: int, seed: int = 0, physics_threads: int = 1,
         progress: Callable[[int, int], None] | None = None, players: list[Any] | None = None) -> Trials:
    """Play ``episodes`` trials of ``pair`` (or stop after ``max_steps`` control steps)."""
    from lma_core.sim.sport import load_sport

    if mode not in ("rally", "match"):
        raise ConfigError("play", "mode", f"expected 'rally' or 'match', found {mode!r}")
    sp = load_sport(sport)
    pls = players if players is not None else load_pair(pair, sp)
    worlds = max(1, min(worlds, episodes))
    t0 = time.perf_counter()
    env = make_env(sp, pls, worlds, mode, seed, physics_threads)
    hits: list[int] = []
    win: list[int] = []
    trunc: list[bool] = []
    why: list[int] = []
    steps = unstable = 0
    try:
        with torch.inference_mode():
            obs = env.reset(seed=seed)
            for s, p in enumerate(pls):
                if hasattr(p, "fast"):
                    p.fast = True
                p.bind(PlayerEnvView(env), s)
            joint = pls[0].act_seats if (getattr(pls[0], "share_key", None) is not None
                                         and pls[0].share_key == getattr(pls[1], "share_key", None)
                                         and hasattr(pls[0], "act_seats")) else None
            while len(hits) < episodes and steps < max_steps:
                if joint is not None:
                    actions = joint(obs)
                else:
                    actions = torch.stack([p.act({k: v[:, s] for k, v in obs.items()}) for s, p in enumerate(pls)], 1)
                obs, _, _, truncated, info = env.step(actions)
                steps += 1
                done = info["done"]
                if bool(done.any()):
                    bad = info["unstable"] & done
                    unstable += int(bad.sum())
                    ok = (done & ~bad).nonzero().flatten().tolist()
                    hits += info["rally_hits"][ok].tolist()
                    win += info["winner"][ok].tolist()
                    trunc += truncated[ok].tolist()
                    why += info["reason"][ok].tolist()
                    if progress is not None:
                        progress(min(len(hits), episodes), episodes)
    finally:
        env.close()
    n = min(len(hits), episodes)
    return Trials(rally_hits=np.asarray(hits[:n], np.int64), winner=np.asarray(win[:n], np.int64),
                  truncated=np.asarray(trunc[:n], bool), steps=steps, unstable=unstable,
                  wall_s=time.perf_counter() - t0, ending=np.asarray([REASONS[int(r)] for r in why[:n]], dtype="<U16"))
