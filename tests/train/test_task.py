"""The stage-2 trainer end to end on a toy task env: the prior stays bit-identical through PPO
updates, the reward rises, checkpoints resume, AMP plugs into the env's style hook."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from lma_core.models.vae import MotionVAE
from lma_core.sim.env_config import EpisodeConfig, RewardConfig
from lma_core.sim.sport import SportPreset
from lma_core.train import checkpoint as ck
from lma_core.train import task as task_mod
from lma_core.train.amp import AMPConfig, AMPStyle
from lma_core.train.config import PPOConfig, RunConfig
from lma_core.train.task import (AMPRewardHook, LatentTaskEnv, TaskConfig, TaskEnvConfig, TaskNetConfig, TaskTrainer,
                                 load_task_policy, train_task)


class ToyTaskEnv:
    """The slice of SportVecEnv's task-mode interface the trainer uses, with cheap toy dynamics.

    Reward r_g = exp(-2 ||a[:3] - g||^2) for a goal g near ``goal`` (in s_g), episodes of
    ``length`` steps (truncated); a "hit" is a step with r_g > 0.5, returned right away, landing
    at p_ball* + (a[:3] - g)[:2]. s_t decays (x <- 0.8 x) whatever the action: feeding actions back
    into the state made this tiny problem needlessly unstable for PPO.
    """

    def __init__(self, num_worlds: int, seed: int = 0, style_reward=None, length: int = 12,
                 goal: tuple[float, float, float] = (0.4, -0.3, 0.2)):
        self.num_worlds, self.num_players, self.mode, self.action_dim = num_worlds, 1, "task", 69
        self.device = torch.device("cpu")
        self.dt, self.length = 1 / 30, length
        self.preset, self.ep = SportPreset(), EpisodeConfig()
        self.reward_cfg = RewardConfig(task_weight=0.5, style_weight=0.5)  # as presets/tennis.toml
        self.style_reward = style_reward
        self.gen = torch.Generator().manual_seed(seed)
        self.goal0 = torch.tensor(goal)
        self.ball_target = torch.zeros(num_worlds, 1, 3)
        self.queue_len = torch.zeros(num_worlds, 1, dtype=torch.long)
        self.closed = False

    def _new(self, w: torch.Tensor) -> None:
        k = int(w.sum())
        self.x[w] = torch.randn(k, 358, generator=self.gen) * 0.1
        self.goal[w] = self.goal0 + 0.05 * torch.randn(k, 3, generator=self.gen)
        self.t[w] = 0
        self.ball_target[w, 0] = torch.tensor([1.0, 0.2, 0.76])

    def _obs(self) -> dict:
        s_g = torch.cat([self.goal, torch.zeros(self.num_worlds, 9), self.ball_target[:, 0]], -1)
        return {"s_t": self.x.unsqueeze(1).clone(), "s_g": s_g.unsqueeze(1), "s_mi": torch.zeros(self.num_worlds, 1, 6)}

    def reset(self, seed: int | None = None) -> dict:
        if seed is not None:
            self.gen.manual_seed(seed)
        n = self.num_worlds
        self.x, self.goal, self.t = torch.zeros(n, 358), torch.zeros(n, 3), torch.zeros(n, dtype=torch.long)
        self._new(torch.ones(n, dtype=torch.bool))
        return self._obs()

    def step(self, actions: torch.Tensor):
        n = self.num_worlds
        a = actions[:, 0].clamp(-1, 1)
        err = a[:, :3] - self.goal
        r_g = torch.exp(-2 * err.square().sum(-1))
        self.x = 0.8 * self.x
        self.t += 1
        hit = r_g > 0.5
        z = torch.zeros(n, dtype=torch.bool)
        land = self.ball_target[:, 0].clone()
        land[:, :2] += err[:, :2]
        ev = SimpleNamespace(hit=hit.unsqueeze(1), returned=hit.unsqueeze(1), landed=torch.stack([z, hit], -1),
                             land_pos=torch.where(hit.unsqueeze(-1), land, 0.0))
        obs_after = self._obs()
        reward = r_g.unsqueeze(1)
        if self.style_reward is not None:
            r_s = self.style_reward(state=SimpleNamespace(unstable=z), obs=obs_after)
            reward = self.reward_cfg.task_weight * reward + self.reward_cfg.style_weight * r_s
        trunc = self.t >= self.length
        info = {"events": ev, "reward_terms": {"task": r_g.unsqueeze(1)}, "reason": torch.zeros(n, dtype=torch.long),
                "unstable": z, "relaunch": hit & ~trunc, "done": trunc}
        if bool(trunc.any()):
            info["final_obs"] = obs_after
            self._new(trunc)
        return self._obs(), reward, z.clone(), trunc, info

    def set_ball_target(self, ids, player, xy):
        self.ball_target[torch.as_tensor(ids), player, :2] = torch.as_tensor(xy, dtype=torch.float32)

    def queue_ball_targets(self, ids, player, xy):
        self.queue_len[torch.as_tensor(ids), player] += xy.shape[1]

    def close(self):
        self.closed = True


def _prior(tmp_path: Path, seed: int = 0) -> Path:
    """A random prior whose decoder reacts strongly to z (a fresh decoder's actions are ~0.01 and
    barely depend on z): its actions then spread about +-0.3 over z ~ N(mu_R, 0.37)."""
    torch.manual_seed(seed)
    vae = MotionVAE(358, 12, 69, 8, (16,), (64, 64), (32,))
    with torch.no_grad():
        vae.decoder.body[0].weight[:, 358:] *= 20.0
        vae.decoder.out.weight.mul_(600.0)
    meta = {"kind": "prior", "arch": vae.arch(), "random_weights": True}
    return ck.save_checkpoint(tmp_path / "prior", {f"vae.{k}": v for k, v in vae.state_dict().items()}, meta)


def reachable_goal(prior: Path) -> tuple[float, float, float]:
    """a[:3] that the prior outputs near s = 0 for a residual a* of norm 1.2: PPO can get there
    with |a_h| inside the bounds loss's +-1.1 per dimension, and a_h = 0 is clearly worse."""
    from lma_core.train.task import load_frozen_prior

    fp, _ = load_frozen_prior(prior)
    a_star = torch.nn.functional.normalize(torch.randn(1, 8, generator=torch.Generator().manual_seed(5)), dim=-1) * 1.2
    with torch.no_grad():
        return tuple(float(v) for v in fp(torch.zeros(1, 358), a_star)[0, :3].clamp(-1, 1))


