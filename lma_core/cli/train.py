"""``lma train ...``: the learning pipeline. Stage 1: ``tracker`` (PHC-style teacher) and
``prior`` (PULSE-style VAE distilled from it); later stages add ``task`` and ``adjuster``.

Every command takes a preset (``presets/train/*.toml``), ``--set key=value`` overrides, an
output folder (default ``runs/<preset name>``) and ``--resume``; it writes the resolved config,
``metrics.csv``, checkpoints under ``ckpt/``, ``best.*`` / ``final.*``, ``curves.png`` and
``summary.json``, and prints the summary as JSON at the end. ``--backend mujoco|warp`` and
``--device cpu|cuda|cuda:<i>`` pick the physics and where tensors live (``lma_core.train.placement``:
stored in the run's config, reused by ``--resume``, a differing flag there switches the run).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from lma_core.cli.common import print_json, user_errors

app = typer.Typer(help="Train the policies: tracker (teacher), prior (motion VAE), prior-latent (kinematic prior).", no_args_is_help=True)

_OVERRIDES = typer.Option(None, "--set", help="Override a preset value, e.g. --set ppo.lr=1e-4 (repeatable).")
_BACKEND = typer.Option(None, "--backend", help="Physics: mujoco (MuJoCo C on CPU threads) or warp (MuJoCo Warp). "
                                                "Default: the preset's run.backend (mujoco); with --resume, the run's.")
_DEVICE = typer.Option(None, "--device", help="cpu, cuda or cuda:<i>: where the envs' tensors, networks and PPO "
                                              "buffers live. Default: the preset's run.device (cpu); with --resume, the run's.")


def _warn(msg: str) -> None:
    typer.secho(f"warning: {msg}", fg=typer.colors.YELLOW, err=True)


def _without_placement(cfg: dict) -> dict:
    run = {k: v for k, v in cfg.get("run", {}).items() if k not in ("backend", "device")}
    return {**cfg, "run": run}


def _prepare(preset: str, cls, overrides: list[str] | None, out: Path | None, resume: bool,
             backend: str | None = None, device: str | None = None):
    """Resolved config (preset + --set + placement flags), run folder and preset hash; writes config.json."""
    from lma_core.config.loader import dump_resolved, load_preset, resolve_preset_path, to_dict
    from lma_core.train import checkpoint as ck
    from lma_core.train.placement import apply_placement, saved_placement

    path = resolve_preset_path(preset if preset.endswith(".toml") or Path(preset).exists() else f"train/{preset}")
    cfg = load_preset(path, cls, overrides or [])
    out = out or Path("runs") / path.stem
    saved = out / "config.json"
    if not resume and ck.latest_checkpoint(out) is not None:
        from lma_core.errors import ConfigError

        raise ConfigError(out, "--out", "already holds a run; pass --resume to continue it or choose another --out")
    cfg = apply_placement(cfg, backend, device, overrides, saved_placement(out) if resume else None, warn=_warn)
    if resume and saved.is_file() and _without_placement(json.loads(saved.read_text())) != _without_placement(to_dict(cfg)):
        _warn(f"{saved} differs from the preset's resolved config; continuing with the preset")
    dump_resolved(cfg, saved)
    return cfg, out, ck.file_sha256(path)


@app.command()
def tracker(
    preset: str = typer.Option("tracker_cpu", help="Preset name under presets/train/ or a TOML path."),
    out: Optional[Path] = typer.Option(None, help="Run folder (default runs/<preset>)."),
    resume: bool = typer.Option(False, "--resume", help="Continue from the run folder's newest checkpoint."),
    overrides: Optional[list[str]] = _OVERRIDES,
    backend: Optional[str] = _BACKEND,
    device: Optional[str] = _DEVICE,
) -> None:
    """Train the PHC-style tracking controller (teacher) with PPO."""
    with user_errors():
        from lma_core.train.config import TrackerConfig
        from lma_core.train.tracker import train_tracker

        cfg, out_dir, h = _prepare(preset, TrackerConfig, overrides, out, resume, backend, device)
        print(f"tracker run in {out_dir} on {cfg.run.backend}/{cfg.run.device} "
              f"(resume: lma train tracker --preset {preset} --out {out_dir} --resume)", file=sys.stderr)
        print_json(train_tracker(cfg, out_dir, resume=resume, preset_hash=h))


@app.command()
def prior(
    tracker_ckpt: Path = typer.Option(..., "--tracker", help="Trained tracker checkpoint (.json) to distil from."),
    preset: str = typer.Option("prior_cpu", help="Preset name under presets/train/ or a TOML path."),
    out: Optional[Path] = typer.Option(None, help="Run folder (default runs/<preset>)."),
    resume: bool = typer.Option(False, "--resume", help="Continue from the run folder's newest checkpoint."),
    overrides: Optional[list[str]] = _OVERRIDES,
    backend: Optional[str] = _BACKEND,
    device: Optional[str] = _DEVICE,
) -> None:
    """Distil the motion prior (encoder, decoder, learned prior) from a tracker (DAgger)."""
    with user_errors():
        from lma_core.train.config import PriorConfig
        from lma_core.train.distill import train_prior

        cfg, out_dir, h = _prepare(preset, PriorConfig, overrides, out, resume, backend, device)
        print(f"prior run in {out_dir} on {cfg.run.backend}/{cfg.run.device} (resume: lma train prior --tracker {tracker_ckpt} --preset {preset} "
              f"--out {out_dir} --resume)", file=sys.stderr)
        print_json(train_prior(cfg, tracker_ckpt, out_dir, resume=resume, preset_hash=h))


@app.command()
def task(
    sport: Optional[str] = typer.Option(None, help="table_tennis or tennis (picks task_<sport>_cpu without --preset)."),
    preset: Optional[str] = typer.Option(None, help="Preset name under presets/train/ or a TOML path."),
    prior_ckpt: Optional[Path] = typer.Option(None, "--prior", help="Motion-prior checkpoint (default: the preset's)."),
    random_prior: Optional[str] = typer.Option(None, "--random-prior",
                                               help="Develop without a trained prior: random weights shaped like this prior preset (e.g. prior_cpu)."),
    out: Optional[Path] = typer.Option(None, help="Run folder (default runs/<preset>)."),
    resume: bool = typer.Option(False, "--resume", help="Continue from the run folder's newest checkpoint."),
    overrides: Optional[list[str]] = _OVERRIDES,
    backend: Optional[str] = _BACKEND,
    device: Optional[str] = _DEVICE,
) -> None:
    """Train the task policy pi_h (stage 2) with the motion prior frozen."""
    with user_errors():
        from lma_core.train.task import TaskConfig, prepare_prior, resolve_task_preset, train_task

        name = resolve_task_preset(sport, preset)
        cfg, out_dir, h = _prepare(name, TaskConfig, overrides, out, resume, backend, device)
        prior_path = prepare_prior(cfg, sport, prior_ckpt, random_prior, out_dir)
        print(f"task run in {out_dir} on prior {prior_path}, {cfg.run.backend}/{cfg.run.device} "
              "(resume: add --resume to the same command)", file=sys.stderr)
        print_json(train_task(cfg, out_dir, resume=resume, preset_hash=h, prior_path=prior_path))


@app.command("task-eval")
def task_eval(
    checkpoint: Path = typer.Option(..., "--checkpoint", help="Task-policy checkpoint (.json), e.g. runs/<run>/best.json."),
    episodes: int = typer.Option(64, help="Episodes per evaluation (random targets, then per fixed target)."),
    envs: int = typer.Option(16, help="Parallel worlds."),
    max_s: float = typer.Option(120.0, help="Simulated seconds after which an evaluation stops."),
    corners: bool = typer.Option(True, help="Also aim at the four corners of the target box."),
    seed: int = typer.Option(0, help="Seed of the ball machine."),
    out: Optional[Path] = typer.Option(None, help="Output folder (default <checkpoint folder>/eval)."),
    threads: int = typer.Option(2, help="Physics threads."),
    backend: str = typer.Option("mujoco", "--backend", help="Physics: mujoco or warp."),
    device: str = typer.Option("cpu", "--device", help="cpu, cuda or cuda:<i> (env tensors and the policy)."),
    sport_set: list[str] = typer.Option([], "--sport-set", help="a.b=value on top of the sport preset the policy "
                                        "trained in, e.g. launch.return_share=0 for the ball machine alone."),
) -> None:
    """Evaluate a task policy: hit, return and fall rates, landing error, J; per fixed target; PNGs."""
    with user_errors():
        from lma_core.train.placement import check_placement
        from lma_core.train.task_eval import evaluate_checkpoint

        check_placement(backend, device)
        print_json(evaluate_checkpoint(checkpoint, episodes, envs, max_s, seed, corners, out, threads, backend, device,
                                       sport_overrides=sport_set))


@app.command("tracker-eval")
def tracker_eval(
    checkpoint: Path = typer.Option(..., "--checkpoint", help="Tracker checkpoint (.json), e.g. runs/<run>/best.json."),
    preset: str = typer.Option("tracker_cpu", help="Preset whose library, held-out clips and clip flags define the sets."),
    threads: int = typer.Option(1, help="Physics threads."),
) -> None:
    """Strict and PHC-style success of a tracker on its training clips (with and without flagged ones) and held-out clips (JSON)."""
    with user_errors():
        from lma_core.train.tracker_eval import evaluate_tracker_checkpoint

        print_json(evaluate_tracker_checkpoint(checkpoint, preset, threads))


@app.command()
def speed(
    preset: str = typer.Option("tracker_cpu", help="Tracker preset to measure."),
    seconds: float = typer.Option(30.0, help="Total measuring time."),
    overrides: Optional[list[str]] = _OVERRIDES,
    backend: Optional[str] = _BACKEND,
    device: Optional[str] = _DEVICE,
) -> None:
    """Steps/s of the bare physics, the imitation env and the full PPO loop (JSON)."""
    with user_errors():
        from lma_core.config.loader import load_preset, resolve_preset_path
        from lma_core.train.config import TrackerConfig
        from lma_core.train.placement import apply_placement
        from lma_core.train.tracker import measure_speed

        path = resolve_preset_path(preset if preset.endswith(".toml") or Path(preset).exists() else f"train/{preset}")
        cfg = apply_placement(load_preset(path, TrackerConfig, overrides or []), backend, device, overrides)
        print_json(measure_speed(cfg, seconds))


@app.command()
def curves(
    run: Path = typer.Argument(..., help="Run folder holding metrics.csv."),
    names: Optional[list[str]] = typer.Option(None, "--name", help="Metric to plot (repeatable; default: the main ones)."),
) -> None:
    """Plot a (possibly still running) run's learning curves to <run>/curves.png."""
    with user_errors():
        from lma_core.errors import InputFileError
        from lma_core.train.logging import plot_curves, read_series

        csv = run / "metrics.csv"
        if not csv.is_file():
            raise InputFileError(csv, "no metrics.csv in this run folder")
        keys = names or [k for k in read_series(csv) if k.startswith(("charts/reward", "charts/success", "charts/mpjpe",
                                                                       "charts/episode_length", "eval/", "losses/action",
                                                                       "losses/kl"))]
        print_json({"curves": str(plot_curves(csv, run / "curves.png", keys))})


