"""The analyses behind ``lma eval <analysis>`` and ``lma report``, each one call that plays or reads
what it needs, writes ``<out>/<name>.json`` and its figures, and returns the JSON document.

``progress(done, total)`` (optional) is called as trials, pairs or methods finish.
This file: rally counts, Elo, compute time, learning curves; :mod:`lma_core.eval.analyses_model`:
Sobol sensitivity, latent space, landing maps, motion quality.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from lma_core.atomic import write_bytes_atomic
from lma_core.errors import ConfigError
from lma_core.eval import plots
from lma_core.eval.config import EvalConfig
from lma_core.eval.trials import PlayerSpec, pairing_label, parse_pairing, play

Progress = Callable[[int, int], None] | None


def write_json(doc: dict[str, Any], path: Path) -> Path:
    """The analysis' JSON document, atomically (NaN as null: strict JSON readers accept it)."""
    def clean(v: Any) -> Any:
        if isinstance(v, float) and not np.isfinite(v):
            return None
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, (np.floating, np.integer)):
            return clean(v.item())
        if isinstance(v, np.ndarray):
            return clean(v.tolist())
        if isinstance(v, Path):
            return str(v)
        return v

    return write_bytes_atomic(path, (json.dumps(clean(doc), indent=2, allow_nan=False) + "\n").encode("utf-8"))


def rally_counts(pairings: Sequence[str] | Mapping[str, Sequence[str]], cfg: EvalConfig, out: Path,
                 progress: Progress = None) -> dict[str, Any]:
    """Rally trials per pairing, grouped into means, Welch's ANOVA + Games-Howell, bar chart (Fig. 5).

    ``pairings``: pairing texts (one bar each) or ``{label: [pairing, ...]}``: the trials of a
    label are split evenly over its pairings (e.g. one per seed of a method) and pooled.
    """
    from lma_core.eval.stats import compare_groups, group_means

    groups = dict(pairings) if isinstance(pairings, Mapping) else {pairing_label(parse_pairing(t)): [t] for t in pairings}
    if not groups or not all(groups.values()):
        raise ConfigError("rally-counts", "pairings", "name at least one pairing, e.g. scripted or task_policy:ckpt.json")
    rc, g = cfg.rally, cfg.stats.group_size
    if rc.trials < g:
        raise ConfigError("rally-counts", "rally.trials", f"{rc.trials} trials make no group of stats.group_size = {g}")
    per: dict[str, Any] = {}
    means: dict[str, np.ndarray] = {}
    total = sum(len(v) for v in groups.values())
    done = 0
    for label, texts in groups.items():
        hits, endings, trunc, unstable, steps, wall = [], [], 0, 0, 0, 0.0
        for k, text in enumerate(texts):
            n = rc.trials // len(texts) + (1 if k < rc.trials % len(texts) else 0)
            tr = play(parse_pairing(text), sport=cfg.sport, mode="rally", episodes=n, worlds=rc.worlds,
                      max_steps=rc.max_steps, seed=rc.seed + k, physics_threads=rc.physics_threads)
            hits.append(tr.rally_hits)
            endings += tr.ending.tolist()
            trunc, unstable, steps, wall = trunc + int(tr.truncated.sum()), unstable + tr.unstable, steps + tr.steps, wall + tr.wall_s
            done += 1
            if progress is not None:
                progress(done, total)
        h = np.concatenate(hits)
        means[label] = group_means(h, g)
        per[label] = {"pairings": list(texts), "trials": int(len(h)), "mean": float(h.mean()) if len(h) else None,
                      "std": float(h.std(ddof=1)) if len(h) > 1 else None, "max": int(h.max()) if len(h) else None,
                      "truncated": trunc, "unstable": unstable, "steps": steps, "wall_s": round(wall, 2),
                      "endings": dict(Counter(endings).most_common()), "counts": h.tolist()}
    cmp = compare_groups(means, cfg.stats.star_levels) if len(means) > 1 else {
        "groups": {k: {"n": len(v), "mean": float(v.mean()) if len(v) else None,
                       "std": float(v.std(ddof=1)) if len(v) > 1 else None} for k, v in means.items()},
        "anova": None, "posthoc": []}
    doc = {"analysis": "rally_counts", "sport": cfg.sport, "group_size": g, "pairings": per, "comparison": cmp,
           "note": "count = legal strokes before the point ended; 'truncated' trials hit the episode time limit "
                   "(their count is a lower bound); 'endings' = how the points ended (the fault's reason)"}
    doc["figures"] = [str(plots.bars_with_stars(cmp, out / "rally_counts.png", f"rally count (means of {g})",
                                                f"{cfg.sport}: rally counts (Fig. 5)"))]
    write_json(doc, out / "rally_counts.json")
    return doc


def _elo_players(entries: Sequence[str]) -> list[dict[str, Any]]:
    """Players of the round robin: a run folder (each dumped checkpoint) or a player spec."""
    from lma_core.eval.runs import find_runs
    from lma_core.rally.players import CHECKPOINT_METHODS

    out = []
    for e in entries:
        if Path(e).is_dir():
            for run in find_runs(e):
                method = CHECKPOINT_METHODS.get(run.kind or "")
                if method is None:
                    continue
                for step, ck in run.checkpoints:
                    out.append({"spec": PlayerSpec(method, str(ck)), "group": run.group, "step": step,
                                "label": f"{run.group}@{step}"})
        else:
            spec = PlayerSpec.parse(e)
            step = None
            if spec.checkpoint and Path(spec.checkpoint).is_file():
                from lma_core.train.checkpoint import load_meta

                step = load_meta(spec.checkpoint).get("env_steps")
            out.append({"spec": spec, "group": spec.method, "step": step, "label": spec.label})
    if len(out) < 2:
        raise ConfigError("elo", "players", f"a round robin needs at least two players (checkpoints), found {len(out)}")
    return out


