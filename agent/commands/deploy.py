"""CLI commands registered on the main `ddsmc` app (see agent/cli.py)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to `app`."""
