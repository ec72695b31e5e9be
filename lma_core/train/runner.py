"""The driver shared by every trainer: progress, CSV logs, periodic atomic checkpoints, resume,
evaluation, best-model export, a summary and a learning-curve PNG at the end.

A trainer is any object with the methods of ``Trainer``. The runner is SIGKILL-safe because the
only state that matters is in the newest complete checkpoint (see ``checkpoint``): a killed run
restarted with ``resume=True`` reloads it, drops the CSV rows logged after it and continues.
SIGTERM / SIGINT stop the loop at the next update boundary and write a checkpoint first.
Checkpoints list the run's ``placements``: from which env step it used which physics backend and
device (``lma_core.train.placement``).
"""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path
from typing import Any, Protocol

import torch

from lma_core.atomic import write_bytes_atomic
from lma_core.errors import InputFileError
from lma_core.sim.backend_factory import resolve_device
from lma_core.train import checkpoint as ck
from lma_core.train.config import RunConfig
from lma_core.train.logging import MetricsLog, plot_curves, truncate_after
from lma_core.train.placement import placement_history


class Trainer(Protocol):
    """What the runner drives."""

    kind: str
    env_steps: int
    updates: int

    def iteration(self) -> dict[str, float]:
        """Collect experience and update once; returns metrics (``charts/...``, ``losses/...``)."""

    def evaluate(self) -> dict[str, float]:
        """Evaluation metrics (``eval/...``)."""

    def state_tensors(self) -> dict[str, torch.Tensor]:
        """Everything needed to resume (weights, optimiser, normalisers, RNG)."""

    def load_state_tensors(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
        """Restore what state_tensors returned."""

    def meta(self) -> dict[str, Any]:
        """JSON part of a checkpoint: architecture, config, hashes, skeleton."""

    def weights(self) -> dict[str, torch.Tensor]:
        """Inference-only tensors (no optimiser), for exported checkpoints."""


def _progress_line(step: int, total: int, sps: float, m: dict[str, float], keys: list[str]) -> str:
    parts = [f"{step:,}/{total:,} steps", f"{sps:,.0f} steps/s"]
    parts += [f"{k.split('/')[-1]}={m[k]:.4g}" for k in keys if k in m]
    return " | ".join(parts)


def run(trainer: Trainer, cfg: RunConfig, out_dir: str | Path, resume: bool = False,
        progress_keys: tuple[str, ...] = ("charts/reward",), best_key: str | None = None,
        curve_keys: tuple[str, ...] = ()) -> dict[str, Any]:
    """Train until ``cfg.total_env_steps``; returns (and writes) the run's summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    wall_offset = 0.0
    best = -float("inf")
    here = (cfg.backend, resolve_device(cfg.device))
    placements = placement_history(None, None, 0, *here)
    if resume:
        last = ck.latest_checkpoint(out)
        if last is None:
            raise InputFileError(out / "ckpt", "--resume given but the run has no checkpoint yet")
        tensors, meta = ck.load_checkpoint(last, expect_kind=trainer.kind)
        trainer.load_state_tensors(tensors, meta)
        ck.load_rng_tensors(tensors)
        wall_offset = float(meta.get("wall_s", 0.0))
        best = float(meta.get("best", -float("inf")))
        placements = placement_history(meta.get("placements"), meta.get("config"), trainer.env_steps, *here)
        dropped = truncate_after(out / "metrics.csv", trainer.env_steps)
        print(f"resumed from {last} at {trainer.env_steps:,} env steps (dropped {dropped} log rows)", file=sys.stderr)
    log = MetricsLog(out / "metrics.csv", tensorboard=cfg.tensorboard)
    stop = {"flag": False}

    def _stop(signum, _frame):
        stop["flag"] = True

    old = {s: signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGINT)}
    t_start = time.perf_counter()
    wall = lambda: wall_offset + time.perf_counter() - t_start  # noqa: E731
    last_ckpt = time.perf_counter()
    last_line = 0.0
    tty = sys.stderr.isatty()
    m: dict[str, float] = {}

    def save(best_now: float) -> Path:
        meta = {**trainer.meta(), "kind": trainer.kind, "env_steps": trainer.env_steps, "updates": trainer.updates,
                "wall_s": wall(), "best": best_now, "placements": placements}
        return ck.save_periodic(out, trainer.env_steps, {**trainer.state_tensors(), **ck.rng_tensors()}, meta,
                                keep=cfg.keep_checkpoints)

    def export(name: str, metrics: dict[str, float]) -> Path:
        meta = {**trainer.meta(), "kind": trainer.kind, "env_steps": trainer.env_steps, "updates": trainer.updates,
                "wall_s": wall(), "metrics": metrics, "placements": placements}
        return ck.save_checkpoint(out / name, trainer.weights(), meta)

    try:
        while trainer.env_steps < cfg.total_env_steps and not stop["flag"]:
            t0 = time.perf_counter()
            steps0 = trainer.env_steps
            m = trainer.iteration()
            m["charts/sps"] = (trainer.env_steps - steps0) / max(time.perf_counter() - t0, 1e-9)
            if cfg.eval_every > 0 and trainer.updates % cfg.eval_every == 0:
                ev = trainer.evaluate()
                m.update(ev)
                if best_key is not None and ev.get(best_key, -float("inf")) > best:
                    best = ev[best_key]
                    export("best", ev)
            if trainer.updates % max(cfg.log_every, 1) == 0:
                log.log(trainer.env_steps, wall(), m)
            now = time.perf_counter()
            if now - last_line > (0.5 if tty else 30.0):
                line = _progress_line(trainer.env_steps, cfg.total_env_steps, m["charts/sps"], m, list(progress_keys))
                print(("\r" + line) if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)
                last_line = now
            if now - last_ckpt > cfg.checkpoint_every_s:
                save(best)
                last_ckpt = now
        save(best)
        final_eval = trainer.evaluate()
        log.log(trainer.env_steps, wall(), final_eval)
        if best_key is not None and final_eval.get(best_key, -float("inf")) > best:
            best = final_eval[best_key]
            export("best", final_eval)
        final = export("final", final_eval)
    finally:
        log.close()
        for s, h in old.items():
            signal.signal(s, h)
        if tty:
            print(file=sys.stderr)
    png = plot_curves(out / "metrics.csv", out / "curves.png", list(dict.fromkeys((*progress_keys, *curve_keys))))
    summary = {"kind": trainer.kind, "env_steps": trainer.env_steps, "updates": trainer.updates, "wall_s": wall(),
               "stopped_early": stop["flag"], "final_checkpoint": str(final),
               "best_checkpoint": str(out / "best.json") if (out / "best.json").is_file() else None,
               "curves": str(png) if png else None, "placements": placements, "last_metrics": m, "final_eval": final_eval}
    write_bytes_atomic(out / "summary.json", (json.dumps(summary, indent=2, default=float) + "\n").encode("utf-8"))
    return summary
