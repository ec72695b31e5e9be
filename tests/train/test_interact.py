"""The interaction stage's trainer: for every method exactly the parameters it should train change
in one update (everything else, the other seat, the prior and pi_h's task-stage normaliser
included, stays bit-identical), self-play swaps on schedule, snapshots for the Elo tournament,
resume, KL penalty, the tier branch point and config errors."""

from __future__ import annotations

import json

import pytest
import torch

from lma_core.errors import ConfigError, InputFileError
from lma_core.train import checkpoint as ck
from lma_core.train.interact import InteractTrainer
from lma_core.train.interact_env import make_interact_env, prior_tier
from lma_core.train.methods import METHODS, rebuild_policy
from lma_core.train.selfplay import SwapSchedule
from tests.train.interact_fixtures import tiny_config, tiny_task_policy

# What each method must train, written out independently of METHODS (module-name prefixes).
EXPECTED = {
    "scratch": {"base.actor."},
    "finetune": {"base.actor."},
    "widened": {"widened.net."},
    "residual": {"residual.net."},
    "film": {"film.film."},
    "kl": {"base.actor."},
    "lma_frozen": {"adjuster.net."},
    "lma_joint": {"adjuster.net.", "base.actor."},
    "prior_strategy": {"strategy.net."},
    "lma_frozen_strategy": {"adjuster.net.", "strategy.net."},
    "lma_joint_strategy": {"adjuster.net.", "base.actor.", "strategy.net."},
}


@pytest.fixture(scope="module")
def task_policy(tmp_path_factory):
    return tiny_task_policy(tmp_path_factory.mktemp("interact"))


def _state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def test_every_method_is_listed_in_the_expectations():
    from typing import get_args

    from lma_core.train.methods import MethodName

    assert set(EXPECTED) == set(METHODS) == set(get_args(MethodName)) and len(METHODS) == 11


@pytest.mark.parametrize("method", sorted(EXPECTED))
def test_one_update_changes_exactly_the_methods_parameters(task_policy, tmp_path, method):
    tr = InteractTrainer(tiny_config(task_policy, method), tmp_path)
    try:
        pols, critics = tr.policies, [p.critic for p in tr.ppos]
        before = [_state(p) for p in pols]
        critic_before = [_state(c) for c in critics]
        params = {k for k, _ in pols[0].named_parameters()}
        m = tr.iteration()
        assert m["charts/learner"] == 0.0 and tr.updates == 1
        after = _state(pols[0])
        changed = {k for k in params if not torch.equal(before[0][k], after[k])}
        want = {k for k in params if k.startswith(tuple(EXPECTED[method]))}
        assert want and changed == want, (method, sorted(changed ^ want))
        assert set(pols[0].trainable()) == want
        # buffers: only the online normalisers of the new modules move; the prior's and a kept pi_h's never
        for k, v in after.items():
            if k.startswith(("base.prior.", "reference.")) or (k.startswith("base.obs_norm.") and method != "scratch"):
                assert torch.equal(before[0][k], v), k
        # the frozen seat: every tensor bit-identical, its critic too
        assert all(torch.equal(before[1][k], v) for k, v in _state(pols[1]).items())
        assert all(torch.equal(critic_before[1][k], v) for k, v in _state(critics[1]).items())
        assert any(not torch.equal(critic_before[0][k], v) for k, v in _state(critics[0]).items())
        # what a checkpoint holds rebuilds each seat's policy exactly (what the rally player loads)
        weights, arch = tr.weights(), tr.arch()
        obs = tr.obs
        for seat in (0, 1):
            pre = f"seat{seat}.actor."
            again = rebuild_policy({k[len(pre):]: v for k, v in weights.items() if k.startswith(pre)}, arch)
            a_want, u_want = pols[seat].act(obs)
            a_got, u_got = again.act(obs)
            assert torch.equal(a_got, a_want) and (u_want is None) == (u_got is None)
    finally:
        tr.close()


