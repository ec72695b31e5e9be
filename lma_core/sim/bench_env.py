"""Environment speed: env steps per second of :class:`SportVecEnv` against the raw physics.

For each sport, one player (task) and two players (rally), and N worlds, the env runs with
humanoids holding their rest pose under PD control (actions = 0 plus a little noise); the
ball machine, events, rewards, resets and observations all run as in training. Measured in the
same run, on the same scene, worlds and threads:

- ``ceiling_world_steps_per_s``: a second backend of the same scene that replays exactly the
  env's physics (the same controls, ball launches and resets, so the same bounces and ball
  sub-steps), timing only its ``step`` calls: MuJoCo stepping plus the backend's state
  gathering, no episode logic. ``replay_identical`` confirms both ended in the same state;
- ``physics_share``: the fraction of the env's own wall time spent inside ``backend.step``.

``ratio`` = env world-steps/s divided by the ceiling.
"""

from __future__ import annotations

import os
import time

import torch

from lma_core.sim.bench_sim import cores
from lma_core.sim.pd import action_to_target
from lma_core.sim.sport import load_sport
from lma_core.sim.vec_env import SportVecEnv

DEFAULT_WORLDS = (1, 16, 64, 256)
QUICK_WORLDS = (1, 16)


class _RecordingBackend:
    """Wraps the env's backend: times ``step`` and records every call that changes the worlds, so
    the same physics can be replayed on a second backend without the episode logic."""

    def __init__(self, backend):
        self._b = backend
        self.seconds = 0.0
        self.calls: list[tuple[str, tuple]] = []

    def step(self, ctrl):
        self.calls.append(("step", (None if ctrl is None else ctrl.clone(),)))
        t0 = time.perf_counter()
        self._b.step(ctrl)
        self.seconds += time.perf_counter() - t0

    def write_state(self, world_ids, qpos, qvel):
        self.calls.append(("write_state", (torch.as_tensor(world_ids).clone(), qpos.clone(), qvel.clone())))
        self._b.write_state(world_ids, qpos, qvel)

    def reset_worlds(self, world_ids):
        self.calls.append(("reset_worlds", (torch.as_tensor(world_ids).clone(),)))
        self._b.reset_worlds(world_ids)

    def __getattr__(self, name):
        return getattr(self._b, name)


def _replay(raw, calls) -> float:
    """Apply recorded calls to ``raw``; returns the wall time of its ``step`` calls alone."""
    spent = 0.0
    for name, args in calls:
        if name == "step":
            t0 = time.perf_counter()
            raw.step(*args)
            spent += time.perf_counter() - t0
        else:
            getattr(raw, name)(*args)
    return spent


def env_rate(sport: str, players: int, worlds: int, threads: int, seconds: float, seed: int = 0, block: int = 10) -> dict:
    """One case: env and ceiling rates for ``worlds`` worlds of ``sport`` with ``players`` humanoids.

    Env and ceiling run in alternating blocks of ``block`` steps until the env has run for
    ``seconds`` (at least two blocks), so a change in the load of a shared machine hits both
    alike; the ceiling replays exactly the env's physics calls.
    """
    from lma_core.sim.backend_factory import make_backend

    preset = load_sport(sport)
    mode = "task" if players == 1 else "rally"
    env = SportVecEnv(preset, worlds, players, mode, seed=seed, num_threads=threads)
    raw = make_backend(env.backend.scene, worlds, "mujoco", threads=threads)
    rec = _RecordingBackend(env.backend)
    env.backend = rec
    gen = torch.Generator().manual_seed(seed)
    env.reset()
    def noise() -> torch.Tensor:
        return 0.05 * torch.randn(worlds, players, 69, generator=gen)

    for _ in range(3):
        env.step(noise())
    _replay(raw, rec.calls)
    rec.calls.clear()
    rec.seconds = 0.0
    env_wall = ceiling_wall = 0.0
    resets = steps = 0
    while env_wall < seconds or steps < 2 * block:
        actions = [noise() for _ in range(block)]
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            resets += int((term | trunc).sum())
        env_wall += time.perf_counter() - t0
        steps += block
        ceiling_wall += _replay(raw, rec.calls)
        rec.calls.clear()
    same = bool(torch.equal(raw.state().qpos, env.backend.state().qpos))
    physics_in_env = rec.seconds
    env.close()
    raw.close()
    env_rate_ = worlds * steps / env_wall
    ceiling = worlds * steps / ceiling_wall
    return {"sport": sport, "players": players, "mode": mode, "worlds": worlds, "threads": threads, "steps": steps,
            "env_world_steps_per_s": env_rate_, "env_control_steps_per_s": steps / env_wall,
            "ceiling_world_steps_per_s": ceiling, "ratio": env_rate_ / ceiling,
            "physics_share": physics_in_env / env_wall, "replay_identical": same,
            "env_overhead_ms_per_step": 1e3 * (env_wall - physics_in_env) / steps,
            "episode_ends": resets}


def run_bench_env(quick: bool = False, sports: tuple[str, ...] = ("table_tennis", "tennis"),
                  worlds: tuple[int, ...] | None = None, budget_s: float | None = None) -> dict:
    """The whole ``lma bench env`` document (``budget_s``: env seconds timed per case)."""
    n = cores()
    worlds = worlds or (QUICK_WORLDS if quick else DEFAULT_WORLDS)
    budget = budget_s if budget_s is not None else (0.3 if quick else 1.0)
    torch.set_num_threads(1)  # tiny tensors: extra intra-op threads only spin against the MuJoCo pool
    cases = []
    for sport in sports:
        for players in (1, 2):
            for w in worlds:
                cases.append(env_rate(sport, players, w, n, budget))
    goal = [c["ratio"] for c in cases if c["worlds"] == 64]
    return {"cores": n, "load_average": list(os.getloadavg()), "quick": quick,
            "goal": "ratio >= 0.8 at 64 worlds", "ratio_at_64": goal, "cases": cases}
