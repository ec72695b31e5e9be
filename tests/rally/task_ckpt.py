"""Random-weight task-policy checkpoints with the layout ``lma train task`` writes (tests only).

The tensors and JSON are those of ``TaskTrainer.weights()`` / ``TaskTrainer.meta()`` exported for
inference (actor, observation normaliser, log-std, the frozen prior under ``prior.*`` and, by
default, the critic with its value normaliser), written
through the project's checkpoint writer. The prior is the shipped ``presets/weights/prior_cpu``
(real architecture and weights) or a tiny random VAE.
"""

from __future__ import annotations

from pathlib import Path

import torch

from lma_core.config.loader import PRESETS_DIR
from lma_core.models.policy import Critic, RunningNorm
from lma_core.models.task_policy import PRIOR_PREFIX, PULSE_LOG_STD, FrozenPrior, TaskActor
from lma_core.models.vae import MotionVAE
from lma_core.sim.observations import PROPRIO_DIM, TASK_DIM
from lma_core.train import checkpoint as ck

SHIPPED_PRIOR = PRESETS_DIR / "weights" / "prior_cpu.json"


def make_task_checkpoint(stem: Path, sport: str = "table_tennis", *, prior: str = "shipped", seed: int = 0,
                         actor_hidden: tuple[int, ...] = (512, 256), out_gain: float = 1.0, control_dt: float = 1 / 30,
                         drop: tuple[str, ...] = (), critic: bool = True) -> Path:
    """Write ``stem.json`` + ``stem.safetensors``; returns the JSON path.

    ``out_gain`` scales pi_h's output layer (a fresh TaskActor's is 0.01, so z ~ mu_R: a larger
    gain makes pi_h matter); ``drop`` removes tensors whose names start with these prefixes;
    ``critic`` keeps a random critic and value normaliser (``lma train export --keep-critic``).
    """
    torch.manual_seed(seed)
    if prior == "shipped":
        from lma_core.train.distill import load_prior

        vae, pmeta = load_prior(SHIPPED_PRIOR)
        prior_info = {"path": str(SHIPPED_PRIOR), "tensors_sha256": pmeta["tensors_sha256"],
                      "env_steps": pmeta.get("env_steps"), "random_weights": False}
    else:
        vae = MotionVAE(PROPRIO_DIM, 12, 69, 8, (16,), (32, 32), (16,))
        prior_info = {"path": "tiny", "tensors_sha256": "none", "env_steps": 0, "random_weights": True}
    fp = FrozenPrior(vae)
    obs_dim = PROPRIO_DIM + TASK_DIM
    actor = TaskActor(obs_dim, fp.latent_dim, actor_hidden)
    with torch.no_grad():
        actor.net.out.weight.mul_(out_gain / 0.01)
    norm = RunningNorm(obs_dim)
    norm.update(torch.randn(64, obs_dim, dtype=torch.float64) * 0.5 + 0.1)
    tensors = {**{f"actor.{k}": v for k, v in actor.state_dict().items()},
               **{f"obs_norm.{k}": v for k, v in norm.state_dict().items()},
               "log_std": torch.full((fp.latent_dim,), PULSE_LOG_STD),
               **{PRIOR_PREFIX + k: v for k, v in fp.tensors().items()}}
    if critic:
        crit = Critic(obs_dim, actor_hidden)
        vnorm = RunningNorm(1, clip=0.0)
        vnorm.update(torch.randn(64, 1, dtype=torch.float64) * 3.0 + 2.0)
        tensors.update({f"critic.{k}": v for k, v in crit.state_dict().items()})
        tensors.update({f"value_norm.{k}": v for k, v in vnorm.state_dict().items()})
    tensors = {k: v for k, v in tensors.items() if not k.startswith(drop)}
    arch = {"obs_dim": obs_dim, "latent_dim": fp.latent_dim, "s_dim": PROPRIO_DIM, "g_dim": TASK_DIM,
            "actor_hidden": list(actor_hidden), "critic_hidden": list(actor_hidden), "activation": "silu",
            "obs_clip": 5.0, "log_std": PULSE_LOG_STD, "prior_arch": fp.vae_arch, "control_dt": control_dt,
            "sport": sport}
    meta = {"kind": "task_policy", "arch": arch, "prior": prior_info, "env_steps": 0, "updates": 0,
            "random_weights": True, "note": "random-weight task policy written by tests/rally/task_ckpt.py"}
    return ck.save_checkpoint(stem, tensors, meta)
