"""``--backend`` / ``--device`` of the trainers: precedence (flag, resumed run, preset), clean errors
for impossible requests, and that the choice reaches the physics and is recorded in config.json,
every checkpoint (``config.run`` and ``placements``) and the summary.

Everything here runs on the MuJoCo backend on the CPU; ``test_cli_trainers_on_warp_cpu`` (slow)
runs one tiny tracker, prior and task iteration on Warp's CPU device.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from lma_core.cli.main import app
from lma_core.config.loader import from_dict
from lma_core.errors import ConfigError
from lma_core.train import checkpoint as ck
from lma_core.train.config import TrackerConfig
from lma_core.train.placement import apply_placement, check_placement, placement_history, saved_placement
from tests.train.synthetic import write_library_npz

pytest.importorskip("mujoco")


@pytest.fixture
def no_cuda(monkeypatch):
    """This machine has no CUDA, whatever it really has (so the tests mean the same on a GPU box)."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)


def _cfg(**run) -> TrackerConfig:
    return from_dict(TrackerConfig, {"run": run})


# ---- precedence and validation -----------------------------------------------------------------

def test_flags_override_the_preset_on_a_fresh_run():
    cfg = apply_placement(_cfg(), None, None)
    assert (cfg.run.backend, cfg.run.device) == ("mujoco", "cpu")
    warned = []
    cfg = apply_placement(_cfg(), "warp", "cpu", warn=warned.append)
    assert (cfg.run.backend, cfg.run.device) == ("warp", "cpu") and warned == []


def test_resume_keeps_the_runs_placement_unless_a_flag_switches_it(no_cuda):
    saved = {"backend": "mujoco", "device": "cuda:0"}
    # no flag: the run's own placement is reused, so a GPU run cannot silently continue on the CPU
    with pytest.raises(ConfigError, match="CUDA"):
        apply_placement(_cfg(), None, None, saved=saved)
    warned = []
    cfg = apply_placement(_cfg(), None, "cpu", saved=saved, warn=warned.append)
    assert cfg.run.device == "cpu" and cfg.run.backend == "mujoco"
    assert len(warned) == 1 and "--device cuda:0 on --device cpu" in warned[0]
    # the preset says warp but the run was trained on mujoco: without a flag the run wins
    cfg = apply_placement(_cfg(backend="warp"), None, None, saved={"backend": "mujoco", "device": "cpu"},
                          warn=warned.append)
    assert cfg.run.backend == "mujoco" and len(warned) == 1


def test_set_override_counts_as_a_flag():
    warned = []
    cfg = apply_placement(_cfg(backend="warp"), None, None, overrides=["run.backend=warp"],
                          saved={"backend": "mujoco", "device": "cpu"}, warn=warned.append)
    assert cfg.run.backend == "warp" and "--backend mujoco on --backend warp" in warned[0]


def test_impossible_requests_are_config_errors(no_cuda, monkeypatch):
    with pytest.raises(ConfigError, match="sees no CUDA GPU"):
        check_placement("mujoco", "cuda")
    with pytest.raises(ConfigError, match="sees no CUDA GPU"):
        check_placement("warp", "cuda:1")
    with pytest.raises(ConfigError, match="expected one of mujoco, warp"):
        check_placement("physx", "cpu")
    with pytest.raises(ConfigError, match="cpu, cuda or cuda:<index>"):
        check_placement("mujoco", "tpu")
    monkeypatch.setitem(sys.modules, "lma_core.sim.backend_warp", None)  # as if mujoco-warp were not installed
    with pytest.raises(ConfigError, match="needs mujoco-warp and warp-lang"):
        check_placement("warp", "cpu")
    assert check_placement("mujoco", "cpu") == "cpu"


def test_placement_history():
    assert placement_history(None, None, 0, "mujoco", "cpu") == [{"from_env_steps": 0, "backend": "mujoco", "device": "cpu"}]
    # a checkpoint from before the flags: one entry from its config's defaults, then the switch
    h = placement_history(None, {"run": {"seed": 0}}, 1000, "warp", "cuda:0")
    assert h == [{"from_env_steps": 0, "backend": "mujoco", "device": "cpu"},
                 {"from_env_steps": 1000, "backend": "warp", "device": "cuda:0"}]
    assert placement_history(h, None, 5000, "warp", "cuda:0") == h  # unchanged placement: no new entry


