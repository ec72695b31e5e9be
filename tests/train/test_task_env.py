"""The latent task env on the real MuJoCo sport env, and (slow) the ``lma train task`` command end
to end on a random-weight prior: train, resume, evaluate."""

from __future__ import annotations

import json

import pytest
import torch

from lma_core.train.config import VAEConfig
from lma_core.train.task import LatentTaskEnv, load_frozen_prior, save_random_prior


def test_latent_env_on_real_table_tennis(tmp_path):
    from lma_core.sim.vec_env import SportVecEnv

    path = save_random_prior(tmp_path / "prior", VAEConfig(encoder_hidden=(32,), decoder_hidden=(64, 32),
                                                           prior_hidden=(32,)))
    prior, meta = load_frozen_prior(path)
    assert meta["random_weights"] is True
    sport = SportVecEnv("table_tennis", 3, 1, mode="task", seed=0, num_threads=1)
    env = LatentTaskEnv(sport, prior)
    try:
        obs = env.reset()
        assert obs.shape == (3, 373) and env.act_dim == 32 and torch.isfinite(obs).all()
        sent = {}
        step = sport.step
        sport.step = lambda a: (sent.__setitem__("a", a.clone()), step(a))[1]
        s = obs[:, :358]
        nxt, r, term, trunc, info = env.step(torch.zeros(3, 32))
        torch.testing.assert_close(sent["a"][:, 0], prior.decode(s, prior.prior_mean(s)))
        assert nxt.shape == (3, 373) and r.shape == (3,) and "reward_task" in info["log"]
        for _ in range(40):  # a standing humanoid misses the tossed first ball within ~1.3 s
            env.step(torch.zeros(3, 32))
        assert env.stats.episodes >= 3 and env.stats.balls >= 3 and env.stats.hits == 0
    finally:
        sport.close()


@pytest.mark.slow
def test_cli_train_resume_and_evaluate(tmp_path):
    from typer.testing import CliRunner

    from lma_core.cli.main import app

    out = tmp_path / "run"
    common = ["train", "task", "--sport", "table_tennis", "--random-prior", "prior_cpu", "--out", str(out),
              "--set", "env.num_envs=8", "--set", "run.eval_every=1", "--set", "env.eval_envs=4",
              "--set", "run.eval_episodes=4", "--set", "env.eval_max_s=3", "--set", "ppo.horizon=16"]
    cli = CliRunner()
    res = cli.invoke(app, [*common, "--set", "run.total_env_steps=256"])
    assert res.exit_code == 0, res.output
    again = cli.invoke(app, [*common, "--set", "run.total_env_steps=256"])
    assert again.exit_code == 2 and "--resume" in again.output  # refuses to overwrite a run
    res = cli.invoke(app, [*common, "--resume", "--set", "run.total_env_steps=384"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] == 384 and summary["updates"] == 3
    assert {"eval/hit_rate", "eval/return_rate", "eval/fall_rate", "eval/J"} <= set(summary["final_eval"])
    res = cli.invoke(app, ["train", "task-eval", "--checkpoint", str(out / "final.json"), "--episodes", "4",
                           "--envs", "4", "--max-s", "3", "--threads", "1"])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "eval" / "eval.json").read_text())
    assert set(doc["fixed_targets"]) == {"short_right", "short_left", "deep_right", "deep_left"}
    assert doc["prior_random_weights"] is True
    assert (out / "eval" / "landings.png").is_file() and (out / "eval" / "curves.png").is_file()
    bad = cli.invoke(app, ["train", "task", "--sport", "tennis", "--preset", "task_table_tennis_cpu",
                           "--random-prior", "prior_cpu", "--out", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "--sport tennis" in bad.output


@pytest.mark.slow
def test_tennis_with_amp_on_the_real_env(tmp_path):
    from tests.train.test_amp import _glide_library

    from lma_core.train.amp import AMPConfig
    from lma_core.train.config import PPOConfig, RunConfig
    from lma_core.train.task import TaskConfig, TaskEnvConfig, TaskNetConfig, TaskTrainer

    lib_path = tmp_path / "lib.npz"
    _glide_library(tmp_path)  # writes tmp_path / "lib.npz"
    prior = save_random_prior(tmp_path / "prior", VAEConfig(encoder_hidden=(32,), decoder_hidden=(64, 32),
                                                            prior_hidden=(32,)))
    cfg = TaskConfig(prior=str(prior), ppo=PPOConfig(init_log_std=-1.0, clip_actions=0.0, horizon=8, minibatch_size=64),
                     run=RunConfig(torch_threads=1, eval_episodes=2),
                     env=TaskEnvConfig(sport="tennis", num_envs=8, physics_threads=1, eval_envs=2, eval_max_s=2.0),
                     net=TaskNetConfig(actor_hidden=(32,), critic_hidden=(32,)),
                     amp=AMPConfig(enabled=True, motion_lib=str(lib_path), clips=("002_07",), hidden=(32,),
                                   minibatch_size=32, real_bank_size=256))
    tr = TaskTrainer(cfg)
    try:
        m = tr.iteration()
        assert {"losses/amp_total", "charts/reward_amp", "charts/reward_task"} <= set(m)
        assert 0.0 <= m["charts/reward_amp"] <= 1.0
        assert tr.meta()["amp"]["clips"] == ["cc_rig/002_07"]
        assert "eval/J" in tr.evaluate()
    finally:
        tr.env.env.close()
