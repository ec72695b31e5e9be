"""Interaction-stage players (the ``lma`` method): a checkpoint of ``lma train interact`` in a rally.

Each seat plays its own learner of the self-play run (seat k of the rally plays ``seat<k>.*`` of
the checkpoint). The player is a :class:`~lma_core.rally.trained.LatentPlayer` whose three stages
are the method's::

    z  = mu_R(s_t) + pi_h(s_t, s_g [, s_mi])      pi_h as trained (widened / FiLM read s_mi)
    z' = adjust(z, obs) = z + eta * pi_LMA(s_mi, z)   LMA methods, through LatentPlayer's adjust hook
    a  = pi_l(s_t, z') [+ pi_res(s_t, s_g, s_mi)]     residual method

Strategy methods (ix-xi) set the seat's p_ball* through the env, as in training: the target chosen
at step t is seen in s_g from step t + 1. Everything is deterministic (the means). The task-policy
player's plain-call fast path does not apply: ``act`` runs the modules whatever ``fast`` says.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from lma_core.errors import ConfigError, InputFileError
from lma_core.rally.trained import LatentPlayer, _json_path

INTERACT_KIND = "interact_policy"
"""Checkpoint kind written by ``lma train interact`` (``lma_core.train.interact.KIND``)."""


def env_history(env: Any) -> int:
    """Opponent states per s_mi of a rally env (RallyEnv keeps deques, VecRallyEnv a SportVecEnv)."""
    if hasattr(env, "vec"):
        return int(env.vec.history.length)
    return int(env.history[0].maxlen)


@dataclass
class InteractPlayer(LatentPlayer):
    """One seat of an interaction-stage checkpoint (``policy`` is its InteractPolicy)."""

    opp_history: int = 1
    """Opponent states the policy reads in s_mi (the env may keep more: the newest are used)."""
    _env: Any = None
    _preset: Any = None

    def for_seat(self, seat: int) -> "InteractPlayer":
        """The other seat plays the checkpoint's other learner (its own weights), not a copy of this one."""
        if seat == self.seat:
            return dataclasses.replace(self)
        return load_interact_player(self.checkpoint_path, preset=self._preset, seat=seat)

    def bind(self, env: Any, seat: int) -> None:
        """LatentPlayer's checks (body and tier, action size), the opponent history; remember the env."""
        super().bind(env, seat)
        if env_history(env) < self.opp_history:
            raise ConfigError("players", self.name, f"policy reads {self.opp_history} opponent states, the rally env keeps "
                                                    f"{env_history(env)}")
        self._env = env

    def _flat(self, obs: dict[str, Tensor]) -> Tensor:
        s_mi = obs["s_mi"][..., :self.policy.mi_dim]
        return torch.cat([obs["s_t"], obs["s_g"], s_mi], -1)

    def latent(self, s_t: Tensor, s_g: Tensor, s_mi: Tensor | None = None) -> Tensor:
        """z = mu_R(s_t) + mean of a_h (pi_h as this method trained it)."""
        pol = self.policy
        mi = s_mi if s_mi is not None else torch.zeros(*s_t.shape[:-1], pol.mi_dim, dtype=s_t.dtype)
        return pol.base.prior.latent(s_t, pol.task_mean(s_t, s_g, mi))

    def adjust(self, z: Tensor, obs: dict[str, Tensor]) -> Tensor:
        """z + eta * pi_LMA(s_mi, z) for the LMA methods; z otherwise."""
        pol = self.policy
        if not pol.spec.adjuster:
            return z
        return z + pol.eta * pol.adjuster(obs["s_mi"][..., :pol.mi_dim], z)

    def act(self, obs: dict[str, Tensor]) -> Tensor:
        """Action ``(N, |a|)`` of this seat; strategy methods also set its p_ball* for the next steps."""
        pol = self.policy
        with torch.inference_mode():
            s_t, s_g = obs["s_t"], obs["s_g"]
            z = self.adjust(self.latent(s_t, s_g, obs["s_mi"][..., :pol.mi_dim]), obs)
            a = self.decode(s_t, z)
            if pol.spec.residual or pol.spec.strategy:
                flat = self._flat(obs)
                if pol.spec.residual:
                    a = a + pol.residual(flat)
                if pol.spec.strategy and self._env is not None:
                    self._set_targets(pol.strategy(flat))
            return a

    def _set_targets(self, u: Tensor) -> None:
        """p_ball* of this seat from the strategy output ``u (N, 2)``, in every world of the env.

        Envs built on a ``SportVecEnv`` (the evaluation's batched worlds and the rally's
        ``VecRallyEnv``, both seen through ``vec``) take one target per world; the scalar
        ``RallyEnv`` takes its one world's through its own ``set_ball_target``."""
        from lma_core.models.strategy import target_xy
        from lma_core.sim.vec_env import SportVecEnv

        xy = target_xy(u, *self._box(), self.seat)
        vec = getattr(self._env, "vec", None)
        if isinstance(vec, SportVecEnv):
            vec.set_ball_target(torch.arange(vec.num_worlds, device=vec.device), self.seat, xy)
        else:
            self._env.set_ball_target(self.seat, (float(xy[0, 0]), float(xy[0, 1])))

    def _box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        ep = self._env.ep if hasattr(self._env, "ep") else self._env.vec.ep
        return tuple(ep.target_x), tuple(ep.target_y)


