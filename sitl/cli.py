"""`ddsmc sitl` / `python -m sitl` (one typer command, sitl/commands.py): N PX4-like MAVLink vehicles in one process.

    ddsmc sitl --count 3                  # vehicles 1..3, URLs udpin://0.0.0.0:14540..14542
    ddsmc sitl --scenario configs/experiments/paper-field-3.yaml --control-port 14600

Stops cleanly on SIGINT/SIGTERM (or the control channel's {"cmd": "shutdown"}).
"""

from __future__ import annotations

import gc
import logging
import signal
import sys
from types import FrameType

import numpy as np

from sitl.launcher import Launcher, VehicleSpec, line_specs
from sitl.wind import WindParams

log = logging.getLogger("sitl.cli")


def scenario_specs(path: str) -> tuple[list[VehicleSpec], WindParams]:
    """Vehicles of a scenario file: system id = drone id, home on the ground below its start.

    Start positions are relative to the leader's initial position (swarm frame); the leader flies
    at altitude, but drones power up on the ground, so each home is (leader + start_m) with z = 0.
    """
    try:
        from sitl.scenario import load_scenario
    except ImportError as e:  # the agent package is optional for the stub itself
        raise RuntimeError(f"--scenario needs agent.scenario ({e})") from e
    scenario = load_scenario(path)
    leader = np.asarray(scenario.leader_start_m(), float)
    specs = []
    for d in scenario.drones:
        start = leader + np.asarray(d.start_m, float)
        specs.append(VehicleSpec(int(d.id), (float(start[0]), float(start[1]), 0.0), scenario.plant_for(d.id)))
    return specs, scenario.wind_params()


def sitl_command(count: int, base_port: int, scenario: str | None, seed: int, physics_hz: float,
                 control_port: int | None, stream_phases: str = "random") -> int:
    """Run until SIGINT/SIGTERM. Returns the process exit code."""
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        if scenario is not None:
            specs, wind = scenario_specs(scenario)
        else:
            specs, wind = line_specs(count), None
        launcher = Launcher(specs, base_port=base_port, physics_hz=physics_hz, wind=wind, seed=seed,
                            control_port=control_port, stream_phases=stream_phases)
    except (OSError, ValueError, RuntimeError) as e:
        print(f"sitl: {e}", file=sys.stderr)
        return 2

    def on_signal(signum: int, frame: FrameType | None) -> None:
        launcher.request_stop()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for spec, home in zip(launcher.specs, launcher.homes, strict=True):
            print(f"vehicle {spec.sysid}: {launcher.url_of(spec.sysid)}  home {home.lat_deg:.7f} "
                  f"{home.lon_deg:.7f} {home.alt_m:.2f} m  (swarm NED {spec.home_ned[0]:.1f} "
                  f"{spec.home_ned[1]:.1f} {spec.home_ned[2]:.1f})", flush=True)
        if launcher.control_port is not None:
            print(f"control: udp://127.0.0.1:{launcher.control_port} (JSON, see docs/sitl.md)", flush=True)
        phases = " ".join(f"{round(p * 1e6) % 20_000 / 1e3:g}" for p in launcher.stream_phases)
        print(f"physics {physics_hz:g} Hz, wind seed {seed}, telemetry phases mod 20 ms: {phases} ms; "
              "Ctrl-C to stop", flush=True)
        # Start-up objects live as long as the process: keep the collector from walking them all in
        # one full collection that would stall the physics thread (agent/app.py does the same).
        gc.collect()
        gc.freeze()
        launcher.run()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        launcher.close()
    print("sitl: stopped", flush=True)
    return 0
