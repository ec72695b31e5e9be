"""The shared runner: checkpoints, best/final exports, summary and curves; a run killed with
SIGKILL resumes from its newest checkpoint without duplicating log rows."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lma_core.errors import InputFileError
from lma_core.train import checkpoint as ck
from lma_core.train import runner
from lma_core.train.config import RunConfig
from lma_core.train.logging import read_rows
from tests.train.toy_trainer import ToyTrainer

REPO = Path(__file__).resolve().parents[2]


def test_run_writes_everything(tmp_path):
    s = runner.run(ToyTrainer(), RunConfig(total_env_steps=64 * 30, eval_every=10), tmp_path, best_key="eval/score",
                   curve_keys=("losses/value",))
    assert s["env_steps"] == 64 * 30 and s["updates"] == 30
    for name in ("metrics.csv", "summary.json", "curves.png", "final.json", "final.safetensors", "best.json"):
        assert (tmp_path / name).is_file(), name
    t, meta = ck.load_checkpoint(tmp_path / "final", expect_kind="toy")
    assert meta["env_steps"] == 64 * 30 and "actor.net.out.weight" in t and not any(k.startswith("optim.") for k in t)
    assert json.loads((tmp_path / "summary.json").read_text())["final_eval"]["eval/score"] <= 0


def test_resume_without_checkpoint_is_clear(tmp_path):
    with pytest.raises(InputFileError, match="no checkpoint"):
        runner.run(ToyTrainer(), RunConfig(total_env_steps=64), tmp_path, resume=True)


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_sigkill_then_resume(tmp_path):
    out = tmp_path / "run"
    total = 64 * 200
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.Popen([sys.executable, "-m", "tests.train.toy_trainer", str(out), str(total), "0.02", "fresh"],
                         cwd=REPO, env=env, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            last = ck.latest_checkpoint(out)
            if last is not None and ck.load_meta(last)["env_steps"] >= 64 * 40:
                break
            time.sleep(0.1)
        else:
            pytest.fail("the run never wrote a checkpoint")
        os.kill(p.pid, signal.SIGKILL)
    finally:
        p.wait(10)
    assert p.returncode == -signal.SIGKILL
    killed_at = ck.load_meta(ck.latest_checkpoint(out))["env_steps"]
    assert 0 < killed_at < total
    assert not (out / "summary.json").exists()
    q = subprocess.run([sys.executable, "-m", "tests.train.toy_trainer", str(out), str(total), "0", "resume"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=90)
    assert q.returncode == 0, q.stderr
    assert f"resumed from" in q.stderr and f"at {killed_at:,} env steps" in q.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] == total
    steps = [int(r["step"]) for r in read_rows(out / "metrics.csv") if r["name"] == "losses/policy"]
    assert steps == sorted(set(steps)), "rows after the checkpoint must not be duplicated"
    assert steps[-1] == total
