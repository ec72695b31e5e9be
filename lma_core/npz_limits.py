"""Refuse an ``.npz`` whose zip directory declares more than a reader should inflate.

``np.load`` inflates each entry whole, so a hostile or broken archive (a zip bomb: a few KB that
declare gigabytes) would exhaust memory and get the process killed without a word. The zip
directory states every entry's uncompressed size and Python's zipfile never inflates past it, so
checking the declared sizes first is enough to turn that into a clear error naming the file.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

from lma_core.errors import InputFileError


def physical_memory_bytes() -> int | None:
    """This machine's RAM in bytes, or None where the OS does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def check_npz_size(path: str | Path, *, what: str, max_entries: int | None = None,
                   max_bytes: int | None = None) -> None:
    """Raise :class:`InputFileError` if ``path`` (a zip archive) declares more than ``max_entries``
    entries or ``max_bytes`` uncompressed bytes (default: the machine's RAM). ``what`` names the
    kind of file in the message. Non-zip files pass through (the caller's reader reports them)."""
    path = Path(path)
    if not zipfile.is_zipfile(path):
        return
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except (OSError, zipfile.BadZipFile) as e:
        raise InputFileError(path, f"corrupt .npz archive: {e}") from None
    limit = max_bytes if max_bytes is not None else physical_memory_bytes()
    declared = sum(i.file_size for i in infos)
    if max_entries is not None and len(infos) > max_entries:
        raise InputFileError(path, f"not a {what}: {len(infos)} entries (at most {max_entries} expected)")
    if limit is not None and declared > limit:
        whose = " (this machine's memory)" if max_bytes is None else ""
        raise InputFileError(path, f"{what} declares {declared / 2**20:.0f} MiB uncompressed, more than "
                                   f"{limit / 2**20:.0f} MiB{whose}: refusing to inflate it (a broken or hostile archive?)")
