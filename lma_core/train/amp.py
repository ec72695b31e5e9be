"""AMP style reward (Peng et al. 2021) beside PPO: observations, real-clip sampling, reward, D updates.

The paper's tennis task stage (A.2) trains pi_h on ``0.5 r_g + 0.5 r_AMP``; r_AMP comes from a
discriminator D that learns to tell transitions of motion clips (swings, shuffles, side steps,
runs) from the simulated player's. Least-squares AMP:

- D's loss: ``E_real[(D - 1)^2] + E_fake[(D + 1)^2]`` (halved), plus a gradient penalty
  ``w_gp / 2 * E_real[||grad D||^2]`` on real samples (in D's normalised input space), a small
  penalty on the output layer's weights and weight decay.
- reward: ``r_AMP = max(0, 1 - 0.25 (D(o_t, o_{t+1}) - 1)^2)``: 1 at D = 1 (looks real),
  0 at D <= -1 (looks fake).

The AMP observation of a transition is ``[f(s_t), f(s_{t+1})]`` with ``f`` a compact selection
of the proprioception s_t (``amp_frame_features``). It is computed by the same function from the
simulator's s_t and from library clips (s_t built with ``proprio_obs`` from the clip's body states
at t and t + control_dt), so the two sides cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from lma_core.errors import ConfigError
from lma_core.models.amp import AMPDiscriminator
from lma_core.sim.observations import NUM_BODIES, PROPRIO_DIM, proprio_obs
from lma_core.train import checkpoint as ck

_H = slice(0, 1)
_P = slice(1, 1 + 3 * (NUM_BODIES - 1))
_THETA = slice(_P.stop, _P.stop + 6 * NUM_BODIES)
_V_ROOT = slice(_THETA.stop, _THETA.stop + 3)
_W_ROOT = slice(_THETA.stop + 3 * NUM_BODIES, _THETA.stop + 3 * NUM_BODIES + 3)
AMP_FRAME_DIM = 1 + 3 * (NUM_BODIES - 1) + 6 * NUM_BODIES + 3 + 3
"""Per-frame AMP features: pelvis height, body positions (69), body rotations 6D (144), pelvis
linear and angular velocity (3 + 3) = 220. Other bodies' velocities are left out: the pair of
frames already carries them."""
AMP_OBS_DIM = 2 * AMP_FRAME_DIM
"""One AMP observation = features of two consecutive control steps."""


@dataclass(frozen=True, kw_only=True)
class AMPConfig:
    """The style reward of the tennis task stage (paper A.2) and its discriminator's training."""

    enabled: bool = False
    """Add r_AMP to the task reward (paper: tennis yes, table tennis no). The mix weights are the
    sport preset's ``reward.task_weight`` / ``reward.style_weight`` (tennis: 0.5 / 0.5)."""
    motion_lib: str = "runs/motion/train_lib.npz"
    """Motion library (npz of ``lma_core.motion.library``) the real transitions come from."""
    clips: tuple[str, ...] = ("swing", "shuffle", "side", "step", "run", "tennis")
    """Clips whose name contains any of these (case-insensitive) are the real motion; () = all."""
    hidden: tuple[int, ...] = (1024, 512)
    """Discriminator hidden layers (AMP: [1024, 512])."""
    activation: str = "relu"
    """Discriminator hidden activation (AMP: ReLU)."""
    lr: float = 1e-4
    """Adam learning rate of the discriminator."""
    minibatch_size: int = 4096
    """Fake transitions per discriminator step (paired with as many real ones)."""
    epochs: int = 1
    """Passes over each rollout's simulated transitions per PPO update."""
    grad_penalty: float = 10.0
    """w_gp: weight of the gradient penalty on real samples (AMP: 10; the loss uses w_gp / 2)."""
    logit_reg: float = 0.05
    """Weight of the squared output-layer weights (keeps scores from drifting)."""
    weight_decay: float = 1e-4
    """Weight of the squared hidden-layer weights."""
    replay_size: int = 200_000
    """Simulated transitions kept from earlier rollouts; half of each fake batch comes from it."""
    real_bank_size: int = 100_000
    """Real transitions pre-sampled from the clips at start (drawn from with replacement)."""
    max_grad_norm: float = 50.0
    """Gradient-norm clip of the discriminator's steps."""

    def __post_init__(self) -> None:
        if self.minibatch_size < 2 or self.epochs < 1 or self.real_bank_size < 2:
            raise ValueError("minibatch_size >= 2, epochs >= 1, real_bank_size >= 2 required")


# --- observations -----------------------------------------------------------------------------