def test_critic_starts_as_the_task_stages_critic(task_policy, tmp_path):
    from lma_core.models.policy import Critic, RunningNorm
    from lma_core.train.methods import InteractCritic, WidenedTaskCritic

    tensors, meta = ck.load_checkpoint(task_policy)
    task_critic = Critic(meta["arch"]["s_dim"] + meta["arch"]["g_dim"], tuple(meta["arch"]["critic_hidden"]))
    task_critic.load_state_dict({k[len("critic."):]: v for k, v in tensors.items() if k.startswith("critic.")})
    task_norm = RunningNorm(meta["arch"]["obs_dim"])
    task_norm.load_state_dict({k[len("obs_norm."):]: v for k, v in tensors.items() if k.startswith("obs_norm.")})
    tr = InteractTrainer(tiny_config(task_policy, "lma_frozen"), tmp_path)
    try:
        obs = tr.obs
        n_task = tr.dims["s_dim"] + tr.dims["g_dim"]
        for ppo in tr.ppos:
            assert isinstance(ppo.critic, WidenedTaskCritic) and tr.arch()["critic_init"] == "task"
            want = task_critic(task_norm(obs[:, :n_task]))
            other = obs.clone()
            other[:, n_task:] += 3.0 * torch.randn_like(other[:, n_task:])  # s_mi does not matter yet
            assert torch.allclose(ppo.critic(obs), want, atol=1e-6) and torch.allclose(ppo.critic(other), want, atol=1e-6)
            assert torch.equal(ppo.value_norm.mean, tensors["value_norm.mean"])
        tr.iteration()  # the task columns' normaliser stays the task stage's; the s_mi one learns
        assert torch.equal(tr.ppos[0].critic.task_norm.mean, task_norm.mean)
        assert tr.ppos[0].critic.norm.count > 1
    finally:
        tr.close()
    fresh = InteractTrainer(tiny_config(task_policy, "lma_frozen", 'critic_init="fresh"'), tmp_path / "fresh")
    try:
        assert all(type(p.critic) is InteractCritic for p in fresh.ppos)
    finally:
        fresh.close()
    # a task-policy file exported without its critic: one clear error naming it
    from tests.rally.task_ckpt import make_task_checkpoint

    bare = make_task_checkpoint(tmp_path / "bare", prior="tiny", actor_hidden=(32,), critic=False)
    with pytest.raises(InputFileError, match="holds no critic.*--keep-critic") as e:
        InteractTrainer(tiny_config(bare, "lma_frozen"), tmp_path / "bare_run")
    assert "bare.json" in str(e.value)


def test_opponent_history_of_four_widens_s_mi(task_policy, tmp_path):
    """A.8: with 4 opponent states s_mi has 4 x 6 entries, the adjuster reads all of them."""
    tr = InteractTrainer(tiny_config(task_policy, "lma_frozen", "env.opp_history=4"), tmp_path)
    try:
        pol = tr.policies[0]
        assert pol.mi_dim == 24 and tr.env.obs_dim == 358 + 15 + 24 and pol.adjuster.net.in_dim == 24 + pol.latent_dim
        tr.iteration()
        assert tr.arch()["opp_history"] == 4
    finally:
        tr.close()


def test_kl_method_adds_the_penalty_and_it_is_the_gaussian_kl(task_policy, tmp_path):
    tr = InteractTrainer(tiny_config(task_policy, "kl", "ppo.epochs=3"), tmp_path)
    try:
        m = tr.iteration()
        assert "losses/aux" in m and m["losses/aux"] >= 0.0
        pol = tr.policies[0]
        obs = tr.obs
        dist = tr.ppos[0].distribution(obs)
        got = pol.kl_penalty(0.5)(obs, dist)
        ref_mean = pol.reference(pol.base.obs_norm(obs[:, :pol.s_dim + pol.g_dim]))
        std = torch.full_like(ref_mean, pol.task_log_std).exp()
        ref = torch.distributions.kl_divergence(torch.distributions.Normal(dist.mean, dist.stddev),
                                                torch.distributions.Normal(ref_mean, std)).sum(-1).mean()
        assert torch.allclose(got, 0.5 * ref, rtol=1e-5, atol=1e-9) and float(ref.detach()) > 0  # pi_h' moved away from pi_h
    finally:
        tr.close()


def test_swap_schedule():
    s = SwapSchedule(500)
    assert [s.learner(u) for u in (0, 499, 500, 999, 1000, 1500)] == [0, 0, 1, 1, 0, 1]
    assert s.phase(1499) == 2
    with pytest.raises(ValueError):
        SwapSchedule(0)


