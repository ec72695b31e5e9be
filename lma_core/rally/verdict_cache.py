"""On-disk cache of qualifying-rally verdicts, so a default ``lma rally`` does not replay the
shipped trained players' ~1-2 s qualifying rally in every new process.

A verdict is a pure function of its inputs: the rally and sport presets as resolved, the
checkpoints' bytes, the installed numpy/torch/mujoco and the simulation code itself (a hash of
``lma_core``'s sources), so the key hashes all of them and any change asks again. The cache is
a convenience: an unreadable or foreign file is ignored (and replaced on the next write), never
an error. Location: ``$LMA_CACHE_DIR``, else ``$XDG_CACHE_HOME/lma``, else ``~/.cache/lma``;
``LMA_CACHE_DIR=none`` turns it off.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import os
import time
from pathlib import Path
from typing import Any

from lma_core.atomic import write_bytes_atomic

_log = logging.getLogger("lma_core.rally.verdict_cache")

FILE_NAME = "qualify_verdicts.json"
FORMAT = "lma-qualify-verdicts/1"
MAX_ENTRIES = 256
"""Oldest entries beyond this are dropped on write (each is a few hundred bytes)."""


def cache_dir() -> Path | None:
    """Where verdicts live, or None when ``LMA_CACHE_DIR=none`` turns the cache off."""
    env = os.environ.get("LMA_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in ("none", "off", "") else Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "lma"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 over ``lma_core``'s Python sources (path and bytes): a verdict depends on the code."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def verdict_key(parts: Any) -> str:
    """Hash of JSON-serialisable ``parts`` plus the code fingerprint."""
    doc = json.dumps([parts, code_fingerprint()], sort_keys=True, default=str)
    return hashlib.sha256(doc.encode()).hexdigest()


def _path() -> Path | None:
    d = cache_dir()
    return None if d is None else d / FILE_NAME


def _read(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        _log.warning("ignoring unreadable verdict cache %s (%s)", path, e)
        return {}
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("verdicts"), dict):
        _log.warning("ignoring verdict cache %s: not a %s file", path, FORMAT)
        return {}
    return doc["verdicts"]


def lookup(key: str) -> tuple[bool, str] | None:
    """The cached (ok, verdict) for ``key``, or None (absent, off, or an entry of the wrong shape)."""
    path = _path()
    if path is None:
        return None
    e = _read(path).get(key)
    if isinstance(e, dict) and isinstance(e.get("ok"), bool) and isinstance(e.get("verdict"), str):
        return e["ok"], e["verdict"]
    return None


def store(key: str, ok: bool, verdict: str) -> None:
    """Add a verdict (atomic replace of the file; a failure to write is logged, not raised)."""
    path = _path()
    if path is None:
        return
    verdicts = _read(path)
    verdicts[key] = {"ok": ok, "verdict": verdict, "written": time.time()}
    if len(verdicts) > MAX_ENTRIES:
        keep = sorted(verdicts.items(), key=lambda kv: kv[1].get("written", 0) if isinstance(kv[1], dict) else 0)
        verdicts = dict(keep[-MAX_ENTRIES:])
    data = json.dumps({"format": FORMAT, "verdicts": verdicts}, indent=1, sort_keys=True) + "\n"
    try:
        write_bytes_atomic(path, data.encode("utf-8"), fsync=False)
    except OSError as e:
        _log.warning("could not write the verdict cache %s (%s)", path, e)
