"""The eleven methods of the interaction stage as one composed policy (paper §4.3, A.7).

Every method is a trained task policy (pi_h over the frozen prior, ``TaskPolicy``) plus what the
method adds; ``InteractPolicy`` is PPO's actor for one seat. It reads the raw observation
``o = [s_t, s_g, s_mi]`` (each new module normalises its own inputs; pi_h keeps the task stage's
normaliser, so a frozen pi_h is exactly the task policy) and returns the mean and log-std of the
learner's action, a concatenation of the segments the method samples::

    [u (2): strategy, p_ball*]  [a_h (d_z): pi_h]  [dz (d_z): pi_LMA]  [a_res (|a|): residual]

``env_action(o, action)`` turns a sample into the env's action, always through the prior's
interface (``latent`` / ``decode``), so the physics and the latent tier share the code::

    z  = mu_R(s_t) + a_h          a_h sampled if pi_h learns, else pi_h's mean (a frozen pi_h is a fixed function)
    z' = z + eta * dz             LMA methods (the adjuster sees z's mean: one diagonal Gaussian for PPO)
    a  = pi_l(s_t, z') [+ a_res]  residual method

What trains in each method (everything else, the prior always, is frozen and bit-identical):

==================== ===================================== =====================================
method               paper                                 trained
==================== ===================================== =====================================
scratch              (i) PULSE from scratch                pi_h (re-initialised; fresh normaliser)
finetune             (ii) PULSE fine-tuning                pi_h
widened              (iii) fine-tuning w/ expansion        pi_h with s_mi columns added
residual             (iv) residual RL (action)             pi_res
film                 (v) residual RL (hidden layer, FiLM)  pi_FiLM
kl                   (vi) PULSE + KL                       pi_h' (+ w_KL KL(pi_h' || pi_h) in the loss)
lma_frozen           (vii) LMA w/ freeze                   pi_LMA
lma_joint            (viii) LMA w/o freeze                 pi_LMA, pi_h
prior_strategy       (ix) PULSE + SEPMC                    pi_strategy
lma_frozen_strategy  (x) LMA + SEPMC w/ freeze             pi_strategy, pi_LMA
lma_joint_strategy   (xi) LMA + SEPMC w/o freeze           pi_strategy, pi_LMA, pi_h
==================== ===================================== =====================================
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Literal

import torch
from torch import nn

from lma_core.models.adjuster import LatentAdjuster, adjust_latent
from lma_core.models.baselines import FiLMTaskActor, ResidualActionPolicy, WidenedTaskActor, frozen_copy, gaussian_kl
from lma_core.models.mlp import MLP
from lma_core.models.policy import RunningNorm
from lma_core.models.strategy import TARGET_DIM, StrategyNet
from lma_core.models.task_policy import TaskActor, TaskPolicy, freeze

PiH = Literal["frozen", "trained", "scratch", "widened", "film", "kl"]


@dataclass(frozen=True)
class MethodSpec:
    """What a method adds to pi_h and which of its modules learn."""

    paper: str
    """The paper's label."""
    pi_h: PiH
    """How pi_h takes part: fixed, trained, re-initialised, widened by s_mi, FiLM-modulated, KL-regularised."""
    adjuster: bool = False
    """pi_LMA adds eta * dz to z."""
    residual: bool = False
    """pi_res adds a residual to the prior's action."""
    strategy: bool = False
    """pi_strategy sets p_ball*."""

    @property
    def samples_a_h(self) -> bool:
        """a_h is part of the learner's action (pi_h or what modulates it learns)."""
        return self.pi_h != "frozen"