@app.command("task-speed")
def task_speed(
    sport: Optional[str] = typer.Option(None, help="table_tennis or tennis (picks task_<sport>_cpu without --preset)."),
    preset: Optional[str] = typer.Option(None, help="Task preset to measure."),
    prior_ckpt: Optional[Path] = typer.Option(None, "--prior", help="Motion-prior checkpoint (default: the preset's)."),
    random_prior: Optional[str] = typer.Option(None, "--random-prior", help="Measure with a random prior of this prior preset's shape."),
    seconds: float = typer.Option(30.0, help="Total measuring time."),
    overrides: Optional[list[str]] = _OVERRIDES,
    backend: Optional[str] = _BACKEND,
    device: Optional[str] = _DEVICE,
) -> None:
    """Steps/s of the sport env (ceiling), the env behind the frozen prior, and the task training loop (JSON)."""
    with user_errors():
        import tempfile

        from lma_core.config.loader import load_preset, resolve_preset_path
        from lma_core.train.placement import apply_placement
        from lma_core.train.task import TaskConfig, measure_task_speed, prepare_prior, resolve_task_preset

        name = resolve_task_preset(sport, preset)
        path = resolve_preset_path(name if name.endswith(".toml") or Path(name).exists() else f"train/{name}")
        cfg = apply_placement(load_preset(path, TaskConfig, overrides or []), backend, device, overrides)
        with tempfile.TemporaryDirectory() as tmp:
            prior_path = prepare_prior(cfg, sport, prior_ckpt, random_prior, tmp)
            print_json(measure_task_speed(cfg, prior_path, seconds))


