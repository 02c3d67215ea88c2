"""`ddsmc experiment`: batch-simulate scenarios and the paper suite."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command("experiment")
    def experiment() -> None:
        """Run a scenario through the batch simulator (placeholder)."""
