"""``lma bench rally``: how long a 10-second two-player rally takes to generate and to export.

Measured: (1) the shipped default, scripted players (free rackets in the physics, bodies posed
kinematically afterwards); (2) the trained-player loop with *random-weight* networks of the cpu
and paper sizes (motion prior R and decoder pi_l, task policy pi_h, adjuster pi_LMA, sizes read
from the training presets) driving two simulated humanoids, so policy inference and humanoid
physics are both in the time; (3) USD, BVH, npz and PNG export of the scripted rally.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

import torch

from lma_core.config.loader import PRESETS_DIR, read_toml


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


def _best(fn, repeats: int) -> tuple[float, Any]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def network_sizes(size: str, bench: BenchConfig) -> dict[str, tuple[int, ...]]:
    """Hidden layers of R, pi_l, pi_h (from presets/train) and pi_LMA for ``cpu`` or ``paper``."""
    tag = "cpu" if size == "cpu" else "full"
    prior = read_toml(PRESETS_DIR / "train" / f"prior_{tag}.toml")["vae"]
    task = read_toml(PRESETS_DIR / "train" / f"task_table_tennis_{tag}.toml")["net"]
    return {"prior_R": tuple(prior["prior_hidden"]), "decoder_pi_l": tuple(prior["decoder_hidden"]),
            "task_policy_pi_h": tuple(task["actor_hidden"]),
            "adjuster_pi_lma": bench.lma_hidden_cpu if size == "cpu" else bench.lma_hidden_paper}


def _network_loop(size: str, seconds: float, threads: int, bench: BenchConfig) -> dict[str, Any]:
    """Two humanoids for ``seconds`` with z = mu_R + pi_h, z' = z + eta pi_LMA, a = pi_l(s, z')."""
    from lma_core.models.mlp import MLP
    from lma_core.sim.vec_env import SportVecEnv

    hid = network_sizes(size, bench)
    env = SportVecEnv("table_tennis", num_worlds=1, num_players=2, mode="rally", seed=0, num_threads=threads)
    obs = env.reset(seed=0)
    s_dim, g_dim, m_dim = obs["s_t"].shape[-1], obs["s_g"].shape[-1], obs["s_mi"].shape[-1]
    d_z, n_act = bench.latent_dim, env.action_dim
    torch.manual_seed(0)
    nets = {"prior_R": MLP(s_dim, hid["prior_R"], d_z), "task_policy_pi_h": MLP(s_dim + g_dim, hid["task_policy_pi_h"], d_z),
            "adjuster_pi_lma": MLP(m_dim + d_z, hid["adjuster_pi_lma"], d_z),
            "decoder_pi_l": MLP(s_dim + d_z, hid["decoder_pi_l"], n_act)}
    params = {k: sum(p.numel() for p in v.parameters()) for k, v in nets.items()}
    steps = int(round(seconds / env.dt))
    infer = 0.0
    t0 = time.perf_counter()
    with torch.inference_mode():
        for _ in range(steps):
            t = time.perf_counter()
            s, g, m = obs["s_t"], obs["s_g"], obs["s_mi"]  # (1, 2, dim): both players as one batch
            z = nets["prior_R"](s) + nets["task_policy_pi_h"](torch.cat([s, g], -1))
            z = z + bench.eta * nets["adjuster_pi_lma"](torch.cat([m, z], -1))
            a = nets["decoder_pi_l"](torch.cat([s, z], -1)).clamp(-1, 1)
            infer += time.perf_counter() - t
            obs, *_ = env.step(a)
    total = time.perf_counter() - t0
    env.close()
    return {"size": size, "hidden": {k: list(v) for k, v in hid.items()}, "parameters": params,
            "steps": steps, "total_s": round(total, 4), "policy_inference_s": round(infer, 4),
            "physics_and_env_s": round(total - infer, 4), "weights": "random (timing only)"}


def run_bench(seconds: float = 10.0, threads: int = 2, repeats: int = 3, networks: bool = True) -> dict[str, Any]:
    """The JSON document of ``lma bench rally``."""
    import tempfile
    from pathlib import Path

    from lma_core.rally.generate import generate_rally, load_rally_config

    cfg = load_rally_config()
    bench = cfg.bench
    prev_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        generate_rally("table_tennis", seconds=1.0, seed=0)  # warm-up: imports, scene compile
        parts: list[dict[str, float]] = []

        def gen():
            parts.append({})
            return generate_rally("table_tennis", seconds=seconds, seed=0, overrides=[f"num_threads={threads}"],
                                  timings=parts[-1])

        t_gen, rally = _best(gen, repeats)
        fastest = min(parts, key=lambda d: sum(d.values()))
        s = rally.summary()
        out: dict[str, Any] = {
            "machine": {"torch_threads": threads, "cpu_count": os.cpu_count(),
                        "load_average_1min": round(os.getloadavg()[0], 2)},
            "scripted": {"seconds": seconds, "frames": rally.num_frames, "hits": s["hits"], "generate_s": round(t_gen, 4),
                         "target_s": 0.5, "players": "scripted rackets + kinematic bodies (the shipped default)",
                         "breakdown_s": {k: round(v, 4) for k, v in fastest.items()}},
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
            out["export"]["usd_bytes"] = (d / "r.usd").stat().st_size
        if networks:
            out["networks"] = [_network_loop(size, seconds, threads, bench) for size in ("cpu", "paper")]
        return out
    finally:
        torch.set_num_threads(prev_threads)
