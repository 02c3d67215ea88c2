"""`python -m sitl`: exactly `ddsmc sitl` (the same typer command, sitl/commands.py), for machines without the
`ddsmc` script on PATH."""

import typer

from sitl.commands import sitl_cmd

app = typer.Typer(add_completion=False)
app.command()(sitl_cmd)
app()
