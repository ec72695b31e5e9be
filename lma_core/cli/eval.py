"""``lma eval <analysis> ...``: the paper's §5 / appendix analyses, one sub-command each (rally-counts,
elo, sobol, latent, landing, curves, timing, motion). Each writes ``<out>/<analysis>.json`` and its
PNGs and prints the JSON document (``--progress jsonl``: one JSON object a line, the document in
the ``result`` line). The protocol's numbers come from ``presets/eval.toml`` (``--set`` changes them).

A player spec is ``method`` or ``method:checkpoint`` (any registered method: ``scripted``,
``task_policy``, ``lma``, ...); a pairing is ``spec`` (both seats) or ``spec+spec``.

Other stages register their own evaluation sub-commands here with one line each (at the end);
heavy packages (torch, mujoco, matplotlib) are imported only when a command runs so ``lma --help``
stays instant.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Callable, Optional

import typer

from lma_core.cli.common import print_json
from lma_core.cli.progress import PROGRESS_OPTION, reporting

app = typer.Typer(help="Evaluate players and runs: rally counts, Elo, Sobol sensitivity, latent space, "
                       "landing maps, learning curves, compute time, motion quality.",
                  no_args_is_help=True)

_PRESET = typer.Option(None, "--preset", help="Eval preset (default presets/eval.toml).")
_SET = typer.Option(None, "--set", help="Override a preset value, e.g. --set rally.trials=1000 (repeatable).")
_OUT = typer.Option(Path("eval"), "--out", help="Folder for the JSON document and the figures.")
_SPORT = typer.Option(None, "--sport", help="table_tennis or tennis (default: the preset's).")


def _run(name: str, progress: str, preset: Optional[str], overrides: Optional[list[str]], sport: Optional[str],
         out: Path, body: Callable[[Any, Path, Callable[[int, int], None]], dict]) -> None:
    """Load the preset, run ``body(cfg, out, progress_fn)``, report files and print the document."""
    with reporting(progress) as rep:
        from lma_core.eval.config import load_eval_config

        cfg = load_eval_config(preset, (overrides or []) + ([f'sport="{sport}"'] if sport else []))
        rep.status(f"{name}: running")
        doc = body(cfg, out, lambda d, t: rep.progress(d, t, unit="item", message=name))
        rep.result(files=doc.get("figures", []) + [str(out / f"{name}.json")], analysis=name)
        if not rep.jsonl:
            print_json(_brief(doc))


def _brief(doc: dict) -> dict:
    """The printed document: the file's, less the per-trial lists (``counts``, ``samples``) and the
    per-input arrays of big networks, which stay in the JSON file."""
    out = {k: v for k, v in doc.items() if k != "samples"}
    if isinstance(out.get("pairings"), dict):
        out["pairings"] = {k: {a: b for a, b in v.items() if a != "counts"} for k, v in out["pairings"].items()}
    if "components" in out and len(out.get("inputs", [])) > 64:
        out = {k: v for k, v in out.items() if k not in ("components", "inputs")}
        out["note"] = "per-input indices of the components are in the JSON file"
    return out


@app.command("rally-counts")
def rally_counts(pairings: list[str] = typer.Argument(..., help="Pairings to compare (one bar each)."),
                 preset: Optional[str] = _PRESET, overrides: Optional[list[str]] = _SET, sport: Optional[str] = _SPORT,
                 out: Path = _OUT, progress: str = PROGRESS_OPTION) -> None:
    """Rally trials per pairing, Welch's ANOVA + Games-Howell, bar chart with stars (Fig. 5)."""
    from lma_core.eval import analyses

    _run("rally_counts", progress, preset, overrides, sport, out, lambda c, o, p: analyses.rally_counts(pairings, c, o, p))


@app.command()
def elo(players: list[str] = typer.Argument(..., help="Run folders (every dumped checkpoint plays) and/or player specs."),
        preset: Optional[str] = _PRESET, overrides: Optional[list[str]] = _SET, sport: Optional[str] = _SPORT,
        out: Path = _OUT, progress: str = PROGRESS_OPTION) -> None:
    """Round robin in match mode, Elo with bootstrap intervals, Elo against training step (Fig. 9)."""
    from lma_core.eval import analyses

    _run("elo", progress, preset, overrides, sport, out, lambda c, o, p: analyses.elo(players, c, o, p))


@app.command()
def sobol(pairing: str = typer.Argument(..., help="Pairing whose seat-0 player is analysed."),
          network: str = typer.Option("latent", help="Attribute of the player to analyse, called as network(*inputs): "
                                                     "latent (z = mu_R + pi_h), adjuster, ..."),
          inputs: str = typer.Option("s_t,s_g", help="Comma-separated inputs in call order: s_t, s_g, s_mi, z."),
          preset: Optional[str] = _PRESET, overrides: Optional[list[str]] = _SET, sport: Optional[str] = _SPORT,
          out: Path = _OUT, progress: str = PROGRESS_OPTION) -> None:
    """Sobol S1/ST of a network's inputs for the first principal components of its output (Fig. 6, 20)."""
    from lma_core.eval import analyses_model

    names = [s.strip() for s in inputs.split(",") if s.strip()]
    _run(f"sobol_{network.replace('.', '_')}", progress, preset, overrides, sport, out,
         lambda c, o, p: analyses_model.sobol(pairing, network, names, c, o, p))


