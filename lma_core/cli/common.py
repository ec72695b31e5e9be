"""Helpers shared by the command modules: JSON output and turning LmaError into a clean exit."""

from __future__ import annotations

import contextlib
import json
import sys
from typing import Any, Iterator

import typer

from lma_core.errors import LmaError


def print_json(doc: Any) -> None:
    """Print one JSON document on stdout (machine-readable output of every bench/check)."""
    sys.stdout.write(json.dumps(doc, indent=2, sort_keys=True, default=float) + "\n")


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Show an LmaError as one red line and exit 2, instead of a traceback; Ctrl-C as one line
    and exit 130 (typer would exit silently: the user should know nothing was lost)."""
    try:
        yield
    except LmaError as e:
        typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
        raise typer.Exit(2) from None
    except KeyboardInterrupt:
        typer.secho("interrupted: no file was left half-written (writes are atomic: a file being written "
                    "keeps its previous version)", fg=typer.colors.YELLOW, err=True)
        raise typer.Exit(130) from None
