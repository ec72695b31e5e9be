"""Exports never leave a half-written file: a failure mid-export keeps the previous USD, Rally,
BVH and preview files byte for byte, and re-exporting to a USD file whose stage is open in this
process works (USD refuses CreateNew on an open layer; the export writes a fresh sibling)."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd

from lma_core.rally.format import Rally
from lma_core.rally.generate import generate_rally


@pytest.fixture(scope="module")
def rally():
    return generate_rally("table_tennis", seconds=1.0, seed=0, method="scripted")


def _only(folder, name):
    return sorted(p.name for p in folder.iterdir()) == [name]


def test_usd_export_over_an_open_stage(tmp_path, rally):
    p = rally.to_usd(tmp_path / "r.usd")
    open_stage = Usd.Stage.Open(str(p))
    assert open_stage.GetEndTimeCode() == 30
    rally.to_usd(p, fps=24)  # previously: "A layer already exists with identifier ..."
    fresh = Usd.Stage.Open(str(p))  # the registry still holds the open layer: re-read the file
    fresh.Reload()
    assert fresh.GetEndTimeCode() == 24 and _only(tmp_path, "r.usd")


def test_failed_usd_export_keeps_the_previous_file(tmp_path, rally, monkeypatch):
    import lma_core.export.usd as usd

    p = rally.to_usd(tmp_path / "r.usda")
    before = p.read_bytes()
    monkeypatch.setattr(usd, "build_ball", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("disk full")))
    with pytest.raises(RuntimeError, match="disk full"):
        rally.to_usd(p, fps=24)
    assert p.read_bytes() == before and _only(tmp_path, "r.usda")


def test_failed_rally_save_keeps_the_previous_file(tmp_path, rally, monkeypatch):
    p = rally.save(tmp_path / "r.npz")
    before = p.read_bytes()
    calls = {"n": 0}
    real = np.lib.format.write_array

    def fail_late(*a, **k):
        calls["n"] += 1
        if calls["n"] > 3:  # some entries are already in the zip
            raise OSError("killed")
        return real(*a, **k)

    monkeypatch.setattr(np.lib.format, "write_array", fail_late)
    with pytest.raises(OSError, match="killed"):
        rally.save(p)
    assert p.read_bytes() == before and _only(tmp_path, "r.npz")
    monkeypatch.undo()
    assert Rally.load(p).num_frames == rally.num_frames


def test_failed_bvh_and_preview_keep_the_previous_files(tmp_path, rally, monkeypatch):
    import lma_core.export.bvh as bvh

    paths = rally.to_bvh(tmp_path)
    before = [q.read_bytes() for q in paths]
    monkeypatch.setattr(bvh, "bvh_text", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("broken")))
    with pytest.raises(RuntimeError, match="broken"):
        rally.to_bvh(tmp_path)
    assert [q.read_bytes() for q in paths] == before
    monkeypatch.undo()

    png = rally.preview(tmp_path / "p" / "r.png")
    before = png.read_bytes()
    from matplotlib.figure import Figure

    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: open(a[0], "wb").write(b"half") and (_ for _ in ()).throw(OSError("killed")))
    with pytest.raises(OSError, match="killed"):
        rally.preview(png)
    assert png.read_bytes() == before and _only(png.parent, "r.png")
