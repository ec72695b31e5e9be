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
        rally = generate_rally("table_tennis", seconds=1.0, seed=2)
    out = physics_ceiling(calls, repeats=1)
    assert out["replay_identical"]
    assert out["physics_calls"] == 2 * (rally.num_frames - 1) + 2  # a racket write and a step per frame, reset + launch
    assert 0 < out["mujoco_s"] <= out["physics_ceiling_s"]


@pytest.mark.slow
def test_bench_document():
    out = run_bench(seconds=0.5, repeats=1)
    assert out["scripted"]["identical"] and out["scripted"]["replay_identical"]
    assert [n["size"] for n in out["networks"]] == ["cpu", "paper"]
    for case in [out["scripted"], *out["networks"]]:
        assert case["identical"] and case["generate_s"] > case["physics_ceiling_s"] > 0
        assert case["real_time_factor"] == pytest.approx(0.5 / case["generate_s"], rel=0.02)
    assert out["export"]["usd_30fps_s"] > 0 and out["export"]["bvh_s"] > 0
