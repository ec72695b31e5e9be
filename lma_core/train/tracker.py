"""Train the PHC-style tracking controller (``tracker``, the teacher pi_PHC+) with PPO.

``train_tracker(cfg, out_dir)`` builds the flat-ground scene and the motion library, wraps them
in ``TrackingEnv``, and lets the shared runner drive ``TrackerTrainer`` (progress, CSV logs,
checkpoints, resume, evaluation on training and held-out clips, curves).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from lma_core.config.loader import to_dict
from lma_core.models.tracker import TrackerPolicy, build_tracker
from lma_core.skeleton.smpl import BODY_NAMES
from lma_core.train import checkpoint as ck
from lma_core.train import runner
from lma_core.train.config import TrackerConfig, TrackingEnvConfig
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
             random_start: bool = True) -> TrackingEnv:
    """A TrackingEnv over a fresh MuJoCo backend on the flat-ground scene."""
    from lma_core.sim.backend_mujoco import MujocoBackend
    from lma_core.sim.scene import build_scene
    from lma_core.sim.sport import SportPreset, load_sport

    preset = load_sport(cfg.physics_preset) if cfg.physics_preset else SportPreset()
    scene = build_scene(preset, num_players=1, players="humanoid", with_ball=False, sport="ground")
    backend = MujocoBackend(scene, num_envs, cfg.physics_threads)
    return TrackingEnv(cfg, library, backend, scene.index.control_dt, seed=seed, clip_ids=clip_ids,
                       random_start=random_start)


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
        torch.manual_seed(cfg.run.seed)
        torch.set_num_threads(cfg.run.torch_threads)
        self.library = library if library is not None else load_library(cfg.env.motion_lib)
        self.holdout = holdout if holdout is not None else (load_library(cfg.env.holdout_lib) if cfg.env.holdout_lib else None)
        self.env = make_env(cfg.env, cfg.env.num_envs, self.library, cfg.run.seed)
        actor, critic = build_tracker(self.env.obs_dim, self.env.act_dim, cfg.net.actor_hidden,
                                      cfg.net.critic_hidden, cfg.net.activation)
        self.ppo = PPO(cfg.ppo, actor, critic, self.env.obs_dim, self.env.act_dim)
        self.obs = self.env.reset()
        self._eval_envs: dict[str, TrackingEnv] = {}
        self.preset_hash = preset_hash
        self.hashes = data_hashes(cfg.env) if library is None else {"motion_lib": "in-memory"}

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
        return pol.eval()

    def _eval_env(self, name: str, library) -> TrackingEnv:
        if name not in self._eval_envs:
            n = min(library.num_clips, self.cfg.run.eval_episodes)
            self._eval_envs[name] = make_env(self.cfg.env, n, library, self.cfg.run.seed + 1, random_start=False)
        return self._eval_envs[name]

    def evaluate(self) -> dict[str, float]:
        """Success and MPJPE following clips from their start (training clips; held-out if given)."""
        pol = self.policy()
        out = {}
        sets = [("train", self.library)] + ([("holdout", self.holdout)] if self.holdout is not None else [])
        for name, lib in sets:
            n = min(lib.num_clips, self.cfg.run.eval_episodes)
            res = evaluate_tracking(self._eval_env(name, lib), pol, torch.arange(n))
            out.update({f"eval/{name}_{k}": v for k, v in res.items()})
        # One number to pick the best checkpoint: success first, MPJPE (mm) breaks ties.
        out["eval/train_success_score"] = 1000.0 * out["eval/train_success"] - out["eval/train_mpjpe_mm"]
        return out

    def arch(self) -> dict[str, Any]:
        """Architecture needed to rebuild the policy from the tensors."""
        return {"obs_dim": self.env.obs_dim, "act_dim": self.env.act_dim, "s_dim": self.env.s_dim,
                "actor_hidden": list(self.cfg.net.actor_hidden), "critic_hidden": list(self.cfg.net.critic_hidden),
                "activation": self.cfg.net.activation, "obs_clip": self.cfg.ppo.obs_clip,
                "future_frames": self.cfg.env.future_frames, "control_dt": self.env.dt,
                "action_mode": self.cfg.env.action_mode}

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
        """Weights + optimiser + the env's sampling RNG."""
        return {**self.ppo.state_tensors(), **ck.optimizer_tensors(self.ppo.optimizer),
                "rng.env": self.env.gen.get_state()}

    def load_state_tensors(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
        """Resume: weights, optimiser, counters; the envs restart from fresh reference states."""
        if meta.get("arch", {}).get("obs_dim") != self.env.obs_dim:
            from lma_core.errors import InputFileError

            raise InputFileError(meta.get("_path", "checkpoint"), "checkpoint was made for another observation size")
        self.ppo.load_state_tensors({k: v for k, v in tensors.items() if not k.startswith(("optim.", "rng."))})
        ck.load_optimizer_tensors(self.ppo.optimizer, tensors)
        if "rng.env" in tensors:
            self.env.gen.set_state(tensors["rng.env"])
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
                      curve_keys=("eval/train_success", "eval/train_mpjpe_mm", "eval/holdout_success",
                                  "eval/holdout_mpjpe_mm", "losses/value", "charts/sps"))


def load_tracker(path: str | Path) -> tuple[TrackerPolicy, dict[str, Any]]:
    """A trained tracker (teacher) from its checkpoint, ready to label states."""
    tensors, meta = ck.load_checkpoint(path, expect_kind="tracker")
    return TrackerPolicy.from_tensors(tensors, meta["arch"]).eval(), meta
