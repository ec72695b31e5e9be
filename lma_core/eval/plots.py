"""The report's figures (matplotlib, Agg): one function per figure of the paper, each taking the
plain result of its analysis and writing one PNG atomically. Returns the path."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from lma_core.atomic import atomic_path

DPI = 110
"""Resolution of every figure (small files: the HTML page embeds them)."""


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    _plt().close(fig)
    return path


def bars_with_stars(res: Mapping[str, Any], path: str | Path, ylabel: str, title: str) -> Path:
    """Means with std error bars per group, brackets with stars over the significant pairs (Fig. 5, 12)."""
    plt = _plt()
    names = list(res["groups"])
    mean = np.array([res["groups"][n]["mean"] for n in names], float)
    std = np.nan_to_num(np.array([res["groups"][n]["std"] for n in names], float))
    fig, ax = plt.subplots(figsize=(max(3.5, 1.3 * len(names) + 1.5), 3.6))
    x = np.arange(len(names))
    ax.bar(x, mean, yerr=std, capsize=4, color="#7aa6c2", edgecolor="#2d5d7b")
    ax.set_xticks(x, names, rotation=20 if len(names) > 3 else 0, ha="right" if len(names) > 3 else "center", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    top = float(np.nanmax(mean + std)) if len(mean) else 1.0
    step = 0.08 * (top if top > 0 else 1.0)
    level = top + step
    for row in res.get("posthoc", []):
        if not row["stars"]:
            continue
        i, j = names.index(row["a"]), names.index(row["b"])
        ax.plot([i, i, j, j], [level - step / 3, level, level, level - step / 3], color="k", lw=0.8)
        ax.text((i + j) / 2, level, row["stars"], ha="center", va="bottom")
        level += step
    ax.set_ylim(0, level + step)
    fig.tight_layout()
    return _save(fig, path)


def elo_vs_step(points: list[dict[str, Any]], path: str | Path) -> Path:
    """Elo with its confidence interval against training step, one line per method (Fig. 9)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.0, 3.4))
    for g in sorted({p["group"] for p in points}):
        ps = sorted((p for p in points if p["group"] == g), key=lambda p: p["step"])
        s = np.array([p["step"] for p in ps], float)
        r = np.array([p["rating"] for p in ps])
        err = np.array([[p["rating"] - p["ci_low"] for p in ps], [p["ci_high"] - p["rating"] for p in ps]])
        ax.errorbar(s, r, yerr=err, marker="o", ms=4, capsize=3, label=g)
    ax.set_xlabel("training env steps")
    ax.set_ylabel("Elo")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def sobol_bars(res: Mapping[str, Any], path: str | Path, title: str) -> Path:
    """S1 and ST of every input, one panel per principal component (Fig. 6, 20)."""
    plt = _plt()
    comps = res["components"]
    d = len(res["inputs"])
    fig, axes = plt.subplots(len(comps), 1, figsize=(min(14, max(5, 0.18 * d + 2)), 1.9 * len(comps) + 0.6),
                             squeeze=False)
    x = np.arange(d)
    for k, (ax, c) in enumerate(zip(axes[:, 0], comps)):
        ax.bar(x - 0.2, c["S1"], 0.4, label="S1", color="#4c72b0")
        ax.bar(x + 0.2, c["ST"], 0.4, label="ST", color="#dd8452")
        ratio = res["explained_variance_ratio"][k] if k < len(res["explained_variance_ratio"]) else float("nan")
        ax.set_ylabel(f"PC{k + 1}\n({ratio:.0%})", fontsize=8)
        ax.tick_params(labelsize=6)
        if d <= 60:
            ax.set_xticks(x, res["inputs"], rotation=90, fontsize=5)
        else:
            ax.set_xticks([])
    axes[0, 0].legend(fontsize=7)
    axes[0, 0].set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def latent_density(res: Mapping[str, Any], path: str | Path, bins: int) -> Path:
    """Task-stage latents in the PCA plane (gray density) with each method's latents as contours (Fig. 17)."""
    plt = _plt()
    base = res["base"]
    fig, ax = plt.subplots(figsize=(4.6, 4.0))
    lo = base.min(0) - 0.1 * np.ptp(base, 0)
    hi = base.max(0) + 0.1 * np.ptp(base, 0)
    rng = [[lo[0], hi[0]], [lo[1], hi[1]]]
    h, xe, ye = np.histogram2d(base[:, 0], base[:, 1], bins=bins, range=rng, density=True)
    ax.imshow(h.T, origin="lower", extent=[xe[0], xe[-1], ye[0], ye[-1]], cmap="Greys", aspect="auto")
    for k, (name, pts) in enumerate(res["overlays"].items()):
        hk, _, _ = np.histogram2d(pts[:, 0], pts[:, 1], bins=bins, range=rng, density=True)
        if hk.max() > 0:
            ax.contour(0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1]), hk.T, levels=3, colors=f"C{k}", linewidths=1)
            ax.plot([], [], color=f"C{k}", label=name)
    ev = res["explained_variance_ratio"]
    ax.set_xlabel(f"PC1 ({ev[0]:.0%})")
    ax.set_ylabel(f"PC2 ({ev[1]:.0%})")
    if res["overlays"]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def latent_trajectory(res: Mapping[str, Any], path: str | Path) -> Path:
    """A trajectory of z before (solid) and after (dashed) adjustment in the PCA plane (Fig. 18)."""
    plt = _plt()
    t = res["trajectory"]
    fig, ax = plt.subplots(figsize=(4.6, 4.0))
    ax.plot(t["z"][:, 0], t["z"][:, 1], "-o", color="0.5", ms=3, label="z (before)")
    ax.plot(t["z_adj"][:, 0], t["z_adj"][:, 1], "--", color="C3", lw=1.2, label="z' (after)")
    ax.set_xlabel("PC1")
    ax.set_ylabel("PC2")
    ax.legend(fontsize=7)
    ax.set_title(f"{len(t['z'])} steps: mean step {t['mean_step']:.3g}, mean adjustment {t['mean_adjustment']:.3g}",
                 fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def landing_panels(res: Mapping[str, Any], path: str | Path, title: str) -> Path:
    """One heat map of landing probability per opponent-state bin, top view of the opponent's half (Fig. 7, 8)."""
    plt = _plt()
    bins = res["bins"] or [{"probability": np.zeros(res["grid"]).tolist(), "mean_value": float("nan"), "shots": 0}]
    x0, x1, y0, y1 = res["extent"]
    fig, axes = plt.subplots(1, len(bins), figsize=(2.6 * len(bins) + 0.6, 3.4), squeeze=False)
    vmax = max(float(np.max(b["probability"])) for b in bins) or 1.0  # one colour scale: bins compare
    for ax, b in zip(axes[0], bins):
        ax.imshow(np.asarray(b["probability"]), origin="lower", extent=[y0, y1, x0, x1], cmap="magma", aspect="equal",
                  vmin=0.0, vmax=vmax)
        ax.set_title(f"{res['field']} ~ {b['mean_value']:.2f}\n({b['shots']} shots)", fontsize=8)
        ax.set_xlabel("y (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].set_ylabel("x (m)", fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def landing_points(first: np.ndarray, second: np.ndarray, extent: list[float], path: str | Path, title: str) -> Path:
    """Each shot's first bounce (circle) and, where the ball bounced again before the opponent
    touched it, its second (triangle), top view of the opponent's half (Fig. 10)."""
    plt = _plt()
    x0, x1, y0, y1 = extent
    fig, ax = plt.subplots(figsize=(3.4, 3.8))
    ax.add_patch(plt.Rectangle((y0, x0), y1 - y0, x1 - x0, fill=False, color="0.4"))
    f = np.asarray(first, float).reshape(-1, 2)
    s2 = np.asarray(second, float).reshape(-1, 2)
    ax.scatter(f[:, 1], f[:, 0], s=12, marker="o", facecolors="none", edgecolors="C0", label=f"first ({len(f)})")
    ok = np.isfinite(s2[:, 0]) if len(s2) else np.zeros(0, bool)
    ax.scatter(s2[ok, 1], s2[ok, 0], s=14, marker="^", color="C3", label=f"second ({int(ok.sum())})")
    ax.set_xlim(y0 - 0.1 * (y1 - y0), y1 + 0.1 * (y1 - y0))
    ax.set_ylim(x0, x1 + 0.1 * (x1 - x0))
    ax.set_aspect("equal")
    ax.set_xlabel("y (m)", fontsize=8)
    ax.set_ylabel("x (m)", fontsize=8)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(title, fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def curves_panel(curves: Mapping[str, Any], path: str | Path) -> Path:
    """Mean (line) and std over seeds (band) per method, one panel per metric (Fig. 3, 13-16)."""
    plt = _plt()
    names = list(curves)
    cols = min(2, max(1, len(names)))
    rows = int(np.ceil(len(names) / cols)) or 1
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.1 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names):
        for g, c in curves[name].items():
            s, m, sd = (np.asarray(c[k]) for k in ("steps", "mean", "std"))
            (line,) = ax.plot(s, m, lw=1, label=f"{g} (n={c['seeds']})")
            ax.fill_between(s, m - sd, m + sd, alpha=0.25, color=line.get_color())  # the band in its line's colour
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("env steps", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.tight_layout()
    return _save(fig, path)


def motion_bars(rows: Mapping[str, Mapping[str, Any]], path: str | Path,
                keys: tuple[str, ...] = ("skate_speed", "jitter", "falls_per_minute")) -> Path:
    """Each motion metric per source (library, each method), one panel per metric."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(keys), figsize=(3.0 * len(keys), 3.0), squeeze=False)
    names = list(rows)
    for ax, k in zip(axes[0], keys):
        v = [rows[n].get(k) if rows[n].get(k) is not None else np.nan for n in names]
        ax.bar(np.arange(len(names)), v, color=[f"C{i}" for i in range(len(names))])
        ax.set_xticks(np.arange(len(names)), names, rotation=25, ha="right", fontsize=7)
        ax.set_title(k, fontsize=9)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    return _save(fig, path)


def physics_pass_mpjpe(doc: Mapping[str, Any], path: str | Path) -> Path:
    """MPJPE per frame of each player in a physics pass (log scale), points cut by dashed lines,
    falls marked (x strict, v PHC-style), kinematic hits as dots at the top (filled: survived)."""
    plt = _plt()
    err = np.array(doc["samples"]["mpjpe_mm"], float)  # (P, T)
    fps = float(doc["fps"])
    t = np.arange(err.shape[1]) / fps
    fig, ax = plt.subplots(figsize=(9.0, 3.6))
    top = np.nanmax(err) * 1.6 if np.isfinite(err).any() else 1000.0
    for p, pl in enumerate(doc["players"]):
        c = f"C{p}"
        ax.plot(t, err[p], color=c, lw=1, label=f"player {p}: mean {pl['mpjpe_mm_mean']} mm")
        for q in pl["points"]:
            for key, marker in (("fall_frame_strict", "x"), ("fall_frame_phc", "v")):
                f = q[key]
                if f is not None and np.isfinite(err[p, f]):
                    ax.plot(f / fps, err[p, f], marker, color=c, ms=7)
    for q in doc["players"][0]["points"][1:]:
        ax.axvline(q["start_frame"] / fps, color="0.6", ls="--", lw=0.8)
    for h in doc["hits"]:
        ax.plot(h["frame"] / fps, top / 1.25, "o", color=f"C{h['player']}", ms=6,
                mfc=f"C{h['player']}" if h["survived"] else "none")
    ax.set_yscale("log")
    ax.set_ylim(top=top)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("MPJPE (mm)")
    ax.set_title("physics pass: x strict fall, v PHC-style fall, o kinematic hit (filled: survived)", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return _save(fig, path)
