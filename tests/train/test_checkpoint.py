"""Checkpoints: round trip (weights, optimiser, normalisers, RNG), atomic pointer, and clear
errors for corrupt, mismatched and foreign files (including a real torch.save pickle)."""

from __future__ import annotations

import json

import pytest
import torch

from lma_core.errors import InputFileError
from lma_core.models.policy import Critic, GaussianActor
from lma_core.train import checkpoint as ck
from lma_core.train.config import PPOConfig
from lma_core.train.ppo import PPO


def _ppo(seed: int) -> PPO:
    torch.manual_seed(seed)
    return PPO(PPOConfig(lr=1e-3), GaussianActor(4, 2, (8,)), Critic(4, (8,)), 4, 2)


def _train_a_bit(p: PPO) -> None:
    p.obs_norm.update(torch.randn(50, 4) * 3 + 1)
    loss = p.actor(torch.randn(7, 4)).square().mean() + p.critic(torch.randn(7, 4)).square().mean()
    loss.backward()
    p.optimizer.step()


def test_round_trip_restores_everything(tmp_path):
    a = _ppo(0)
    _train_a_bit(a)
    a.optimizer.param_groups[0]["lr"] = 4.5e-4  # as an adaptive schedule would leave it
    tensors = {**a.state_tensors(), **ck.optimizer_tensors(a.optimizer), **ck.rng_tensors()}
    ck.save_checkpoint(tmp_path / "c", tensors, {"kind": "test", "arch": {"hidden": [8]}, "env_steps": 5})
    expected_draw = torch.rand(3)
    b = _ppo(1)
    t, meta = ck.load_checkpoint(tmp_path / "c.json", expect_kind="test")
    b.load_state_tensors(t)
    ck.load_optimizer_tensors(b.optimizer, t)
    ck.load_rng_tensors(t)
    assert torch.equal(torch.rand(3), expected_draw)
    assert meta["env_steps"] == 5 and meta["arch"] == {"hidden": [8]}
    for k, v in a.state_tensors().items():
        assert torch.equal(v, b.state_tensors()[k]), k
    assert b.optimizer.param_groups[0]["lr"] == 4.5e-4
    sa, sb = a.optimizer.state_dict()["state"], b.optimizer.state_dict()["state"]
    assert sa.keys() == sb.keys()
    for i in sa:
        for k in sa[i]:
            assert torch.equal(torch.as_tensor(sa[i][k]), torch.as_tensor(sb[i][k]))
    x = torch.randn(3, 4)
    assert torch.equal(a.actor(a.normalize(x)), b.actor(b.normalize(x)))


def test_periodic_keeps_newest_and_pointer(tmp_path):
    for step in (10, 20, 30):
        ck.save_periodic(tmp_path, step, {"w": torch.full((2,), float(step))}, {"kind": "k"}, keep=2)
    names = sorted(p.name for p in (tmp_path / "ckpt").glob("step_*"))
    assert names == ["step_000000000020.json", "step_000000000020.safetensors",
                     "step_000000000030.json", "step_000000000030.safetensors"]
    t, _ = ck.load_checkpoint(ck.latest_checkpoint(tmp_path))
    assert t["w"].tolist() == [30.0, 30.0]
    assert not list((tmp_path / "ckpt").glob("*.tmp"))


def test_truncated_tensor_file_is_clear_error(tmp_path):
    ck.save_checkpoint(tmp_path / "c", {"w": torch.ones(100)}, {"kind": "k"})
    p = tmp_path / "c.safetensors"
    p.write_bytes(p.read_bytes()[:50])
    with pytest.raises(InputFileError, match="hash differs"):
        ck.load_checkpoint(tmp_path / "c")


def test_garbage_with_matching_hash_is_clear_error(tmp_path):
    ck.save_checkpoint(tmp_path / "c", {"w": torch.ones(3)}, {"kind": "k"})
    import hashlib

    bad = b"\x00" * 40
    (tmp_path / "c.safetensors").write_bytes(bad)
    doc = json.loads((tmp_path / "c.json").read_text())
    doc["tensors_sha256"] = hashlib.sha256(bad).hexdigest()
    (tmp_path / "c.json").write_text(json.dumps(doc))
    with pytest.raises(InputFileError, match="not a readable safetensors"):
        ck.load_checkpoint(tmp_path / "c")


def test_foreign_files_are_rejected_without_unpickling(tmp_path):
    torch.save({"w": torch.ones(2)}, tmp_path / "model.safetensors")  # a pickle in disguise
    (tmp_path / "model.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(InputFileError, match="not an LMA checkpoint"):
        ck.load_checkpoint(tmp_path / "model.safetensors")
    (tmp_path / "model.json").write_text("not json at all {")
    with pytest.raises(InputFileError, match="not a JSON"):
        ck.load_checkpoint(tmp_path / "model")
    with pytest.raises(InputFileError, match="not found"):
        ck.load_checkpoint(tmp_path / "missing.json")


def test_wrong_kind_is_rejected(tmp_path):
    ck.save_checkpoint(tmp_path / "c", {"w": torch.ones(1)}, {"kind": "tracker"})
    with pytest.raises(InputFileError, match="expected a 'prior'"):
        ck.load_checkpoint(tmp_path / "c", expect_kind="prior")


def test_export_weights_drops_training_state(tmp_path):
    a = _ppo(0)
    _train_a_bit(a)
    tensors = {**a.state_tensors(), **ck.optimizer_tensors(a.optimizer), **ck.rng_tensors()}
    ck.save_checkpoint(tmp_path / "run" / "ckpt", tensors, {"kind": "tracker", "env_steps": 9})
    ck.export_weights(tmp_path / "run" / "ckpt.json", tmp_path / "w" / "tracker")
    t, meta = ck.load_checkpoint(tmp_path / "w" / "tracker.json", expect_kind="tracker")
    assert meta["env_steps"] == 9 and meta["exported_from"]["path"].endswith("ckpt.json")
    assert not any(k.startswith(("optim.", "rng.", "critic.", "value_norm.")) for k in t)
    assert torch.equal(t["actor.net.out.weight"], tensors["actor.net.out.weight"])


def test_saved_files_follow_the_umask_not_mkstemps_0600(tmp_path):
    import os
    import stat

    old = os.umask(0o022)
    try:
        ck.save_checkpoint(tmp_path / "c", {"w": torch.zeros(2)}, {"kind": "test"})
    finally:
        os.umask(old)
    for name in ("c.json", "c.safetensors"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644, name
