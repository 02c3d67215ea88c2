"""The MAVLink shell of one stub vehicle, around its pure VehicleCore (sitl/vehicle.py).

    shell.py     VehicleLink: socket, framing, fault flags, dispatch of what arrives
    streams.py   StreamSchedule: which telemetry is due when (rates, per-vehicle phase)
    encoders.py  one function per telemetry message, as PX4 fills it
    commands.py  COMMAND_LONG/INT: the link's own commands, the rest to the core
    params.py    the parameter protocol over the vehicle's ParamStore

The core stays pure and the shell mutates no class attribute (docs/decisions/0004).
"""

from sitl.link.encoders import PlantView
from sitl.link.shell import LinkStats, VehicleLink

__all__ = ["LinkStats", "PlantView", "VehicleLink"]