@app.command()
def export(
    src: Path = typer.Argument(..., help="Checkpoint to export (.json), e.g. a run's ckpt/step_*.json or best.json."),
    out: Path = typer.Option(..., "--out", help="Output stem (writes <out>.json and <out>.safetensors)."),
    keep_critic: bool = typer.Option(False, "--keep-critic", help="Keep the critic and value normaliser."),
) -> None:
    """Write an inference-only copy of a checkpoint (no optimiser state), e.g. for presets/weights/."""
    with user_errors():
        from lma_core.train.checkpoint import export_weights

        drop = ("optim.", "rng.") if keep_critic else ("optim.", "rng.", "critic.", "value_norm.")
        print_json({"exported": str(export_weights(src, out.with_suffix("") if out.suffix == ".json" else out, drop))})


@app.command("prior-latent")
def prior_latent(
    preset: str = typer.Option("prior_latent_cpu", help="Preset name under presets/train/ or a TOML path."),
    out: Optional[Path] = typer.Option(None, help="Run folder (default runs/<preset>)."),
    resume: bool = typer.Option(False, "--resume", help="Continue from the run folder's newest checkpoint."),
    overrides: Optional[list[str]] = _OVERRIDES,
) -> None:
    """Train the latent tier's kinematic motion prior (pi_e, pi_l, R) on the motion library (CPU)."""
    with user_errors():
        from lma_core.train.kinematic_prior import LatentPriorConfig, train_latent_prior

        cfg, out_dir, h = _prepare(preset, LatentPriorConfig, overrides, out, resume)
        print(f"latent prior run in {out_dir} (resume: lma train prior-latent --preset {preset} --out {out_dir} --resume)",
              file=sys.stderr)
        print_json(train_latent_prior(cfg, out_dir, resume=resume, preset_hash=h))


