"""The imitation task as a batched torch VecEnv (PHC-style): one humanoid per world follows a
clip of the motion library.

- observation: ``[s_t (358), reference features of the next F frames (576 F)]``
- action: 69 PD-target actions in [-1, 1] (``lma_core.sim.pd``)
- reward: PHC's four exponential terms (``tracking.tracking_reward``)
- termination: any body > ``termination_distance`` from the reference (a failure)
- truncation: the clip's end (a success) or ``max_episode_s``
- reset: reference-state initialisation at a random time of a random clip (qpos/qvel written
  from the library's root pose and dof_pos/dof_vel)

The physics is any ``lma_core.sim.backend.PhysicsBackend`` built on the flat-ground scene; the
clips come from ``lma_core.motion.library``. Counters of finished episodes (success, MPJPE)
are kept so the trainer can report them per update without biasing towards short episodes.

Every tensor of the env (clip ids, start times, step counters, error sums, counters, the action
scale) lives on the backend's device, and the references come from the library's copy on that
device, so a step moves no data between host and GPU; the only synchronisation per step is the
check whether any world finished. Reset clips and start times are drawn on the CPU generator
(``gen``, saved in checkpoints, the same stream on every device) and copied over on resets.
"""

from __future__ import annotations

import torch
from torch import Tensor

from lma_core.errors import LmaError
from lma_core.motion.library import MotionLibrary
from lma_core.sim.observations import PROPRIO_DIM, proprio_obs
from lma_core.sim.pd import action_scale_vector, damping_lag_vector
from lma_core.train.config import TrackingEnvConfig
from lma_core.train.tracking import (REF_FEATURES_PER_FRAME, BodyState, mpjpe_mm, reference_features, too_far,
                                     tracking_reward)

_BODY_KEYS = ("body_pos", "body_rot", "body_vel", "body_ang_vel")
"""Reference entries the reward and the imitation observation read."""

ACT_DIM = 69


