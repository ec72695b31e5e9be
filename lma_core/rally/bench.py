"""``lma bench rally``: how long a 10-second two-player rally takes to generate and to export.

Every case is timed twice in the same run, in alternating repeats (best of each), so that a
change in the load of a shared machine hits both alike:

- ``generate_s``: the shipped fast path (one-world :class:`~lma_core.rally.rally_env.RallyEnv`,
  the scripted players' scalar twin), and ``reference_s``: the batched ``SportVecEnv`` path with
  the torch scripted players (``fast = false``), which gives the same rally bit for bit
  (``identical``);
- ``physics_ceiling_s``: the rally's own physics replayed on a fresh backend (every recorded
  ``step`` / ``write_state`` / ``reset_worlds`` call: MuJoCo stepping, the ball's sub-stepping
  and the backend's state gathering, no players, no episode logic), of which ``mujoco_s`` is
  spent inside ``mj_step`` / ``mj_forward``.

Cases: (1) the scripted fallback players (free rackets in the physics, bodies posed kinematically
afterwards); (2) ``task_policy_shipped``: the trained-player rally (two simulated humanoids, each
z = mu_R + pi_h through ``generate_rally``) with the task policies shipped in presets/weights/ for
each sport, or why it was skipped; (3) ``task_policy_random_cpu``: the same player code with
random pi_h weights of the cpu size over the shipped prior (the cost before trained weights ship);
(4) the hand-written network loop with *random-weight* networks of the cpu and paper sizes (R,
pi_l, pi_h and the adjuster pi_LMA, sizes from the training presets), so the cost of the coming
LMA stage is in view; (5) USD, BVH, npz and PNG export of the scripted rally.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from lma_core.config.loader import PRESETS_DIR, read_toml
from lma_core.rally.trained import functional


@dataclass(frozen=True, kw_only=True)
class BenchConfig:
    """Sizes the bench needs that no training preset holds yet (``[bench]`` in presets/rally.toml)."""

    lma_hidden_paper: tuple[int, ...] = (1024, 512)
    """pi_LMA hidden layers of the paper (Table 1)."""
    lma_hidden_cpu: tuple[int, ...] = (256, 128)
    """pi_LMA hidden layers assumed for the cpu size until an LMA cpu preset exists."""
    latent_dim: int = 32
    """d_z."""
    eta: float = 1e-4
    """LMA step size (only its cost matters here)."""
    real_time_target: float = 20.0
    """Generation must run this many times faster than real time (issue: a 10 s rally in 0.5 s)."""


def _best(fn, repeats: int) -> tuple[float, Any]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


@contextmanager
def _recording():
    """Record every physics call of the MuJoCo backends created meanwhile: ``[(backend, name, args)]``."""
    from lma_core.sim.backend_mujoco import MujocoBackend

    calls: list[tuple[Any, str, tuple]] = []
    orig = {n: getattr(MujocoBackend, n) for n in ("step", "write_state", "reset_worlds")}

    def wrap(name):
        def f(self, *args):
            calls.append((self, name, tuple(a.clone() if isinstance(a, torch.Tensor) else np.array(a, copy=True)
                                            if isinstance(a, np.ndarray) else a for a in args)))
            return orig[name](self, *args)
        return f

    for n in orig:
        setattr(MujocoBackend, n, wrap(n))
    try:
        yield calls
    finally:
        for n, f in orig.items():
            setattr(MujocoBackend, n, f)


def physics_ceiling(calls: list[tuple[Any, str, tuple]], repeats: int) -> dict[str, Any]:
    """Replay recorded physics calls on a fresh backend of the same scene: the time physics alone
    takes (best of ``repeats``), the part inside MuJoCo, and whether the replay ended identically."""
    import mujoco

    from lma_core.sim.backend_mujoco import MujocoBackend

    source = calls[0][0]
    calls = [c for c in calls if c[0] is source]

    def replay() -> Any:
        be = MujocoBackend(source.scene, source.num_worlds, 1)
        t = time.perf_counter()
        for _, name, args in calls:
            getattr(be, name)(*args)
        be.close()
        return time.perf_counter() - t, be

    ceiling = min(replay()[0] for _ in range(repeats))
    inside = [0.0]
    orig = mujoco.mj_step, mujoco.mj_forward

    def timed(fn):
        def f(m, d):
            t = time.perf_counter()
            fn(m, d)
            inside[0] += time.perf_counter() - t
        return f

    mujoco.mj_step, mujoco.mj_forward = timed(orig[0]), timed(orig[1])
    try:
        _, be = replay()
    finally:
        mujoco.mj_step, mujoco.mj_forward = orig
    same = bool(np.array_equal(be.state().qpos.numpy(), source.state().qpos.numpy()))
    return {"physics_ceiling_s": round(ceiling, 4), "mujoco_s": round(inside[0], 4), "replay_identical": same,
            "physics_calls": len(calls)}


def network_sizes(size: str, bench: BenchConfig) -> dict[str, tuple[int, ...]]:
    """Hidden layers of R, pi_l, pi_h (from presets/train) and pi_LMA for ``cpu`` or ``paper``."""
    tag = "cpu" if size == "cpu" else "full"
    prior = read_toml(PRESETS_DIR / "train" / f"prior_{tag}.toml")["vae"]
    task = read_toml(PRESETS_DIR / "train" / f"task_table_tennis_{tag}.toml")["net"]
    return {"prior_R": tuple(prior["prior_hidden"]), "decoder_pi_l": tuple(prior["decoder_hidden"]),
            "task_policy_pi_h": tuple(task["actor_hidden"]),
            "adjuster_pi_lma": bench.lma_hidden_cpu if size == "cpu" else bench.lma_hidden_paper}


def _network_loop(size: str, seconds: float, bench: BenchConfig, repeats: int) -> dict[str, Any]:
    """Two humanoids for ``seconds`` with z = mu_R + pi_h, z' = z + eta pi_LMA, a = pi_l(s, z'):
    fast (RallyEnv, functional networks) and reference (SportVecEnv, nn.Module calls) alternately."""
    from lma_core.models.mlp import MLP
    from lma_core.rally.rally_env import RallyEnv, VecRallyEnv

    hid = network_sizes(size, bench)
    probe = RallyEnv("table_tennis", seed=0)
    obs = probe.reset(seed=0)
    probe.close()
    s_dim, g_dim, m_dim = obs["s_t"].shape[-1], obs["s_g"].shape[-1], obs["s_mi"].shape[-1]
    d_z, n_act = bench.latent_dim, probe.action_dim
    torch.manual_seed(0)
    nets = {"prior_R": MLP(s_dim, hid["prior_R"], d_z), "task_policy_pi_h": MLP(s_dim + g_dim, hid["task_policy_pi_h"], d_z),
            "adjuster_pi_lma": MLP(m_dim + d_z, hid["adjuster_pi_lma"], d_z),
            "decoder_pi_l": MLP(s_dim + d_z, hid["decoder_pi_l"], n_act)}
    params = {k: sum(p.numel() for p in v.parameters()) for k, v in nets.items()}
    fast_nets = {k: functional(v) for k, v in nets.items()}
    steps = int(round(seconds / probe.dt))

    def run(fast: bool, calls: list | None = None) -> dict[str, Any]:
        net = fast_nets if fast else nets
        env = (RallyEnv if fast else VecRallyEnv)("table_tennis", seed=0, players="humanoid")
        infer = 0.0
        t0 = time.perf_counter()
        obs = env.reset(seed=0)
        with torch.inference_mode():
            for _ in range(steps):
                t = time.perf_counter()
                s, g, m = obs["s_t"], obs["s_g"], obs["s_mi"]  # (1, 2, dim): both players as one batch
                z = net["prior_R"](s) + net["task_policy_pi_h"](torch.cat([s, g], -1))
                z = z + bench.eta * net["adjuster_pi_lma"](torch.cat([m, z], -1))
                a = net["decoder_pi_l"](torch.cat([s, z], -1)).clamp(-1, 1)
                infer += time.perf_counter() - t
                obs, _ = env.step(a)
        total = time.perf_counter() - t0
        qpos = env.backend.state().qpos.clone()
        env.close()
        return {"total": total, "infer": infer, "qpos": qpos}

    fast = ref = None
    for _ in range(repeats):
        f, r = run(True), run(False)
        fast = f if fast is None or f["total"] < fast["total"] else fast
        ref = r if ref is None or r["total"] < ref["total"] else ref
    with _recording() as calls:
        run(True)
    ceiling = physics_ceiling(calls, repeats)
    return {"size": size, "hidden": {k: list(v) for k, v in hid.items()}, "parameters": params, "steps": steps,
            "generate_s": round(fast["total"], 4), "policy_inference_s": round(fast["infer"], 4),
            "env_and_physics_s": round(fast["total"] - fast["infer"], 4), **ceiling,
            "reference_s": round(ref["total"], 4), "reference_policy_inference_s": round(ref["infer"], 4),
            "speedup": round(ref["total"] / fast["total"], 2), "identical": bool(torch.equal(fast["qpos"], ref["qpos"])),
            "real_time_factor": round(seconds / fast["total"], 2), "target_s": round(seconds / bench.real_time_target, 4),
            "meets_target": fast["total"] <= seconds / bench.real_time_target, "weights": "random (timing only)"}


def _time_generate(sport: str, seconds: float, repeats: int, over: list[str], target: float, **kw: Any) -> dict[str, Any]:
    """``generate_rally`` timed on the shipped fast path and the batched reference (``fast =
    false``) in alternating repeats after a warm-up of each, with the fast rally's physics ceiling."""
    from lma_core.rally.generate import generate_rally

    for fast in ("true", "false"):  # warm-up: imports, scene compile, racket calibration, weights
        generate_rally(sport, seconds=1.0, seed=0, overrides=over + [f"fast={fast}"], **kw)
    best: dict[str, Any] = {}
    for _ in range(repeats):
        for fast in ("true", "false"):
            parts: dict[str, float] = {}
            t = time.perf_counter()
            rally = generate_rally(sport, seconds=seconds, seed=0, overrides=over + [f"fast={fast}"], timings=parts, **kw)
            dt = time.perf_counter() - t
            if fast not in best or dt < best[fast][0]:
                best[fast] = (dt, rally, parts)
    (t_gen, rally, parts), (t_ref, ref, _) = best["true"], best["false"]
    with _recording() as calls:
        generate_rally(sport, seconds=seconds, seed=0, overrides=over, **kw)
    s = rally.summary()
    identical = all(np.array_equal(v, ref.arrays()[k]) for k, v in rally.arrays().items())
    return {"sport": sport, "seconds": seconds, "frames": rally.num_frames, "hits": s["hits"],
            "longest_rally": s["longest_rally"], "faults": len(s["faults"]), "players": s["players"],
            "generate_s": round(t_gen, 4), "breakdown_s": {k: round(v, 4) for k, v in parts.items()},
            **physics_ceiling(calls, repeats),
            "reference_s": round(t_ref, 4), "speedup": round(t_ref / t_gen, 2), "identical": identical,
            "real_time_factor": round(seconds / t_gen, 2), "target_s": round(seconds / target, 4),
            "meets_target": t_gen <= seconds / target, "_rally": rally}


