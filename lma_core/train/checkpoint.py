"""Checkpoints: safetensors tensors + a JSON document, written atomically, loaded without pickle.

A checkpoint is two files with one stem: ``<stem>.safetensors`` (every tensor: weights,
normaliser statistics, optimiser moments, RNG state) and ``<stem>.json`` (format tag, kind,
architecture, config, skeleton, preset and data hashes, step counts, wall time, the SHA-256 of
the tensor file, and the observation-normalisation statistics in plain numbers for readers
without torch). The JSON is written last and names the tensor file's hash, so a crash between the
two writes is detected instead of silently pairing mismatched files. Loading never unpickles.

A run directory keeps periodic checkpoints under ``ckpt/`` and a one-line pointer
``ckpt/latest`` naming the newest complete one (replaced atomically after both files exist).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import torch

from lma_core.atomic import write_bytes_atomic
from lma_core.errors import InputFileError

FORMAT = "lma-checkpoint"
"""The JSON's ``format`` tag; anything else is a foreign file."""
VERSION = 1
"""Bumped when the layout changes incompatibly."""


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    write_bytes_atomic(path, data)  # permissions follow the umask: shared weights stay readable


def save_checkpoint(stem: str | Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> Path:
    """Write ``stem.safetensors`` then ``stem.json`` atomically; returns the JSON path."""
    from safetensors.torch import save

    stem = Path(stem)
    flat = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    blob = save(flat)
    _atomic_write_bytes(stem.with_suffix(".safetensors"), blob)
    doc = {"format": FORMAT, "version": VERSION, **meta,
           "tensors_file": stem.with_suffix(".safetensors").name,
           "tensors_sha256": hashlib.sha256(blob).hexdigest()}
    _atomic_write_bytes(stem.with_suffix(".json"), (json.dumps(doc, indent=1, default=_json_default) + "\n").encode())
    return stem.with_suffix(".json")


def _json_default(x: Any) -> Any:
    if isinstance(x, torch.Tensor):
        return x.tolist()
    if hasattr(x, "tolist"):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _stem(path: str | Path) -> Path:
    p = Path(path)
    return p.with_suffix("") if p.suffix in (".json", ".safetensors") else p


def load_meta(path: str | Path) -> dict[str, Any]:
    """Read and validate a checkpoint's JSON (``path`` may name either file or the stem)."""
    jpath = _stem(path).with_suffix(".json")
    if not jpath.is_file():
        raise InputFileError(jpath, "checkpoint JSON not found (a checkpoint is <stem>.json + <stem>.safetensors)")
    try:
        doc = json.loads(jpath.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputFileError(jpath, f"not a JSON checkpoint description ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputFileError(jpath, f"not an LMA checkpoint (format tag {doc.get('format') if isinstance(doc, dict) else None!r}, expected {FORMAT!r})")
    if doc.get("version") != VERSION:
        raise InputFileError(jpath, f"checkpoint version {doc.get('version')!r}, this code reads version {VERSION}")
    return doc


def load_checkpoint(path: str | Path, expect_kind: str | None = None) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Load (tensors, meta); checks format, kind, and the tensor file's hash. Never unpickles."""
    from safetensors import SafetensorError
    from safetensors.torch import load

    meta = load_meta(path)
    jpath = _stem(path).with_suffix(".json")
    tpath = jpath.parent / meta.get("tensors_file", jpath.with_suffix(".safetensors").name)
    if expect_kind is not None and meta.get("kind") != expect_kind:
        raise InputFileError(jpath, f"checkpoint holds a {meta.get('kind')!r}, expected a {expect_kind!r}")
    if not tpath.is_file():
        raise InputFileError(tpath, "checkpoint tensor file not found")
    blob = tpath.read_bytes()
    if hashlib.sha256(blob).hexdigest() != meta.get("tensors_sha256"):
        raise InputFileError(tpath, "tensor file does not match its JSON (hash differs): corrupt or from another checkpoint")
    try:
        tensors = load(blob)
    except (SafetensorError, Exception) as e:  # safetensors raises its own error or a ValueError
        raise InputFileError(tpath, f"not a readable safetensors file ({e})") from None
    return tensors, meta


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The JSON of the newest complete checkpoint of a run, or None."""
    ptr = Path(run_dir) / "ckpt" / "latest"
    if not ptr.is_file():
        return None
    stem = ptr.read_text(encoding="utf-8").strip()
    j = Path(run_dir) / "ckpt" / f"{stem}.json"
    return j if j.is_file() else None


def save_periodic(run_dir: str | Path, step: int, tensors: dict[str, torch.Tensor], meta: dict[str, Any],
                  keep: int = 2) -> Path:
    """Write ``ckpt/step_<n>.*``, point ``ckpt/latest`` at it, delete all but the newest ``keep``."""
    ckdir = Path(run_dir) / "ckpt"
    name = f"step_{step:012d}"
    out = save_checkpoint(ckdir / name, tensors, meta)
    _atomic_write_bytes(ckdir / "latest", (name + "\n").encode())
    olds = sorted(p.with_suffix("") for p in ckdir.glob("step_*.json"))
    for old in olds[:-max(keep, 1)]:
        for suffix in (".json", ".safetensors"):
            old.with_suffix(suffix).unlink(missing_ok=True)
    return out


def file_sha256(path: str | Path, limit: int | None = None) -> str:
    """Hash of a data file (preset, motion library) recorded in checkpoints."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        h.update(f.read() if limit is None else f.read(limit))
    return h.hexdigest()


def optimizer_tensors(opt: torch.optim.Optimizer, prefix: str = "optim.") -> dict[str, torch.Tensor]:
    """Adam-style optimiser state as flat named tensors (safetensors cannot hold a state_dict)."""
    out = {f"{prefix}lr": torch.tensor([g["lr"] for g in opt.param_groups], dtype=torch.float64)}
    for i, st in opt.state_dict()["state"].items():
        for k, v in st.items():
            out[f"{prefix}{i}.{k}"] = v if isinstance(v, torch.Tensor) else torch.tensor(v)
    return out


def load_optimizer_tensors(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], prefix: str = "optim.") -> None:
    """Inverse of optimizer_tensors; the param groups (lr etc.) come from the live optimiser."""
    sd = opt.state_dict()
    state: dict[int, dict[str, torch.Tensor]] = {}
    for name, v in tensors.items():
        if name == f"{prefix}lr":
            continue
        if name.startswith(prefix):
            i, k = name[len(prefix):].split(".", 1)
            state.setdefault(int(i), {})[k] = v.clone()
    sd["state"] = state
    opt.load_state_dict(sd)
    if f"{prefix}lr" in tensors:  # a schedule may have changed it
        for g, lr in zip(opt.param_groups, tensors[f"{prefix}lr"].tolist()):
            g["lr"] = lr


def rng_tensors() -> dict[str, torch.Tensor]:
    """torch's global RNG state (and the current GPU's, once CUDA is in use: PPO samples its
    actions there on ``--device cuda``), so a resumed run continues the same random stream."""
    out = {"rng.torch": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        out["rng.cuda"] = torch.cuda.get_rng_state()
    return out


def load_rng_tensors(tensors: dict[str, torch.Tensor]) -> None:
    """Restore what rng_tensors saved (absent in weights-only checkpoints; the GPU state only
    where CUDA is available)."""
    if "rng.torch" in tensors:
        torch.set_rng_state(tensors["rng.torch"])
    if "rng.cuda" in tensors and torch.cuda.is_available():
        torch.cuda.set_rng_state(tensors["rng.cuda"])


def export_weights(src: str | Path, dst_stem: str | Path, drop_prefixes: tuple[str, ...] = ("optim.", "rng.", "critic.", "value_norm.")) -> Path:
    """Copy a checkpoint as an inference-only one (no optimiser/RNG state, no critic by default)."""
    tensors, meta = load_checkpoint(src)
    keep = {k: v for k, v in tensors.items() if not k.startswith(drop_prefixes)}
    meta = {k: v for k, v in meta.items() if k not in ("format", "version", "tensors_file", "tensors_sha256")}
    meta["exported_from"] = {"path": str(src), "tensors_sha256": load_meta(src).get("tensors_sha256"),
                             "dropped": list(drop_prefixes)}
    return save_checkpoint(dst_stem, keep, meta)