@pytest.fixture
def toy(monkeypatch):
    """Trainer builds ToyTaskEnv instead of the MuJoCo sport env (``made.goal`` sets its goal)."""
    made = _Made()

    def fake(cfg, num_worlds, seed, style_reward=None, backend="mujoco", device="cpu", tier="physics"):
        assert tier == "physics"  # the toy prior is a physics-tier VAE
        made.append(ToyTaskEnv(num_worlds, seed, style_reward, goal=made.goal))
        made.placements.append((backend, str(device)))
        return made[-1]

    monkeypatch.setattr(task_mod, "make_sport_env", fake)
    n = torch.get_num_threads()
    yield made
    torch.set_num_threads(n)


class _Made(list):
    goal = (0.4, -0.3, 0.2)

    def __init__(self):
        super().__init__()
        self.placements: list[tuple[str, str]] = []


def _cfg(prior: Path, steps: int, **amp) -> TaskConfig:
    return TaskConfig(prior=str(prior),
                      ppo=PPOConfig(init_log_std=-1.0, clip_actions=0.0, horizon=16, epochs=4, minibatch_size=128, lr=3e-4),
                      run=RunConfig(total_env_steps=steps, eval_every=0, eval_episodes=4, checkpoint_every_s=1e9,
                                    torch_threads=1),
                      env=TaskEnvConfig(num_envs=16, eval_envs=4, eval_max_s=2.0), net=TaskNetConfig(actor_hidden=(64, 64),
                                                                                                      critic_hidden=(64, 64)),
                      amp=AMPConfig(**amp))


def test_prior_stays_bit_identical_through_ppo_updates(tmp_path, toy):
    path = _prior(tmp_path)
    tr = TaskTrainer(_cfg(path, 10**9))
    before = {k: v.clone() for k, v in tr.prior.state_dict().items()}  # weights and s_norm buffers
    source, _ = ck.load_checkpoint(path)
    prior_ids = {id(p) for p in tr.prior.parameters()}
    assert prior_ids.isdisjoint(id(p) for g in tr.ppo.optimizer.param_groups for p in g["params"])
    actor_before = [p.clone() for p in tr.ppo.actor.parameters()]
    for _ in range(3):
        tr.iteration()
    after = tr.prior.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert not tr.prior.training and all(not p.requires_grad for p in tr.prior.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(actor_before, tr.ppo.actor.parameters()))  # pi_h did learn
    # what a checkpoint stores as the prior is exactly the source file's pi_l, R and normaliser
    w = tr.weights()
    for k, v in source.items():
        if k.startswith("vae.") and not k.startswith("vae.encoder.") and not k.startswith("vae.ref_norm."):
            assert torch.equal(w["prior." + k[4:]], v), k