class TrackingEnv:
    """N worlds imitating library clips; satisfies ``lma_core.train.ppo.VecEnv``."""

    def __init__(self, cfg: TrackingEnvConfig, library, backend, control_dt: float, seed: int = 0,
                 clip_ids: Tensor | None = None, random_start: bool = True):
        self.cfg, self.lib, self.backend = cfg, library, backend
        self.num_envs = backend.num_worlds
        self.device = dev = torch.device(getattr(backend, "device", "cpu"))
        self.dt = float(control_dt)
        self.obs_dim = PROPRIO_DIM + REF_FEATURES_PER_FRAME * cfg.future_frames
        self.s_dim = PROPRIO_DIM
        self.act_dim = ACT_DIM
        self.gen = torch.Generator().manual_seed(seed)
        self.durations = torch.as_tensor(library.clip_duration(), dtype=torch.float64).to(dev)
        allowed = torch.as_tensor(clip_ids if clip_ids is not None else torch.arange(len(self.durations))).long()
        if allowed.numel() == 0 or int(allowed.min()) < 0 or int(allowed.max()) >= len(self.durations):
            raise LmaError(f"clip ids must be a non-empty subset of [0, {len(self.durations)}), got {allowed.tolist()[:8]}")
        self.allowed = allowed.to(dev)
        self._check_ids = not isinstance(library, MotionLibrary)  # its ids were checked once, above
        self.random_start = random_start
        self.max_steps = max(1, round(cfg.max_episode_s / self.dt))
        N = self.num_envs
        self.clip = torch.zeros(N, dtype=torch.long, device=dev)
        self.t0 = torch.zeros(N, dtype=torch.float64, device=dev)
        self.steps = torch.zeros(N, dtype=torch.long, device=dev)
        self.err_sum = torch.zeros(N, dtype=torch.float64, device=dev)
        self.scale = torch.as_tensor(action_scale_vector(), dtype=torch.float64).to(dev)
        self._lag = torch.as_tensor(damping_lag_vector(), dtype=torch.float64).to(dev)
        """kd / kp per hinge: the PD's lag (s) behind a target moving at constant speed."""
        self.w = (cfg.w_pos, cfg.w_rot, cfg.w_vel, cfg.w_ang)
        self.k = (cfg.k_pos, cfg.k_rot, cfg.k_vel, cfg.k_ang)
        self.reset_counters()

    # --- counters the trainer reads -------------------------------------------------------
    def reset_counters(self) -> None:
        """Zero the finished-episode counters (device tensors: no host round trip per step)."""
        z = lambda dt: torch.zeros((), dtype=dt, device=self.device)  # noqa: E731
        self._n_done, self._n_success = z(torch.long), z(torch.long)
        self._mpjpe_total, self._frames_total = z(torch.float64), z(torch.long)

    @property
    def n_done(self) -> int:
        """Episodes finished since the last reset_counters()."""
        return int(self._n_done)

    @property
    def n_success(self) -> int:
        """Of those, episodes that reached their clip's end."""
        return int(self._n_success)

    @property
    def mpjpe_total(self) -> float:
        """Sum over their frames of the MPJPE (mm)."""
        return float(self._mpjpe_total)

    @property
    def frames_total(self) -> int:
        """Frames of those episodes."""
        return int(self._frames_total)

    def counters(self) -> dict[str, float]:
        """Success rate and MPJPE of episodes finished since the last reset_counters()."""
        out = {}
        n_done, frames = self.n_done, self.frames_total
        if n_done:
            out["success"] = self.n_success / n_done
        if frames:
            out["mpjpe_mm"] = self.mpjpe_total / frames
        return out

    # --- reference and state --------------------------------------------------------------
    def _ref(self, clip: Tensor, t: Tensor, keys: tuple[str, ...] | None = None) -> dict[str, Tensor]:
        t = torch.minimum(t, self.durations[clip])
        return self.lib.sample(clip, t, check_ids=self._check_ids, keys=keys)

    def _ref_body(self, clip: Tensor, t: Tensor) -> BodyState:
        """The reference bodies alone (no slerp of local rotations, no hinge decomposition)."""
        return self._ref_state(self._ref(clip, t, _BODY_KEYS))

    def _ref_state(self, r: dict[str, Tensor]) -> BodyState:
        return BodyState(r["body_pos"].float(), r["body_rot"].float(), r["body_vel"].float(), r["body_ang_vel"].float())

    def _sim_state(self) -> BodyState:
        s = self.backend.state()
        return BodyState(s.body_pos[:, 0].float(), s.body_quat[:, 0].float(), s.body_linvel[:, 0].float(),
                         s.body_angvel[:, 0].float())

    def _time(self) -> Tensor:
        return self.t0 + self.steps.to(torch.float64) * self.dt

    def _obs(self, cur: BodyState, ids: Tensor | None = None) -> Tensor:
        """Observations of every world, or of worlds ``ids`` only (rows computed identically)."""
        clip, t = self.clip, self._time()
        if ids is not None:
            cur = BodyState(cur.pos[ids], cur.quat[ids], cur.linvel[ids], cur.angvel[ids])
            clip, t = clip[ids], t[ids]
        s = proprio_obs(cur.pos, cur.quat, cur.linvel, cur.angvel)
        feats = [reference_features(cur, self._ref_body(clip, t + k * self.dt)) for k in range(1, self.cfg.future_frames + 1)]
        return torch.cat([s, *feats], -1)

    def _reset_ids(self, ids: Tensor) -> None:
        if ids.numel() == 0:
            return
        pick = torch.randint(len(self.allowed), (ids.numel(),), generator=self.gen).to(self.device)
        clip = self.allowed[pick]
        if self.random_start:
            span = (self.durations[clip] - 2 * self.dt).clamp_min(0.0)
            t0 = torch.rand(ids.numel(), generator=self.gen, dtype=torch.float64).to(self.device) * span
        else:
            t0 = torch.zeros(ids.numel(), dtype=torch.float64, device=self.device)
        self.start_at(ids, clip, t0)

    def start_at(self, ids: Tensor, clip: Tensor, t0: Tensor) -> None:
        """Reference-state initialisation of worlds ``ids`` at time ``t0`` of clips ``clip``."""
        ids, clip = ids.to(self.device), clip.to(self.device)
        t0 = t0.to(self.device, torch.float64)
        self.clip[ids], self.t0[ids] = clip, t0
        self.steps[ids], self.err_sum[ids] = 0, 0.0
        r = self._ref(clip, t0, ("qpos", "qvel"))
        qpos = r["qpos"].to(torch.float64).clone()  # MuJoCo convention: root pos, quat, 69 hinges
        qpos[:, 2] += self.cfg.init_ground_margin
        qvel = r["qvel"].to(torch.float64)  # root linear (world), angular (pelvis frame), hinges
        self.backend.write_state(ids, qpos, qvel)

    # --- VecEnv ---------------------------------------------------------------------------
    def reset(self) -> Tensor:
        """Reset every world (reference-state init) and return the observation."""
        self._reset_ids(torch.arange(self.num_envs, device=self.device))
        return self._obs(self._sim_state())

    def next_reference_dof(self, feedforward: float | None = None) -> Tensor:
        """The hinge targets of the reference frame the next step aims at ``[N, 69]``: its dof_pos,
        plus ``feedforward`` (default: this env's ``velocity_feedforward``) x (kd / kp) x its dof_vel."""
        g = self.cfg.velocity_feedforward if feedforward is None else feedforward
        if not g:
            return self._ref(self.clip, self._time() + self.dt, ("dof_pos",))["dof_pos"].to(torch.float64)
        r = self._ref(self.clip, self._time() + self.dt, ("dof_pos", "dof_vel"))
        return r["dof_pos"].to(torch.float64) + g * self._lag * r["dof_vel"].to(torch.float64)

    def to_absolute(self, action: Tensor, mode: str | None = None, feedforward: float | None = None) -> Tensor:
        """The absolute action (PD target / scale) equivalent to ``action`` given in ``mode`` with
        the velocity ``feedforward`` it was trained with (defaults: this env's; distillation passes
        the teacher's)."""
        a = action.to(self.device, torch.float64).clamp(-1.0, 1.0)
        if (mode or self.cfg.action_mode) == "reference_residual":
            a = a + self.next_reference_dof(feedforward) / self.scale
        return a

    def targets(self, action: Tensor) -> Tensor:
        """PD targets ``[N, 69]`` for an action in this env's action mode."""
        target = action.detach().to(self.device, torch.float64).clamp(-1.0, 1.0) * self.scale
        if self.cfg.action_mode == "reference_residual":
            target = target + self.next_reference_dof()
        return target

    def step(self, action: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict]:
        """Apply PD targets for one control step, score against the next reference frame."""
        self.backend.step(self.targets(action).unsqueeze(1))
        self.steps += 1
        cur = self._sim_state()
        ref = self._ref_body(self.clip, self._time())
        reward, _ = tracking_reward(cur, ref, self.w, self.k)
        # branch-free (no host sync): a world with a non-finite body or flagged unstable fails with reward 0
        bad = ~torch.isfinite(cur.pos).reshape(self.num_envs, -1).all(-1) | self.backend.state().unstable.to(self.device).bool()
        reward = torch.where(bad, torch.zeros_like(reward), reward)
        fail = too_far(cur.pos.nan_to_num(1e3), ref.pos, self.cfg.termination_distance) | bad
        self.err_sum += mpjpe_mm(cur.pos.nan_to_num(0.0), ref.pos).to(torch.float64)
        clip_end = self._time() + self.dt > self.durations[self.clip] + 1e-9
        trunc = (clip_end | (self.steps >= self.max_steps)) & ~fail
        done = fail | trunc
        obs = self._obs(cur)
        info = {}
        self._n_done += done.sum()
        self._n_success += (trunc & clip_end).sum()
        self._mpjpe_total += torch.where(done, self.err_sum, 0.0).sum()
        self._frames_total += torch.where(done, self.steps, 0).sum()
        if done.any():
            ids = done.nonzero().squeeze(-1)
            info["final_obs"] = obs.clone()
            self._reset_ids(ids)
            obs = obs.clone()
            obs[ids] = self._obs(self._sim_state(), ids)
        return obs, reward.float(), fail, trunc, info


