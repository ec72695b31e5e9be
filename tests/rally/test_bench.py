"""``lma bench rally``'s pieces: functional networks, the physics-only replay, the JSON document."""

from __future__ import annotations

import pytest
import torch

from lma_core.models.mlp import MLP
from lma_core.rally.bench import _recording, functional, physics_ceiling, run_bench
from lma_core.rally.generate import generate_rally


@pytest.mark.parametrize("activation", ["silu", "relu", "elu", "tanh"])
def test_functional_network_is_the_module_bit_for_bit(activation):
    torch.manual_seed(0)
    net = MLP(40, (64, 32), 7, activation=activation)
    x = torch.randn(2, 40)
    with torch.inference_mode():
        assert torch.equal(functional(net)(x), net(x))


def test_physics_replay_reproduces_the_rally():
    with _recording() as calls:
        rally = generate_rally("table_tennis", seconds=1.0, seed=2, method="scripted")
    out = physics_ceiling(calls, repeats=1)
    assert out["replay_identical"]
    assert out["physics_calls"] == 2 * (rally.num_frames - 1) + 2  # a racket write and a step per frame, reset + launch
    assert 0 < out["mujoco_s"] <= out["physics_ceiling_s"]


def test_random_task_policy_for_timing_is_a_loadable_checkpoint(tmp_path):
    """The bench's random-weight task policy goes through the real loader and plays."""
    from lma_core.config.loader import PRESETS_DIR
    from lma_core.rally.bench import write_random_task_policy
    from lma_core.rally.players import load_player
    from lma_core.sim.sport import load_sport

    ck = write_random_task_policy(tmp_path / "t", "table_tennis", PRESETS_DIR / "weights" / "prior_cpu.json", (64,))
    p = load_player("task_policy", preset=load_sport("table_tennis"), seat=0, checkpoint=ck)
    assert p.info["random_weights"] and p.policy.actor.net.hidden == (64,)
    obs = {"s_t": torch.randn(2, 358), "s_g": torch.randn(2, 15), "s_mi": torch.randn(2, 6)}
    assert p.act(obs).shape == (2, 69)


@pytest.mark.slow
def test_bench_document():
    out = run_bench(seconds=0.5, repeats=1)
    assert out["scripted"]["identical"] and out["scripted"]["replay_identical"]
    assert [n["size"] for n in out["networks"]] == ["cpu", "paper"]
    cases = [out["scripted"], out["task_policy_random_cpu"], *out["networks"]]
    cases += [c for c in out["task_policy_shipped"].values() if "skipped" not in c]
    for case in cases:
        # no timing order asserted (generation vs its physics replay): on a loaded machine a 0.5 s
        # case's margin is noise; benchmarks report timings, tests check structure
        assert case["identical"] and case["generate_s"] > 0 and case["physics_ceiling_s"] > 0
        assert case["real_time_factor"] == pytest.approx(0.5 / case["generate_s"], rel=0.02)
        assert case["target_s"] == pytest.approx(0.5 / 20)
    assert out["task_policy_random_cpu"]["players"][0].startswith("task_policy [task_random.json")
    for sport, case in out["task_policy_shipped"].items():
        assert ("skipped" in case) != (case.get("weights") == "shipped (trained)"), sport
    assert out["export"]["usd_30fps_s"] > 0 and out["export"]["bvh_s"] > 0
