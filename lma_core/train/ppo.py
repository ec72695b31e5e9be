"""PPO, once for the whole project (tracker, task_policy, adjuster and the baselines).

Reads top to bottom like CleanRL's ppo_continuous_action.py, with rl_games' extras that PHC,
PULSE and SMPLOlympics rely on: running observation and value normalisation, clipped value loss
(optional), a critic with its own optimiser and lr (optional, ProtoMotions),
a soft bounds loss on the action mean, per-minibatch advantage standardisation, a fixed (or
learned) log-std. Policies are plain torch modules passed in: an *actor* ``obs -> mean`` (or
``(mean, log_std)``) and a *critic* ``obs -> value``; parameters with ``requires_grad=False``
(frozen priors) are simply not optimised.

The environment is any batched torch env (``VecEnv``): ``reset() -> obs [N, D]`` and
``step(action [N, A]) -> (obs, reward [N], terminated [N], truncated [N], info)`` with automatic
reset; ``info["final_obs"]`` (if given) holds the pre-reset observation of finished envs, used to
bootstrap time-limit truncations; ``info["log"]`` (if given) is a dict of scalars (numbers or 0-d
tensors, read back once per rollout) to average into the update's metrics. ``GymVecEnv`` adapts a Gymnasium vector env.

``aux_loss(nobs, dist) -> scalar`` (optional) is added to every minibatch's loss and logged as
``losses/aux``: the hook of objectives beyond J, e.g. the interaction stage's KL-regularised
baseline ``J - w_KL KL(pi_h' || pi_h)`` (its frozen reference pi_h lives in the callback).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np
import torch
from torch import nn

from lma_core.models.policy import RunningNorm
from lma_core.train.config import PPOConfig


class VecEnv(Protocol):
    """What PPO needs from an environment: N envs stepping together on torch tensors."""

    num_envs: int
    obs_dim: int
    act_dim: int

    def reset(self) -> torch.Tensor: ...

    def step(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict]: ...


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_value: torch.Tensor,
                gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over [T, N] tensors, vectorised over envs.

    ``dones[t]`` is true when the episode ended after step t (its successor belongs to a new
    episode, so nothing is bootstrapped across it). Returns (advantages, returns).
    """
    T = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(last_value)
    for t in reversed(range(T)):
        next_value = last_value if t == T - 1 else values[t + 1]
        not_done = 1.0 - dones[t].to(rewards.dtype)
        delta = rewards[t] + gamma * next_value * not_done - values[t]
        last = delta + gamma * lam * not_done * last
        adv[t] = last
    return adv, adv + values


@dataclass
class Rollout:
    """One horizon of experience, [T, N, ...] tensors (observations already normalised)."""

    obs: torch.Tensor
    actions: torch.Tensor
    logp: torch.Tensor
    values: torch.Tensor
    rewards: torch.Tensor
    dones: torch.Tensor
    last_value: torch.Tensor


