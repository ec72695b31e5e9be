"""Stage 2, the task stage (paper §3.2 Eq. 2, Alg. 2, A.2): one player returns the machine's balls
by steering the latent z of the frozen motion prior.

Per control step, for N task-mode worlds of ``lma_core.sim.vec_env.SportVecEnv``::

    obs = [s_t, s_g] (373) --pi_h (PPO actor)--> a_h (d_z), sampled with std exp(-1)
    z = mu_R(s_t) + a_h            (frozen learned prior R, PULSE residual)
    a = pi_l(s_t, z) (69)          (frozen decoder) -> PD targets -> physics
    r = r_g (Eq. 5 / Eq. 6)        table tennis
    r = 0.5 r_g + 0.5 r_AMP        tennis (the env's style-reward hook, weights from the sport preset)

``LatentTaskEnv`` hides the frozen prior inside the environment, so the project's one PPO sees an
ordinary VecEnv whose action is a_h: nothing of the prior is in PPO's optimiser, and the prior
only ever runs under ``no_grad``. ``TaskTrainer`` is what the shared runner drives (progress, CSV
metrics, atomic checkpoints, resume, evaluation, curves). The sport env's physics and every tensor
(env, prior, pi_h, critic, PPO buffers, discriminator, ball statistics) follow ``cfg.run.backend`` /
``cfg.run.device``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import torch
from torch import Tensor

from lma_core.config.loader import to_dict
from lma_core.errors import ConfigError, InputFileError
from lma_core.models.policy import Critic
from lma_core.models.task_policy import PRIOR_PREFIX, PULSE_LOG_STD, FrozenPrior, TaskActor, TaskPolicy
from lma_core.sim.observations import PROPRIO_DIM, TASK_DIM
from lma_core.skeleton.smpl import BODY_NAMES
from lma_core.train import checkpoint as ck
from lma_core.train import runner
from lma_core.train.amp import AMPConfig, AMPStyle, amp_observation, sample_clip_transitions, select_clips
from lma_core.train.config import PPOConfig, RunConfig, VAEConfig
from lma_core.train.placement import run_device
from lma_core.train.ppo import PPO
from lma_core.train.task_eval import TaskStats, corner_targets, evaluate

KIND = "task_policy"
"""Checkpoint kind of stage-2 runs."""


@dataclass(frozen=True, kw_only=True)
class TaskEnvConfig:
    """The task-mode sport environment the policy trains and is evaluated in."""

    sport: Literal["table_tennis", "tennis"] = "table_tennis"
    """Which sport (paper Eq. 5 for table tennis, Eq. 6 + AMP for tennis)."""
    sport_preset: str = ""
    """Sport preset name or TOML path ("" = ``presets/<sport>.toml``)."""
    sport_overrides: tuple[str, ...] = ()
    """``a.b=value`` overrides applied to the sport preset (e.g. ``launch.speed=[3.5, 4.0]``)."""
    num_envs: int = 2048
    """Parallel worlds collecting experience (paper: 2048 in the task stage)."""
    physics_threads: int = 2
    """Threads of the MuJoCo backend."""
    eval_envs: int = 32
    """Worlds of the evaluation environment."""
    eval_max_s: float = 120.0
    """Simulated seconds after which an evaluation stops even if fewer episodes ended."""
    eval_fixed_targets: bool = False
    """Also evaluate with p_ball* fixed at the four corners in every training evaluation (5x cost)."""
    ball_model: Literal["batched", "mujoco"] = "batched"
    """Latent tier only (a kinematic prior): the vectorised ball world or MuJoCo itself (the reference)."""


@dataclass(frozen=True, kw_only=True)
class TaskNetConfig:
    """Hidden sizes of pi_h and its critic."""

    actor_hidden: tuple[int, ...] = (2048, 1024, 512)
    """pi_h hidden layers (paper Table 1)."""
    critic_hidden: tuple[int, ...] = (2048, 1024, 512)
    """Value-function hidden layers."""
    activation: Literal["silu", "relu", "elu", "tanh"] = "silu"
    """Hidden activation (paper: SiLU)."""


@dataclass(frozen=True, kw_only=True)
class TaskConfig:
    """Train the task policy pi_h on one sport with the motion prior frozen."""

    prior: str = "presets/weights/prior_full.json"
    """Trained motion-prior checkpoint (``lma train prior``); relative to the repository root."""
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(init_log_std=PULSE_LOG_STD, clip_actions=0.0))
    """PPO settings (PULSE: fixed log-std -1 on a_h, no action clipping)."""
    run: RunConfig = field(default_factory=RunConfig)
    """Budget, checkpoints, logging."""
    env: TaskEnvConfig = field(default_factory=TaskEnvConfig)
    """The sport environment."""
    net: TaskNetConfig = field(default_factory=TaskNetConfig)
    """Network sizes."""
    amp: AMPConfig = field(default_factory=AMPConfig)
    """Style reward (paper: tennis only)."""
    init_from: str = ""
    """Start pi_h (and its observation normaliser) from this task-policy checkpoint, e.g. a shipped
    one, for a new run with changed settings; not its optimiser, log-std or step count. Its prior
    must be this run's. "" = from scratch."""
    init_critic: bool = True
    """With ``init_from``: also take its critic and value normaliser when the file has them
    (``lma train export --keep-critic``). Measured on the 60M-step latent table-tennis policy,
    continued at lr 1e-4 with 20 critic-only updates first: with its own critic the training
    return rate held 0.26-0.40 over 60 updates; with a fresh one it fell to 0.004 by update 115
    (a fresh critic plateaued at explained variance 0.76 after 100 warm-up updates, the trained
    one 0.85), so false is for that experiment, not for use."""


