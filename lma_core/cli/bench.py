"""``lma bench ...``: speed and memory benchmarks, each printing one JSON document."""

from __future__ import annotations

import typer

app = typer.Typer(help="Benchmarks (JSON output).", no_args_is_help=True)


# rally generation and export timings (lma_core.rally.bench)
app.command("rally")(__import__("lma_core.cli.rally", fromlist=["bench_rally"]).bench_rally)
