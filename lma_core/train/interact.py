"""Stage 3, the multi-agent interaction stage (paper §3.3 Alg. 3, §4.2-4.3, A.5-A.8).

Two players start from one trained task policy (each its own copy) and learn by self-play to
rally (reward r_g) or to win points (r_g + r_match, +-100)::

    o_k = [s_t, s_g, s_mi] of seat k        (s_mi: opponent pelvis + racket, history 1/4/8, A.8)
    learner seat k: PPO on InteractPolicy_k  (the method decides what it adds and what trains,
                                              lma_core.train.methods)
    other seat: its own policy, frozen       (swap every ``swap_every`` updates, lma_core.train.selfplay)
    a_k = prior.decode(s_t, z'_k)            (opaque to this code: PD targets or pose features)

The reward is the env's: r_g in a rally, r_g + r_match in a match (§4.1), with no style reward
(the tennis task stage's AMP term is not part of the interaction stage). The project's one PPO drives each seat (``norm_obs`` off: every module normalises its own input, so
a frozen pi_h keeps its task-stage normaliser and acts exactly as it did). ``InteractTrainer`` is
what the shared runner drives; it also dumps weight snapshots every ``snapshot_every`` updates
(``snapshots/update_*.json``, for the Elo round robin of the evaluation).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import torch
from torch import Tensor

from lma_core.config.loader import to_dict
from lma_core.errors import ConfigError, InputFileError
from lma_core.train import checkpoint as ck
from lma_core.train import runner
from lma_core.train.config import PPOConfig, RunConfig
from lma_core.train.interact_env import InteractEnv, evaluate_pair, make_interact_env, prior_tier
from lma_core.models.policy import RunningNorm
from lma_core.train.methods import METHODS, InteractCritic, InteractPolicy, MethodName, WidenedTaskCritic
from lma_core.train.placement import run_device
from lma_core.train.ppo import PPO
from lma_core.train.selfplay import SwapSchedule

KIND = "interact_policy"
"""Checkpoint kind of interaction-stage runs (both seats' policies; ``method`` says which)."""


@dataclass(frozen=True, kw_only=True)
class InteractEnvConfig:
    """The two-player sport environment of the interaction stage."""

    sport: Literal["table_tennis", "tennis"] = "table_tennis"
    """Which sport (the task policy must be trained for it)."""
    task: Literal["rally", "match"] = "rally"
    """Cooperative rally (reward r_g) or competitive match (r_g + r_match, +-100 per point)."""
    sport_preset: str = ""
    """Sport preset name or TOML path ("" = ``presets/<sport>.toml``)."""
    sport_overrides: tuple[str, ...] = ()
    """``a.b=value`` overrides applied to the sport preset."""
    num_envs: int = 512
    """Parallel two-player worlds (paper: 512 in the interaction stage)."""
    physics_threads: int = 2
    """Threads of the MuJoCo backend."""
    opp_history: int = 1
    """Opponent states in s_mi (paper A.8: 1, 4 or 8)."""
    opponent_deterministic: bool = False
    """The frozen seat plays its policy's mean instead of sampling it."""
    ball_model: Literal["batched", "mujoco"] = "batched"
    """Latent tier only (a kinematic prior): the vectorised ball world or MuJoCo itself (the reference)."""
    eval_envs: int = 16
    """Worlds of the evaluation env (both seats deterministic)."""
    eval_max_s: float = 60.0
    """Simulated seconds after which an evaluation stops even if fewer episodes ended."""


@dataclass(frozen=True, kw_only=True)
class InteractNetConfig:
    """Sizes of the modules the methods add (paper §4.2, A.6, A.7)."""

    adjuster_hidden: tuple[int, ...] = (1024, 512)
    """pi_LMA hidden layers (paper; A.6 also [1024] and [1024, 512, 512, 256])."""
    residual_hidden: tuple[int, ...] = (1024, 512)
    """pi_res hidden layers (method iv)."""
    film_hidden: tuple[int, ...] = (1024, 512)
    """pi_FiLM hidden layers (method v)."""
    film_identity_init: bool = True
    """pi_FiLM starts at c = 1, b = 0 (the modulated pi_h is pi_h), else a small random output."""
    strategy_hidden: tuple[int, ...] = ()
    """pi_strategy hidden layers (A.7: "the same architecture as pi_h"; () = pi_h's)."""
    critic_hidden: tuple[int, ...] = (2048, 1024, 512)
    """Value-function hidden layers (one critic per seat, on [s_t, s_g, s_mi])."""
    activation: Literal["silu", "relu", "elu", "tanh"] = "silu"
    """Hidden activation of the new modules (paper: SiLU)."""
    obs_clip: float = 5.0
    """Normalised inputs of the new modules are clipped to +-this."""


@dataclass(frozen=True, kw_only=True)
class ExplorationConfig:
    """Fixed log-std of each segment of the learner's action (PPO samples around the means)."""

    task: float = -1.0
    """a_h when pi_h (or what modulates it) learns (PULSE: -1, std 0.37)."""
    adjuster: float = -1.0
    """dz of pi_LMA (z moves by eta times this noise)."""
    residual: float = -2.9
    """a_res of the residual action policy (PHC's fixed action log-std)."""
    strategy: float = -1.0
    """u of the strategy network (pre-tanh p_ball*)."""


@dataclass(frozen=True, kw_only=True)
class InteractConfig:
    """Train one interaction-stage method by self-play from a trained task policy."""

    task_policy: str = ""
    """Stage-2 checkpoint (``lma train task``) both seats start from; relative to the repository root."""
    method: MethodName = "lma_frozen"
    """Which method (lma_core.train.methods.METHODS; paper i-xi)."""
    eta: float = 1e-4
    """Adjustment scale in z' = z + eta * dz (paper 1e-4; A.5 sweeps 1e-8 ... 1)."""
    kl_weight: float = 0.5
    """w_KL of method vi, J - w_KL KL(pi_h' || pi_h)."""
    critic_init: Literal["task", "fresh"] = "task"
    """Each seat's critic: "task" starts as the task stage's critic, widened by s_mi with zero
    weights (``methods.WidenedTaskCritic``; ``net.critic_hidden`` is then the task critic's), and
    needs a task-policy file that kept it (``lma train export --keep-critic``); "fresh" a new
    critic of ``net.critic_hidden``. Measured: with a fresh critic and 20 critic-only updates, the
    60M-step table-tennis policy lost its returns in 100 updates even in its own task stage."""
    swap_every: int = 500
    """Updates between swaps of the learning seat (paper: 500)."""
    snapshot_every: int = 2000
    """Weight snapshots every this many updates for the Elo tournament (paper: every 2000 steps; 0 = none)."""
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(init_log_std=-1.0, clip_actions=0.0, norm_obs=False,
                                                             minibatch_size=8192))
    """PPO settings (self-play minibatch 8192; ``norm_obs`` must stay off, see the module docstring)."""
    run: RunConfig = field(default_factory=RunConfig)
    """Budget, checkpoints, logging."""
    env: InteractEnvConfig = field(default_factory=InteractEnvConfig)
    """The two-player environment."""
    net: InteractNetConfig = field(default_factory=InteractNetConfig)
    """Sizes of the added modules."""
    log_std: ExplorationConfig = field(default_factory=ExplorationConfig)
    """Exploration noise per action segment."""

    def __post_init__(self) -> None:
        if self.ppo.norm_obs:
            raise ValueError("ppo.norm_obs must be false in the interaction stage: each module normalises its own "
                             "input (a frozen pi_h keeps its task-stage normaliser)")
        if self.eta < 0:
            raise ValueError(f"eta must be >= 0, found {self.eta}")
        if self.swap_every < 1:
            raise ValueError(f"swap_every must be >= 1, found {self.swap_every}")