@torch.no_grad()
def evaluate_tracking(env: TrackingEnv, policy, clip_ids: Tensor) -> dict[str, float]:
    """Follow each clip from its start with ``policy(obs) -> action`` (deterministic).

    Success: the clip was followed to its end (or to ``max_episode_s``) without termination.
    Progress: fraction of that span followed before termination, averaged over clips.
    MPJPE: mean over every simulated frame of every clip (mm), i.e. over the frames followed.
    Runs in batches of num_envs.
    """
    succ, err, frames, progress = 0, 0.0, 0, 0.0
    N, dev = env.num_envs, env.device
    clip_ids = torch.as_tensor(clip_ids).to(dev)
    for start in range(0, len(clip_ids), N):
        batch = clip_ids[start:start + N]
        n = len(batch)
        ids = torch.arange(N, device=dev)
        clips = torch.cat([batch, batch[:1].expand(N - n)]) if n < N else batch
        env.start_at(ids, clips, torch.zeros(N, dtype=torch.float64, device=dev))
        obs = env._obs(env._sim_state())
        alive = torch.ones(N, dtype=torch.bool, device=dev)
        alive[n:] = False
        ok = torch.zeros(N, dtype=torch.bool, device=dev)
        e = torch.zeros(N, dtype=torch.float64, device=dev)
        f = torch.zeros(N, dtype=torch.long, device=dev)
        limit = (env.durations[clips] / env.dt).clamp(max=float(env.max_steps)).floor().long()
        while alive.any():
            env.backend.step(env.targets(policy(obs)).unsqueeze(1))
            env.steps += 1
            cur = env._sim_state()
            ref = env._ref_body(env.clip, env._time())
            fail = (too_far(cur.pos.nan_to_num(1e3), ref.pos, env.cfg.termination_distance)
                    | env.backend.state().unstable.to(dev).bool())
            e += torch.where(alive, mpjpe_mm(cur.pos.nan_to_num(0.0), ref.pos).to(torch.float64), 0.0)
            f += alive.long()
            finished = alive & (env.steps >= limit)
            ok |= finished & ~fail
            alive &= ~(fail | finished)
            obs = env._obs(cur)
        succ += int(ok[:n].sum())
        progress += float((f[:n].double() / limit[:n].clamp_min(1).double()).sum())
        err += float(e[:n].sum())
        frames += int(f[:n].sum())
    return {"success": succ / max(len(clip_ids), 1), "mpjpe_mm": err / max(frames, 1),
            "progress": progress / max(len(clip_ids), 1)}