class PPO:
    """The learner: acts, collects a rollout, updates the actor and critic."""

    def __init__(self, cfg: PPOConfig, actor: nn.Module, critic: nn.Module, obs_dim: int, act_dim: int,
                 device: str | torch.device = "cpu",
                 aux_loss: Callable[[torch.Tensor, torch.distributions.Normal], torch.Tensor] | None = None):
        self.cfg, self.device = cfg, torch.device(device)
        self.aux_loss = aux_loss
        self.actor, self.critic = actor.to(self.device), critic.to(self.device)
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.obs_norm = RunningNorm(obs_dim, clip=cfg.obs_clip).to(self.device)
        self.value_norm = RunningNorm(1, clip=0.0).to(self.device)
        self.log_std = nn.Parameter(torch.full((act_dim,), cfg.init_log_std, device=self.device),
                                    requires_grad=cfg.learn_log_std)
        def trainable(ps) -> list[nn.Parameter]:
            out, seen = [], set()
            for p in ps:
                if p.requires_grad and id(p) not in seen:
                    seen.add(id(p))
                    out.append(p)
            return out

        self.params = trainable([*self.actor.parameters(), *self.critic.parameters(), self.log_std])
        critic_ids = {id(p) for p in self.critic.parameters()}
        self.actor_params = [p for p in trainable([*self.actor.parameters(), self.log_std]) if id(p) not in critic_ids]
        """What ``critic_warmup_updates`` holds still (parameters shared with the critic still train)."""
        self.critic_optimizer: torch.optim.Optimizer | None = None
        if cfg.critic_lr > 0:
            actor_params = trainable([*self.actor.parameters(), self.log_std])
            critic_params = trainable(self.critic.parameters())
            if {id(p) for p in actor_params} & {id(p) for p in critic_params}:
                raise ValueError("critic_lr > 0 needs an actor and a critic that share no parameters")
            self.param_groups = [actor_params, critic_params]
            self.optimizer = torch.optim.Adam(actor_params, lr=cfg.lr, eps=cfg.adam_eps)
            self.critic_optimizer = torch.optim.Adam(critic_params, lr=cfg.critic_lr, eps=cfg.adam_eps)
        else:
            self.param_groups = [self.params]
            self.optimizer = torch.optim.Adam(self.params, lr=cfg.lr, eps=cfg.adam_eps)
        self.updates = 0
        self.env_steps = 0
        self._ep_return: torch.Tensor | None = None
        self._ep_len: torch.Tensor | None = None

    # --- acting ---------------------------------------------------------------------------
    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """Observation as the networks see it."""
        return self.obs_norm(obs) if self.cfg.norm_obs else obs

    def distribution(self, nobs: torch.Tensor) -> torch.distributions.Normal:
        """The policy's Gaussian at normalised observations."""
        out = self.actor(nobs)
        mean, log_std = out if isinstance(out, tuple) else (out, self.log_std.expand_as(out))
        return torch.distributions.Normal(mean, log_std.exp())

    def value(self, nobs: torch.Tensor) -> torch.Tensor:
        """Critic output in reward units (denormalised when value normalisation is on)."""
        v = self.critic(nobs)
        return self.value_norm.denormalize(v.unsqueeze(-1)).squeeze(-1) if self.cfg.norm_value else v

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """Action for the env (clipped), from raw observations; deterministic = the mean."""
        dist = self.distribution(self.normalize(obs.to(self.device)))
        return self._env_action(dist.mean if deterministic else dist.sample())

    def _env_action(self, a: torch.Tensor) -> torch.Tensor:
        c = self.cfg.clip_actions
        return a.clamp(-c, c) if c > 0 else a

    # --- collecting -----------------------------------------------------------------------
    @torch.no_grad()
    def collect(self, env: VecEnv, obs: torch.Tensor) -> tuple[Rollout, torch.Tensor, dict[str, float]]:
        """Step ``env`` for one horizon from ``obs``; returns the rollout, the next obs and stats."""
        T, N, dev = self.cfg.horizon, env.num_envs, self.device
        buf_obs = torch.zeros(T, N, self.obs_dim, device=dev)
        buf_act = torch.zeros(T, N, self.act_dim, device=dev)
        buf_logp, buf_val, buf_rew, buf_done = (torch.zeros(T, N, device=dev) for _ in range(4))
        if self._ep_return is None or self._ep_return.shape[0] != N:
            self._ep_return, self._ep_len = torch.zeros(N, device=dev), torch.zeros(N, device=dev)
        finished_ret, finished_len, logs = [], [], {}
        raw_obs = []
        for t in range(T):
            obs = obs.to(dev)
            raw_obs.append(obs)
            nobs = self.normalize(obs)
            dist = self.distribution(nobs)
            action = dist.sample()
            buf_obs[t], buf_act[t] = nobs, action
            buf_logp[t], buf_val[t] = dist.log_prob(action).sum(-1), self.value(nobs)
            obs, reward, term, trunc, info = env.step(self._env_action(action))
            reward, term, trunc = reward.to(dev).float(), term.to(dev).bool(), trunc.to(dev).bool()
            self._ep_return += reward
            self._ep_len += 1
            boot = trunc & ~term
            if self.cfg.bootstrap_truncated and boot.any() and "final_obs" in info:
                final = self.normalize(info["final_obs"].to(dev)[boot])
                reward = reward.clone()
                reward[boot] += self.cfg.gamma * self.value(final)
            done = term | trunc
            buf_rew[t], buf_done[t] = reward, done.float()
            if done.any():
                finished_ret.append(self._ep_return[done].clone())
                finished_len.append(self._ep_len[done].clone())
                self._ep_return[done] = 0.0
                self._ep_len[done] = 0.0
            for k, v in info.get("log", {}).items():  # tensors stay on the device until the rollout ends
                logs.setdefault(k, []).append(v.detach().float().reshape(()) if isinstance(v, torch.Tensor)
                                              else torch.tensor(float(v)))
        obs = obs.to(dev)
        last_value = self.value(self.normalize(obs))
        if self.cfg.norm_obs:
            self.obs_norm.update(torch.stack(raw_obs))
        self.env_steps += T * N
        stats = {f"charts/{k}": float(torch.stack([x.to(dev) for x in v]).mean()) for k, v in logs.items()}
        stats["charts/reward"] = float(buf_rew.mean())
        if finished_ret:
            stats["charts/episode_return"] = float(torch.cat(finished_ret).mean())
            stats["charts/episode_length"] = float(torch.cat(finished_len).mean())
        return Rollout(buf_obs, buf_act, buf_logp, buf_val, buf_rew, buf_done, last_value), obs, stats

    # --- learning -------------------------------------------------------------------------
    def update(self, ro: Rollout) -> dict[str, float]:
        """GAE, then ``epochs`` passes of shuffled minibatches of the clipped PPO loss."""
        cfg = self.cfg
        adv, ret = compute_gae(ro.rewards, ro.values, ro.dones, ro.last_value, cfg.gamma, cfg.gae_lambda)
        b_obs, b_act = ro.obs.reshape(-1, self.obs_dim), ro.actions.reshape(-1, self.act_dim)
        b_logp, b_adv, b_ret, b_val = ro.logp.reshape(-1), adv.reshape(-1), ret.reshape(-1), ro.values.reshape(-1)
        if cfg.norm_value:
            self.value_norm.update(b_ret.unsqueeze(-1))
            b_ret_n = self.value_norm(b_ret.unsqueeze(-1)).squeeze(-1)
            b_val_n = self.value_norm(b_val.unsqueeze(-1)).squeeze(-1)
        else:
            b_ret_n, b_val_n = b_ret, b_val
        B = b_obs.shape[0]
        mb = min(cfg.minibatch_size, B)
        warmup = self.updates < cfg.critic_warmup_updates
        sums: dict[str, float] = {}
        n = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(B, device=self.device)
            for start in range(0, B - mb + 1, mb):
                idx = perm[start:start + mb]
                dist = self.distribution(b_obs[idx])
                logp = dist.log_prob(b_act[idx]).sum(-1)
                log_ratio = logp - b_logp[idx]
                ratio = log_ratio.exp()
                a = b_adv[idx]
                if cfg.norm_adv and a.numel() > 1:
                    a = (a - a.mean()) / (a.std() + 1e-8)
                pg_loss = torch.max(-a * ratio, -a * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean()
                v = self.critic(b_obs[idx])
                v_loss = (v - b_ret_n[idx]).square()
                if cfg.clip_value:
                    v_clip = b_val_n[idx] + (v - b_val_n[idx]).clamp(-cfg.clip, cfg.clip)
                    v_loss = torch.max(v_loss, (v_clip - b_ret_n[idx]).square())
                v_loss = v_loss.mean()
                mean = dist.mean
                bounds = ((mean - cfg.bounds_soft).clamp_min(0).square()
                          + (-cfg.bounds_soft - mean).clamp_min(0).square()).sum(-1).mean()
                entropy = dist.entropy().sum(-1).mean()
                loss = (pg_loss + 0.5 * cfg.critic_coef * v_loss + cfg.bounds_coef * bounds
                        - cfg.entropy_coef * entropy)
                aux = self.aux_loss(b_obs[idx], dist) if self.aux_loss is not None else None
                if aux is not None:
                    loss = loss + aux
                opts = self.optimizers()
                for opt in opts.values():
                    opt.zero_grad(set_to_none=True)
                loss.backward()
                if warmup:  # Adam leaves parameters without a gradient untouched
                    for p in self.actor_params:
                        p.grad = None
                norms = [nn.utils.clip_grad_norm_(ps, cfg.max_grad_norm) for ps in self.param_groups]
                grad_norm = norms[0] if len(norms) == 1 else torch.stack(norms).square().sum().sqrt()
                for opt in opts.values():
                    opt.step()
                with torch.no_grad():
                    terms = {"losses/policy": pg_loss, "losses/value": v_loss, "losses/bounds": bounds,
                             "losses/entropy": entropy, "losses/approx_kl": ((ratio - 1) - log_ratio).mean(),
                             "losses/clipfrac": ((ratio - 1).abs() > cfg.clip).float().mean(),
                             "losses/grad_norm": grad_norm}
                    if aux is not None:
                        terms["losses/aux"] = aux
                for k, t in terms.items():
                    sums[k] = sums.get(k, 0.0) + float(t.detach())
                n += 1
        self.updates += 1
        out = {k: s / max(n, 1) for k, s in sums.items()}
        if cfg.lr_schedule == "adaptive" and not warmup:
            self.adapt_lr(out["losses/approx_kl"])
        var_ret = float(b_ret.var())
        out["charts/explained_variance"] = float("nan") if var_ret == 0 else 1 - float((b_ret - b_val).var()) / var_ret
        out["charts/action_std"] = float(self.log_std.exp().mean())
        out["charts/lr"] = float(self.optimizer.param_groups[0]["lr"])
        if self.critic_optimizer is not None:
            out["charts/critic_lr"] = float(self.critic_optimizer.param_groups[0]["lr"])
        return out

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """The optimisers by checkpoint prefix: ``optim.`` (actor, or everything), ``optim_critic.``."""
        out = {"optim.": self.optimizer}
        if self.critic_optimizer is not None:
            out["optim_critic."] = self.critic_optimizer
        return out

    def adapt_lr(self, kl: float) -> float:
        """rl_games' KL-adaptive step size: keeps each update's policy change near kl_target."""
        cfg = self.cfg
        lr = self.optimizer.param_groups[0]["lr"]
        if kl > 2.0 * cfg.kl_target:
            lr = max(lr / 1.5, cfg.lr_min)
        elif kl < 0.5 * cfg.kl_target:
            lr = min(lr * 1.5, cfg.lr_max)
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        return lr

    # --- state for checkpoints ------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        """Named modules whose tensors make up the learner's state."""
        return {"actor": self.actor, "critic": self.critic, "obs_norm": self.obs_norm, "value_norm": self.value_norm}

    def state_tensors(self) -> dict[str, torch.Tensor]:
        """Every tensor needed to resume (weights, normalisers, log-std), flat and named."""
        out = {f"{name}.{k}": v for name, m in self.modules().items() for k, v in m.state_dict().items()}
        out["log_std"] = self.log_std.detach()
        return out

    def load_modules(self, tensors: dict[str, torch.Tensor], names: tuple[str, ...],
                     required: tuple[str, ...] = ("actor", "obs_norm")) -> None:
        """Warm start: load the named modules from flat ``tensors`` (strict per module); a module the
        tensors do not hold stays as it is unless it is ``required`` (a torch RuntimeError then)."""
        for name in names:
            part = {k[len(name) + 1:]: v for k, v in tensors.items() if k.startswith(name + ".")}
            if part or name in required:
                self.modules()[name].load_state_dict(part, strict=True)

    def load_state_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        """Inverse of state_tensors (strict: missing or extra names are errors)."""
        for name, m in self.modules().items():
            prefix = name + "."
            m.load_state_dict({k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}, strict=True)
        with torch.no_grad():
            self.log_std.copy_(tensors["log_std"])


def train(cfg: PPOConfig, env: VecEnv, actor: nn.Module, critic: nn.Module, total_env_steps: int,
          on_update: Callable[[int, dict[str, float]], Any] | None = None, device: str = "cpu") -> PPO:
    """Train for ``total_env_steps`` and return the learner (the simple loop tests call)."""
    ppo = PPO(cfg, actor, critic, env.obs_dim, env.act_dim, device)
    obs = env.reset()
    while ppo.env_steps < total_env_steps:
        t0 = time.perf_counter()
        ro, obs, stats = ppo.collect(env, obs)
        stats.update(ppo.update(ro))
        stats["charts/sps"] = env.num_envs * cfg.horizon / (time.perf_counter() - t0)
        if on_update is not None:
            on_update(ppo.env_steps, stats)
    return ppo


class GymVecEnv:
    """A Gymnasium vector env (created with ``autoreset_mode=SAME_STEP``) as a torch VecEnv."""

    def __init__(self, env: Any, device: str = "cpu"):
        import gymnasium as gym

        if env.metadata.get("autoreset_mode") not in (gym.vector.AutoresetMode.SAME_STEP, None):
            raise ValueError("GymVecEnv needs autoreset_mode=AutoresetMode.SAME_STEP")
        self.env, self.device = env, torch.device(device)
        self.num_envs = env.num_envs
        self.obs_dim = int(np.prod(env.single_observation_space.shape))
        self.act_dim = int(np.prod(env.single_action_space.shape))
        self._scale = torch.as_tensor(env.single_action_space.high, dtype=torch.float32)

    def _t(self, x: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x), dtype=torch.float32, device=self.device)

    def reset(self) -> torch.Tensor:
        obs, _ = self.env.reset()
        return self._t(obs).reshape(self.num_envs, -1)

    def step(self, action: torch.Tensor):
        """Actions in [-1, 1] are scaled to the action space's bounds."""
        a = (action.cpu() * self._scale).numpy()
        obs, rew, term, trunc, info = self.env.step(a)
        out = {}
        if "final_obs" in info:
            final = self._t(obs).reshape(self.num_envs, -1).clone()
            for i in np.flatnonzero(info["_final_obs"]):
                final[i] = self._t(info["final_obs"][i]).reshape(-1)
            out["final_obs"] = final
        return (self._t(obs).reshape(self.num_envs, -1), self._t(rew), torch.as_tensor(term),
                torch.as_tensor(trunc), out)