def test_saved_placement_of_a_run_older_than_the_flags(tmp_path):
    assert saved_placement(tmp_path) is None
    (tmp_path / "config.json").write_text(json.dumps({"run": {"seed": 0}}))
    assert saved_placement(tmp_path) == {"backend": "mujoco", "device": "cpu"}


# ---- through the command line ------------------------------------------------------------------

def _tracker_preset(tmp: Path, total: int) -> Path:
    lib = write_library_npz(tmp / "lib.npz")
    p = tmp / "tiny_tracker.toml"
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
max_episode_s = 1.0
holdout_clips = ["stand_1"]
[run]
total_env_steps = {total}
checkpoint_every_s = 1e9
eval_every = 0
eval_episodes = 1
""")
    return p


def _prior_preset(tmp: Path, total: int) -> Path:
    p = tmp / "tiny_prior.toml"
    p.write_text(f"""
[distill]
horizon = 8
epochs = 1
minibatch_size = 16
eval_prior_s = 0.2
[vae]
encoder_hidden = [16]
decoder_hidden = [16]
prior_hidden = [16]
[env]
motion_lib = "{tmp / 'lib.npz'}"
num_envs = 4
physics_threads = 1
max_episode_s = 1.0
holdout_clips = ["stand_1"]
[run]
total_env_steps = {total}
checkpoint_every_s = 1e9
eval_every = 0
eval_episodes = 1
""")
    return p


def _invoke(*args: str):
    res = CliRunner().invoke(app, list(args))
    torch.set_num_threads(1)  # the trainers set it; keep the rest of the session as it was
    return res


def _placements(run: Path) -> list[dict]:
    return ck.load_meta(ck.latest_checkpoint(run))["placements"]


@pytest.mark.parametrize("cmd", [["tracker"], ["prior", "--tracker", "nowhere.json"],
                                 ["task", "--random-prior", "prior_cpu"]])
def test_cli_device_cuda_without_cuda_is_one_clean_line(tmp_path, no_cuda, cmd):
    res = _invoke("train", *cmd, "--out", str(tmp_path / "run"), "--device", "cuda")
    assert res.exit_code == 2, res.output
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: --device") and "no CUDA GPU" in lines[0], res.output
    assert "Traceback" not in res.output and not (tmp_path / "run" / "ckpt").exists()


def test_cli_help_lists_the_flags():
    for cmd in ("tracker", "prior", "task", "task-eval", "speed", "task-speed"):
        out = CliRunner().invoke(app, ["train", cmd, "--help"]).output
        assert "--backend" in out and "--device" in out, cmd


def test_cli_tracker_and_prior_record_and_resume_their_placement(tmp_path, no_cuda):
    run, steps = tmp_path / "tracker", 4 * 8 * 2
    tracker = _tracker_preset(tmp_path, steps)
    res = _invoke("train", "tracker", "--preset", str(tracker), "--out", str(run), "--backend", "mujoco", "--device", "cpu")
    assert res.exit_code == 0, res.output
    cfg = json.loads((run / "config.json").read_text())["run"]
    assert (cfg["backend"], cfg["device"]) == ("mujoco", "cpu")
    first = {"from_env_steps": 0, "backend": "mujoco", "device": "cpu"}
    assert _placements(run) == [first] and ck.load_meta(run / "final.json")["placements"] == [first]
    assert ck.load_meta(ck.latest_checkpoint(run))["config"]["run"]["backend"] == "mujoco"

    # pretend the run so far was trained on a GPU: a plain --resume must then ask for that GPU ...
    last = ck.latest_checkpoint(run)
    meta = json.loads(last.read_text())
    meta["config"]["run"]["device"] = "cuda:0"
    meta["placements"] = [{**first, "device": "cuda:0"}]
    last.write_text(json.dumps(meta))
    more = ["--set", f"run.total_env_steps={2 * steps}"]
    res = _invoke("train", "tracker", "--preset", str(tracker), "--out", str(run), "--resume", *more)
    assert res.exit_code == 2 and "'cuda:0' asked for" in res.output, res.output
    # ... and --device cpu moves it to the CPU, with a warning and a new placements entry
    res = _invoke("train", "tracker", "--preset", str(tracker), "--out", str(run), "--resume", "--device", "cpu", *more)
    assert res.exit_code == 0, res.output
    assert "trained with --device cuda:0 on --device cpu" in res.output
    assert _placements(run) == [{**first, "device": "cuda:0"}, {"from_env_steps": steps, "backend": "mujoco", "device": "cpu"}]
    assert json.loads((run / "config.json").read_text())["run"]["device"] == "cpu"

    prior_run = tmp_path / "prior"
    res = _invoke("train", "prior", "--tracker", str(run / "final.json"), "--preset", str(_prior_preset(tmp_path, 32)),
                  "--out", str(prior_run), "--backend", "mujoco", "--device", "cpu")
    assert res.exit_code == 0, res.output
    assert _placements(prior_run) == [first]
    assert json.loads((prior_run / "summary.json").read_text())["placements"] == [first]


def test_trainers_build_their_envs_on_the_run_backend(tmp_path):
    """The run's backend and device reach the physics (MuJoCo C here) and the PPO device."""
    from lma_core.sim.backend_mujoco import MujocoBackend
    from lma_core.train.tracker import TrackerTrainer
    from tests.train.synthetic import SyntheticLibrary

    cfg = from_dict(TrackerConfig, {"net": {"actor_hidden": [16], "critic_hidden": [16]},
                                    "ppo": {"horizon": 4, "epochs": 1, "minibatch_size": 8},
                                    "env": {"num_envs": 2, "physics_threads": 1},
                                    "run": {"backend": "mujoco", "device": "cpu"}})
    tr = TrackerTrainer(cfg, library=SyntheticLibrary(("wave",), 1.0))
    torch.set_num_threads(1)
    assert isinstance(tr.env.backend, MujocoBackend) and tr.env.device == torch.device("cpu")
    assert tr.ppo.device == torch.device("cpu") and next(tr.ppo.actor.parameters()).device == torch.device("cpu")
    assert tr.iteration()["charts/reward"] > 0