def amp_frame_features(s_t: Tensor) -> Tensor:
    """Compact AMP features ``(..., 220)`` of proprioception s_t ``(..., 358)`` (see AMP_FRAME_DIM)."""
    if s_t.shape[-1] != PROPRIO_DIM:
        raise ValueError(f"expected s_t of size {PROPRIO_DIM}, got {s_t.shape[-1]}")
    return torch.cat([s_t[..., _H], s_t[..., _P], s_t[..., _THETA], s_t[..., _V_ROOT], s_t[..., _W_ROOT]], -1)


def amp_observation(s_t: Tensor, s_next: Tensor) -> Tensor:
    """The AMP observation of the transition s_t -> s_{t+1}: ``(..., 440)``."""
    return torch.cat([amp_frame_features(s_t), amp_frame_features(s_next)], -1)


def select_clips(library: Any, patterns: tuple[str, ...], source: str = "amp.clips") -> Tensor:
    """Indices of the library clips whose names contain any pattern (all clips if none given)."""
    names = list(library.names)
    if not patterns:
        return torch.arange(len(names))
    pats = [p.lower() for p in patterns]
    ids = [i for i, n in enumerate(names) if any(p in n.lower() for p in pats)]
    if not ids:
        shown = ", ".join(names[:12]) + (" ..." if len(names) > 12 else "")
        raise ConfigError(source, "clips", f"no clip name contains any of {list(patterns)}; the library has: {shown}")
    return torch.tensor(ids, dtype=torch.long)


@torch.no_grad()
def sample_clip_transitions(library: Any, clip_ids: Tensor, dt: float, n: int, generator: torch.Generator) -> Tensor:
    """``n`` real AMP observations from random times of the given clips (chosen by duration).

    ``library`` is a ``lma_core.motion.library.MotionLibrary`` (``clip_duration()``, ``sample``).
    Each is built from the clip's body states at t and t + dt with ``proprio_obs``, exactly as
    the simulator's s_t is.
    """
    dur = torch.as_tensor(library.clip_duration(), dtype=torch.float64)[clip_ids]
    usable = (dur - dt).clamp_min(0.0)
    if float(usable.sum()) <= 0.0:
        raise ConfigError("amp.clips", "clips", f"every selected clip is shorter than one control step ({dt:g} s)")
    pick = torch.multinomial(usable, n, replacement=True, generator=generator)
    clip = clip_ids[pick]
    t0 = torch.rand(n, generator=generator, dtype=torch.float64) * usable[pick]
    frames = []
    for t in (t0, t0 + dt):
        r = library.sample(clip, t)
        frames.append(proprio_obs(r["body_pos"].float(), r["body_rot"].float(), r["body_vel"].float(),
                                  r["body_ang_vel"].float()))
    return amp_observation(frames[0], frames[1])


# --- reward and loss --------------------------------------------------------------------------

def amp_reward(d: Tensor) -> Tensor:
    """r_AMP = max(0, 1 - 0.25 (d - 1)^2) from discriminator scores."""
    return (1.0 - 0.25 * (d - 1.0).square()).clamp_min(0.0)


def discriminator_loss(disc: AMPDiscriminator, real: Tensor, fake: Tensor, cfg: AMPConfig) -> dict[str, Tensor]:
    """Least-squares AMP loss on raw real and fake AMP observations; ``total`` is what to minimise."""
    n_real = disc.normalize(real).detach().requires_grad_(True)
    d_real = disc.score_normalized(n_real)
    d_fake = disc(fake)
    ls = 0.5 * ((d_real - 1.0).square().mean() + (d_fake + 1.0).square().mean())
    grad, = torch.autograd.grad(d_real.sum(), n_real, create_graph=True)
    gp = grad.square().sum(-1).mean()
    logit = disc.logit_weight().square().sum()
    decay = sum(m.weight.square().sum() for m in disc.net.body if isinstance(m, torch.nn.Linear))
    decay = decay if isinstance(decay, Tensor) else torch.zeros(())
    total = ls + 0.5 * cfg.grad_penalty * gp + cfg.logit_reg * logit + cfg.weight_decay * decay
    return {"total": total, "least_squares": ls, "grad_penalty": gp, "d_real": d_real.detach().mean(),
            "d_fake": d_fake.detach().mean()}


# --- the learner ------------------------------------------------------------------------------

