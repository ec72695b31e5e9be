"""The GPU check: one command, no network, a time budget, a JSON of results.

    python -m lma_core.sim.gpu_check --out OUT [--device cuda] [--budget-s 480] [--quick]

1. ``env``: torch / CUDA / Warp / MJWarp versions and the GPU.
2. ``cpu_backend``: MuJoCo C on 2 threads (the CPU number to compare with), ball in play.
3. ``warp``: the Warp backend at N = 1024, 4096, 8192 worlds for the 1- and 2-player scenes of both
   sports (humanoids holding their pose under PD with small target noise, ball re-launched at
   player 0 whenever a point ends, as ``lma bench sim``), plus two variants at 4096: no ball (the
   tracker's physics) and no ball refinement (what the fast-ball pieces cost). Each scene runs in
   a subprocess with a deadline, so a compile that overruns or a crash costs only that scene.
   ``raw_mjwarp`` times bare ``mujoco_warp.step`` graphs (no torch), so there is a GPU physics
   number even when torch is a CPU-only build.
4. ``train``: a few minutes of ``lma train tracker --backend warp --device cuda`` (when the
   trainer has those flags and a motion library exists), killed at its time limit; its run folder
   (checkpoints, metrics.csv) and log land in OUT.

Everything is written to ``OUT/gpu_check.json`` after every phase (so a killed run still leaves
its partial results); errors are recorded there, never raised. Exit code 0 only if no phase
failed. ``--device cpu --worlds 4 --quick`` runs the same path on Warp's CPU device.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCENES = (("table_tennis", 2), ("table_tennis", 1), ("tennis", 2), ("tennis", 1))
"""Most important first: a budget cut drops the last ones."""


# ---- one scene, in a worker process ------------------------------------------------------------

def _relaunch(be, preset, gen, ids) -> None:
    """Throw the ball from the far end towards player 0's half (``bench_sim._relaunch`` in torch)."""
    import torch

    sc, ix, n, dev = preset.scene, be.index, len(ids), be.device
    st = be.state()
    q, v = st.qpos[ids].clone(), st.qvel[ids].clone()

    def u(lo: float, hi: float):
        return lo + (hi - lo) * torch.rand(n, generator=gen, device=dev, dtype=q.dtype)

    table = sc.kind == "table"
    full = lambda x: torch.full((n,), float(x), device=dev, dtype=q.dtype)  # noqa: E731
    start = torch.stack([full(sc.length / 2 * 0.9), u(-0.3, 0.3) * sc.width,
                         full(sc.surface_height + (0.3 if table else 1.0))], 1)
    vel = torch.stack([-(u(3.5, 5.0) if table else u(12.0, 18.0)), u(-0.3, 0.3), full(1.5 if table else 4.0)], 1)
    unit = torch.tensor([1.0, 0.0, 0.0, 0.0], device=dev, dtype=q.dtype).expand(n, 4)
    q[:, ix.ball_qpos] = torch.cat([start, unit], 1)
    v[:, ix.ball_qvel] = torch.cat([vel, torch.zeros_like(vel)], 1)
    be.write_state(ids, q, v)


