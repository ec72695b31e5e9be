"""Trained players: a task policy pi_h steers the frozen motion prior of a simulated humanoid.

The paper's "task policy only" baseline (each player its own stage-2 checkpoint, no adjuster)::

    z = mu_R(s_t) + pi_h(s_t, s_g)        (PULSE residual on the frozen prior R, paper Eq. 2)
    z = adjust(z, obs)                    (identity here; the LMA stage adds eta * dz)
    a = pi_l(s_t, z)                      (frozen decoder) -> PD targets (the env clips and scales)

Seat 1 needs no special case: every observation is egocentric (heading frame, relative to the
pelvis; :mod:`lma_core.sim.observations`), and seat 1's world is seat 0's turned 180 degrees
about z (player 1 starts at x > 0 facing -x), so a policy trained as the ball machine's player 0
sees the same kind of inputs from either seat.

Speed: the rally's networks run with batch 1 or 2, where ``nn.Module`` dispatch and small tensor
ops cost more than the matrix products. The fast path (``fast = True``) runs the same kernels on
the same tensors as plain ``F.linear`` / activation calls with the normalisers' float32 constants
computed once, so it gives the module path's actions bit for bit; both seats of one checkpoint
share one batch-2 call (:meth:`LatentPlayer.act_seats`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lma_core.errors import ConfigError, InputFileError

TASK_POLICY_KIND = "task_policy"
"""Checkpoint kind written by ``lma train task`` (``lma_core.train.task.KIND``)."""


def functional(mlp: Any) -> Callable[[Tensor], Tensor]:
    """``mlp.forward`` as a chain of ``F.linear`` / activation calls on its own parameters: the
    same kernels (so the same result bit for bit) without ``nn.Module``'s per-call dispatch,
    which costs more than a batch-2 matrix product on small layers."""
    acts = {nn.SiLU: F.silu, nn.ReLU: F.relu, nn.Tanh: torch.tanh}
    ops: list[Callable[[Tensor], Tensor]] = []
    for m in [*mlp.body, mlp.out]:
        if isinstance(m, nn.Linear):
            ops.append(lambda x, w=m.weight, b=m.bias: F.linear(x, w, b))
        elif isinstance(m, nn.ELU):
            ops.append(lambda x, a=m.alpha: F.elu(x, a))
        elif type(m) in acts:
            ops.append(acts[type(m)])
        else:
            ops.append(m)

    def forward(x: Tensor) -> Tensor:
        for op in ops:
            x = op(x)
        return x
    return forward


def functional_norm(norm: Any, dtype: torch.dtype = torch.float32) -> Callable[[Tensor], Tensor]:
    """``RunningNorm.forward`` for inputs of ``dtype`` with its mean and std converted once
    (the module converts them on every call: the same values, so the same result bit for bit)."""
    std = torch.sqrt(norm.var + norm.eps).to(dtype)
    mean = norm.mean.to(dtype)
    clip = norm.clip
    if clip > 0:
        return lambda x: ((x - mean) / std).clamp(-clip, clip)
    return lambda x: (x - mean) / std


@dataclass
class LatentPlayer:
    """A simulated humanoid driven through the latent space of its frozen motion prior.

    ``policy`` is a :class:`lma_core.models.task_policy.TaskPolicy` (pi_h + normaliser + frozen
    pi_l and R). Later stages plug in by overriding :meth:`adjust` (module path) and
    :meth:`_adjust_fast` (the same arithmetic in plain calls), e.g. ``z + eta * dz(s_mi, z)``,
    and by extending :attr:`share_key` with what they add, so that two seats are batched only
    when everything they compute is the same function.
    """

    policy: Any
    seat: int = 0
    name: str = "task_policy"
    body: str = "simulated"
    """"simulated" (physics tier: MuJoCo humanoids) or "latent" (the kinematic prior's bodies)."""
    kind: str = "trained"
    fast: bool = True
    """Plain-call networks (bit-identical to the module path, faster at batch 1-2)."""
    needs_obs: bool = True
    checkpoint_path: Path | None = None
    """The checkpoint's JSON (what the Rally's metadata hashes)."""
    info: dict[str, Any] = field(default_factory=dict)
    """Extra metadata for the Rally (checkpoint tensors' hash, prior, training steps, ...)."""
    share_key: str | None = None
    """Players with equal keys compute the same function: :meth:`act_seats` serves both seats."""
    _fast_fn: Callable[[Tensor, Tensor, dict[str, Tensor]], Tensor] | None = field(default=None, repr=False)
    """The plain-call twin, built on first use (set to None after changing the normalisers)."""

    def bind(self, env: Any, seat: int) -> None:
        """Check that the env has a simulated humanoid taking this policy's actions (the control
        rate was checked against the sport preset when loading)."""
        self.seat = seat
        if getattr(env, "kinematic", False):
            raise ConfigError("players", self.name, "a trained player needs a simulated humanoid, not a kinematic racket")
        if bool(getattr(env, "body_driven", False)) != (self.body == "latent"):
            raise ConfigError("players", self.name, f"a {self.body} player cannot drive this env's bodies "
                                                    f"({'latent tier' if getattr(env, 'body_driven', False) else 'physics'})")
        act_dim = self.policy.prior.act_dim
        if env.action_dim != act_dim:
            raise ConfigError("players", self.name, f"policy outputs {act_dim} actions, the env takes {env.action_dim}")

    def for_seat(self, seat: int) -> "LatentPlayer":
        """The same player for another seat, sharing the loaded networks (one load for both)."""
        return dataclasses.replace(self, seat=seat)

    # -- the three stages of a latent player (module path: the reference) --------------------

    def latent(self, s_t: Tensor, s_g: Tensor) -> Tensor:
        """z = mu_R(s_t) + pi_h(s_t, s_g) (the mean: rallies are deterministic)."""
        return self.policy.latent(s_t, s_g)

    def adjust(self, z: Tensor, obs: dict[str, Tensor]) -> Tensor:
        """Hook of the interaction stage (z + eta * dz); the task-policy baseline keeps z."""
        return z

    def decode(self, s_t: Tensor, z: Tensor) -> Tensor:
        """a = pi_l(s_t, z), before the env's clipping and PD scaling."""
        return self.policy.prior.decode(s_t, z)

    # -- acting ---------------------------------------------------------------------------------

    def act(self, obs: dict[str, Tensor]) -> Tensor:
        """Action ``(N, 69)`` of this seat from its ``s_t``, ``s_g`` (and ``s_mi``), ``(N, dim)``."""
        with torch.inference_mode():
            if self.fast:
                return self._fast()(obs["s_t"], obs["s_g"], obs)
            s_t = obs["s_t"]
            return self.decode(s_t, self.adjust(self.latent(s_t, obs["s_g"]), obs))

    def act_seats(self, obs: dict[str, Tensor]) -> Tensor:
        """Actions ``(N, 2, 69)`` of both seats in one batch from observations ``(N, 2, dim)``
        (valid when the other seat's player has the same :attr:`share_key`)."""
        n, p = obs["s_t"].shape[:2]
        flat = {k: v.reshape(n * p, v.shape[-1]) for k, v in obs.items()}
        return self.act(flat).reshape(n, p, -1)

    def _adjust_fast(self, z: Tensor, obs: dict[str, Tensor]) -> Tensor:
        """:meth:`adjust` as plain calls (override both together)."""
        return z

    def _fast(self) -> Callable[[Tensor, Tensor, dict[str, Tensor]], Tensor]:
        if self._fast_fn is None:
            self._fast_fn = _fast_task_policy(self.policy, self._adjust_fast)
        return self._fast_fn


def _fast_task_policy(policy: Any, adjust: Callable[[Tensor, dict[str, Tensor]], Tensor]):
    """``decode(s, adjust(latent(s, g)))`` of a TaskPolicy as plain calls: the module path's
    operations in its order (s_t is normalised once; the module normalises it twice, identically).
    The latent tier's prior (``KinematicPrior``) decodes to normalised features: its ``a_norm``
    turns them back (``y * std + mean``, the constants converted once)."""
    prior = policy.prior
    s_norm, o_norm = functional_norm(prior.s_norm), functional_norm(policy.obs_norm)
    mu_r, actor, dec = functional(prior.prior.net), functional(policy.actor.net), functional(prior.decoder)
    d_z = prior.latent_dim
    a_norm = getattr(prior, "a_norm", None)
    a_std = None if a_norm is None else torch.sqrt(a_norm.var + a_norm.eps).to(torch.float32)
    a_mean = None if a_norm is None else a_norm.mean.to(torch.float32)

    def run(s_t: Tensor, s_g: Tensor, obs: dict[str, Tensor]) -> Tensor:
        ns = s_norm(s_t)
        a_h = actor(o_norm(torch.cat([s_t, s_g], -1)))
        z = adjust(mu_r(ns)[..., :d_z] + a_h, obs)
        out = dec(torch.cat([ns, z], -1))
        return out if a_std is None else out * a_std + a_mean
    return run


# --- loading ------------------------------------------------------------------------------------

def load_task_policy_player(checkpoint: Path | None, *, preset: Any, seat: int, device: str = "cpu") -> LatentPlayer:
    """The ``task_policy`` method: a stage-2 checkpoint (``lma train task``) for ``preset``'s sport.

    Every problem with the file is an :class:`InputFileError` naming it: not a checkpoint,
    corrupt, another kind, another sport or control rate, tensors missing (the frozen prior's
    included) or not fitting the architecture its JSON describes. Loaded without pickle.
    """
    from lma_core.train import checkpoint as ck
    from lma_core.train.task import load_task_policy

    if checkpoint is None:
        raise ConfigError("players", "checkpoints", "the task_policy player needs a task-policy checkpoint "
                                                    "(`lma train task` output, e.g. presets/weights/task_table_tennis_cpu.json)")
    if device != "cpu":
        raise ConfigError("players", "device", f"rallies run their networks on the cpu, found {device!r}")
    jpath = _json_path(checkpoint)
    meta = ck.load_meta(jpath)
    if meta.get("kind") != TASK_POLICY_KIND:
        raise InputFileError(jpath, f"checkpoint holds a {meta.get('kind')!r}, the task_policy player needs a "
                                    f"{TASK_POLICY_KIND!r} (`lma train task` output)")
    arch = meta.get("arch")
    if not isinstance(arch, dict):
        raise InputFileError(jpath, "checkpoint JSON has no 'arch' (the network description)")
    sport = arch.get("sport") or meta.get("config", {}).get("env", {}).get("sport")
    if sport != preset.sport:
        raise InputFileError(jpath, f"task policy was trained for {sport!r}, this rally is {preset.sport!r}")
    dt = arch.get("control_dt")
    if dt is not None and not math.isclose(float(dt), float(preset.physics.control_dt), rel_tol=1e-9):
        raise InputFileError(jpath, f"task policy acts at {1 / float(dt):g} Hz, the sport preset at "
                                    f"{1 / float(preset.physics.control_dt):g} Hz")
    policy, meta = load_task_policy(jpath)
    prior = meta.get("prior", {}) if isinstance(meta.get("prior"), dict) else {}
    info = {"checkpoint_kind": TASK_POLICY_KIND, "tensors_sha256": meta.get("tensors_sha256"),
            "env_steps": meta.get("env_steps"), "random_weights": bool(meta.get("random_weights", False)
                                                                      or prior.get("random_weights", False)),
            "prior_tensors_sha256": prior.get("tensors_sha256"), "actor_hidden": list(arch.get("actor_hidden", [])),
            "latent": "z = mu_R(s_t) + pi_h(s_t, s_g), no adjuster"}
    latent = arch.get("prior_arch", {}).get("tier") == "latent"
    info["tier"] = "latent" if latent else "physics"
    return LatentPlayer(policy=policy, seat=seat, checkpoint_path=jpath, info=info, body="latent" if latent else "simulated",
                        share_key=f"task_policy:{meta.get('tensors_sha256')}")


def _json_path(checkpoint: Path) -> Path:
    p = Path(checkpoint)
    return p.with_suffix(".json") if p.suffix in (".json", ".safetensors") else p.with_name(p.name + ".json")
