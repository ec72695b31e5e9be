"""The on-disk cache of qualifying-rally verdicts: round trip, keys that change with what the
verdict depends on, and files it must shrug off (corrupt, foreign, unwritable folder, turned off)."""

from __future__ import annotations

import json
import logging

import pytest

from lma_core.rally import verdict_cache as vc


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LMA_CACHE_DIR", str(tmp_path / "c"))
    return tmp_path / "c" / vc.FILE_NAME


def test_round_trip_and_absent_keys(cache):
    k = vc.verdict_key({"method": "task_policy", "checkpoints_sha256": ["aa"]})
    assert vc.lookup(k) is None and not cache.exists()
    vc.store(k, False, "longest rally 1 hits")
    assert vc.lookup(k) == (False, "longest rally 1 hits")
    vc.store(vc.verdict_key({"other": 1}), True, "ok")
    assert vc.lookup(k) == (False, "longest rally 1 hits")  # a second entry keeps the first
    doc = json.loads(cache.read_text())
    assert doc["format"] == vc.FORMAT and len(doc["verdicts"]) == 2


def test_key_depends_on_inputs_and_code(monkeypatch):
    a = vc.verdict_key({"checkpoints_sha256": ["aa"], "sport": {"x": 1}})
    assert a == vc.verdict_key({"sport": {"x": 1}, "checkpoints_sha256": ["aa"]})  # order-free
    assert a != vc.verdict_key({"checkpoints_sha256": ["ab"], "sport": {"x": 1}})
    assert a != vc.verdict_key({"checkpoints_sha256": ["aa"], "sport": {"x": 2}})
    monkeypatch.setattr(vc, "code_fingerprint", lambda: "edited sources")
    assert a != vc.verdict_key({"checkpoints_sha256": ["aa"], "sport": {"x": 1}})


def test_code_fingerprint_covers_the_simulation_sources():
    assert len(vc.code_fingerprint()) == 64


@pytest.mark.parametrize("text", ["{not json", '{"format": "something-else/1", "verdicts": {}}', "[1, 2]",
                                  '{"format": "lma-qualify-verdicts/1", "verdicts": {"K": {"ok": "yes"}}}'])
def test_bad_files_are_ignored_then_replaced(cache, text, caplog):
    cache.parent.mkdir(parents=True)
    cache.write_text(text)
    with caplog.at_level(logging.WARNING, logger="lma_core.rally.verdict_cache"):
        assert vc.lookup("K") is None
    vc.store("K", True, "fine")
    assert vc.lookup("K") == (True, "fine")


def test_off_and_unwritable(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("LMA_CACHE_DIR", "none")
    assert vc.cache_dir() is None
    vc.store("K", True, "x")
    assert vc.lookup("K") is None
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("LMA_CACHE_DIR", str(blocker / "sub"))  # a file where the folder should be
    with caplog.at_level(logging.WARNING, logger="lma_core.rally.verdict_cache"):
        vc.store("K", True, "x")  # logged, not raised
    assert "could not write the verdict cache" in caplog.text


def test_default_location_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv("LMA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert vc.cache_dir() == tmp_path / "lma"


def test_old_entries_are_dropped(cache, monkeypatch):
    monkeypatch.setattr(vc, "MAX_ENTRIES", 3)
    for i in range(5):
        vc.store(f"K{i}", True, str(i))
    assert [vc.lookup(f"K{i}") is not None for i in range(5)] == [False, False, True, True, True]