def write_random_task_policy(stem: Any, sport: str, prior: Any, actor_hidden: tuple[int, ...], seed: int = 0) -> Any:
    """A task-policy checkpoint (``lma train task``'s layout) with random pi_h weights over the
    given prior checkpoint, so the trained-player rally can be timed before trained weights ship."""
    from lma_core.models.policy import RunningNorm
    from lma_core.models.task_policy import PRIOR_PREFIX, PULSE_LOG_STD, TaskActor, task_obs_dim
    from lma_core.train import checkpoint as ck
    from lma_core.train.task import load_frozen_prior

    fp, pmeta = load_frozen_prior(prior)
    torch.manual_seed(seed)
    obs_dim = task_obs_dim()
    actor, norm = TaskActor(obs_dim, fp.latent_dim, actor_hidden), RunningNorm(obs_dim)
    tensors = {**{f"actor.{k}": v for k, v in actor.state_dict().items()},
               **{f"obs_norm.{k}": v for k, v in norm.state_dict().items()},
               "log_std": torch.full((fp.latent_dim,), PULSE_LOG_STD),
               **{PRIOR_PREFIX + k: v for k, v in fp.tensors().items()}}
    arch = {"obs_dim": obs_dim, "latent_dim": fp.latent_dim, "actor_hidden": list(actor_hidden), "activation": "silu",
            "obs_clip": 5.0, "log_std": PULSE_LOG_STD, "prior_arch": fp.vae_arch, "control_dt": 1 / 30, "sport": sport}
    meta = {"kind": "task_policy", "arch": arch, "env_steps": 0, "updates": 0, "random_weights": True,
            "prior": {"path": str(prior), "tensors_sha256": pmeta.get("tensors_sha256"), "random_weights": False},
            "note": "random pi_h weights (lma bench rally: timing only)"}
    return ck.save_checkpoint(stem, tensors, meta)