# --- the frozen prior -------------------------------------------------------------------------

def load_frozen_prior(path: str | Path) -> tuple[FrozenPrior, dict[str, Any]]:
    """pi_l and R of a motion-prior checkpoint, frozen; checks they fit the sport envs."""
    from lma_core.train.distill import load_prior
    from lma_core.train.tracker import resolve_data_path

    p = _require_prior(resolve_data_path(str(path)))
    if ck.load_meta(p).get("arch", {}).get("tier") == "latent":  # the kinematic tier's prior, same interface
        from lma_core.train.kinematic_prior import load_kinematic_prior

        kprior, meta = load_kinematic_prior(p)
        return kprior, {**meta, "_path": str(p)}
    vae, meta = load_prior(p)
    if vae.s_dim != PROPRIO_DIM:
        raise InputFileError(p, f"prior reads s_t of size {vae.s_dim}, the sport envs give {PROPRIO_DIM}")
    meta = {**meta, "_path": str(p)}
    return FrozenPrior(vae), meta


def _require_prior(p: Path) -> Path:
    if not p.with_suffix(".json").is_file():
        raise InputFileError(p, "no motion-prior checkpoint here: train one with `lma train prior`, pass "
                                "--prior CKPT, or develop with --random-prior prior_cpu")
    return p


def save_random_prior(stem: str | Path, vae: VAEConfig, seed: int = 0) -> Path:
    """A prior checkpoint of the right shape with random weights, marked as such (development only)."""
    from lma_core.models.vae import MotionVAE
    from lma_core.train.tracking import REF_FEATURES_PER_FRAME

    torch.manual_seed(seed)
    model = MotionVAE(PROPRIO_DIM, REF_FEATURES_PER_FRAME, 69, vae.latent_dim, vae.encoder_hidden,
                      vae.decoder_hidden, vae.prior_hidden, vae.activation, vae.residual_encoder)
    meta = {"kind": "prior", "arch": model.arch(), "random_weights": True, "env_steps": 0, "updates": 0,
            "note": "untrained motion prior with random weights, for developing later stages only"}
    return ck.save_checkpoint(stem, {f"vae.{k}": v for k, v in model.state_dict().items()}, meta)


# --- the environment PPO sees -----------------------------------------------------------------

