"""Archives that declare more than a reader should inflate are refused unread, with the file named;
every npz reader of the project (Rally files, AMASS/motion npz, SMPL models) checks first."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

import lma_core.npz_limits as nl
from lma_core.errors import InputFileError
from lma_core.npz_limits import check_npz_size, physical_memory_bytes


def _bomb(path, declared_mb: int = 64):
    """A real, valid npz whose one entry inflates to ``declared_mb`` MiB from a few KB."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        with zf.open("poses.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "<f4", "fortran_order": False,
                                                     "shape": (declared_mb * 2**18,)})
            chunk = bytes(2**20)
            for _ in range(declared_mb):
                f.write(chunk)
    return path


def test_declared_size_and_entry_count_are_checked(tmp_path):
    bomb = _bomb(tmp_path / "bomb.npz")
    assert bomb.stat().st_size < 2**20  # small on disk
    with pytest.raises(InputFileError, match=r"bomb\.npz: motion declares 64 MiB uncompressed, more than 8 MiB"):
        check_npz_size(bomb, what="motion", max_bytes=8 * 2**20)
    check_npz_size(bomb, what="motion", max_bytes=2**30)  # under the limit: fine
    with pytest.raises(InputFileError, match=r"bomb\.npz: not a motion: 1 entries \(at most 0 expected\)"):
        check_npz_size(bomb, what="motion", max_entries=0)
    (tmp_path / "text.npz").write_text("not a zip")
    check_npz_size(tmp_path / "text.npz", what="motion")  # the reader reports non-zips itself


def test_default_limit_is_the_machines_memory(tmp_path, monkeypatch):
    assert physical_memory_bytes() is None or physical_memory_bytes() > 2**28
    monkeypatch.setattr(nl, "physical_memory_bytes", lambda: 8 * 2**20)
    with pytest.raises(InputFileError, match=r"more than 8 MiB \(this machine's memory\)"):
        check_npz_size(_bomb(tmp_path / "b.npz"), what="motion")


def test_readers_check_before_inflating(tmp_path, monkeypatch):
    from lma_core.motion.amass import read_npz_dict
    from lma_core.skeleton import smpl_model

    bomb = _bomb(tmp_path / "clip.npz")
    monkeypatch.setattr(nl, "physical_memory_bytes", lambda: 8 * 2**20)
    with pytest.raises(InputFileError, match=r"clip\.npz: \.npz of arrays declares 64 MiB"):
        read_npz_dict(bomb)
    monkeypatch.setattr(smpl_model, "SMPL_MODEL_MAX_BYTES", 8 * 2**20)
    with pytest.raises(InputFileError, match=r"clip\.npz: SMPL model declares 64 MiB"):
        smpl_model._read_npz(bomb)
