"""`ddsmc identify URL --out FILE`: fit one vehicle's velocity loop (see agent/identify_flight.py)."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("identify")
    def identify_cmd(
        url: str = typer.Argument(..., help="MAVSDK URL of the vehicle, e.g. udpin://0.0.0.0:14540."),
        out: Path = typer.Option(Path("out/identify.json"), "--out", help="Recorded samples and the fit (JSON)."),
        altitude_m: float = typer.Option(5.0, "--altitude", min=2.0, help="Takeoff altitude above home (m)."),
    ) -> None:
        """Fly the identification schedule (steps and a multisine, ~25 s, <= 1 m/s) and fit the plant.

        Prints the plant keys to paste into a scenario's `plant:` block; tune gains on it with
        `python -m sitl.tuning` (docs/controller.md, "Tuning for a different airframe").
        """
        from rich.console import Console

        from agent.identify_flight import identify

        fit, rec = identify(url, out, altitude_m)
        c = Console()
        c.print(f"{len(rec.t_sp)} setpoints, {len(rec.t_v)} velocity samples; residual {fit.rms_mps:.3f} m/s "
                f"(nominal plant: {fit.rms_nominal_mps:.3f} m/s)")
        c.print("plant: {" + ", ".join(f"{k}: {v}" for k, v in fit.as_dict().items()) + "}")
        c.print(f"samples and fit: {out}")