class AMPStyle:
    """Discriminator, its optimiser, the bank of real transitions and a replay of simulated ones.

    ``source`` records where the real transitions came from (library path, hash, clips) for
    checkpoints.

    Per PPO iteration: ``reward()`` scores each simulated transition as it happens (D is fixed
    during a rollout), ``record()`` keeps it, and ``update()`` trains D on what was recorded.
    """

    def __init__(self, cfg: AMPConfig, real_bank: Tensor, seed: int = 0, source: dict[str, Any] | None = None):
        if real_bank.ndim != 2 or real_bank.shape[0] < 2:
            raise ValueError("real_bank must be [M >= 2, obs_dim]")
        self.cfg = cfg
        self.source = dict(source or {})
        self.obs_dim = int(real_bank.shape[1])
        self.disc = AMPDiscriminator(self.obs_dim, cfg.hidden, cfg.activation)
        self.opt = torch.optim.Adam(self.disc.parameters(), lr=cfg.lr)
        self.real = real_bank.float()
        self.disc.norm.update(self.real)
        self.gen = torch.Generator().manual_seed(seed)
        self.replay = torch.zeros(0, self.obs_dim)
        self._replay_pos = 0
        self._pending: list[tuple[Tensor, Tensor | None]] = []
        self.updates = 0

    @property
    def device(self) -> torch.device:
        """Where D, the real bank and the replay live."""
        return self.real.device

    def to(self, device: str | torch.device) -> "AMPStyle":
        """Move D (its optimiser follows its parameters), the real bank and the replay to ``device``.
        The sampling generator stays on the CPU (its state is checkpointed); indices are copied over."""
        self.disc.to(device)
        self.real, self.replay = self.real.to(device), self.replay.to(device)
        return self

    @torch.no_grad()
    def reward(self, amp_obs: Tensor) -> Tensor:
        """r_AMP of raw transitions ``[N, obs_dim]`` with the current D."""
        return amp_reward(self.disc(amp_obs.float()))

    def record(self, amp_obs: Tensor, keep: Tensor | None = None) -> None:
        """Keep simulated transitions for the next ``update`` (only rows where ``keep`` is true;
        the mask is applied then, so a rollout on a GPU does not sync per step)."""
        self._pending.append((amp_obs.detach().float().reshape(-1, self.obs_dim), keep))

    def _push_replay(self, x: Tensor) -> None:
        cap = self.cfg.replay_size
        if cap <= 0:
            return
        x = x[-cap:]
        free = cap - self.replay.shape[0]
        if free > 0:
            self.replay = torch.cat([self.replay, x[:free]])
            x = x[free:]
        k = x.shape[0]
        if k:
            self.replay[(self._replay_pos + torch.arange(k, device=x.device)) % cap] = x
            self._replay_pos = (self._replay_pos + k) % cap

    def update(self) -> dict[str, float]:
        """Train D on the recorded simulated transitions (+ replay) against real ones."""
        if not self._pending:
            return {}
        cfg = self.cfg
        fake_all = torch.cat([x if keep is None else x[keep] for x, keep in self._pending]).to(self.device)
        self._pending = []
        if fake_all.shape[0] == 0:
            return {}
        self.disc.norm.update(fake_all)
        mb = min(cfg.minibatch_size, fake_all.shape[0])
        sums: dict[str, Tensor] = {}
        n = 0
        self.disc.train()
        for _ in range(cfg.epochs):
            perm = torch.randperm(fake_all.shape[0], generator=self.gen).to(self.device)
            for start in range(0, fake_all.shape[0] - mb + 1, mb):
                fake = fake_all[perm[start:start + mb]]
                if self.replay.shape[0] >= mb // 2 > 0:
                    k = mb // 2
                    old = self.replay[torch.randint(self.replay.shape[0], (k,), generator=self.gen).to(self.device)]
                    fake = torch.cat([fake[: mb - k], old])
                real = self.real[torch.randint(self.real.shape[0], (mb,), generator=self.gen).to(self.device)]
                terms = discriminator_loss(self.disc, real, fake, cfg)
                self.opt.zero_grad(set_to_none=True)
                terms["total"].backward()
                torch.nn.utils.clip_grad_norm_(self.disc.parameters(), cfg.max_grad_norm)
                self.opt.step()
                for k_, v in terms.items():
                    sums[k_] = sums.get(k_, 0.0) + v.detach()
                n += 1
        self._push_replay(fake_all)
        self.updates += 1
        out = {f"losses/amp_{k}": float(v) / max(n, 1) for k, v in sums.items()}
        with torch.no_grad():
            out["charts/amp_reward_real"] = float(self.reward(self.real[:mb]).mean())
        return out

    # --- checkpoints ----------------------------------------------------------------------
    def weights(self) -> dict[str, Tensor]:
        """D's tensors (weights and input normaliser) under ``amp.``."""
        return {f"amp.{k}": v.detach() for k, v in self.disc.state_dict().items()}

    def state_tensors(self) -> dict[str, Tensor]:
        """Weights + optimiser + RNG (the replay is not kept: it refills within a few updates)."""
        return {**self.weights(), **ck.optimizer_tensors(self.opt, prefix="amp_optim."), "rng.amp": self.gen.get_state()}

    def load_state_tensors(self, tensors: dict[str, Tensor]) -> None:
        """Inverse of state_tensors."""
        self.disc.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("amp.")}, strict=True)
        ck.load_optimizer_tensors(self.opt, tensors, prefix="amp_optim.")
        if "rng.amp" in tensors:
            self.gen.set_state(tensors["rng.amp"])