@pytest.mark.slow
def test_cli_trainers_on_warp_cpu(tmp_path):
    """One tiny tracker, prior and task run each with ``--backend warp --device cpu`` (Warp's CPU
    device: kernels compile on first use, ~40-80 s; then ~12 s per scene)."""
    pytest.importorskip("mujoco_warp")
    warp = {"from_env_steps": 0, "backend": "warp", "device": "cpu"}
    run = tmp_path / "tracker"
    res = _invoke("train", "tracker", "--preset", str(_tracker_preset(tmp_path, 32)), "--out", str(run),
                  "--backend", "warp", "--device", "cpu")
    assert res.exit_code == 0, res.output
    assert _placements(run) == [warp] and "on warp/cpu" in res.output
    assert json.loads((run / "summary.json").read_text())["env_steps"] == 32

    prior_run = tmp_path / "prior"
    res = _invoke("train", "prior", "--tracker", str(run / "final.json"), "--preset", str(_prior_preset(tmp_path, 32)),
                  "--out", str(prior_run), "--backend", "warp", "--device", "cpu")
    assert res.exit_code == 0, res.output
    assert _placements(prior_run) == [warp]

    task_run = tmp_path / "task"
    res = _invoke("train", "task", "--sport", "table_tennis", "--random-prior", "prior_cpu", "--out", str(task_run),
                  "--backend", "warp", "--device", "cpu",
                  "--set", "env.num_envs=2", "--set", "env.eval_envs=2", "--set", "env.eval_max_s=0.5",
                  "--set", "ppo.horizon=4", "--set", "ppo.epochs=1", "--set", "ppo.minibatch_size=8",
                  "--set", "run.total_env_steps=8", "--set", "run.eval_every=0", "--set", "run.eval_episodes=1",
                  "--set", "env.physics_threads=1", "--set", "amp.enabled=false")
    assert res.exit_code == 0, res.output
    assert _placements(task_run) == [warp]
    assert json.loads((task_run / "summary.json").read_text())["env_steps"] == 8
    res = _invoke("train", "task-eval", "--checkpoint", str(task_run / "final.json"), "--episodes", "1", "--envs", "2",
                  "--max-s", "0.5", "--threads", "1", "--no-corners", "--backend", "warp", "--device", "cpu")
    assert res.exit_code == 0, res.output
    doc = json.loads((task_run / "eval" / "eval.json").read_text())
    assert (doc["backend"], doc["device"]) == ("warp", "cpu")