def run_bench(seconds: float = 10.0, threads: int = 1, repeats: int = 3, networks: bool = True) -> dict[str, Any]:
    """The JSON document of ``lma bench rally`` (``threads``: torch intra-op threads)."""
    import tempfile
    from pathlib import Path

    from lma_core.rally.generate import _shipped_checkpoints, load_rally_config
    from lma_core.sim.sport import load_sport

    prev_threads = torch.get_num_threads()
    load = os.getloadavg()
    torch.set_num_threads(threads)
    over = [f"torch_threads={threads}"]
    cfg = load_rally_config()
    rt = cfg.bench.real_time_target
    try:
        scripted = _time_generate("table_tennis", seconds, repeats, over, rt, method="scripted")
        rally = scripted.pop("_rally")
        out: dict[str, Any] = {
            "machine": {"torch_threads": threads, "cpu_count": os.cpu_count(),
                        "load_average_1_5_15min": [round(x, 2) for x in load]},
            "scripted": {**scripted, "players": "scripted rackets + kinematic bodies (the fallback default)"},
        }
        with tempfile.TemporaryDirectory() as tmp:
            d = Path(tmp)
            exports = {
                "usd_30fps_s": lambda: rally.to_usd(d / "r.usd"),
                "usd_24fps_s": lambda: rally.to_usd(d / "r24.usd", fps=24),
                "bvh_s": lambda: rally.to_bvh(d),
                "npz_s": lambda: rally.save(d / "r.npz"),
                "preview_png_s": lambda: rally.preview(d / "r.png"),
            }
            out["export"] = {k: round(_best(f, repeats)[0], 4) for k, f in exports.items()}
            out["export"]["usd_target_s"] = 1.0
            out["export"]["meets_target"] = out["export"]["usd_30fps_s"] <= 1.0
            out["export"]["usd_bytes"] = (d / "r.usd").stat().st_size
            # the trained-player rally of the shipped task policies, where they exist
            out["task_policy_shipped"] = {}
            for sport in ("table_tennis", "tennis"):
                ckpts = _shipped_checkpoints(cfg, load_sport(sport), "task_policy")
                if ckpts[0] is None:
                    want = [c for p in cfg.players.get(sport).prefer if p.method == "task_policy" for c in p.checkpoints]
                    out["task_policy_shipped"][sport] = {"skipped": f"no shipped task policy ({', '.join(want) or 'none in presets/rally.toml'} absent)"}
                    continue
                case = _time_generate(sport, seconds, repeats, over, rt, method="task_policy", checkpoints=ckpts)
                case.pop("_rally")
                out["task_policy_shipped"][sport] = {**case, "checkpoints": ckpts, "weights": "shipped (trained)"}
            # the same player code with random pi_h weights of the cpu size over the shipped prior
            prior = PRESETS_DIR / "weights" / "prior_cpu.json"
            if networks and prior.is_file():
                hid = network_sizes("cpu", cfg.bench)["task_policy_pi_h"]
                ck = write_random_task_policy(d / "task_random", "table_tennis", prior, hid)
                case = _time_generate("table_tennis", seconds, repeats, over, rt, method="task_policy", checkpoints=[str(ck)])
                case.pop("_rally")
                out["task_policy_random_cpu"] = {**case, "prior": str(prior.relative_to(PRESETS_DIR.parent)),
                                                 "task_policy_hidden": list(hid),
                                                 "weights": "random pi_h over the shipped prior (timing only)"}
        if networks:
            out["networks"] = [_network_loop(size, seconds, cfg.bench, repeats) for size in ("cpu", "paper")]
        out["machine"]["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
        return out
    finally:
        torch.set_num_threads(prev_threads)
