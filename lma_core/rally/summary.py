"""What an animator wants to know about a Rally at a glance, as plain JSON data and as text."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from lma_core.rally.format import FAULT_KINDS

if TYPE_CHECKING:
    from lma_core.rally.format import Rally


def summarize(rally: "Rally") -> dict[str, Any]:
    """Counts of hits/bounces/faults, points and winner, rally lengths and shot-plan landing errors.

    A fault (net, out, fall, ...) ends a point and gives it to the other player; the winner of a
    match is the player with more points (None on a tie, and always None in ``rally`` mode,
    where the players cooperate and the score of interest is how long the exchanges last).
    """
    ev, fps, p = rally.events, rally.fps, rally.num_players
    hits = ev.of_kind("hit")
    faults = ev.of_kind(*FAULT_KINDS)
    points = [0] * p
    for i in faults:
        at_fault = int(ev.player[i])
        if 0 <= at_fault < p and p == 2:
            points[1 - at_fault] += 1
    lengths, run = [], 0
    for kind in ev.kind:
        if kind == "hit":
            run += 1
        elif kind in FAULT_KINDS:
            lengths.append(run)
            run = 0
    if run:
        lengths.append(run)
    mode = rally.meta.get("mode", "rally")
    winner = None
    if mode == "match" and p == 2 and points[0] != points[1]:
        winner = int(np.argmax(points))
    errors = rally.shots.landing_errors()
    shots = [
        {"target": [float(x) for x in rally.shots.target[k]], "player": int(rally.shots.player[k]),
         "landing": None if np.isnan(rally.shots.landing[k, 0]) else [round(float(x), 4) for x in rally.shots.landing[k]],
         "error_m": None if np.isnan(errors[k]) else round(float(errors[k]), 4),
         "outcome": str(rally.shots.outcome[k])}
        for k in range(len(rally.shots))
    ]
    landed = errors[~np.isnan(errors)]
    return {
        "sport": rally.meta.get("sport"),
        "mode": mode,
        "seed": rally.meta.get("seed"),
        "players": [_player_line(pl) for pl in rally.meta.get("players", [])],
        "duration_s": round(rally.duration, 4),
        "frames": rally.num_frames,
        "fps": fps,
        "hits": int(len(hits)),
        "hits_per_player": [int(np.sum(ev.player[hits] == k)) for k in range(p)],
        "bounces": int(len(ev.of_kind("bounce"))),
        "faults": [{"time_s": round(float(ev.frame[i]) / fps, 4), "kind": str(ev.kind[i]),
                    "player": int(ev.player[i])} for i in faults],
        "points": points,
        "winner": winner,
        "rally_lengths": lengths,
        "longest_rally": max(lengths, default=0),
        "shots": shots,
        "shots_landed": int(len(landed)),
        "mean_landing_error_m": round(float(landed.mean()), 4) if len(landed) else None,
    }


def _player_line(pl: dict[str, Any]) -> str:
    """``scripted (kinematic body)``-style description of one player from its metadata."""
    name = pl.get("name", "?")
    if pl.get("checkpoint"):
        from pathlib import Path

        sha = pl.get("checkpoint_sha256") or ""
        name += f" [{Path(pl['checkpoint']).name}" + (f" sha256 {sha[:12]}" if sha else "") + "]"
        if pl.get("random_weights"):
            name += " [random weights]"
    note = pl.get("note")
    return f"{name} ({note})" if note else name


def format_summary(s: dict[str, Any]) -> str:
    """Human-readable multi-line form of :func:`summarize`'s result (what ``lma rally`` prints)."""
    lines = [
        f"sport: {s['sport']}   mode: {s['mode']}   seed: {s['seed']}",
        "players: " + "; ".join(f"P{k}: {t}" for k, t in enumerate(s["players"])),
        f"duration: {s['duration_s']:.2f} s ({s['frames']} frames at {s['fps']:g} Hz)",
        f"hits: {s['hits']} (per player {s['hits_per_player']})   bounces: {s['bounces']}   "
        f"longest rally: {s['longest_rally']} hits",
        f"faults: {len(s['faults'])}" + ("" if not s["faults"] else "  (" + ", ".join(
            f"{f['kind']} by P{f['player']} at {f['time_s']:.2f} s" for f in s["faults"][:6])
            + (", ..." if len(s["faults"]) > 6 else "") + ")"),
    ]
    if s["mode"] == "match":
        lines.append(f"points: {s['points']}   winner: {'tie' if s['winner'] is None else 'P%d' % s['winner']}")
    if s["shots"]:
        lines.append(f"shot plan: {s['shots_landed']}/{len(s['shots'])} landed, mean landing error "
                     + ("n/a" if s["mean_landing_error_m"] is None else f"{s['mean_landing_error_m'] * 100:.1f} cm"))
        for k, sh in enumerate(s["shots"]):
            err = sh["outcome"].replace("_", " ") if sh["error_m"] is None else f"{sh['error_m'] * 100:.1f} cm"
            if sh["outcome"] == "volleyed" and sh["error_m"] is not None:
                err += " (volleyed by the opponent: predicted landing)"
            lines.append(f"  shot {k}: P{sh['player']} -> ({sh['target'][0]:+.2f}, {sh['target'][1]:+.2f}): {err}")
    return "\n".join(lines)