class AMPRewardHook:
    """The env's style-reward hook: r_AMP of this step's transition s_t -> s_{t+1} of player 0.

    ``begin(s_t)`` is called by ``LatentTaskEnv`` before each step (the env hands the hook only
    the state after the step). Transitions of unstable worlds get 0 and are not learned from.
    """

    def __init__(self, style: AMPStyle):
        self.style = style
        self._prev: Tensor | None = None
        self.last_mean = float("nan")

    def begin(self, s_t: Tensor) -> None:
        """Remember s_t of the transition about to happen."""
        self._prev = s_t

    def __call__(self, *, state: Any, obs: dict[str, Tensor]) -> Tensor:
        s_next = obs["s_t"][:, 0]
        if self._prev is None:
            raise RuntimeError("AMPRewardHook.begin() must be called before each env step")
        amp_obs = amp_observation(self._prev.to(s_next), s_next)
        ok = torch.isfinite(amp_obs).all(-1) & ~state.unstable.to(amp_obs.device).bool()
        # branch-free (no host sync per step): every row is scored, the bad ones get 0 and are not learned from
        r = torch.where(ok, self.style.reward(amp_obs.nan_to_num(0.0, 0.0, 0.0)).to(s_next.dtype), 0.0)
        self.style.record(amp_obs, ok)
        self.last_mean = r.mean()
        return r.unsqueeze(-1)


class LatentTaskEnv:
    """A task-mode SportVecEnv as PPO's VecEnv: observation [s_t, s_g], action a_h (see module doc)."""

    def __init__(self, env: Any, prior: FrozenPrior, hook: AMPRewardHook | None = None):
        if env.num_players != 1 or env.mode != "task":
            raise ConfigError("LatentTaskEnv", "env", "needs a one-player task-mode SportVecEnv")
        if env.action_dim != prior.act_dim:
            raise ConfigError("LatentTaskEnv", "prior", f"prior outputs {prior.act_dim} actions, the env takes {env.action_dim}")
        self.env, self.prior, self.hook = env, prior, hook
        self.device = env.device
        self.num_envs = env.num_worlds
        self.obs_dim = PROPRIO_DIM + TASK_DIM
        self.act_dim = prior.latent_dim
        self.dt = env.dt
        self.stats = TaskStats(self.num_envs, device=self.device)
        self._s: Tensor | None = None

    @staticmethod
    def flat(obs: dict[str, Tensor]) -> Tensor:
        """[s_t, s_g] of player 0."""
        return torch.cat([obs["s_t"][:, 0], obs["s_g"][:, 0]], -1)

    def reset(self) -> Tensor:
        """Reset every world; returns [N, 373]."""
        obs = self.env.reset()
        self._s = obs["s_t"][:, 0]
        return self.flat(obs)

    @torch.no_grad()
    def step(self, a_h: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict]:
        """Decode a = pi_l(s_t, mu_R(s_t) + a_h), step the sport env, update the ball statistics."""
        s = self._s
        a = self.prior(s, a_h.to(s))
        if self.hook is not None:
            self.hook.begin(s)
        target = self.env.ball_target[:, 0].clone()
        obs, r, term, trunc, info = self.env.step(a.unsqueeze(1))
        r = r[:, 0].float()
        self.stats.update(info, r, target, term, trunc)
        self._s = obs["s_t"][:, 0]
        log = {"reward_task": info["reward_terms"]["task"][:, 0].mean()}
        if self.hook is not None:
            log["reward_amp"] = self.hook.last_mean
        out = {"log": log}
        if "final_obs" in info:
            out["final_obs"] = self.flat(info["final_obs"])
        return self.flat(obs), r, term, trunc, out


def load_task_sport(cfg: TaskEnvConfig):
    """The sport preset of the run, with its overrides, checked against ``env.sport``."""
    from lma_core.sim.sport import load_sport

    preset = load_sport(cfg.sport_preset or cfg.sport, list(cfg.sport_overrides))
    if preset.sport != cfg.sport:
        raise ConfigError(cfg.sport_preset, "env.sport", f"the sport preset describes {preset.sport!r}, not {cfg.sport!r}")
    return preset


