"""Physics speed: what one mj_step costs and where it goes (MuJoCo's own timers), and how many
control steps per second the backend delivers for 1- and 2-player scenes of both sports, on one
thread and on all cores, next to the same humanoids with every contact pair enabled.

The humanoids hold their rest pose under PD control with small random target noise; the scenes
are timed without a ball (the humanoids' cost) and, separately, with the ball kept in play by
re-launching it at the players every time it lands or leaves (bounces, ball substeps included).
Wall time and CPU time are both reported: this machine is shared, CPU time is the steadier one.
"""

from __future__ import annotations

import os
import time

import mujoco
import numpy as np
import torch

from lma_core.sim.backend import CONTACT_KINDS
from lma_core.sim.backend_mujoco import MujocoBackend
from lma_core.sim.pd import action_to_target
from lma_core.sim.scene import build_scene
from lma_core.sim.sport import load_sport

_TIMERS = ("STEP", "FORWARD", "POSITION", "POS_KINEMATICS", "POS_INERTIA", "POS_COLLISION", "POS_MAKE",
           "POS_PROJECT", "VELOCITY", "ACTUATION", "CONSTRAINT", "ADVANCE")


def cores() -> int:
    """CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def mj_step_profile(sport: str, num_players: int, contacts: str = "sport", steps: int = 600) -> dict:
    """Microseconds per mj_step of one world and MuJoCo's per-stage timers (us per step, wall
    clock, so inflated on a loaded machine; ``timer_share_of_step`` is the steadier view)."""
    preset = load_sport(sport, [f"physics.contact_filter={contacts}"])
    scene = build_scene(preset, num_players=num_players, with_ball=False)
    m, d = scene.model, scene.make_data()
    for _ in range(30):
        mujoco.mj_step(m, d)
    for t in d.timer:
        t.duration, t.number = 0.0, 0
    t0, c0 = time.perf_counter(), time.thread_time()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    timers = {}
    for name in _TIMERS:
        t = d.timer[getattr(mujoco.mjtTimer, f"mjTIMER_{name}")]
        timers[name.lower()] = 1e6 * t.duration / max(t.number, 1) * (t.number / steps)
    share = {k: v / timers["step"] for k, v in timers.items() if k != "step"} if timers["step"] else {}
    return {"sport": sport, "players": num_players, "contacts": contacts, "us_per_step_wall": 1e6 * wall / steps,
            "us_per_step_cpu": 1e6 * cpu / steps, "timers_us_per_step": timers, "timer_share_of_step": share,
            "ncon": int(d.ncon), "nefc": int(d.nefc)}


def _relaunch(be: MujocoBackend, preset, rng: np.random.Generator, ids: np.ndarray) -> None:
    """Throw the ball from the far end towards player 0's half (as a launcher would)."""
    sc, ix = preset.scene, be.index
    st = be.state()
    qpos, qvel = st.qpos[ids].clone(), st.qvel[ids].clone()
    half = sc.length / 2
    table = sc.kind == "table"
    start = np.stack([np.full(len(ids), half * 0.9), rng.uniform(-0.3, 0.3, len(ids)) * sc.width,
                      np.full(len(ids), sc.surface_height + (0.3 if table else 1.0))], 1)
    speed = rng.uniform(3.5, 5.0, len(ids)) if table else rng.uniform(12.0, 18.0, len(ids))
    vel = np.stack([-speed, rng.uniform(-0.3, 0.3, len(ids)), np.full(len(ids), 1.5 if table else 4.0)], 1)
    qpos[:, ix.ball_qpos] = torch.from_numpy(np.concatenate([start, np.tile([1.0, 0, 0, 0], (len(ids), 1))], 1))
    qvel[:, ix.ball_qvel] = torch.from_numpy(np.concatenate([vel, np.zeros((len(ids), 3))], 1))
    be.write_state(torch.from_numpy(ids), qpos, qvel)


def _ball_out(pos: np.ndarray, vel: np.ndarray, sc, lo: float) -> np.ndarray:
    """Worlds whose ball is below the play level, past player 0, off to the side or rolling."""
    return np.flatnonzero((pos[:, 2] < lo) | (pos[:, 0] < -(sc.length / 2 + 2.0)) | (np.abs(pos[:, 1]) > sc.width)
                          | (np.linalg.norm(vel, axis=1) < 0.5))


def control_step_rate(sport: str, num_players: int, threads: int, worlds: int, seconds: float,
                      contacts: str = "sport", ball: str = "none", seed: int = 0) -> dict:
    """Control steps per second (summed over worlds) for one scene, backend and thread count.
    ``ball``: "none" (physics of the humanoids only) or "in_play" (re-launched whenever it lands)."""
    preset = load_sport(sport, [f"physics.contact_filter={contacts}"])
    scene = build_scene(preset, num_players=num_players, with_ball=ball == "in_play")
    be = MujocoBackend(scene, worlds, threads=threads)
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    if ball == "in_play":
        _relaunch(be, preset, rng, np.arange(worlds))
    steps = wall = cpu = 0.0
    unstable = 0
    bounces = np.zeros(worlds, np.int64)  # a second bounce ends the point, as in the env
    ground = [CONTACT_KINDS.index("surface"), CONTACT_KINDS.index("floor")]
    lo = preset.scene.surface_height - 0.2 if preset.scene.kind == "table" else -1.0
    while wall < seconds or steps < 10:
        noise = 0.05 * torch.randn(worlds, num_players, 69, generator=gen, dtype=torch.float64)
        ctrl = action_to_target(noise, preset.humanoid)
        t0, c0 = time.perf_counter(), time.process_time()
        be.step(ctrl)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        steps += 1
        st = be.state()
        bad = torch.nonzero(st.unstable).flatten()
        unstable += len(bad)
        if len(bad):
            be.reset_worlds(bad)
        if ball == "in_play":
            bounces += st.ball_contact[:, ground].any(1).numpy()
            out = np.union1d(_ball_out(st.ball_pos.numpy(), st.ball_vel.numpy(), preset.scene, lo), np.flatnonzero(bounces >= 2))
            if out.size:
                _relaunch(be, preset, rng, out)
                bounces[out] = 0
    be.close()
    world_steps = steps * worlds
    return {"sport": sport, "players": num_players, "contacts": contacts, "ball": ball, "threads": threads,
            "worlds": worlds, "control_steps_per_s": world_steps / wall,
            "ms_per_control_step_per_player_wall": 1e3 * wall * threads / (world_steps * num_players),
            "ms_per_control_step_per_player_cpu": 1e3 * cpu / (world_steps * num_players),
            "unstable_worlds": unstable}


def run_bench(seconds: float = 1.0, worlds: int = 8, sports=("table_tennis", "tennis")) -> dict:
    """The whole ``lma bench sim`` document."""
    n = cores()
    profile = [mj_step_profile(s, p, c) for s in sports for p in (1, 2) for c in ("sport", "all")]
    rates = []
    for s in sports:
        for p in (1, 2):
            for threads in sorted({1, n}):
                rates.append(control_step_rate(s, p, threads, worlds, seconds))
            rates.append(control_step_rate(s, p, 1, worlds, seconds, contacts="all"))
        rates.append(control_step_rate(s, 2, n, worlds, seconds, ball="in_play"))
    return {"mujoco": mujoco.__version__, "cores": n, "load_average": list(os.getloadavg()),
            "note": "ms_per_control_step_per_player_wall = wall time x threads / (world steps x players)",
            "mj_step": profile, "control_steps": rates}