@app.command()
def latent(base: str = typer.Argument(..., help="Task-stage pairing whose latents the PCA is fitted on."),
           overlay: Optional[list[str]] = typer.Option(None, "--overlay", help="Pairing whose (adjusted) latents are overlaid (repeatable)."),
           preset: Optional[str] = _PRESET, overrides: Optional[list[str]] = _SET, sport: Optional[str] = _SPORT,
           out: Path = _OUT, progress: str = PROGRESS_OPTION) -> None:
    """PCA of latents with each method's density (Fig. 17) and a trajectory before/after adjustment (Fig. 18)."""
    from lma_core.eval import analyses_model

    _run("latent", progress, preset, overrides, sport, out,
         lambda c, o, p: analyses_model.latent(base, overlay or [], c, o, p))


@app.command()
def landing(pairing: str = typer.Argument(..., help="Pairing whose seat-0 shots are mapped."),
            field: str = typer.Option("racket_x", help="Opponent state binned: pelvis_x/y/z, racket_x/y/z."),
            rally: Optional[list[Path]] = typer.Option(None, "--rally", help="Shot-directed Rally files for the aiming error (repeatable)."),
            mode: str = typer.Option("rally", help="rally (cooperative) or match (competitive, Fig. 10)."),
            preset: Optional[str] = _PRESET, overrides: Optional[list[str]] = _SET, sport: Optional[str] = _SPORT,
            out: Path = _OUT, progress: str = PROGRESS_OPTION) -> None:
    """Landing maps on the opponent's half per opponent-state bin (Fig. 7, 8, 10), aiming error per target."""
    from lma_core.eval import analyses_model

    _run(f"landing_{field}", progress, preset, overrides, sport, out,
         lambda c, o, p: analyses_model.landing(pairing, field, c, o, rally or [], p, mode))


@app.command()
def curves(runs_dir: Path = typer.Argument(..., help="A run folder, a sweep (folder of runs) or a folder of sweeps."),
           preset: Optional[str] = _PRESET, overrides: Optional[list[str]] = _SET,
           out: Path = _OUT, progress: str = PROGRESS_OPTION) -> None:
    """Learning curves, mean and std over seeds per method (Fig. 3, 13-16)."""
    from lma_core.eval import analyses

    _run("curves", progress, preset, overrides, None, out, lambda c, o, p: analyses.curves(runs_dir, c, o, p))


@app.command()
def timing(players: list[str] = typer.Argument(..., help="Player specs to time (one bar each)."),
           preset: Optional[str] = _PRESET, overrides: Optional[list[str]] = _SET, sport: Optional[str] = _SPORT,
           out: Path = _OUT, progress: str = PROGRESS_OPTION) -> None:
    """Compute time of one action per method, Welch's ANOVA + Games-Howell (Fig. 12)."""
    from lma_core.eval import analyses

    _run("timing", progress, preset, overrides, sport, out, lambda c, o, p: analyses.timing(players, c, o, p))


@app.command()
def motion(pairings: list[str] = typer.Argument(..., help="Pairings whose generated rallies are measured."),
           library: Path = typer.Option(Path("runs/motion/train_lib.npz"), help="Motion library to compare with."),
           preset: Optional[str] = _PRESET, overrides: Optional[list[str]] = _SET, sport: Optional[str] = _SPORT,
           out: Path = _OUT, progress: str = PROGRESS_OPTION) -> None:
    """Foot skating, jitter, joint limits, falls per minute, racket speed at hits, next to the library."""
    from lma_core.eval import analyses_model

    _run("motion", progress, preset, overrides, sport, out,
         lambda c, o, p: analyses_model.motion(pairings, c, o, library, p))


@app.command("physics-pass")
def physics_pass(rally: Path = typer.Option(..., "--rally", help="Rally file (.npz) whose players the tracker follows."),
                 tracker: Path = typer.Option(Path("presets/weights/tracker_cpu.json"), "--tracker",
                                              help="Tracker checkpoint (.json beside its .safetensors)."),
                 preset: Optional[str] = _PRESET, overrides: Optional[list[str]] = _SET,
                 out: Path = _OUT, progress: str = PROGRESS_OPTION) -> None:
    """Both players as MuJoCo humanoids following the rally's motion with the tracker, the ball
    re-simulated: per-frame MPJPE, falls, and which of the rally's hits survive."""
    from lma_core.eval.physics_pass import run_physics_pass

    _run("physics_pass", progress, preset, overrides, None, out,
         lambda c, o, p: run_physics_pass(rally, tracker, c.physics_pass, o, p))


# Sub-commands from other modules register here, one line each, e.g.
# app.command("prior")(importlib.import_module("lma_core.cli.eval_prior").prior)
app.command("prior")(importlib.import_module("lma_core.cli.eval_prior").prior)
