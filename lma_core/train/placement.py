"""Where a training run computes: the physics backend (``--backend mujoco|warp``) and the torch
device (``--device cpu|cuda|cuda:<i>``) of its environments, networks and PPO buffers.

Both live in the run's config (``run.backend``, ``run.device``), so ``config.json`` and every
checkpoint record them. On ``--resume`` a run keeps the placement it was trained with unless a
flag asks for another one: that is an override on purpose (a CPU run continued on a GPU that
became available), reported on stderr and appended to the checkpoints' ``placements`` history.
Impossible requests (``--device cuda`` without CUDA, ``--backend warp`` without MuJoCo Warp)
are ``ConfigError`` s before anything is built.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import torch

from lma_core.errors import ConfigError

DEFAULT_BACKEND, DEFAULT_DEVICE = "mujoco", "cpu"
"""What runs made before the flags existed used (their configs have no ``run.backend`` / ``run.device``)."""


def check_placement(backend: str, device: str) -> str:
    """Validate a backend/device pair; returns the torch device string to use (``cuda`` ->
    ``cuda:$LOCAL_RANK`` under torchrun). Raises ``ConfigError`` naming the flag and the problem."""
    from lma_core.sim.backend_factory import check_backend_device, resolve_device

    resolved = resolve_device(str(device))
    check_backend_device(backend, resolved)
    if backend == "warp":
        try:
            import lma_core.sim.backend_warp  # noqa: F401
        except ImportError as e:
            raise ConfigError("--backend", "backend", f"'warp' needs mujoco-warp and warp-lang, which do not import "
                                                      f"here ({e}); install the '[gpu]' extra or use --backend mujoco") from None
    return resolved


def run_device(run_cfg: Any) -> torch.device:
    """The torch device of a run config (validated)."""
    return torch.device(check_placement(run_cfg.backend, run_cfg.device))


def saved_placement(out_dir: str | Path) -> dict[str, str] | None:
    """``{"backend", "device"}`` a run folder was last trained with (newest checkpoint, else its
    ``config.json``; defaults for runs older than the flags), or None for a fresh folder."""
    from lma_core.train import checkpoint as ck

    out = Path(out_dir)
    last = ck.latest_checkpoint(out)
    cfg = None
    if last is not None:
        cfg = ck.load_meta(last).get("config")
    elif (out / "config.json").is_file():
        try:
            cfg = json.loads((out / "config.json").read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            cfg = None
    if not isinstance(cfg, dict):
        return None
    run = cfg.get("run") if isinstance(cfg.get("run"), dict) else {}
    return {"backend": run.get("backend", DEFAULT_BACKEND), "device": run.get("device", DEFAULT_DEVICE)}


def _explicit(overrides: list[str] | None, key: str) -> bool:
    return any(o.split("=", 1)[0].strip() == f"run.{key}" for o in overrides or [])


def apply_placement(cfg: Any, backend: str | None, device: str | None, overrides: list[str] | None = None,
                    saved: dict[str, str] | None = None, warn=None) -> Any:
    """``cfg`` with ``run.backend`` / ``run.device`` set from the flags, the saved run and the preset.

    Precedence: a flag (``--backend``/``--device``, or ``--set run.backend=...``), then on resume
    the placement the run was trained with (``saved``), then the preset. A flag that differs from
    ``saved`` switches the run (reported through ``warn``). The result is validated.
    """
    warn = warn or (lambda msg: print(f"warning: {msg}", file=sys.stderr))
    chosen = {}
    for key, flag in (("backend", backend), ("device", device)):
        value = getattr(cfg.run, key)
        if flag is not None:
            value = flag
        elif saved is not None and not _explicit(overrides, key):
            value = saved[key]
        if saved is not None and value != saved[key]:
            warn(f"resuming a run trained with --{key} {saved[key]} on --{key} {value} "
                 "(recorded in the checkpoints' placements)")
        chosen[key] = value
    check_placement(chosen["backend"], chosen["device"])
    return dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, **chosen))


def placement_history(previous: list[dict[str, Any]] | None, meta_config: dict[str, Any] | None,
                      env_steps: int, backend: str, device: str) -> list[dict[str, Any]]:
    """The ``placements`` list of a checkpoint: from which env step the run used which backend
    and device. ``previous`` is the resumed checkpoint's list (absent in older checkpoints: then
    one entry is made from its config)."""
    hist = [dict(p) for p in previous or []]
    if not hist and meta_config is not None:
        run = meta_config.get("run", {}) if isinstance(meta_config, dict) else {}
        hist = [{"from_env_steps": 0, "backend": run.get("backend", DEFAULT_BACKEND),
                 "device": run.get("device", DEFAULT_DEVICE)}]
    if not hist or (hist[-1]["backend"], hist[-1]["device"]) != (backend, device):
        hist.append({"from_env_steps": int(env_steps), "backend": backend, "device": device})
    return hist