def load_start_policy(path: str | Path):
    """The task policy both seats start from, with its checkpoint JSON (clear errors)."""
    from lma_core.train.task import load_task_policy
    from lma_core.train.tracker import resolve_data_path

    p = resolve_data_path(str(path)) if str(path) else Path("")
    if not str(path) or not p.with_suffix(".json").is_file():
        raise InputFileError(p, "no task-policy checkpoint here: train one with `lma train task`, pass "
                                "--task-policy CKPT or set task_policy in the preset")
    policy, meta = load_task_policy(p.with_suffix(".json"))
    return policy, {**meta, "_path": str(p.with_suffix(".json"))}


def load_task_critic(path: str | Path, task_arch: dict[str, Any]) -> tuple[torch.nn.Module, RunningNorm]:
    """The task stage's critic MLP (on its normalised ``[s_t, s_g]``) and value normaliser from a
    task-policy checkpoint; a clear error when the file was exported without them."""
    from lma_core.models.mlp import MLP

    tensors, _ = ck.load_checkpoint(path)
    crit = {k[len("critic.net."):]: v for k, v in tensors.items() if k.startswith("critic.net.")}
    vn = {k[len("value_norm."):]: v for k, v in tensors.items() if k.startswith("value_norm.")}
    if not crit or not vn:
        raise InputFileError(path, "holds no critic (critic.* and value_norm.* tensors), which critic_init = \"task\" "
                                   "starts from: export the task run with `lma train export --keep-critic`, or set "
                                   "critic_init = \"fresh\"")
    mlp = MLP(int(task_arch["s_dim"]) + int(task_arch["g_dim"]), tuple(task_arch["critic_hidden"]), 1,
              task_arch["activation"])
    norm = RunningNorm(1, clip=0.0)
    try:
        mlp.load_state_dict(crit, strict=True)
        norm.load_state_dict(vn, strict=True)
    except RuntimeError as e:
        raise InputFileError(path, f"its critic does not fit arch.critic_hidden {task_arch['critic_hidden']} "
                                   f"({' '.join(str(e).split())[:200]})") from None
    return mlp, norm


