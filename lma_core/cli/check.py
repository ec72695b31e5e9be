"""``lma check ...``: physical and installation self-checks with JSON output."""

from __future__ import annotations

import typer

app = typer.Typer(help="Self-checks (JSON output).", no_args_is_help=True)


@app.command("physics")
def check_physics(
    sport: list[str] = typer.Option(["table_tennis", "tennis"], help="Sport presets to check (name or path; repeatable)."),
    override: list[str] = typer.Option([], "--set", help="Preset override KEY=VALUE (repeatable), e.g. physics.timestep=0.01."),
) -> None:
    """Rebound height (ITTF/ITF), no tunnelling at the fastest launch speed, PD statue standing 10 s."""
    from lma_core.cli.common import print_json, user_errors

    with user_errors():
        from lma_core.sim.physics_checks import run_all
        from lma_core.sim.sport import load_sport

        results = [run_all(load_sport(s, list(override))) for s in sport]
        print_json({"checks": results, "ok": all(r["ok"] for r in results)})
        if not all(r["ok"] for r in results):
            raise typer.Exit(1)
