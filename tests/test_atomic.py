"""Atomic writes: the target changes only when the writer succeeded; failures and kills leave the
previous file and no partial sibling; permissions follow the umask; the suffix is kept."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from lma_core.atomic import atomic_path, partial_name, write_bytes_atomic


def test_success_replaces_the_target_and_leaves_nothing_else(tmp_path):
    p = tmp_path / "sub" / "a.usd"
    write_bytes_atomic(p, b"old")
    with atomic_path(p) as tmp:
        assert tmp.parent == p.parent and tmp.suffix == ".usd" and tmp.name.startswith(".a.usd.")
        tmp.write_bytes(b"new")
        assert p.read_bytes() == b"old"  # not before the writer is done
    assert p.read_bytes() == b"new" and sorted(x.name for x in p.parent.iterdir()) == ["a.usd"]


def test_an_exception_keeps_the_old_file(tmp_path):
    p = tmp_path / "a.npz"
    p.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="writer broke"):
        with atomic_path(p) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("writer broke")
    assert p.read_bytes() == b"old" and sorted(x.name for x in tmp_path.iterdir()) == ["a.npz"]


def test_a_writer_that_wrote_nothing_is_an_error(tmp_path):
    p = tmp_path / "a.png"
    with pytest.raises(FileNotFoundError, match="a.png: the writer produced no file"):
        with atomic_path(p):
            pass
    assert not p.exists()


def test_a_killed_writer_leaves_the_old_file(tmp_path):
    p = tmp_path / "a.bvh"
    p.write_bytes(b"old")
    code = ("import os, sys\nfrom lma_core.atomic import atomic_path\n"
            f"with atomic_path({str(p)!r}) as t:\n    t.write_bytes(b'half')\n    os._exit(9)\n")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 9
    assert p.read_bytes() == b"old"  # a stale hidden sibling may remain; the target is intact


def test_permissions_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        p = write_bytes_atomic(tmp_path / "w.json", b"{}")
    finally:
        os.umask(old)
    assert p.stat().st_mode & 0o777 == 0o644


def test_partial_names_are_unique_hidden_siblings(tmp_path):
    a, b = partial_name(tmp_path / "r.usda"), partial_name(tmp_path / "r.usda")
    assert a != b and a.name.startswith(".r.usda.") and a.suffix == b.suffix == ".usda"