def load_interact_player(checkpoint: Path | None, *, preset: Any, seat: int, device: str = "cpu") -> InteractPlayer:
    """The ``lma`` method: seat ``seat`` of an ``lma train interact`` checkpoint for ``preset``'s sport."""
    from lma_core.train import checkpoint as ck
    from lma_core.train.methods import rebuild_policy

    if checkpoint is None:
        raise ConfigError("players", "checkpoints", "the lma player needs an interaction-stage checkpoint "
                                                    "(`lma train interact` output, e.g. runs/interact/<run>/best.json)")
    if device != "cpu":
        raise ConfigError("players", "device", f"rallies run their networks on the cpu, found {device!r}")
    jpath = _json_path(checkpoint)
    tensors, meta = ck.load_checkpoint(jpath)
    if meta.get("kind") != INTERACT_KIND:
        raise InputFileError(jpath, f"checkpoint holds a {meta.get('kind')!r}, the lma player needs an "
                                    f"{INTERACT_KIND!r} (`lma train interact` output)")
    arch = meta.get("arch")
    if not isinstance(arch, dict):
        raise InputFileError(jpath, "checkpoint JSON has no 'arch' (the network description)")
    if arch.get("sport") != preset.sport:
        raise InputFileError(jpath, f"policy was trained for {arch.get('sport')!r}, this rally is {preset.sport!r}")
    dt = arch.get("control_dt")
    if dt is not None and not math.isclose(float(dt), float(preset.physics.control_dt), rel_tol=1e-9):
        raise InputFileError(jpath, f"policy acts at {1 / float(dt):g} Hz, the sport preset at {1 / float(preset.physics.control_dt):g} Hz")
    pre = f"seat{seat}.actor."
    try:
        policy = rebuild_policy({k[len(pre):]: v for k, v in tensors.items() if k.startswith(pre)}, arch)
    except (KeyError, RuntimeError, TypeError, ValueError) as e:
        problem = " ".join(str(e).split())[:300]
        raise InputFileError(jpath, f"tensors of seat {seat} do not fit the architecture in its JSON "
                                    f"({type(e).__name__}: {problem})") from None
    tp = meta.get("task_policy", {}) if isinstance(meta.get("task_policy"), dict) else {}
    info = {"checkpoint_kind": INTERACT_KIND, "tensors_sha256": meta.get("tensors_sha256"), "method_trained": arch["method"],
            "paper": arch.get("paper"), "task": arch.get("task"), "eta": arch.get("eta"), "seat_learner": seat,
            "env_steps": meta.get("env_steps"), "updates": meta.get("updates"),
            "random_weights": bool(tp.get("random_weights", False)), "task_policy_tensors_sha256": tp.get("tensors_sha256"),
            "latent": f"{arch.get('paper')}: z' = z + eta * pi_LMA(s_mi, z)" if policy.spec.adjuster
            else f"{arch.get('paper')}, no adjuster"}
    latent = arch.get("tier") == "latent"
    info["tier"] = "latent" if latent else "physics"
    return InteractPlayer(policy=policy, seat=seat, name="lma", checkpoint_path=jpath, info=info,
                          body="latent" if latent else "simulated",
                          share_key=f"lma:{meta.get('tensors_sha256')}:seat{seat}", opp_history=int(arch.get("opp_history", 1)),
                          _preset=preset)
