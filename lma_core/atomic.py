"""Write files so that a crash, a kill or an exception never leaves a half-written file in place.

Every file the project writes for a user (Rally files, USD, BVH, previews, checkpoints, caches)
goes through :func:`atomic_path`: the writer fills a hidden sibling with the same suffix (USD and
matplotlib pick the format from it), which then replaces the target with ``os.replace`` (atomic
on POSIX and Windows). Until then the previous file is untouched; on failure the sibling is
removed. The writer creates the sibling itself, so permissions follow the umask like a plain
write (no mkstemp 0600). Side effect worth having: USD refuses ``CreateNew`` on a path whose layer
is open in the process (a stage the user is looking at); a fresh sibling never is.
"""

from __future__ import annotations

import os
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


def partial_name(path: Path) -> Path:
    """The hidden sibling a write goes to first: ``.<name>.<pid>.<random>.partial<suffix>``."""
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.partial{path.suffix}")


@contextmanager
def atomic_path(path: str | Path, *, fsync: bool = True) -> Iterator[Path]:
    """Yield the path to write instead of ``path``; on leaving without an exception it becomes
    ``path`` (flushed to disk first when ``fsync``), otherwise it is deleted and ``path`` stays as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = partial_name(path)
    try:
        yield tmp
        if not tmp.is_file():
            raise FileNotFoundError(f"{path}: the writer produced no file")
        if fsync:
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | Path, data: bytes, *, fsync: bool = True) -> Path:
    """``Path.write_bytes`` through :func:`atomic_path`."""
    with atomic_path(path, fsync=fsync) as tmp:
        tmp.write_bytes(data)
    return Path(path)
