"""Task metrics: hand-counted ball and episode statistics, corner targets, fixed targets in the
real table-tennis env, and the landing plot."""

from __future__ import annotations

import math
from types import SimpleNamespace

import torch

from lma_core.sim.events import REASON
from lma_core.train.task_eval import TaskStats, corner_targets, plot_landings, run_episodes

N = 3


def _info(hit=(), returned=(), land=None, relaunch=(), reason=None, unstable=()):
    """One step's info for 3 worlds; ``land`` maps world -> (x, y) of a landing."""
    b = lambda idx: torch.tensor([i in idx for i in range(N)])  # noqa: E731
    land_pos = torch.zeros(N, 3)
    landed = torch.zeros(N, 2, dtype=torch.bool)
    for w, xy in (land or {}).items():
        land_pos[w, :2] = torch.tensor(xy)
        landed[w, 1] = True
    ev = SimpleNamespace(hit=b(hit).unsqueeze(1), returned=b(returned).unsqueeze(1), landed=landed, land_pos=land_pos)
    r = torch.zeros(N, dtype=torch.long)
    for w, name in (reason or {}).items():
        r[w] = REASON[name]
    return {"events": ev, "unstable": b(unstable), "relaunch": b(relaunch), "reason": r,
            "reward_terms": {"task": torch.ones(N, 1)}}


def test_ball_and_episode_counts_by_hand():
    st = TaskStats(N)
    target = torch.tensor([[1.0, 0.0, 0.76]] * N)
    z = torch.zeros(N, dtype=torch.bool)
    t = lambda *idx: torch.tensor([i in idx for i in range(N)])  # noqa: E731
    rew = torch.full((N,), 0.5)
    # step 1: world 0 hits; world 2's machine launch fails (relaunch without a hit: not counted)
    st.update(_info(hit=(0,), relaunch=(2,)), rew, target, z, z)
    # step 2: world 0's ball lands in at (1.3, 0.4): returned, error 0.5 (3-4-5 triangle / 10);
    #         world 1 misses its ball: terminated
    st.update(_info(returned=(0,), land={0: (1.3, 0.4)}, reason={1: "missed"}), rew, target, t(1), z)
    # step 3: world 0 relaunches after the return (ball counted); world 2 falls
    st.update(_info(relaunch=(0,), reason={2: "fall"}), rew, target, t(2), z)
    # step 4: world 0 hits the new ball, it lands out at (2.0, 0.0) (error 1.0) and the episode ends
    st.update(_info(hit=(0,), land={0: (2.0, 0.0)}, reason={0: "out"}), rew, target, t(0), z)
    out = st.summary(dt=0.1)
    # balls: w0 returned, w1 missed, w2 fall, w0 out = 4 (the failed launch is left out)
    assert out["balls"] == 4 and out["hit_rate"] == 2 / 4 and out["return_rate"] == 1 / 4
    assert math.isclose(out["landing_error"], 0.5, rel_tol=1e-6)
    assert math.isclose(out["landing_error_any"], (0.5 + 1.0) / 2, rel_tol=1e-6)
    # episodes: w1 (2 steps), w2 (3 steps), w0 (4 steps); one fall; J = sum of r_g = length here
    assert out["episodes"] == 3 and math.isclose(out["fall_rate"], 1 / 3)
    assert math.isclose(out["J"], (2 + 3 + 4) / 3) and math.isclose(out["J_total"], 0.5 * (2 + 3 + 4) / 3)
    assert math.isclose(out["episode_length_s"], 0.1 * 3) and math.isclose(out["balls_per_episode"], 4 / 3)


def test_unstable_worlds_and_untouched_truncations_are_left_out():
    st = TaskStats(N)
    target = torch.zeros(N, 3)
    z = torch.zeros(N, dtype=torch.bool)
    all_ = torch.ones(N, dtype=torch.bool)
    # world 0 unstable (truncated), worlds 1-2 hit the time limit before touching the ball
    st.update(_info(unstable=(0,)), torch.zeros(N), target, z, all_)
    assert st.balls == 0 and st.episodes == 2
    assert "hit_rate" not in st.summary(1.0)


def test_corner_targets_are_the_target_box_corners():
    c = corner_targets((0.3, 1.2), (-0.6, 0.6))
    assert set(c.values()) == {(0.3, -0.6), (0.3, 0.6), (1.2, -0.6), (1.2, 0.6)}


def test_fixed_target_holds_for_every_ball_in_the_real_env(tmp_path):
    from lma_core.sim.vec_env import SportVecEnv

    env = SportVecEnv("table_tennis", 4, 1, mode="task", seed=3, num_threads=1)
    seen = []

    def still(s_t, s_g):
        seen.append(env.ball_target[:, 0, :2].clone())
        return torch.zeros(s_t.shape[0], 69)

    try:
        stats = run_episodes(env, still, episodes=6, max_steps=150, target_xy=(1.2, -0.6), keep_landings=True)
    finally:
        env.close()
    # a standing player misses: every ball counted, none hit; episodes restarted with new launches
    assert stats.episodes >= 6 and stats.balls >= stats.episodes and stats.hits == 0
    targets = torch.stack(seen)
    assert torch.allclose(targets, torch.tensor([1.2, -0.6]).expand_as(targets))
    png = plot_landings(SimpleNamespace(half_length=1.37, half_width=0.7625), {"deep_right": (1.2, -0.6)},
                        {"deep_right": torch.tensor([[1.0, -0.5], [1.1, -0.4]])}, tmp_path / "l.png")
    assert png.stat().st_size > 1000


def test_sport_overrides_change_the_evaluated_world(tmp_path):
    """``--sport-set``: the shipped latent policy evaluated against return-like balls only; a bad value is one line."""
    from pathlib import Path

    from typer.testing import CliRunner

    from lma_core.cli.main import app

    ckpt = Path(__file__).resolve().parents[2] / "presets" / "weights" / "task_latent_table_tennis_cpu.json"
    cli = CliRunner()
    out = tmp_path / "eval"
    res = cli.invoke(app, ["train", "task-eval", "--checkpoint", str(ckpt), "--episodes", "2", "--envs", "2",
                           "--max-s", "2", "--threads", "1", "--no-corners", "--out", str(out),
                           "--sport-set", "launch.return_share=1.0"])
    assert res.exit_code == 0, res.output
    import json

    doc = json.loads((out / "eval.json").read_text())
    assert doc["sport_overrides"] == ["launch.return_share=1.0"]
    bad = cli.invoke(app, ["train", "task-eval", "--checkpoint", str(ckpt), "--episodes", "1", "--envs", "1",
                           "--max-s", "1", "--threads", "1", "--no-corners", "--out", str(tmp_path / "bad"),
                           "--sport-set", "launch.return_share=1.5"])
    assert bad.exit_code == 2 and "return_share" in bad.output and "Traceback" not in bad.output
