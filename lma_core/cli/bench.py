"""``lma bench ...``: speed and memory benchmarks, each printing one JSON document."""

from __future__ import annotations

import typer

app = typer.Typer(help="Benchmarks (JSON output).", no_args_is_help=True)
