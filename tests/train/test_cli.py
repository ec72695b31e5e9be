"""``lma train tracker`` from the command line: a run killed with SIGKILL mid-run resumes from its
last checkpoint; an existing run is not overwritten without --resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lma_core.train import checkpoint as ck
from tests.train.synthetic import write_library_npz

REPO = Path(__file__).resolve().parents[2]
LMA = [sys.executable, "-m", "lma_core.cli.main"]


def _preset(tmp: Path, lib: Path, total: int) -> Path:
    p = tmp / "tiny.toml"
    p.write_text(f"""
[ppo]
horizon = 8
epochs = 1
minibatch_size = 32
[net]
actor_hidden = [32]
critic_hidden = [32]
[env]
motion_lib = "{lib}"
num_envs = 4
physics_threads = 1
action_mode = "reference_residual"
holdout_clips = ["stand_1"]
[run]
total_env_steps = {total}
checkpoint_every_s = 0.5
eval_every = 0
eval_episodes = 1
""")
    return p


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_cli_tracker_sigkill_resume(tmp_path):
    lib = write_library_npz(tmp_path / "lib.npz")
    total = 4 * 8 * 400
    preset, out = _preset(tmp_path, lib, total), tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.Popen([*LMA, "train", "tracker", "--preset", str(preset), "--out", str(out)], cwd=REPO, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 200
        while time.time() < deadline and p.poll() is None:
            last = ck.latest_checkpoint(out)
            if last is not None and ck.load_meta(last)["env_steps"] >= 4 * 8 * 20:
                break
            time.sleep(0.2)
        else:
            pytest.fail("no checkpoint before the deadline (or the run ended)")
        os.kill(p.pid, signal.SIGKILL)
    finally:
        p.wait(10)
    at = ck.load_meta(ck.latest_checkpoint(out))["env_steps"]
    assert at < total
    again = subprocess.run([*LMA, "train", "tracker", "--preset", str(preset), "--out", str(out)], cwd=REPO, env=env,
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "--resume" in again.stderr
    done = subprocess.run([*LMA, "train", "tracker", "--preset", str(preset), "--out", str(out), "--resume",
                           "--set", f"run.total_env_steps={at + 4 * 8 * 10}"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=200)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"at {at:,} env steps" in done.stderr
    summary = json.loads(done.stdout)
    assert summary["env_steps"] == at + 4 * 8 * 10 and summary["kind"] == "tracker"
    assert (out / "final.json").is_file() and (out / "curves.png").is_file()