class InteractTrainer:
    """Self-play PPO over two seats; the object ``runner.run`` drives."""

    kind = KIND

    def __init__(self, cfg: InteractConfig, out_dir: str | Path | None = None, preset_hash: str = "",
                 task_policy: str | Path | None = None):
        self.cfg, self.preset_hash = cfg, preset_hash
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.device = run_device(cfg.run)
        torch.manual_seed(cfg.run.seed)
        torch.set_num_threads(cfg.run.torch_threads)
        base, self.task_meta = load_start_policy(task_policy or cfg.task_policy)
        self.task_arch = dict(self.task_meta["arch"])
        sport = self.task_arch.get("sport")
        if sport is not None and sport != cfg.env.sport:
            raise InputFileError(self.task_meta["_path"], f"task policy was trained for {sport!r}, this run is {cfg.env.sport!r}")
        self.tier = prior_tier(self.task_arch)
        self.schedule = SwapSchedule(cfg.swap_every)
        env = make_interact_env(cfg.env, self.task_arch, cfg.env.num_envs, cfg.run.seed, cfg.run.backend, self.device)
        self.dims = {"s_dim": int(env.reset()["s_t"].shape[-1]), "g_dim": int(self.task_arch["g_dim"]),
                     "mi_dim": 6 * cfg.env.opp_history}
        if self.dims["s_dim"] != int(self.task_arch["s_dim"]):
            raise InputFileError(self.task_meta["_path"], f"task policy reads s_t of size {self.task_arch['s_dim']}, "
                                                          f"the env gives {self.dims['s_dim']}")
        self.net_arch = {**to_dict(cfg.net)}
        self.log_std = to_dict(cfg.log_std)
        self.policies = [InteractPolicy(cfg.method, base, self.dims, self.net_arch, self.log_std, cfg.eta).to(self.device)
                         for _ in range(2)]
        self.env = InteractEnv(env, self.policies, learner=0, opponent_deterministic=cfg.env.opponent_deterministic)
        obs_dim, act_dim = self.env.obs_dim, self.env.act_dim
        self.ppos = []
        task_critic = load_task_critic(self.task_meta["_path"], self.task_arch) if cfg.critic_init == "task" else None
        for pol in self.policies:
            if task_critic is None:
                critic = InteractCritic(obs_dim, cfg.net.critic_hidden, cfg.net.activation, cfg.net.obs_clip)
            else:
                critic = WidenedTaskCritic(copy.deepcopy(task_critic[0]), base.obs_norm, self.dims["mi_dim"], cfg.net.obs_clip)
            aux = pol.kl_penalty(cfg.kl_weight) if METHODS[cfg.method].pi_h == "kl" else None
            ppo = PPO(cfg.ppo, pol, critic, obs_dim, act_dim, device=self.device, aux_loss=aux)
            if task_critic is not None:
                ppo.value_norm.load_state_dict(task_critic[1].state_dict())
            self.ppos.append(ppo)
        self.obs = self.env.reset()
        self._eval_env = None

    @property
    def env_steps(self) -> int:
        return sum(p.env_steps for p in self.ppos)

    @property
    def updates(self) -> int:
        return sum(p.updates for p in self.ppos)

    def iteration(self) -> dict[str, float]:
        """One rollout + PPO update of the seat whose turn it is; snapshots on schedule."""
        seat = self.schedule.learner(self.updates)
        if seat != self.env.learner:
            self.obs = self.env.set_learner(seat)
        ppo, pol = self.ppos[seat], self.policies[seat]
        self.env.clear_stats()
        ro, self.obs, m = ppo.collect(self.env, self.obs)
        m.update(ppo.update(ro))
        pol.update_norms(ro.obs)  # after the update: the rollout's log-probs were taken with the old statistics
        ppo.critic.update_norm(ro.obs.reshape(-1, ro.obs.shape[-1]))
        m.update({f"charts/{k}": v for k, v in self.env.summary().items()})
        m["charts/learner"] = float(seat)
        m["charts/phase"] = float(self.schedule.phase(self.updates - 1))
        if self.cfg.snapshot_every > 0 and self.updates % self.cfg.snapshot_every == 0 and self.out_dir is not None:
            self.snapshot()
        return m

    def snapshot(self) -> Path:
        """Weights of both seats now, under ``snapshots/update_<n>`` (kind, method and counts in the JSON)."""
        meta = {**self.meta(), "kind": KIND, "env_steps": self.env_steps, "updates": self.updates}
        return ck.save_checkpoint(self.out_dir / "snapshots" / f"update_{self.updates:08d}", self.weights(), meta)

    def evaluate(self) -> dict[str, float]:
        """Both seats deterministic in a separate env until ``run.eval_episodes`` episodes ended."""
        if self._eval_env is None:
            self._eval_env = make_interact_env(self.cfg.env, self.task_arch, self.cfg.env.eval_envs, self.cfg.run.seed + 1,
                                               self.cfg.run.backend, self.device)
        steps = max(1, round(self.cfg.env.eval_max_s / self._eval_env.dt))
        return evaluate_pair(self._eval_env, self.policies, self.cfg.run.eval_episodes, steps, self.cfg.run.seed + 1)

    def arch(self) -> dict[str, Any]:
        """What ``methods.rebuild_policy`` needs (per seat) plus what readers of the file want to know."""
        return {"method": self.cfg.method, "paper": METHODS[self.cfg.method].paper, "eta": self.cfg.eta,
                "critic_init": self.cfg.critic_init,
                "dims": self.dims, "net": self.net_arch, "log_std": self.log_std, "task_arch": self.task_arch,
                "obs_dim": self.env.obs_dim, "act_dim": self.env.act_dim, "segments": self.policies[0].segments(),
                "opp_history": self.cfg.env.opp_history, "sport": self.cfg.env.sport, "task": self.cfg.env.task,
                "tier": self.tier, "control_dt": self.env.dt, "seats": 2}

    def meta(self) -> dict[str, Any]:
        """JSON part of a checkpoint (kind and method at the top level, for the evaluation's readers)."""
        tm = self.task_meta
        return {"arch": self.arch(), "method": self.cfg.method, "sport": self.cfg.env.sport, "task": self.cfg.env.task,
                "config": to_dict(self.cfg), "preset_sha256": self.preset_hash,
                "task_policy": {"path": tm.get("_path"), "tensors_sha256": tm.get("tensors_sha256"),
                                "env_steps": tm.get("env_steps"), "random_weights": bool(tm.get("random_weights", False))},
                "prior": tm.get("prior"), "selfplay": {"swap_every": self.cfg.swap_every,
                                                       "learner": self.schedule.learner(self.updates),
                                                       "seat_updates": [p.updates for p in self.ppos],
                                                       "seat_env_steps": [p.env_steps for p in self.ppos]}}

    def weights(self) -> dict[str, Tensor]:
        """Both seats' actors, critics and normalisers (``seat<k>.*``)."""
        return {f"seat{k}.{n}": v for k, p in enumerate(self.ppos) for n, v in p.state_tensors().items()}

    def state_tensors(self) -> dict[str, Tensor]:
        """Weights + both optimisers + the env's sampling RNG."""
        out = self.weights()
        for k, p in enumerate(self.ppos):
            out.update(ck.optimizer_tensors(p.optimizer, prefix=f"seat{k}.optim."))
        out["rng.env"] = self.env.env.gen.get_state()
        return out

    def load_state_tensors(self, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
        """Resume; the checkpoint must be of the same method, observation layout and task policy."""
        src = meta.get("_path", "checkpoint")
        if meta.get("method") != self.cfg.method:
            raise InputFileError(src, f"checkpoint trains {meta.get('method')!r}, the config {self.cfg.method!r}")
        if meta.get("arch", {}).get("obs_dim") != self.env.obs_dim:
            raise InputFileError(src, "checkpoint was made for another observation size (opponent history?)")
        want = meta.get("task_policy", {}).get("tensors_sha256")
        if want != self.task_meta.get("tensors_sha256"):
            raise InputFileError(src, f"run started from task policy {meta.get('task_policy', {}).get('path')}, "
                                      f"not {self.task_meta.get('_path')}")
        for k, p in enumerate(self.ppos):
            pre = f"seat{k}."
            p.load_state_tensors({n[len(pre):]: v for n, v in tensors.items() if n.startswith(pre) and ".optim." not in n})
            ck.load_optimizer_tensors(p.optimizer, tensors, prefix=f"seat{k}.optim.")
            p.updates = int(meta["selfplay"]["seat_updates"][k])
            p.env_steps = int(meta["selfplay"]["seat_env_steps"][k])
        if "rng.env" in tensors:
            try:
                self.env.env.gen.set_state(tensors["rng.env"])
            except RuntimeError:
                import sys

                print(f"warning: {src} holds the env's RNG state of another device; drawing from the seed again",
                      file=sys.stderr)
        self.obs = self.env.reset()
        self.env.learner = 0
        self.obs = self.env.set_learner(self.schedule.learner(self.updates))

    def close(self) -> None:
        """Release the envs' physics threads."""
        self.env.env.close()
        if self._eval_env is not None:
            self._eval_env.close()


PROGRESS_KEYS = ("charts/J", "charts/rally_hits", "charts/learner", "charts/reward_task")
"""Shown on the progress line."""
CURVE_KEYS = ("eval/J", "eval/rally_hits", "charts/J_seat0", "charts/J_seat1", "losses/value", "losses/aux", "charts/sps")


def train_interact(cfg: InteractConfig, out_dir: str | Path, resume: bool = False, preset_hash: str = "",
                   task_policy: str | Path | None = None) -> dict[str, Any]:
    """Train (or resume) one method into ``out_dir``; returns the run summary."""
    trainer = InteractTrainer(cfg, out_dir, preset_hash, task_policy)
    try:
        return runner.run(trainer, cfg.run, out_dir, resume=resume, progress_keys=PROGRESS_KEYS,
                          best_key="eval/J", curve_keys=CURVE_KEYS)
    finally:
        trainer.close()


def resolve_interact_preset(sport: str | None, preset: str | None) -> str:
    """The preset a ``lma train interact`` call means: ``--preset`` if given, else ``interact_<sport>_cpu``."""
    if sport is not None and sport not in ("table_tennis", "tennis"):
        raise ConfigError("--sport", "sport", f"expected 'table_tennis' or 'tennis', found {sport!r}")
    return preset or f"interact_{sport or 'table_tennis'}_cpu"


def flag_overrides(sport: str | None, task: str | None, method: str | None, seed: int | None) -> list[str]:
    """``--sport/--task/--method/--seed`` as preset overrides (applied after the preset, before ``--set``)."""
    if method is not None and method not in METHODS:
        raise ConfigError("--method", "method", f"unknown method {method!r}; known: {', '.join(METHODS)}")
    if task is not None and task not in ("rally", "match"):
        raise ConfigError("--task", "env.task", f"expected 'rally' or 'match', found {task!r}")
    out = [f'env.sport="{sport}"'] if sport else []
    out += [f'env.task="{task}"'] if task else []
    out += [f'method="{method}"'] if method else []
    return out + ([f"run.seed={int(seed)}"] if seed is not None else [])