def test_self_play_swaps_on_schedule_and_the_other_seat_stays_frozen(task_policy, tmp_path):
    tr = InteractTrainer(tiny_config(task_policy, "lma_frozen", "swap_every=2"), tmp_path)
    try:
        seats, frozen_ok = [], []
        for _ in range(5):
            other = 1 - tr.schedule.learner(tr.updates)
            before = _state(tr.policies[other])
            seats.append(int(tr.iteration()["charts/learner"]))
            frozen_ok.append(all(torch.equal(before[k], v) for k, v in _state(tr.policies[other]).items()))
        assert seats == [0, 0, 1, 1, 0] and all(frozen_ok)
        assert [p.updates for p in tr.ppos] == [3, 2] and tr.updates == 5
        assert tr.env_steps == 5 * 4 * 2  # updates x horizon x worlds
    finally:
        tr.close()


def test_snapshots_every_n_updates_name_kind_and_method(task_policy, tmp_path):
    tr = InteractTrainer(tiny_config(task_policy, "lma_joint", "snapshot_every=2"), tmp_path)
    try:
        for _ in range(4):
            tr.iteration()
    finally:
        tr.close()
    snaps = sorted((tmp_path / "snapshots").glob("*.json"))
    assert [p.name for p in snaps] == ["update_00000002.json", "update_00000004.json"]
    meta = json.loads(snaps[-1].read_text())
    assert meta["kind"] == "interact_policy" and meta["method"] == "lma_joint" and meta["updates"] == 4
    tensors, _ = ck.load_checkpoint(snaps[-1], expect_kind="interact_policy")
    for seat in (0, 1):
        pol = rebuild_policy({k[len(f"seat{seat}.actor."):]: v for k, v in tensors.items()
                              if k.startswith(f"seat{seat}.actor.")}, meta["arch"])
        assert pol.method == "lma_joint" and not pol.trainable()


def test_resume_restores_both_seats_and_the_schedule(task_policy, tmp_path):
    cfg = tiny_config(task_policy, "widened", "swap_every=1")
    tr = InteractTrainer(cfg, tmp_path)
    try:
        for _ in range(3):
            tr.iteration()
        stem = ck.save_checkpoint(tmp_path / "c", {**tr.state_tensors(), **ck.rng_tensors()},
                                  {**tr.meta(), "kind": tr.kind, "env_steps": tr.env_steps, "updates": tr.updates})
        saved = [_state(p) for p in tr.policies]
    finally:
        tr.close()
    tr2 = InteractTrainer(cfg, tmp_path / "b")
    try:
        tensors, meta = ck.load_checkpoint(stem)
        tr2.load_state_tensors(tensors, meta)
        assert tr2.updates == 3 and [p.updates for p in tr2.ppos] == [2, 1] and tr2.env.learner == 1
        for seat in (0, 1):
            assert all(torch.equal(saved[seat][k], v) for k, v in _state(tr2.policies[seat]).items())
        other = InteractTrainer(tiny_config(task_policy, "film"), tmp_path / "c2")
        try:
            with pytest.raises(InputFileError, match="checkpoint trains 'widened', the config 'film'"):
                other.load_state_tensors(tensors, meta)
        finally:
            other.close()
    finally:
        tr2.close()


def test_config_and_tier_errors(task_policy, tmp_path):
    with pytest.raises(ConfigError, match="ppo.norm_obs must be false"):
        tiny_config(task_policy, "lma_frozen", "ppo.norm_obs=true")
    with pytest.raises(ConfigError, match="method: expected one of"):
        tiny_config(task_policy, "lma")
    with pytest.raises(InputFileError, match="no task-policy checkpoint here"):
        InteractTrainer(tiny_config(tmp_path / "missing.json"), tmp_path)
    with pytest.raises(InputFileError, match="trained for 'table_tennis', this run is 'tennis'"):
        InteractTrainer(tiny_config(task_policy, "lma_frozen", 'env.sport="tennis"'), tmp_path)
    assert prior_tier({"prior_arch": {"s_dim": 358}}) == "physics"
    assert prior_tier({"prior_arch": {"tier": "latent"}}) == "latent"
    cfg = tiny_config(task_policy)
    with pytest.raises(ConfigError, match="unknown prior tier 'nope'"):
        make_interact_env(cfg.env, {"prior_arch": {"tier": "nope"}}, 1, 0)
    env = make_interact_env(cfg.env, {"prior_arch": {}}, 1, 0)
    try:
        assert env.num_players == 2 and env.mode == "rally" and env.history.length == 1
    finally:
        env.close()