def _body(spec: PlayerSpec, sport: str) -> str:
    from lma_core.rally.players import load_player
    from lma_core.sim.sport import load_sport

    return load_player(spec.method, preset=load_sport(sport), seat=0, checkpoint=spec.checkpoint).body


def elo(entries: Sequence[str], cfg: EvalConfig, out: Path, progress: Progress = None) -> dict[str, Any]:
    """Round robin in ``match`` mode among checkpoints, Bradley-Terry Elo with bootstrap CIs (Fig. 9).

    Players of different body kinds (physics tier, latent tier) cannot share a scene: each body
    kind is its own pool with its own ratings (comparable only within the pool).
    """
    from lma_core.eval.elo import elo_ratings, match_scores, round_robin

    players = _elo_players(entries)
    ec, rc = cfg.elo, cfg.rally
    pools: dict[str, list[dict[str, Any]]] = {}
    for p in players:
        pools.setdefault(_body(p["spec"], cfg.sport), []).append(p)
    pools = {k: v for k, v in pools.items() if len(v) >= 2}
    if not pools:
        raise ConfigError("elo", "players", "no body kind has two players to match against each other")

    def play_pair(a: dict, b: dict, n: int) -> np.ndarray:
        if n == 0:
            return np.zeros(0)
        tr = play((a["spec"], b["spec"]), sport=cfg.sport, mode="match", episodes=n, worlds=min(rc.worlds, n),
                  max_steps=rc.max_steps, seed=ec.seed, physics_threads=rc.physics_threads)
        return match_scores(tr.winner)

    table, wins_by_pool = [], {}
    n_pairs = sum(len(v) * (len(v) - 1) // 2 for v in pools.values())
    done = [0]

    def step(*_: int) -> None:
        done[0] += 1
        if progress is not None:
            progress(done[0], n_pairs)

    for body, ps in pools.items():
        wins, outcomes = round_robin(ps, play_pair, ec.matches_per_pair, step)
        res = elo_ratings(wins, ec, outcomes)
        wins_by_pool[body] = wins.tolist()
        table += [{"label": p["label"], "group": p["group"], "step": p["step"], "player": str(p["spec"]), "pool": body,
                   "rating": res["rating"][i], "ci_low": res["ci_low"][i], "ci_high": res["ci_high"][i],
                   "score": float(wins[i].sum() / max(wins[i].sum() + wins[:, i].sum(), 1))} for i, p in enumerate(ps)]
    doc = {"analysis": "elo", "sport": cfg.sport, "matches_per_pair": ec.matches_per_pair, "players": table,
           "wins": wins_by_pool if len(wins_by_pool) > 1 else next(iter(wins_by_pool.values())),
           "pools": list(pools), "ci": ec.ci, "bootstrap": ec.bootstrap,
           "method": "Bradley-Terry maximum likelihood (scipy BFGS) on the Elo scale, draws as half wins"}
    pts = [{**r, "group": r["group"] if len(pools) == 1 else f"{r['group']} ({r['pool']})"} for r in table if r["step"] is not None]
    doc["figures"] = [str(plots.elo_vs_step(pts, out / "elo.png"))] if pts else []
    write_json(doc, out / "elo.json")
    return doc


def timing(specs: Sequence[str], cfg: EvalConfig, out: Path, progress: Progress = None) -> dict[str, Any]:
    """Per-action compute time per method, Welch + Games-Howell, bar chart (Fig. 12)."""
    from lma_core.eval.timing import compare_timings

    if not specs:
        raise ConfigError("timing", "players", "name at least one player spec")
    res = compare_timings([PlayerSpec.parse(s) for s in specs], cfg.sport, cfg.timing, cfg.stats, progress)
    doc = {"analysis": "timing", "sport": cfg.sport, **res}
    doc["figures"] = [str(plots.bars_with_stars(res, out / "timing.png", "µs per action",
                                                f"compute time per action ({cfg.timing.groups} means of {cfg.timing.per_group})"))]
    write_json(doc, out / "timing.json")
    return doc


def curves(runs_dir: Path, cfg: EvalConfig, out: Path, progress: Progress = None) -> dict[str, Any]:
    """Learning curves of the run folders under ``runs_dir``, mean and std over seeds (Fig. 3, 13-16)."""
    from lma_core.eval.curves import learning_curves
    from lma_core.eval.runs import find_runs

    runs = find_runs(runs_dir)
    if not runs:
        raise ConfigError("curves", str(runs_dir), "holds no run folder (a folder with metrics.csv)")
    res = learning_curves(runs, cfg.curves)
    doc = {"analysis": "curves", "runs": [{"path": str(r.path), "group": r.group, "seed": r.seed, "kind": r.kind,
                                           "checkpoints": len(r.checkpoints)} for r in runs],
           "curves": res, "final": {m: {g: {"mean": c["final_mean"], "std": c["final_std"], "seeds": c["seeds"],
                                            "at_step": c["steps"][-1]} for g, c in d.items()} for m, d in res.items()}}
    doc["figures"] = [str(plots.curves_panel(res, out / "curves.png"))] if res else []
    if progress is not None:
        progress(1, 1)
    write_json(doc, out / "curves.json")
    return doc
