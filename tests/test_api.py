"""The public Python API: what the README shows works, and the documented names exist."""

from __future__ import annotations

import numpy as np

import lma_core.api as api
from lma_core.rally.format import FAULT_KINDS


def test_api_exports_are_documented():
    for name in api.__all__:
        obj = getattr(api, name)
        assert obj.__doc__ or not callable(obj), name
    assert "generate_rally(" in api.__doc__ and "shot_plan=" in api.__doc__


def test_readme_example_runs(tmp_path):
    rally = api.generate_rally("table_tennis", seconds=1.0, seed=0)
    assert rally.summary()["duration_s"] == 1.0
    rally.save(tmp_path / "rally.npz")
    rally.to_usd(tmp_path / "rally.usd", fps=24)
    paths = rally.to_bvh(tmp_path / "bvh", fps=24)
    rally.preview(tmp_path / "rally.png")
    back = api.load_rally(tmp_path / "rally.npz")
    assert np.array_equal(back.local_quat, rally.local_quat)
    assert [p.name for p in paths] == ["player0.bvh", "player1.bvh"]
    assert "scripted" in api.player_methods()
    plan = api.parse_shots("0:0.9,0.4;1:-0.8,-0.5")
    assert list(plan.players) == [0, 1]


def test_fault_kinds_match_the_simulator():
    from lma_core.sim.events import REASONS

    assert FAULT_KINDS == tuple(r for r in REASONS if r != "none")


def test_readme_trained_players_example_runs(tmp_path):
    """The README's task_policy example, with random-weight checkpoints in the layout `lma train
    task` writes (tests/rally/task_ckpt.py) standing in for runs/task_*/best.json."""
    from pathlib import Path

    from tests.rally.task_ckpt import make_task_checkpoint

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert 'generate_rally("table_tennis", method="task_policy", seconds=10, seed=0,' in readme
    a = make_task_checkpoint(tmp_path / "task_a" / "best", seed=0)
    b = make_task_checkpoint(tmp_path / "task_b" / "best", seed=1)
    rally = api.generate_rally("table_tennis", method="task_policy", seconds=1, seed=0, checkpoints=[a, b])
    players = rally.summary()["players"]
    assert players[0].startswith("task_policy [best.json sha256 ") and players[0] != players[1]
    assert len(rally.meta["players"][0]["checkpoint_sha256"]) == 64 and rally.meta["players"][0]["tensors_sha256"]
    rally.to_usd(tmp_path / "trained.usd")
    assert "task_policy" in api.player_methods()