def test_env_decodes_a_h_through_the_frozen_prior(tmp_path, toy):
    from lma_core.train.distill import load_prior

    path = _prior(tmp_path)
    vae, _ = load_prior(path)  # the reference: the VAE's own prior head and decoder
    tr = TaskTrainer(_cfg(path, 10**9))
    env: LatentTaskEnv = tr.env
    s = env._s.clone()
    seen = {}
    real_step = env.env.step

    def spy(a):
        seen["a"] = a.clone()
        return real_step(a)

    env.env.step = spy
    a_h = torch.randn(16, 8)
    env.step(a_h)
    with torch.no_grad():
        expect = vae.decode(s, vae.prior_dist(s)[0] + a_h)  # a = pi_l(s_t, mu_R(s_t) + a_h)
    torch.testing.assert_close(seen["a"][:, 0], expect)
    s_next = env._s.clone()
    env.step(torch.zeros(16, 8))  # a_h = 0 reproduces the prior's own mean action
    torch.testing.assert_close(seen["a"][:, 0], vae.act_from_prior(s_next, sample=False))


def test_short_run_reward_rises_and_resumes(tmp_path, toy):
    path = _prior(tmp_path)
    toy.goal = reachable_goal(path)
    steps_per_it = 16 * 16
    cfg = _cfg(path, 30 * steps_per_it)
    j0 = TaskTrainer(cfg).evaluate()["eval/J"]  # the untrained deterministic policy (a_h ~ 0)
    out = tmp_path / "run"
    summary = train_task(cfg, out, prior_path=path)
    assert summary["env_steps"] == 30 * steps_per_it and toy[-1].closed
    from lma_core.train.logging import read_series

    steps, rew = read_series(out / "metrics.csv")["charts/reward_task"]
    first, last = sum(rew[:4]) / 4, sum(rew[-4:]) / 4
    assert last > first + 0.08, (first, last)
    # J: sum of r_g over a 12-step episode, at most 12; the trained policy must be clearly better
    assert summary["final_eval"]["eval/J"] > j0 + 2.0, (j0, summary["final_eval"]["eval/J"])
    policy, meta = load_task_policy(out / "final.json")
    assert meta["prior"]["random_weights"] is True and meta["kind"] == "task_policy"
    # resume: continue the same run to a larger budget from its newest checkpoint
    cfg2 = _cfg(path, 34 * steps_per_it)
    s2 = train_task(cfg2, out, resume=True, prior_path=path)
    assert s2["env_steps"] == 34 * steps_per_it and s2["updates"] == 34
    # the resumed learner started from the saved weights: the new rows continue the curve
    steps2, rew2 = read_series(out / "metrics.csv")["charts/reward_task"]
    assert steps2[:30] == steps[:30] and len(steps2) == 34
    assert sum(rew2[30:]) / 4 > first + 0.08


def test_resume_refuses_another_prior(tmp_path, toy):
    p1, p2 = _prior(tmp_path / "a", 0), _prior(tmp_path / "b", 1)
    out = tmp_path / "run"
    train_task(_cfg(p1, 256), out, prior_path=p1)
    from lma_core.errors import InputFileError

    with pytest.raises(InputFileError, match="trained on prior"):
        train_task(_cfg(p2, 512), out, resume=True, prior_path=p2)


def test_init_from_takes_pi_h_and_its_critic_but_not_the_optimiser(tmp_path, toy):
    import dataclasses

    from lma_core.errors import InputFileError

    path = _prior(tmp_path)
    src = TaskTrainer(_cfg(path, 10**9))
    for _ in range(2):
        src.iteration()
    ck.save_checkpoint(tmp_path / "src", src.weights(), {**src.meta(), "kind": "task_policy", "env_steps": 1, "updates": 2})
    weights = src.weights()
    cfg = dataclasses.replace(_cfg(path, 10**9), init_from=str(tmp_path / "src.json"))
    warm = TaskTrainer(cfg)
    for name in ("actor", "obs_norm", "critic", "value_norm"):
        got = warm.ppo.modules()[name].state_dict()
        assert all(torch.equal(got[k], weights[f"{name}.{k}"]) for k in got), name
    assert warm.updates == 0 and not warm.ppo.optimizer.state  # a new run: no Adam moments, no steps
    cold = TaskTrainer(dataclasses.replace(cfg, init_critic=False))
    assert torch.equal(cold.ppo.actor.net.out.weight, src.ppo.actor.net.out.weight)
    assert not torch.equal(cold.ppo.critic.net.out.weight, src.ppo.critic.net.out.weight)
    # another prior: refused with the file named
    other = _prior(tmp_path / "other", 1)
    with pytest.raises(InputFileError, match="init_from: that task policy steers prior") as e:
        TaskTrainer(dataclasses.replace(_cfg(other, 10**9), init_from=str(tmp_path / "src.json")))
    assert "src.json" in str(e.value)