def warp_rate(sport: str, players: int, worlds: int, seconds: float, device: str, ball: bool = True,
              overrides: tuple[str, ...] = (), min_steps: int = 5) -> dict:
    """Env-steps/s of the Warp backend for one scene: ``step`` alone and the loop with re-launches."""
    import torch

    from lma_core.sim.backend import contact_kind
    from lma_core.sim.backend_factory import make_backend
    from lma_core.sim.pd import action_to_target
    from lma_core.sim.scene import build_scene
    from lma_core.sim.sport import load_sport

    preset = load_sport(sport, list(overrides))
    scene = build_scene(preset, num_players=players, with_ball=ball, sport=None if ball else "ground")
    cuda = device.startswith("cuda")
    sync = torch.cuda.synchronize if cuda else (lambda: None)
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    free0 = torch.cuda.mem_get_info()[0] if cuda else 0
    t0 = time.perf_counter()
    be = make_backend(scene, worlds, backend="warp", device=device)
    sync()
    build_s = time.perf_counter() - t0
    dev = be.device
    gen = torch.Generator(device=dev).manual_seed(0)
    all_ids = torch.arange(worlds, device=dev)
    ground = torch.tensor([contact_kind("surface"), contact_kind("floor")], device=dev)
    sc = preset.scene
    lo = sc.surface_height - 0.2 if sc.kind == "table" else -1.0
    bounces = torch.zeros(worlds, dtype=torch.long, device=dev)
    if ball:
        _relaunch(be, preset, gen, all_ids)
    na = be.index.actuators_per_player

    def ctrl():
        return action_to_target(0.05 * torch.randn(worlds, players, na, generator=gen, device=dev), preset.humanoid)

    for _ in range(3):
        be.step(ctrl())
    sync()
    steps, step_wall, unstable = 0, 0.0, 0
    loop0 = time.perf_counter()
    while (time.perf_counter() - loop0 < seconds) or steps < min_steps:
        c = ctrl()
        sync()
        t = time.perf_counter()
        be.step(c)
        sync()
        step_wall += time.perf_counter() - t
        steps += 1
        st = be.state()
        bad = torch.nonzero(st.unstable).flatten()
        unstable += len(bad)
        if len(bad):
            be.reset_worlds(bad)
        if ball:
            bounces += st.ball_contact[:, ground].any(1).long()
            p, v = st.ball_pos, st.ball_vel
            out = ((p[:, 2] < lo) | (p[:, 0] < -(sc.length / 2 + 2.0)) | (p[:, 1].abs() > sc.width)
                   | (v.norm(dim=1) < 0.5) | (bounces >= 2))
            ids = torch.nonzero(out).flatten()
            if len(ids):
                _relaunch(be, preset, gen, ids)
                bounces[ids] = 0
    sync()
    loop_wall = time.perf_counter() - loop0
    used = (free0 - torch.cuda.mem_get_info()[0]) / 2**20 if cuda else 0.0
    del be
    gc.collect()
    if cuda:
        torch.cuda.empty_cache()
    return {"sport": sport, "players": players, "worlds": worlds, "ball": ball, "overrides": list(overrides),
            "device": device, "build_s": round(build_s, 2), "steps": steps,
            "env_steps_per_s": steps * worlds / step_wall,
            "env_steps_per_s_with_relaunch": steps * worlds / loop_wall,
            "ms_per_control_step": 1e3 * step_wall / steps, "unstable_worlds": unstable,
            "device_memory_mib": round(used, 1)}


def raw_mjwarp_rate(sport: str, players: int, worlds: int, seconds: float, device: str) -> dict:
    """Physics steps/s of bare ``mujoco_warp.step`` graphs (no torch, no ball pieces)."""
    import mujoco_warp as mjw
    import warp as wp

    from lma_core.sim.backend_warp import _warp_compatible
    from lma_core.sim.scene import build_scene
    from lma_core.sim.sport import load_sport

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    scene = build_scene(load_sport(sport), num_players=players, with_ball=True)
    wdev = wp.get_device("cuda:0" if device.startswith("cuda") else "cpu")
    with wp.ScopedDevice(wdev):
        t0 = time.perf_counter()
        m = mjw.put_model(_warp_compatible(scene.model))
        d = mjw.put_data(scene.model, scene.make_data(), nworld=worlds, nconmax=32 + 64 * players,
                         njmax=4 * (32 + 64 * players) + 64)
        mjw.step(m, d)
        with wp.ScopedCapture() as cap:
            for _ in range(10):
                mjw.step(m, d)
        wp.synchronize_device(wdev)
        build_s = time.perf_counter() - t0
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds or n < 2:
            wp.capture_launch(cap.graph)
            wp.synchronize_device(wdev)
            n += 10
        wall = time.perf_counter() - t0
    return {"sport": sport, "players": players, "worlds": worlds, "device": str(wdev), "build_s": round(build_s, 2),
            "physics_steps": n, "physics_steps_per_s": n * worlds / wall,
            "control_steps_per_s_equiv": n * worlds / wall / scene.index.n_substeps}


