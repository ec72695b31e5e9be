"""A PNG overview of a Rally, written beside every export: is this the rally I wanted?

Left: top view of the table/court with the ball's path (shaded by time), bounces, hits, and the
shot plan's targets joined to where those shots landed. Right: side view with the ball's path and
stick figures of both players at a few moments (hits first, then evenly spaced frames).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lma_core.atomic import atomic_path
from lma_core.export.usd_scene import scene_config_for
from lma_core.skeleton.smpl import BODY_PARENTS

if TYPE_CHECKING:
    from lma_core.rally.format import Rally

STICK_FRAMES = 4
"""Stick-figure moments drawn in the side view."""
PLAYER_COLORS = ("#3366cc", "#d94a38")
DPI = 100


def _stick_frames(rally: "Rally") -> list[int]:
    hits = [int(f) for f in rally.events.frame[rally.events.of_kind("hit")]]
    frames = hits[:STICK_FRAMES]
    if len(frames) < STICK_FRAMES:
        extra = np.linspace(0, rally.num_frames - 1, STICK_FRAMES - len(frames) + 2)[1:-1]
        frames += [int(round(f)) for f in extra]
    return sorted(set(frames))


def write_preview(rally: "Rally", path: str | Path) -> Path:
    """Render the overview PNG (matplotlib's object API: no pyplot, no display, no global state)."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    scene = scene_config_for(rally.meta)
    L, W, H = scene.length / 2, scene.width / 2, scene.surface_height
    s = rally.summary()
    fig = Figure(figsize=(13, 5.2))
    top, side = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.15, 1]})
    t = np.arange(rally.num_frames) / rally.fps

    top.add_patch(Rectangle((-L, -W), 2 * L, 2 * W, facecolor="#1f4e79" if scene.kind == "table" else "#2e6b4d",
                            edgecolor="white", lw=2, zorder=0))
    top.plot([0, 0], [-W - scene.net_overhang, W + scene.net_overhang], color="k", lw=3, zorder=1)
    top.plot([-L, L], [0, 0], color="white", lw=0.6, zorder=1)
    top.scatter(rally.ball_pos[:, 0], rally.ball_pos[:, 1], c=t, cmap="autumn", s=4, zorder=2)
    ev = rally.events
    for kind, marker, size in (("bounce", "o", 40), ("hit", "*", 120)):
        for i in ev.of_kind(kind):
            color = PLAYER_COLORS[ev.player[i] % 2] if ev.player[i] >= 0 else "white"
            top.scatter(ev.pos[i, 0], ev.pos[i, 1], marker=marker, s=size, facecolor=color if kind == "hit" else "none",
                        edgecolor=color if kind == "bounce" else "k", lw=1.2, zorder=3)
    for target, landing in zip(rally.shots.target, rally.shots.landing):
        top.scatter(*target, marker="x", color="yellow", s=60, zorder=4)
        if not np.isnan(landing[0]):
            top.plot([target[0], landing[0]], [target[1], landing[1]], color="yellow", lw=1, ls=":", zorder=4)
    for k in range(rally.num_players):
        top.plot(rally.root_pos[:, k, 0], rally.root_pos[:, k, 1], color=PLAYER_COLORS[k % 2], lw=1, alpha=0.7)
    span = max(L * 1.8, np.abs(rally.root_pos[..., 0]).max() + 0.5)
    top.set_xlim(-span, span)
    top.set_ylim(-max(W * 2.2, 1.5), max(W * 2.2, 1.5))
    top.set_aspect("equal")
    top.set_title("top view: ball path (light = late), o bounce, * hit, x shot target")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")

    side.plot([-L, L], [H, H], color="#1f4e79" if scene.kind == "table" else "#2e6b4d", lw=4)
    side.plot([0, 0], [H, H + scene.net_height], color="k", lw=3)
    side.plot([-span, span], [0, 0], color="grey", lw=1)
    side.scatter(rally.ball_pos[:, 0], rally.ball_pos[:, 2], c=t, cmap="autumn", s=4)
    frames = _stick_frames(rally)
    for n, f in enumerate(frames):
        alpha = 0.35 + 0.65 * (n + 1) / len(frames)
        for k in range(rally.num_players):
            pos = rally.body_pos[f, k]
            for j, p in enumerate(BODY_PARENTS):
                if p >= 0:
                    side.plot(pos[[p, j], 0], pos[[p, j], 2], color=PLAYER_COLORS[k % 2], lw=1.5, alpha=alpha)
            side.scatter(rally.racket_pos[f, k, 0], rally.racket_pos[f, k, 2], marker="s", s=18,
                         color=PLAYER_COLORS[k % 2], alpha=alpha)
    side.set_xlim(-span, span)
    side.set_aspect("equal")
    side.set_title(f"side view: stick figures at t = {', '.join(f'{f / rally.fps:.1f}' for f in frames)} s")
    side.set_xlabel("x (m)")
    side.set_ylabel("z (m)")
    fig.suptitle(f"{s['sport']} {s['mode']}, seed {s['seed']}: {s['duration_s']:.1f} s, {s['hits']} hits, "
                 f"{s['bounces']} bounces, {len(s['faults'])} faults"
                 + ("" if s["mean_landing_error_m"] is None else f", shot error {s['mean_landing_error_m'] * 100:.0f} cm"))
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format=path.suffix.lstrip(".").lower() or "png")
    return path