METHODS: dict[str, MethodSpec] = {
    "scratch": MethodSpec("(i) PULSE (from scratch)", "scratch"),
    "finetune": MethodSpec("(ii) PULSE (fine tuning)", "trained"),
    "widened": MethodSpec("(iii) PULSE (fine tuning w/ expansion)", "widened"),
    "residual": MethodSpec("(iv) PULSE + residual RL (action)", "frozen", residual=True),
    "film": MethodSpec("(v) PULSE + residual RL (hidden layer, FiLM)", "film"),
    "kl": MethodSpec("(vi) PULSE + KL", "kl"),
    "lma_frozen": MethodSpec("(vii) PULSE + LMA (ours w/ freeze)", "frozen", adjuster=True),
    "lma_joint": MethodSpec("(viii) PULSE + LMA (ours w/o freeze)", "trained", adjuster=True),
    "prior_strategy": MethodSpec("(ix) PULSE + SEPMC", "frozen", strategy=True),
    "lma_frozen_strategy": MethodSpec("(x) PULSE + LMA + SEPMC (ours w/ freeze)", "frozen", adjuster=True, strategy=True),
    "lma_joint_strategy": MethodSpec("(xi) PULSE + LMA + SEPMC (ours w/o freeze)", "trained", adjuster=True, strategy=True),
}
"""Every method, by its ``--method`` name."""
MethodName = Literal["scratch", "finetune", "widened", "residual", "film", "kl", "lma_frozen", "lma_joint",
                     "prior_strategy", "lma_frozen_strategy", "lma_joint_strategy"]


