"""The Rally file: exact round trip, stable bytes, and clear errors for foreign/old/newer/corrupt files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lma_core.errors import InputFileError
from lma_core.rally.format import FORMAT_VERSION, Rally
from tests.rally.synthetic import make_rally


def _raw(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _rewrite(src, dst, **changes):
    data = _raw(src)
    meta = json.loads(data["meta"].tobytes())
    for k, v in changes.pop("meta", {}).items():
        meta[k] = v
    data["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    for k, v in changes.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    np.savez(dst, **data)
    return dst


def test_round_trip_is_exact(tmp_path):
    r = make_rally()
    back = Rally.load(r.save(tmp_path / "r.npz"))
    for name, arr in r.arrays().items():
        got = back.arrays()[name]
        assert got.dtype == arr.dtype or arr.dtype.kind == got.dtype.kind, name
        np.testing.assert_array_equal(got, arr, err_msg=name)
    assert back.meta == {**r.meta, "format": "lma.rally", "version": FORMAT_VERSION}
    assert back.num_frames == 40 and back.num_players == 2 and back.duration == pytest.approx(39 / 30)


def test_same_rally_same_bytes(tmp_path):
    a = make_rally().save(tmp_path / "a.npz").read_bytes()
    b = make_rally().save(tmp_path / "b.npz").read_bytes()
    assert a == b


def test_loads_without_pickle_in_plain_numpy(tmp_path):
    path = make_rally().save(tmp_path / "r.npz")
    data = _raw(path)  # allow_pickle=False: a consumer without lma can read every entry
    assert data["local_quat"].shape == (40, 2, 24, 4)
    assert json.loads(data["meta"].tobytes())["format"] == "lma.rally"


def test_newer_version_is_refused(tmp_path):
    good = make_rally().save(tmp_path / "r.npz")
    bad = _rewrite(good, tmp_path / "new.npz", meta={"version": FORMAT_VERSION + 1})
    with pytest.raises(InputFileError, match=r"new\.npz: Rally format version 2 is newer.*upgrade"):
        Rally.load(bad)


def test_old_version_is_refused(tmp_path):
    good = make_rally().save(tmp_path / "r.npz")
    bad = _rewrite(good, tmp_path / "old.npz", meta={"version": 0})
    with pytest.raises(InputFileError, match=r"old\.npz: Rally format version 0 is too old.*regenerate"):
        Rally.load(bad)


def test_foreign_files_are_refused(tmp_path):
    np.savez(tmp_path / "motion.npz", poses=np.zeros((3, 72)), trans=np.zeros((3, 3)))
    with pytest.raises(InputFileError, match=r"motion\.npz: not a Rally file: no 'meta' entry \(entries: poses, trans\)"):
        Rally.load(tmp_path / "motion.npz")
    good = make_rally().save(tmp_path / "r.npz")
    with pytest.raises(InputFileError, match=r"meta.format is 'amass'"):
        Rally.load(_rewrite(good, tmp_path / "f.npz", meta={"format": "amass"}))
    (tmp_path / "t.npz").write_text("hello")
    with pytest.raises(InputFileError, match=r"t\.npz: not a Rally file: not an \.npz"):
        Rally.load(tmp_path / "t.npz")
    with pytest.raises(InputFileError, match=r"no such Rally file"):
        Rally.load(tmp_path / "missing.npz")


def test_pickled_entries_are_refused(tmp_path):
    good = make_rally().save(tmp_path / "r.npz")
    bad = _rewrite(good, tmp_path / "p.npz", event_kind=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(InputFileError, match=r"p\.npz: .*pickle"):
        Rally.load(bad)


def test_zip_bombs_and_entry_floods_are_refused_unread(tmp_path, monkeypatch):
    import zipfile

    import lma_core.rally.format as fmt

    good = make_rally().save(tmp_path / "r.npz")
    monkeypatch.setattr(fmt, "MAX_UNCOMPRESSED_BYTES", 1000)  # what a bomb declares, scaled down
    with pytest.raises(InputFileError, match=r"r\.npz: Rally file declares \d+ MiB uncompressed, more than 0 MiB: refusing to inflate it"):
        Rally.load(good)
    monkeypatch.undo()
    flood = tmp_path / "flood.npz"
    with zipfile.ZipFile(flood, "w") as zf:
        for i in range(fmt.MAX_ENTRIES + 1):
            zf.writestr(f"e{i}.npy", b"")
    with pytest.raises(InputFileError, match=r"flood\.npz: not a Rally file: 257 entries \(at most 256 expected\)"):
        Rally.load(flood)


def test_missing_and_inconsistent_entries(tmp_path):
    good = make_rally().save(tmp_path / "r.npz")
    with pytest.raises(InputFileError, match=r"lacks the entry 'ball_pos'"):
        Rally.load(_rewrite(good, tmp_path / "m.npz", ball_pos=None))
    with pytest.raises(InputFileError, match=r"s\.npz: inconsistent Rally: ball_pos must have shape \(40, 3\), found \(39, 3\)"):
        Rally.load(_rewrite(good, tmp_path / "s.npz", ball_pos=np.zeros((39, 3))))
    with pytest.raises(InputFileError, match=r"event frames must lie in \[0, 40\)"):
        Rally.load(_rewrite(good, tmp_path / "e.npz", event_frame=np.array([0, 1, 2, 99])))


def test_summary_counts_events_and_landing_errors():
    s = make_rally().summary()
    # synthetic events: hit P0, bounce, hit P1, out by P1 -> P0 scores the only point
    assert (s["hits"], s["bounces"], s["hits_per_player"]) == (2, 1, [1, 1])
    assert s["faults"][0]["kind"] == "out" and s["points"] == [1, 0] and s["winner"] == 0
    assert s["rally_lengths"] == [2]
    # shot 0 aimed at (0.8, 0.2), landed at (0.75, 0.25): error sqrt(0.05^2 + 0.05^2) = 0.0707
    assert s["shots"][0]["error_m"] == pytest.approx(0.0707, abs=1e-4)
    assert s["shots"][1]["error_m"] is None and s["shots_landed"] == 1
    assert s["mean_landing_error_m"] == pytest.approx(0.0707, abs=1e-4)
    json.dumps(s)  # plain data
