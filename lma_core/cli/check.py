"""``lma check ...``: physical and installation self-checks with JSON output."""

from __future__ import annotations

import typer

app = typer.Typer(help="Self-checks (JSON output).", no_args_is_help=True)