def make_sport_env(cfg: TaskEnvConfig, num_worlds: int, seed: int, style_reward: Any = None,
                   backend: str = "mujoco", device: str | torch.device = "cpu", tier: str = "physics"):
    """A task-mode SportVecEnv for the configured sport.

    ``tier="physics"``: simulated humanoids on ``backend`` (mujoco | warp) and ``device``;
    ``tier="latent"``: kinematic bodies moved by the kinematic prior's decoder over the ball world
    ``cfg.ball_model`` (CPU). The tier follows from the prior checkpoint (:func:`latent_world.prior_tier`).
    """
    from lma_core.sim.vec_env import SportVecEnv

    preset = load_task_sport(cfg)
    if tier == "latent":
        from lma_core.train.latent_world import make_latent_backend

        if str(device) != "cpu":
            raise ConfigError("--device", "run.device", "the latent tier's world runs on the CPU only")
        backend = make_latent_backend(preset, num_worlds, 1, ball=cfg.ball_model, threads=cfg.physics_threads)
    return SportVecEnv(preset, num_worlds, 1, mode="task", backend=backend, seed=seed,
                       device=device, style_reward=style_reward, num_threads=cfg.physics_threads)


# --- the trainer ------------------------------------------------------------------------------

class TaskTrainer:
    """PPO on pi_h with the prior frozen; the object ``runner.run`` drives."""

    kind = KIND

    def __init__(self, cfg: TaskConfig, prior_path: str | Path | None = None, preset_hash: str = ""):
        self.cfg, self.preset_hash = cfg, preset_hash
        self.device = run_device(cfg.run)
        torch.manual_seed(cfg.run.seed)
        torch.set_num_threads(cfg.run.torch_threads)
        self.prior, self.prior_meta = load_frozen_prior(prior_path or cfg.prior)
        self.prior.to(self.device)
        self.style: AMPStyle | None = None
        hook = None
        if cfg.amp.enabled:
            sport = load_task_sport(cfg.env)
            if sport.reward.style_weight <= 0:
                raise ConfigError(cfg.env.sport_preset or cfg.env.sport, "reward.style_weight",
                                  "AMP is on (amp.enabled) but the sport preset gives the style reward weight 0")
            self.style = build_amp(cfg.amp, sport.physics.control_dt, cfg.run.seed).to(self.device)
            hook = AMPRewardHook(self.style)
        env = self.make_env(cfg.env.num_envs, cfg.run.seed, style_reward=hook)
        self.env = LatentTaskEnv(env, self.prior, hook)
        actor = TaskActor(self.env.obs_dim, self.env.act_dim, cfg.net.actor_hidden, cfg.net.activation)
        critic = Critic(self.env.obs_dim, cfg.net.critic_hidden, cfg.net.activation)
        self.ppo = PPO(cfg.ppo, actor, critic, self.env.obs_dim, self.env.act_dim, device=self.device)
        if cfg.init_from:
            self.init_from(cfg.init_from, cfg.init_critic)
        self.obs = self.env.reset()
        self._eval_env = None

    def init_from(self, path: str, with_critic: bool = True) -> None:
        """Load pi_h, its observation normaliser and (``with_critic``, if present) the critic and
        value normaliser of another task-policy checkpoint; the prior must be this run's."""
        from lma_core.train.tracker import resolve_data_path

        src = resolve_data_path(path)
        tensors, meta = ck.load_checkpoint(src, expect_kind=KIND)
        if meta.get("arch", {}).get("obs_dim") != self.env.obs_dim:
            raise InputFileError(src, "init_from: that task policy was made for another observation size")
        if meta.get("prior", {}).get("tensors_sha256") != self.prior_meta.get("tensors_sha256"):
            raise InputFileError(src, f"init_from: that task policy steers prior {meta.get('prior', {}).get('path')}, "
                                      f"not this run's {self.prior_meta.get('_path')}")
        try:
            self.ppo.load_modules(tensors, ("actor", "obs_norm") + (("critic", "value_norm") if with_critic else ()))
        except RuntimeError as e:
            raise InputFileError(src, f"init_from: its networks do not fit this run's sizes "
                                      f"({' '.join(str(e).split())[:200]})") from None

    def make_env(self, num_worlds: int, seed: int, style_reward: Any = None):
        """A task-mode sport env on this run's backend and device, of the prior's tier."""
        from lma_core.train.latent_world import prior_tier

        return make_sport_env(self.cfg.env, num_worlds, seed, style_reward, self.cfg.run.backend, self.device,
                              tier=prior_tier(self.prior_meta))

    @property
    def env_steps(self) -> int:
        return self.ppo.env_steps

    @property
    def updates(self) -> int:
        return self.ppo.updates

    def iteration(self) -> dict[str, float]:
        """One rollout + PPO update (+ discriminator update), with the rollout's ball statistics."""
        self.env.stats.clear()
        ro, self.obs, m = self.ppo.collect(self.env, self.obs)
        m.update(self.ppo.update(ro))
        if self.style is not None:
            m.update(self.style.update())
        m.update({f"charts/{k}": v for k, v in self.env.stats.summary(self.env.dt).items()})
        return m

    def policy(self) -> TaskPolicy:
        """The current deterministic policy (shares the live modules)."""
        return TaskPolicy(self.ppo.actor, self.ppo.obs_norm, self.prior, self.cfg.ppo.init_log_std)

    def evaluate(self) -> dict[str, float]:
        """Deterministic episodes in a separate env (random targets; corners if configured)."""
        if self._eval_env is None:
            self._eval_env = self.make_env(self.cfg.env.eval_envs, self.cfg.run.seed + 1)
        env = self._eval_env
        targets = corner_targets(env.ep.target_x, env.ep.target_y) if self.cfg.env.eval_fixed_targets else None
        pol = self.policy()
        was_training = pol.actor.training
        pol.actor.eval()
        try:
            return evaluate(env, pol, self.cfg.run.eval_episodes, max(1, round(self.cfg.env.eval_max_s / env.dt)),
                            seed=self.cfg.run.seed + 1, targets=targets)
        finally:
            pol.actor.train(was_training)

    def arch(self) -> dict[str, Any]:
        """What TaskPolicy.from_tensors needs."""
        return {"obs_dim": self.env.obs_dim, "latent_dim": self.env.act_dim, "s_dim": PROPRIO_DIM, "g_dim": TASK_DIM,
                "actor_hidden": list(self.cfg.net.actor_hidden), "critic_hidden": list(self.cfg.net.critic_hidden),
                "activation": self.cfg.net.activation, "obs_clip": self.cfg.ppo.obs_clip,
                "log_std": self.cfg.ppo.init_log_std, "prior_arch": self.prior.vae_arch, "control_dt": self.env.dt,
                "sport": self.cfg.env.sport}

    def meta(self) -> dict[str, Any]:
        """JSON part of a checkpoint."""
        pm = self.prior_meta
        out = {"arch": self.arch(), "config": to_dict(self.cfg), "preset_sha256": self.preset_hash,
               "prior": {"path": pm.get("_path"), "tensors_sha256": pm.get("tensors_sha256"),
                         "env_steps": pm.get("env_steps"), "random_weights": bool(pm.get("random_weights", False))},
               "sport_preset": to_dict(self.env.env.preset),
               "skeleton": {"body_names": list(BODY_NAMES), "offsets": "neutral"},
               "obs_norm": {"mean": self.ppo.obs_norm.mean.tolist(), "var": self.ppo.obs_norm.var.tolist(),
                            "count": float(self.ppo.obs_norm.count)}}
        if self.style is not None:
            out["amp"] = {"arch": self.style.disc.arch(), **self.style.source}
        return out

    def weights(self) -> dict[str, Tensor]:
        """Inference tensors: actor, critic, normalisers, log-std, the frozen prior (and D)."""
        out = {**self.ppo.state_tensors(), **{PRIOR_PREFIX + k: v for k, v in self.prior.tensors().items()}}
        if self.style is not None:
            out.update(self.style.weights())
        return out

    def state_tensors(self) -> dict[str, Tensor]:
        """Weights + optimisers + the env's sampling RNG."""
        out = {**self.weights(), **ck.optimizer_tensors(self.ppo.optimizer), "rng.env": self.env.env.gen.get_state()}
        if self.style is not None:
            out.update(self.style.state_tensors())
        return out

    def load_state_tensors(self, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
        """Resume; the checkpoint must come from the same prior and observation layout."""
        src = meta.get("_path", "checkpoint")
        if meta.get("arch", {}).get("obs_dim") != self.env.obs_dim:
            raise InputFileError(src, "checkpoint was made for another observation size")
        want = meta.get("prior", {}).get("tensors_sha256")
        if want != self.prior_meta.get("tensors_sha256"):
            raise InputFileError(src, f"run was trained on prior {meta.get('prior', {}).get('path')} "
                                      f"(sha {str(want)[:12]}), not on {self.prior_meta.get('_path')}")
        if (self.style is None) != ("amp" not in meta):
            raise InputFileError(src, "checkpoint and config disagree on whether AMP is on")
        self.ppo.load_state_tensors(tensors)
        ck.load_optimizer_tensors(self.ppo.optimizer, tensors)
        if self.style is not None:
            self.style.load_state_tensors(tensors)
        if "rng.env" in tensors:
            try:
                self.env.env.gen.set_state(tensors["rng.env"])
            except RuntimeError:  # saved on another device type (the env's generator lives on its device)
                import sys

                print(f"warning: {src} holds the env's RNG state of another device; the balls of this run "
                      "are drawn from the seed again", file=sys.stderr)
        self.ppo.env_steps, self.ppo.updates = int(meta["env_steps"]), int(meta["updates"])
        self.obs = self.env.reset()


def _data_path(p: str) -> Path:
    from lma_core.train.tracker import resolve_data_path

    return resolve_data_path(p)


def build_amp(cfg: AMPConfig, dt: float, seed: int) -> AMPStyle:
    """The discriminator with its bank of real transitions from the configured clips."""
    from lma_core.train.tracker import load_library

    path = _data_path(cfg.motion_lib)
    if not path.is_file():
        raise InputFileError(path, "AMP needs a motion library (build it with the motion tools) or amp.enabled=false")
    lib = load_library(path)
    ids = select_clips(lib, cfg.clips)
    gen = torch.Generator().manual_seed(seed)
    bank = sample_clip_transitions(lib, ids, dt, cfg.real_bank_size, gen)
    names = list(lib.names)
    source = {"motion_lib": str(path), "data_sha256": ck.file_sha256(path), "clips": [names[i] for i in ids.tolist()]}
    return AMPStyle(cfg, bank, seed, source)


PROGRESS_KEYS = ("charts/reward_task", "charts/hit_rate", "charts/return_rate", "charts/fall_rate", "charts/J")
"""Shown on the progress line (``charts/reward`` would include PPO's truncation bootstrap)."""
CURVE_KEYS = ("eval/J", "eval/hit_rate", "eval/return_rate", "eval/landing_error", "eval/fall_rate",
              "charts/landing_error", "charts/episode_return", "charts/reward_amp",
              "charts/amp_reward_real", "losses/amp_d_real", "losses/amp_d_fake", "losses/value", "charts/sps")


def train_task(cfg: TaskConfig, out_dir: str | Path, resume: bool = False, preset_hash: str = "",
               prior_path: str | Path | None = None) -> dict[str, Any]:
    """Train (or resume) pi_h into ``out_dir``; returns the run summary."""
    trainer = TaskTrainer(cfg, prior_path, preset_hash)
    try:
        return runner.run(trainer, cfg.run, out_dir, resume=resume, progress_keys=PROGRESS_KEYS,
                          best_key="eval/score", curve_keys=CURVE_KEYS)
    finally:
        trainer.env.env.close()
        if trainer._eval_env is not None:
            trainer._eval_env.close()


def load_task_policy(path: str | Path) -> tuple[TaskPolicy, dict[str, Any]]:
    """A trained task policy (with its frozen prior) from a checkpoint, ready for inference.

    A file without the prior's tensors, or whose tensors do not fit the architecture its JSON
    describes, is an :class:`InputFileError` naming it (never a raw torch error).
    """
    tensors, meta = ck.load_checkpoint(path, expect_kind=KIND)
    if not any(k.startswith(PRIOR_PREFIX) for k in tensors):
        raise InputFileError(path, f"checkpoint holds no frozen motion prior ({PRIOR_PREFIX}* tensors): "
                                   "a task policy is useless without the prior it steers")
    try:
        return TaskPolicy.from_tensors(tensors, meta["arch"]), meta
    except (KeyError, RuntimeError, TypeError, ValueError) as e:
        problem = " ".join(str(e).split())  # torch's missing/unexpected key lists span lines
        problem = problem if len(problem) <= 300 else problem[:297] + "..."
        raise InputFileError(path, f"tensors do not fit the architecture in its JSON ({type(e).__name__}: {problem})") from None


def resolve_task_preset(sport: str | None, preset: str | None) -> str:
    """The preset a ``lma train task`` call means: ``--preset`` if given, else ``task_<sport>_cpu``."""
    if sport is not None and sport not in ("table_tennis", "tennis"):
        raise ConfigError("--sport", "sport", f"expected 'table_tennis' or 'tennis', found {sport!r}")
    return preset or f"task_{sport or 'table_tennis'}_cpu"


def prepare_prior(cfg: TaskConfig, sport: str | None, prior: str | Path | None, random_prior: str | None,
                  out_dir: str | Path) -> Path:
    """The prior checkpoint a run uses: ``--prior``, else a random one (``--random-prior``), else the preset's.

    Also checks that ``--sport`` agrees with the preset. A random prior is written once into the
    run folder (``random_prior.*``) and reused on ``--resume``.
    """
    if sport is not None and sport != cfg.env.sport:
        raise ConfigError("--sport", "env.sport", f"--sport {sport} but the preset trains {cfg.env.sport}")
    if prior is not None and random_prior is not None:
        raise ConfigError("--random-prior", "prior", "give either --prior or --random-prior, not both")
    if random_prior is not None:
        from lma_core.config.loader import load_preset
        from lma_core.train.config import PriorConfig

        stem = Path(out_dir) / "random_prior"
        if not stem.with_suffix(".json").is_file():
            name = random_prior if random_prior.endswith(".toml") else f"train/{random_prior}"
            save_random_prior(stem, load_preset(name, PriorConfig).vae, cfg.run.seed)
        return stem.with_suffix(".json")
    return _require_prior(_data_path(str(prior) if prior is not None else cfg.prior))


def measure_task_speed(cfg: TaskConfig, prior_path: str | Path, seconds: float = 30.0) -> dict[str, Any]:
    """Steps/s of the sport env alone (zero actions: the ceiling), of the env behind the frozen
    prior (a_h = 0), and of the full training loop (rollout + PPO update [+ D update])."""
    import time

    trainer = TaskTrainer(cfg, prior_path)
    lat, N = trainer.env, trainer.env.num_envs
    try:
        def rate(fn) -> float:
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds / 3:
                n += fn()
            return n / (time.perf_counter() - t0)

        zero_a = torch.zeros(N, 1, lat.env.action_dim, device=lat.device)
        zero_h = torch.zeros(N, lat.act_dim, device=lat.device)
        if lat.hook is not None:
            lat.hook.begin(lat._s)
        env_sps = rate(lambda: (lat.env.step(zero_a), N)[1])
        trainer.obs = lat.reset()
        latent_sps = rate(lambda: (lat.step(zero_h), N)[1])
        trainer.obs = lat.reset()

        def full() -> int:
            before = trainer.env_steps
            trainer.iteration()
            return trainer.env_steps - before

        loop_sps = rate(full)
    finally:
        lat.env.close()
    return {"sport": cfg.env.sport, "num_envs": N, "backend": cfg.run.backend, "device": str(lat.device),
            "physics_threads": cfg.env.physics_threads,
            "torch_threads": cfg.run.torch_threads, "amp": cfg.amp.enabled, "actor_hidden": list(cfg.net.actor_hidden),
            "prior_decoder_hidden": trainer.prior.vae_arch["decoder_hidden"], "env_sps": env_sps,
            "env_with_prior_sps": latent_sps, "train_loop_sps": loop_sps, "loop_fraction_of_env": loop_sps / env_sps}