@app.command()
def interact(
    sport: Optional[str] = typer.Option(None, help="table_tennis or tennis (picks interact_<sport>_cpu without --preset)."),
    task: Optional[str] = typer.Option(None, help="rally (cooperative, reward r_g) or match (r_g + r_match)."),
    method: Optional[str] = typer.Option(None, help="scratch, finetune, widened, residual, film, kl, lma_frozen, lma_joint, "
                                                    "prior_strategy, lma_frozen_strategy, lma_joint_strategy (paper i-xi)."),
    seed: Optional[int] = typer.Option(None, help="Seed of torch and the env (run.seed)."),
    preset: Optional[str] = typer.Option(None, help="Preset name under presets/train/ or a TOML path."),
    task_policy: Optional[Path] = typer.Option(None, "--task-policy", help="Task-policy checkpoint both seats start from "
                                                                           "(default: the preset's)."),
    out: Optional[Path] = typer.Option(None, help="Run folder (default runs/interact/<sport>_<task>_<method>_s<seed>)."),
    resume: bool = typer.Option(False, "--resume", help="Continue from the run folder's newest checkpoint."),
    overrides: Optional[list[str]] = _OVERRIDES,
    backend: Optional[str] = _BACKEND,
    device: Optional[str] = _DEVICE,
) -> None:
    """Train an interaction-stage method (LMA or a baseline) by self-play (stage 3)."""
    with user_errors():
        from lma_core.train.interact import InteractConfig, flag_overrides, resolve_interact_preset, train_interact

        name = resolve_interact_preset(sport, preset)
        sets = flag_overrides(sport, task, method, seed) + list(overrides or [])
        if task_policy is not None:  # recorded in config.json like any override, so --resume finds it again
            sets.append(f"task_policy={json.dumps(str(task_policy.resolve()))}")
        if out is None:
            from lma_core.config.loader import load_preset, resolve_preset_path

            c = load_preset(resolve_preset_path(name if name.endswith(".toml") or Path(name).exists() else f"train/{name}"),
                            InteractConfig, sets)
            out = Path("runs") / "interact" / f"{c.env.sport}_{c.env.task}_{c.method}_s{c.run.seed}"
        cfg, out_dir, h = _prepare(name, InteractConfig, sets, out, resume, backend, device)
        print(f"interaction run ({cfg.method}, {cfg.env.sport} {cfg.env.task}, seed {cfg.run.seed}) in {out_dir} on "
              f"{cfg.run.backend}/{cfg.run.device} (resume: add --resume to the same command)", file=sys.stderr)
        print_json(train_interact(cfg, out_dir, resume=resume, preset_hash=h))