def _worker(spec: dict) -> None:
    """Run the measurements of one scene, printing one JSON line per result (or error)."""
    for job in spec["jobs"]:
        try:
            fn = raw_mjwarp_rate if job.pop("raw", False) else warp_rate
            out = fn(**job)
        except Exception as e:  # recorded, the next job still runs
            out = {**job, "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(limit=6)}
        print("RESULT " + json.dumps(out), flush=True)


# ---- the driver ------------------------------------------------------------------------------

class Check:
    """Results document, deadline and the phases."""

    def __init__(self, args: argparse.Namespace):
        self.args = args
        self.out = Path(args.out).resolve()
        self.out.mkdir(parents=True, exist_ok=True)
        self.t0 = time.monotonic()
        self.deadline = self.t0 + args.budget_s
        self.doc: dict = {"started": time.strftime("%Y-%m-%dT%H:%M:%S"), "args": vars(args), "errors": [],
                          "env": {}, "cpu_backend": [], "warp": [], "raw_mjwarp": [], "train": None}

    def left(self) -> float:
        return self.deadline - time.monotonic()

    def write(self) -> None:
        self.doc["elapsed_s"] = round(time.monotonic() - self.t0, 1)
        self.doc["ok"] = not self.doc["errors"]
        (self.out / "gpu_check.json").write_text(json.dumps(self.doc, indent=2, default=str) + "\n")

    def error(self, phase: str, e: BaseException | str) -> None:
        msg = e if isinstance(e, str) else f"{type(e).__name__}: {e}"
        self.doc["errors"].append({"phase": phase, "error": msg})

    def env(self) -> bool:
        """Versions and device; False if the requested device cannot run the backend."""
        import mujoco
        import torch

        e = self.doc["env"]
        e.update(python=platform.python_version(), torch=torch.__version__, mujoco=mujoco.__version__,
                 torch_cuda=torch.version.cuda, cuda_available=torch.cuda.is_available(), cpu_count=os.cpu_count())
        try:
            import mujoco_warp
            import warp as wp

            wp.config.log_level = wp.LOG_WARNING
            wp.init()
            e.update(warp=wp.__version__, mujoco_warp=mujoco_warp.__version__, warp_cuda=wp.is_cuda_available(),
                     warp_cuda_driver=str(wp.get_cuda_driver_version()), warp_cuda_toolkit=str(wp.get_cuda_toolkit_version()))
        except Exception as err:
            self.error("env", err)
            return False
        if torch.cuda.is_available():
            e.update(gpu=torch.cuda.get_device_name(0), gpu_memory_gib=round(torch.cuda.get_device_properties(0).total_memory / 2**30, 1))
        if self.args.device.startswith("cuda") and not torch.cuda.is_available():
            self.error("env", f"torch {torch.__version__} has no CUDA (CPU-only build or no driver): the Warp backend "
                              "needs a CUDA torch (README: GPU). Only the raw MJWarp numbers can be measured.")
            return False
        return True

    def cpu_backend(self) -> None:
        """MuJoCo C, 2 threads, ball in play: the CPU reference numbers."""
        from lma_core.sim.bench_sim import control_step_rate

        worlds = 4 if self.args.quick else 64
        for sport, players in self.scenes():
            if self.left() < 30:
                self.doc["cpu_backend"].append({"sport": sport, "players": players, "skipped": "budget"})
                continue
            try:
                self.doc["cpu_backend"].append(control_step_rate(sport, players, threads=2, worlds=worlds,
                                                                 seconds=0.3 if self.args.quick else 2.0, ball="in_play"))
            except Exception as err:
                self.error("cpu_backend", err)
            self.write()

    def scenes(self):
        return SCENES[:1] if self.args.quick and self.args.device == "cpu" else SCENES

    def run_worker(self, jobs: list[dict], timeout: float, key: str) -> None:
        """Run ``jobs`` in a subprocess with a deadline; collect its RESULT lines under ``key``."""
        spec = json.dumps({"jobs": jobs})
        cmd = [sys.executable, "-m", "lma_core.sim.gpu_check", "--worker", spec, "--out", str(self.out)]
        log = self.out / "worker.log"
        try:
            with open(log, "a") as f:
                p = subprocess.run(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=f, text=True, timeout=max(timeout, 1))
            lines, rc = p.stdout.splitlines(), p.returncode
        except subprocess.TimeoutExpired as t:
            out = t.stdout.decode() if isinstance(t.stdout, bytes) else (t.stdout or "")
            lines, rc = out.splitlines(), "timeout"
        got = [json.loads(x[7:]) for x in lines if x.startswith("RESULT ")]
        self.doc[key].extend(got)
        for r in got:
            if "error" in r:
                self.error(key, f"{r['sport']} {r['players']}p N={r['worlds']}: {r['error']}")
        for j in jobs[len(got):]:
            self.doc[key].append({**j, "skipped": f"worker ended ({rc}) before this job (see worker.log)"})
            if rc == "timeout":
                self.error(key, f"{j['sport']} {j['players']}p N={j['worlds']}: not measured, scene deadline {timeout:.0f} s passed")
        if rc not in (0, "timeout") and len(got) < len(jobs):
            self.error(key, f"worker exited {rc}; see worker.log")
        self.write()

    def warp(self, reserve: float) -> None:
        """The Warp backend per scene and world count, each scene in a worker with a deadline."""
        a = self.args
        secs = 0.5 if a.quick else a.seconds
        scenes = self.scenes()
        for i, (sport, players) in enumerate(scenes):
            jobs = [dict(sport=sport, players=players, worlds=n, seconds=secs, device=a.device) for n in a.worlds]
            if i == 0:
                mid = a.worlds[len(a.worlds) // 2]
                jobs += [dict(sport=sport, players=players, worlds=mid, seconds=secs, device=a.device, ball=False),
                         dict(sport=sport, players=players, worlds=mid, seconds=secs, device=a.device,
                              overrides=["physics.ball_refine_max=1"])]
            # later scenes share most compiled kernels; the first pays the compile
            share = (self.left() - reserve) / (len(scenes) - i)
            if share < 20:
                self.doc["warp"].extend({**j, "skipped": "budget"} for j in jobs)
                continue
            self.run_worker(jobs, share * (1.6 if i == 0 and len(scenes) > 1 else 1.0), "warp")

    def raw(self, reserve: float) -> None:
        a = self.args
        n = a.worlds[len(a.worlds) // 2]
        if self.left() - reserve < 20:
            self.doc["raw_mjwarp"].append({"skipped": "budget"})
            return
        jobs = [dict(raw=True, sport=s, players=p, worlds=n, seconds=0.5 if a.quick else 2.0, device=a.device)
                for s, p in self.scenes()[:2]]
        self.run_worker(jobs, self.left() - reserve, "raw_mjwarp")

    # ---- training -------------------------------------------------------------------------------
    def trainer_status(self) -> str | None:
        """None if ``lma train tracker`` can run here, else why not. Sets ``self.train_flags``:
        whether it takes ``--backend/--device`` (a CPU dry run also exercises a trainer without them,
        on its default backend)."""
        self.train_flags = False
        try:
            h = subprocess.run([sys.executable, "-m", "lma_core.cli.main", "train", "tracker", "--help"], cwd=REPO,
                               capture_output=True, text=True, timeout=60)
        except Exception as err:
            return f"cannot run the trainer's --help: {err}"
        if h.returncode != 0:
            return f"no tracker trainer (lma train tracker --help exited {h.returncode})"
        self.train_flags = "--backend" in h.stdout and "--device" in h.stdout
        if not self.train_flags and self.args.device != "cpu":
            return "lma train tracker has no --backend/--device flags yet"
        if not self.motion_lib().is_file():
            return (f"no motion library at {self.motion_lib()} (build it with `lma motion build-default`, "
                    "or carry runs/motion to this machine)")
        return None

    def motion_lib(self) -> Path:
        p = Path(self.args.motion_lib)
        return p if p.is_absolute() else REPO / p

    def train(self) -> None:
        a = self.args
        why = self.trainer_status()
        if why:
            self.doc["train"] = {"skipped": why}
            return
        limit = min(a.train_s if not a.quick else min(a.train_s, 60.0), self.left() - 45)
        if limit < 30:
            self.doc["train"] = {"skipped": f"budget: {self.left():.0f} s left"}
            return
        run = self.out / "train"
        preset = "tracker_cpu" if a.quick else "tracker_full"
        envs = a.worlds[0] if a.quick else a.train_envs
        flags = ["--backend", "warp", "--device", a.device] if self.train_flags else []
        cmd = [sys.executable, "-m", "lma_core.cli.main", "train", "tracker", "--preset", preset, "--out", str(run),
               *flags, "--set", f"env.num_envs={envs}",
               "--set", f"env.motion_lib={self.motion_lib()}", "--set", f"run.checkpoint_every_s={max(20.0, limit / 3):.0f}"]
        t0 = time.monotonic()
        with open(self.out / "train.log", "w") as log:
            p = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
            try:
                rc = p.wait(timeout=limit)
                stopped = False
            except subprocess.TimeoutExpired:
                stopped = True
                os.killpg(p.pid, signal.SIGINT)  # let the trainer write its checkpoint
                try:
                    rc = p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    rc = p.wait()
        files = sorted(str(f.relative_to(self.out)) for f in run.rglob("*") if f.is_file()) if run.exists() else []
        metrics = run / "metrics.csv"
        rows = metrics.read_text().splitlines() if metrics.is_file() and metrics.stat().st_size else []
        last = rows[-1] if rows else None
        header = rows[0] if last else None
        sps = [float(r.rsplit(",", 1)[1]) for r in rows[1:] if r.split(",")[2:3] == ["charts/sps"]]
        steps = max((int(r.split(",", 1)[0]) for r in rows[1:]), default=0)
        self.doc["train"] = {"command": " ".join(cmd), "backend_flags": self.train_flags,
                             "seconds": round(time.monotonic() - t0, 1),
                             "stopped_at_time_limit": stopped, "returncode": rc, "files": files,
                             "checkpoints": [f for f in files if f.endswith((".safetensors", ".json")) and "ckpt" in f],
                             "env_steps_logged": steps, "updates_logged": len(sps),
                             "train_env_steps_per_s_median": sorted(sps)[len(sps) // 2] if sps else None,
                             "metrics_header": header, "metrics_last": last}
        if not stopped and rc != 0:
            self.error("train", f"trainer exited {rc} after {self.doc['train']['seconds']} s (see train.log)")
        elif not self.doc["train"]["checkpoints"]:
            self.error("train", "the training run left no checkpoint (see train.log)")


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m lma_core.sim.gpu_check", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="Output folder (gpu_check.json, logs, the training run).")
    p.add_argument("--device", default="cuda", help="cuda, cuda:<i> or cpu (Warp's CPU device: a dry run).")
    p.add_argument("--worlds", default="1024,4096,8192", help="Comma-separated world counts.")
    p.add_argument("--budget-s", type=float, default=480.0, help="Total time budget in seconds (default 8 min).")
    p.add_argument("--seconds", type=float, default=3.0, help="Timed seconds per benchmark configuration.")
    p.add_argument("--train-s", type=float, default=180.0, help="Time limit of the training run.")
    p.add_argument("--train-envs", type=int, default=4096, help="Worlds of the training run.")
    p.add_argument("--motion-lib", default="runs/motion/train_lib.npz", help="Motion library for the tracker.")
    p.add_argument("--quick", action="store_true", help="Tiny timings and the CPU tracker preset (dry runs).")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker is None:
        args.worlds = [int(x) for x in str(args.worlds).split(",") if x.strip()]
    return args


def main(argv: list[str] | None = None) -> int:
    """Run the check; 0 if every phase that ran succeeded."""
    args = parse(argv)
    if args.worker is not None:
        _worker(json.loads(args.worker))
        return 0
    chk = Check(args)
    try:
        chk.write()
        device_ok = chk.env()
        chk.write()
        chk.cpu_backend()
        has_trainer = chk.trainer_status() is None and device_ok
        reserve = min(args.train_s, 0.5 * args.budget_s) + 45 if has_trainer else 10
        if device_ok:
            chk.warp(reserve)
        chk.raw(reserve)
        if device_ok:
            chk.train()
        else:
            chk.doc["train"] = {"skipped": "device not usable (see errors)"}
    except Exception as err:  # the JSON must still say what happened
        chk.error("driver", f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=8)}")
    chk.write()
    print(json.dumps({"ok": chk.doc["ok"], "errors": chk.doc["errors"], "json": str(chk.out / "gpu_check.json")}, indent=2))
    return 0 if chk.doc["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