class InteractPolicy(nn.Module):
    """One seat's composed policy (see the module docstring); PPO's actor, returns (mean, log_std)."""

    def __init__(self, method: str, base: TaskPolicy, dims: dict[str, int], net: dict[str, Any],
                 log_std: dict[str, float], eta: float):
        super().__init__()
        self.method, self.spec, self.eta = method, METHODS[method], float(eta)
        self.s_dim, self.g_dim, self.mi_dim = int(dims["s_dim"]), int(dims["g_dim"]), int(dims["mi_dim"])
        self.obs_dim = self.s_dim + self.g_dim + self.mi_dim
        spec, act = self.spec, net["activation"]
        self.base = copy.deepcopy(base)  # this seat's own pi_h (and a copy of the frozen prior)
        self.base.requires_grad_(False)
        prior = self.base.prior
        self.latent_dim, self.env_act_dim = int(prior.latent_dim), int(prior.act_dim)
        mlp = self.base.actor.net
        if spec.pi_h == "scratch":
            self.base.actor = TaskActor(mlp.in_dim, mlp.out_dim, mlp.hidden, mlp.activation)
            self.base.obs_norm = RunningNorm(mlp.in_dim, clip=self.base.obs_norm.clip)
        if spec.pi_h in ("trained", "scratch", "kl"):
            self.base.actor.requires_grad_(True)
        if spec.pi_h == "kl":
            self.reference = frozen_copy(self.base.actor)
        if spec.pi_h == "widened":
            self.widened = WidenedTaskActor(copy.deepcopy(mlp), self.mi_dim, net["obs_clip"])
            self.widened.requires_grad_(True)
        if spec.pi_h == "film":
            self.film = FiLMTaskActor(copy.deepcopy(mlp), self.mi_dim, tuple(net["film_hidden"]), act,
                                      bool(net["film_identity_init"]), net["obs_clip"])
            self.film.task.requires_grad_(False)
        if spec.adjuster:
            self.adjuster = LatentAdjuster(self.mi_dim, self.latent_dim, tuple(net["adjuster_hidden"]), act,
                                           obs_clip=net["obs_clip"])
        if spec.residual:
            self.residual = ResidualActionPolicy(self.obs_dim, self.env_act_dim, tuple(net["residual_hidden"]), act,
                                                 net["obs_clip"])
        if spec.strategy:
            self.strategy = StrategyNet(self.obs_dim, tuple(net["strategy_hidden"] or mlp.hidden), act, net["obs_clip"])
        segs = [(TARGET_DIM, log_std["strategy"])] if spec.strategy else []
        segs += [(self.latent_dim, log_std["task"])] if spec.samples_a_h else []
        segs += [(self.latent_dim, log_std["adjuster"])] if spec.adjuster else []
        segs += [(self.env_act_dim, log_std["residual"])] if spec.residual else []
        self.register_buffer("log_std", torch.cat([torch.full((n,), float(v)) for n, v in segs]))
        self.act_dim = int(self.log_std.numel())
        self.task_log_std = float(log_std["task"])

    @property
    def prior(self) -> nn.Module:
        """The frozen prior (pi_l, R) this seat decodes with."""
        return self.base.prior

    # --- pieces --------------------------------------------------------------------------------
    def split(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(s_t, s_g, s_mi) of a raw flat observation."""
        return obs.split([self.s_dim, self.g_dim, self.mi_dim], -1)

    def task_mean(self, s_t: torch.Tensor, s_g: torch.Tensor, s_mi: torch.Tensor) -> torch.Tensor:
        """Mean of a_h: pi_h (plain, widened by s_mi, or FiLM-modulated) on its own normalised input."""
        n_task = self.base.obs_norm(torch.cat([s_t, s_g], -1))
        if self.spec.pi_h == "widened":
            return self.widened(n_task, s_mi)
        if self.spec.pi_h == "film":
            return self.film(n_task, s_mi)
        return self.base.actor(n_task)

    def trainable(self) -> list[str]:
        """Names of the parameters this method optimises."""
        return [k for k, p in self.named_parameters() if p.requires_grad]

    def online_norms(self) -> list[tuple[RunningNorm, str]]:
        """Normalisers of the new modules with what they read ("mi": s_mi, "obs": all of o, "task":
        [s_t, s_g]), fed from the rollouts; pi_h's task-stage normaliser stays fixed except in
        ``scratch``, whose pi_h starts from nothing."""
        out = [(m.mi_norm, "mi") for m in (getattr(self, n, None) for n in ("adjuster", "widened", "film")) if m is not None]
        out += [(m.norm, "obs") for m in (getattr(self, n, None) for n in ("residual", "strategy")) if m is not None]
        return out + ([(self.base.obs_norm, "task")] if self.spec.pi_h == "scratch" else [])

    @torch.no_grad()
    def update_norms(self, obs: torch.Tensor) -> None:
        """Fold raw observations ``[..., obs_dim]`` into the online normalisers."""
        obs = obs.reshape(-1, self.obs_dim)
        s_t, s_g, s_mi = self.split(obs)
        inputs = {"mi": s_mi, "obs": obs, "task": torch.cat([s_t, s_g], -1)}
        for norm, key in self.online_norms():
            norm.update(inputs[key])

    # --- PPO's actor ---------------------------------------------------------------------------
    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, log_std) of the learner's action at raw observations ``(N, obs_dim)``."""
        s_t, s_g, s_mi = self.split(obs)
        segs = [self.strategy(obs)] if self.spec.strategy else []
        a_h = self.task_mean(s_t, s_g, s_mi)
        if self.spec.samples_a_h:
            segs.append(a_h)
        if self.spec.adjuster:
            segs.append(self.adjuster(s_mi, self.base.prior.latent(s_t, a_h)))
        if self.spec.residual:
            segs.append(self.residual(obs))
        mean = torch.cat(segs, -1)
        return mean, self.log_std.expand_as(mean)

    def env_action(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(the env's action a, strategy output u or None) for a sampled (or mean) learner action."""
        s_t, s_g, s_mi = self.split(obs)
        parts, off = {}, 0
        for name, n in self.segments():
            parts[name], off = action[..., off:off + n], off + n
        a_h = parts["a_h"] if "a_h" in parts else self.task_mean(s_t, s_g, s_mi)
        z = self.base.prior.latent(s_t, a_h)
        if "dz" in parts:
            z = adjust_latent(z, parts["dz"], self.eta)
        a = self.base.prior.decode(s_t, z)
        if "a_res" in parts:
            a = a + parts["a_res"]
        return a, parts.get("u")

    def segments(self) -> list[tuple[str, int]]:
        """Names and sizes of the learner action's segments, in order."""
        spec = self.spec
        return ([("u", TARGET_DIM)] if spec.strategy else []) + ([("a_h", self.latent_dim)] if spec.samples_a_h else []) \
            + ([("dz", self.latent_dim)] if spec.adjuster else []) + ([("a_res", self.env_act_dim)] if spec.residual else [])

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Deterministic (mean) env action and strategy output (evaluation, rallies)."""
        return self.env_action(obs, self(obs)[0])

    def kl_penalty(self, weight: float):
        """(vi) PPO's ``aux_loss``: w_KL * mean KL(pi_h'(.|s) || pi_h(.|s)) of a_h (fixed equal stds)."""
        start = 0
        for name, width in self.segments():
            if name == "a_h":
                break
            start += width

        def aux(obs: torch.Tensor, dist: torch.distributions.Normal) -> torch.Tensor:
            s_t, s_g, _ = self.split(obs)
            ref = self.reference(self.base.obs_norm(torch.cat([s_t, s_g], -1)))
            mean, std = dist.mean[..., start:start + width], dist.stddev[..., start:start + width]
            ref_std = torch.full_like(ref, self.task_log_std).exp()
            return weight * gaussian_kl(mean, std, ref, ref_std).mean()
        return aux


class InteractCritic(nn.Module):
    """Value of a seat's raw ``[s_t, s_g, s_mi]`` from scratch (its own running normaliser)."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], activation: str = "silu", obs_clip: float = 5.0):
        super().__init__()
        self.norm = RunningNorm(int(obs_dim), clip=obs_clip)
        self.net = MLP(int(obs_dim), hidden, 1, activation)

    @torch.no_grad()
    def update_norm(self, obs: torch.Tensor) -> None:
        """Fold raw observations ``[..., obs_dim]`` into the normaliser."""
        self.norm.update(obs)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.norm(obs)).squeeze(-1)


class WidenedTaskCritic(nn.Module):
    """Value of a seat's raw ``[s_t, s_g, s_mi]`` that starts as the task stage's critic.

    Why: a fresh critic wrecks a trained policy before it learns to judge it. Measured by
    continuing the 60M-step latent table-tennis task run itself (no second player) for 120
    updates at lr 1e-4: with its own critic the training return rate stayed at 0.28-0.40; with a
    fresh critic and 20 critic-only updates first (explained variance 0.70 then, 0.85 for the
    trained one) it fell to 0.25 by update 50 and to 0.004 by 115; a fresh optimiser alone did
    nothing. The interaction stage had both seats lose their rallies the same way.

    The task critic's MLP (on ``[s_t, s_g]`` through the task stage's fixed observation
    normaliser) gets its first layer widened by s_mi with zero weights, so at the start
    ``V(s_t, s_g, s_mi)`` is exactly the task stage's ``V(s_t, s_g)``; s_mi has its own online
    normaliser. The task stage's value normaliser comes along (``InteractTrainer``).
    """

    def __init__(self, task_mlp: MLP, task_norm: RunningNorm, mi_dim: int, obs_clip: float = 5.0):
        super().__init__()
        from lma_core.models.baselines import widen_input

        self.task_dim, self.mi_dim = int(task_norm.dim), int(mi_dim)
        self.task_norm = copy.deepcopy(task_norm)
        self.norm = RunningNorm(self.mi_dim, clip=obs_clip)
        self.net = widen_input(task_mlp, self.mi_dim)
        first = self.net.body[0] if len(self.net.hidden) else self.net.out
        with torch.no_grad():
            first.weight[:, self.task_dim:] = 0.0

    @torch.no_grad()
    def update_norm(self, obs: torch.Tensor) -> None:
        """Fold raw observations into the s_mi normaliser (the task columns' stay the task stage's)."""
        self.norm.update(obs.reshape(-1, self.task_dim + self.mi_dim)[:, self.task_dim:])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        task, mi = obs.split([self.task_dim, self.mi_dim], -1)
        return self.net(torch.cat([self.task_norm(task), self.norm(mi)], -1)).squeeze(-1)


def rebuild_policy(tensors: dict[str, torch.Tensor], arch: dict[str, Any]) -> InteractPolicy:
    """A seat's InteractPolicy from its ``actor.*`` tensors (prefix stripped) and the run's arch, frozen.

    The task policy (and through it the prior, whatever its tier) is rebuilt by the task stage's
    own ``TaskPolicy.from_tensors``; the method's modules are then loaded strictly.
    """
    base = TaskPolicy.from_tensors({k[len("base."):]: v for k, v in tensors.items() if k.startswith("base.")},
                                   arch["task_arch"])
    pol = InteractPolicy(arch["method"], base, arch["dims"], arch["net"], arch["log_std"], arch["eta"])
    pol.load_state_dict(tensors, strict=True)
    return freeze(pol)
