"""Train the PHC-style tracking controller (``tracker``, the teacher pi_PHC+) with PPO.

``train_tracker(cfg, out_dir)`` builds the flat-ground scene and the motion library, wraps them
in ``TrackingEnv``, and lets the shared runner drive ``TrackerTrainer`` (progress, CSV logs,
checkpoints, resume, evaluation on training and held-out clips, curves). The envs' physics and
every tensor (env, policy, normalisers, PPO buffers) follow ``cfg.run.backend`` / ``cfg.run.device``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from lma_core.config.loader import to_dict
from lma_core.models.tracker import TrackerPolicy, build_tracker
from lma_core.skeleton.smpl import BODY_NAMES
from lma_core.train import checkpoint as ck
from lma_core.train import runner
from lma_core.train.config import TrackerConfig, TrackingEnvConfig
from lma_core.train.placement import run_device
from lma_core.train.ppo import PPO
from lma_core.train.tracking_env import TrackingEnv, evaluate_tracking

REPO = Path(__file__).resolve().parents[2]


def resolve_data_path(p: str) -> Path:
    """Paths in presets are relative to the repository root unless absolute."""
    path = Path(p)
    return path if path.is_absolute() else REPO / path


def load_library(path: str | Path):
    """The motion library (``lma_core.motion.library``) from an npz file."""
    from lma_core.motion.library import MotionLibrary

    return MotionLibrary.load(resolve_data_path(str(path)))


def make_env(cfg: TrackingEnvConfig, num_envs: int, library, seed: int, clip_ids: torch.Tensor | None = None,
             random_start: bool = True, backend: str = "mujoco", device: str | torch.device = "cpu") -> TrackingEnv:
    """A TrackingEnv over a fresh physics backend (``--backend``/``--device``) on the flat-ground scene."""
    from lma_core.sim.backend_factory import make_backend
    from lma_core.sim.scene import build_scene
    from lma_core.sim.sport import SportPreset, load_sport

    preset = load_sport(cfg.physics_preset) if cfg.physics_preset else SportPreset()
    preset = with_floor_timeconst(preset, cfg.floor_timeconst)
    scene = build_scene(preset, num_players=1, players="humanoid", with_ball=False, sport="ground")
    physics = make_backend(scene, num_envs, backend, str(device), seed=seed, threads=cfg.physics_threads)
    return TrackingEnv(cfg, library, physics, scene.index.control_dt, seed=seed, clip_ids=clip_ids,
                       random_start=random_start)


def with_floor_timeconst(preset, timeconst: float):
    """The sport preset with its body-floor contact time constant set (0: unchanged). MuJoCo
    silently raises a time constant below 2 x timestep to that floor, so smaller values are refused."""
    if not timeconst:
        return preset
    phys = preset.physics
    if timeconst < 2.0 * phys.timestep - 1e-12:
        from lma_core.errors import ConfigError

        raise ConfigError("env.floor_timeconst", "floor_timeconst",
                          f"{timeconst:g} s is below 2 x the physics timestep ({2 * phys.timestep:.5f} s), MuJoCo's floor")
    return replace(preset, physics=replace(phys, floor_solref=(float(timeconst), phys.floor_solref[1])))


def split_clips(library, holdout_names: tuple[str, ...],
                exclude_flags: tuple[str, ...] = ()) -> tuple[torch.Tensor, torch.Tensor]:
    """(training clip ids, held-out clip ids) of a library given held-out clip names; clips
    carrying any of ``exclude_flags`` (``lma_core.motion.quality``) are not trained on."""
    held = sorted(library.clip_index(n) for n in holdout_names)
    dropped = set(library.flagged(exclude_flags)) if exclude_flags else set()
    train = [i for i in range(library.num_clips) if i not in held and i not in dropped]
    if not train:
        from lma_core.errors import ConfigError

        raise ConfigError("env.holdout_clips", "holdout_clips", "every clip is held out; nothing left to train on")
    return torch.tensor(train, dtype=torch.long), torch.tensor(held, dtype=torch.long)


def eval_sets(library, train_ids: torch.Tensor, holdout_lib, holdout_ids: torch.Tensor, limit: int):
    """The evaluation clip sets, each capped at ``limit`` clips."""
    sets = [("train", library, train_ids[:limit])]
    if len(holdout_ids):
        sets.append(("holdout", holdout_lib, holdout_ids[:limit]))
    return sets


def success_score(ev: dict[str, float], name: str) -> float:
    """One number to pick the best checkpoint: PHC-style success first, then PHC-style progress,
    then strict success, then MPJPE (mm)."""
    return (1000.0 * ev[f"eval/{name}_success_phc"] + 100.0 * ev[f"eval/{name}_progress_phc"]
            + 10.0 * ev[f"eval/{name}_success"] - 0.01 * ev[f"eval/{name}_mpjpe_mm"])


def data_hashes(cfg: TrackingEnvConfig) -> dict[str, str]:
    """SHA-256 of the motion libraries a run used (recorded in every checkpoint)."""
    out = {"motion_lib": ck.file_sha256(resolve_data_path(cfg.motion_lib))}
    if cfg.holdout_lib:
        out["holdout_lib"] = ck.file_sha256(resolve_data_path(cfg.holdout_lib))
    return out


class TrackerTrainer:
    """PPO on the imitation task; the object the runner drives (see ``runner.Trainer``)."""

    kind = "tracker"

    def __init__(self, cfg: TrackerConfig, preset_hash: str = "", library=None, holdout=None):
        self.cfg = cfg
        self.device = run_device(cfg.run)
        torch.manual_seed(cfg.run.seed)
        torch.set_num_threads(cfg.run.torch_threads)
        self.library = library if library is not None else load_library(cfg.env.motion_lib)
        self.holdout = holdout if holdout is not None else (load_library(cfg.env.holdout_lib) if cfg.env.holdout_lib else None)
        self.train_ids, self.holdout_ids = split_clips(self.library, cfg.env.holdout_clips, cfg.env.exclude_flags)
        if self.holdout is not None:
            self.holdout_ids = torch.arange(self.holdout.num_clips)
        self.env = self.make_env(cfg.env.num_envs, self.library, cfg.run.seed, clip_ids=self.train_ids)
        actor, critic = build_tracker(self.env.obs_dim, self.env.act_dim, cfg.net.actor_hidden,
                                      cfg.net.critic_hidden, cfg.net.activation)
        self.ppo = PPO(cfg.ppo, actor, critic, self.env.obs_dim, self.env.act_dim, device=self.device)
        if cfg.init_from:
            self.init_from(cfg.init_from)
        self.obs = self.env.reset()
        self._eval_envs: dict[str, TrackingEnv] = {}
        self.preset_hash = preset_hash
        self.hashes = data_hashes(cfg.env) if library is None else {"motion_lib": "in-memory"}

    def init_from(self, path: str) -> None:
        """Start from another tracker's actor, critic and normalisers (not its log-std, optimiser
        or step count): a new run with changed settings keeps what an earlier run learned. An
        exported (inference-only) tracker gives the actor and observation normaliser alone."""
        tensors, meta = ck.load_checkpoint(resolve_data_path(path), expect_kind="tracker")
        if meta.get("arch", {}).get("obs_dim") != self.env.obs_dim or meta["arch"].get("act_dim") != self.env.act_dim:
            from lma_core.errors import InputFileError

            raise InputFileError(path, "init_from: that tracker was made for other observation or action sizes")
        self.ppo.load_modules(tensors, tuple(self.ppo.modules()))  # an exported tracker has no critic: it stays fresh

    def make_env(self, num_envs: int, library, seed: int, **kw) -> TrackingEnv:
        """A TrackingEnv on this run's backend and device."""
        return make_env(self.cfg.env, num_envs, library, seed, backend=self.cfg.run.backend, device=self.device, **kw)

    @property
    def env_steps(self) -> int:
        return self.ppo.env_steps

    @property
    def updates(self) -> int:
        return self.ppo.updates

    def iteration(self) -> dict[str, float]:
        """One PPO rollout + update, with the success rate / MPJPE of episodes that ended."""
        self.env.reset_counters()
        ro, self.obs, stats = self.ppo.collect(self.env, self.obs)
        stats.update(self.ppo.update(ro))
        stats.update({f"charts/{k}": v for k, v in self.env.counters().items()})
        return stats

    def policy(self) -> TrackerPolicy:
        """The current deterministic policy as a standalone module."""
        pol = TrackerPolicy.from_tensors(self.weights(), self.arch())
        return pol.to(self.device).eval()

    def eval_sets(self) -> list[tuple[str, Any, torch.Tensor]]:
        """(name, library, clip ids) evaluated: training clips, and held-out clips if any."""
        return eval_sets(self.library, self.train_ids, self.holdout if self.holdout is not None else self.library,
                         self.holdout_ids, self.cfg.run.eval_episodes)

    def evaluate(self) -> dict[str, float]:
        """Success and MPJPE following clips from their start (training clips; held-out if given)."""
        pol = self.policy()
        out = {}
        for name, lib, ids in self.eval_sets():
            if name not in self._eval_envs:
                self._eval_envs[name] = self.make_env(len(ids), lib, self.cfg.run.seed + 1, random_start=False)
            res = evaluate_tracking(self._eval_envs[name], pol, ids)
            out.update({f"eval/{name}_{k}": v for k, v in res.items()})
        out["eval/train_success_score"] = success_score(out, "train")
        return out

    def arch(self) -> dict[str, Any]:
        """Architecture needed to rebuild the policy from the tensors."""
        return {"obs_dim": self.env.obs_dim, "act_dim": self.env.act_dim, "s_dim": self.env.s_dim,
                "actor_hidden": list(self.cfg.net.actor_hidden), "critic_hidden": list(self.cfg.net.critic_hidden),
                "activation": self.cfg.net.activation, "obs_clip": self.cfg.ppo.obs_clip,
                "future_frames": self.cfg.env.future_frames, "control_dt": self.env.dt,
                "action_mode": self.cfg.env.action_mode, "velocity_feedforward": self.cfg.env.velocity_feedforward}

    def meta(self) -> dict[str, Any]:
        """JSON part of a checkpoint."""
        return {"arch": self.arch(), "config": to_dict(self.cfg), "preset_sha256": self.preset_hash,
                "data_sha256": self.hashes, "skeleton": {"body_names": list(BODY_NAMES), "offsets": "neutral"},
                "obs_norm": {"mean": self.ppo.obs_norm.mean.tolist(), "var": self.ppo.obs_norm.var.tolist(),
                             "count": float(self.ppo.obs_norm.count)},
                "residual_force": "none (no invisible forces: the backend has no assistance option)"}

    def weights(self) -> dict[str, torch.Tensor]:
        """Inference tensors: actor, critic, normalisers, log-std."""
        return self.ppo.state_tensors()

    def state_tensors(self) -> dict[str, torch.Tensor]:
        """Weights + optimiser(s) + the env's sampling RNG and per-clip failure rates."""
        optim = {k: v for prefix, opt in self.ppo.optimizers().items() for k, v in ck.optimizer_tensors(opt, prefix).items()}
        return {**self.ppo.state_tensors(), **optim, "rng.env": self.env.gen.get_state(),
                "envstate.clip_failure": self.env.clip_failure.clone()}

    def load_state_tensors(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
        """Resume: weights, optimiser, counters; the envs restart from fresh reference states."""
        if meta.get("arch", {}).get("obs_dim") != self.env.obs_dim:
            from lma_core.errors import InputFileError

            raise InputFileError(meta.get("_path", "checkpoint"), "checkpoint was made for another observation size")
        if meta.get("data_sha256") not in (None, self.hashes):
            import sys

            print(f"warning: the motion data changed since the checkpoint ({meta.get('data_sha256')} -> {self.hashes})",
                  file=sys.stderr)
        self.ppo.load_state_tensors({k: v for k, v in tensors.items() if not k.startswith(("optim", "rng.", "envstate."))})
        saved_critic_lr = float(meta.get("config", {}).get("ppo", {}).get("critic_lr", 0.0))
        if (saved_critic_lr > 0) == (self.cfg.ppo.critic_lr > 0):
            for prefix, opt in self.ppo.optimizers().items():
                ck.load_optimizer_tensors(opt, tensors, prefix)
        else:  # one optimiser then, two now (or the reverse): the Adam moments belong to other groups
            import sys

            print("warning: ppo.critic_lr switched the optimiser layout since the checkpoint; Adam restarts",
                  file=sys.stderr)
        if "rng.env" in tensors:
            self.env.gen.set_state(tensors["rng.env"])
        failure = tensors.get("envstate.clip_failure")
        if failure is not None and failure.shape == self.env.clip_failure.shape:
            self.env.clip_failure.copy_(failure)
        self.ppo.env_steps, self.ppo.updates = int(meta["env_steps"]), int(meta["updates"])
        self.obs = self.env.reset()


def train_tracker(cfg: TrackerConfig, out_dir: str | Path, resume: bool = False, preset_hash: str = "",
                  library=None, holdout=None) -> dict[str, Any]:
    """Train (or resume) a tracker into ``out_dir``; returns the run summary (libraries may be
    passed in memory, e.g. by tests; otherwise they are read from the config's paths)."""
    trainer = TrackerTrainer(cfg, preset_hash, library, holdout)
    return runner.run(trainer, cfg.run, out_dir, resume=resume,
                      progress_keys=("charts/reward", "charts/success", "charts/mpjpe_mm", "charts/episode_length"),
                      best_key="eval/train_success_score",
                      curve_keys=("eval/train_success", "eval/train_success_phc", "eval/train_progress_phc",
                                  "eval/train_mpjpe_mm", "eval/holdout_success", "eval/holdout_success_phc",
                                  "eval/holdout_progress_phc", "losses/value", "charts/sps"))


def load_tracker(path: str | Path) -> tuple[TrackerPolicy, dict[str, Any]]:
    """A trained tracker (teacher) from its checkpoint, ready to label states."""
    tensors, meta = ck.load_checkpoint(path, expect_kind="tracker")
    return TrackerPolicy.from_tensors(tensors, meta["arch"]).eval(), meta


def measure_speed(cfg: TrackerConfig, seconds: float = 20.0, library=None) -> dict[str, Any]:
    """Steps/s of the bare physics, of the imitation env, and of the full PPO loop (same worlds,
    same threads), each measured for about a third of ``seconds``."""
    import time

    trainer = TrackerTrainer(cfg, library=library)
    env, N = trainer.env, trainer.env.num_envs
    zero = torch.zeros(N, 1, env.act_dim, dtype=torch.float64, device=env.device)
    sync = torch.cuda.synchronize if env.device.type == "cuda" else (lambda: None)

    def rate(fn) -> float:
        sync()
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds / 3:
            n += fn()
        sync()
        return n / (time.perf_counter() - t0)

    def bare() -> int:
        env.backend.step(zero)
        return N

    def env_step() -> int:
        env.step(torch.zeros(N, env.act_dim, device=env.device))
        return N

    def full() -> int:
        before = trainer.env_steps
        trainer.iteration()
        return trainer.env_steps - before

    bare_sps = rate(bare)
    env.reset()
    env_sps = rate(env_step)
    trainer.obs = env.reset()
    loop_sps = rate(full)
    return {"num_envs": N, "backend": cfg.run.backend, "device": str(env.device),
            "physics_threads": cfg.env.physics_threads, "torch_threads": cfg.run.torch_threads,
            "bare_physics_sps": bare_sps, "env_sps": env_sps, "ppo_loop_sps": loop_sps,
            "loop_fraction_of_bare": loop_sps / bare_sps, "actor_hidden": list(cfg.net.actor_hidden)}