def test_amp_reward_enters_through_the_style_hook(tmp_path, toy, monkeypatch):
    built = {}

    def fake_amp(cfg, dt, seed):
        built["style"] = AMPStyle(cfg, torch.randn(512, 440), seed)
        return built["style"]

    monkeypatch.setattr(task_mod, "build_amp", fake_amp)
    monkeypatch.setattr(task_mod, "load_task_sport", lambda cfg: SimpleNamespace(
        reward=RewardConfig(task_weight=0.5, style_weight=0.5), physics=SimpleNamespace(control_dt=1 / 30)))
    cfg = _cfg(_prior(tmp_path), 10**9, enabled=True, hidden=(16,), minibatch_size=64)
    tr = TaskTrainer(cfg)
    assert isinstance(tr.env.env.style_reward, AMPRewardHook)
    # the learner's reward is 0.5 r_g + 0.5 r_AMP(s_t, s_{t+1}): recompute one step by hand
    env = tr.env
    s = env._s.clone()
    a_h = torch.randn(16, 8)
    with torch.no_grad():
        a = tr.prior(s, a_h)
    g = env.env.goal.clone()
    _, r, _, trunc, _ = env.step(a_h)
    assert not trunc.any()  # first step of fresh episodes: s_{t+1} is the returned s_t
    r_g = torch.exp(-2 * (a[:, :3].clamp(-1, 1) - g).square().sum(-1))
    from lma_core.train.amp import amp_observation

    r_amp = built["style"].reward(amp_observation(s, env._s))
    torch.testing.assert_close(r, 0.5 * r_g + 0.5 * r_amp)
    m = tr.iteration()
    assert "losses/amp_total" in m and built["style"].updates == 1
    assert built["style"].replay.shape[0] == 16 * 17  # every transition recorded once (1 + 16 steps)
    assert "amp" in tr.meta()


def test_amp_needs_a_style_weight(tmp_path, toy, monkeypatch):
    monkeypatch.setattr(task_mod, "load_task_sport", lambda cfg: SimpleNamespace(
        reward=RewardConfig(), physics=SimpleNamespace(control_dt=1 / 30)))
    from lma_core.errors import ConfigError

    with pytest.raises(ConfigError, match="style_weight"):
        TaskTrainer(_cfg(_prior(tmp_path), 10**9, enabled=True))


def test_speed_report_has_the_three_rates(tmp_path, toy):
    from lma_core.train.task import measure_task_speed

    res = measure_task_speed(_cfg(_prior(tmp_path), 10**9), _prior(tmp_path / "p"), seconds=0.9)
    assert res["env_sps"] > 0 and res["env_with_prior_sps"] > 0 and res["train_loop_sps"] > 0
    assert toy[-1].closed and res["num_envs"] == 16


def test_run_backend_and_device_reach_the_sport_envs(tmp_path, toy):
    """``run.backend``/``run.device`` (the --backend/--device flags) go to every sport env it builds."""
    import dataclasses

    cfg = _cfg(_prior(tmp_path), 10**9)
    cfg = dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, backend="warp", device="cpu"))
    tr = TaskTrainer(cfg)
    tr.evaluate()
    assert toy.placements == [("warp", "cpu"), ("warp", "cpu")]  # training env, evaluation env
    assert tr.ppo.device == torch.device("cpu") and tr.env.stats.device == torch.device("cpu")
    assert tr.meta()["config"]["run"]["backend"] == "warp"


def test_make_sport_env_builds_the_named_backend():
    from lma_core.sim.backend_mujoco import MujocoBackend
    from lma_core.train.task import make_sport_env

    env = make_sport_env(TaskEnvConfig(num_envs=2, physics_threads=1), 2, 0, backend="mujoco", device="cpu")
    try:
        assert isinstance(env.backend, MujocoBackend) and env.device == torch.device("cpu")
    finally:
        env.close()
