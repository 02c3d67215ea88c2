"""What the agents' logs say happened: failsafe-level, phase and graph changes, with their wall times.

The chaos runner judges detection and re-parenting times from these lines (the agents' own words),
and the recovery of the formation error from SITL truth (`recovered_after`).
"""

from __future__ import annotations

import datetime as dt
import re
from pathlib import Path

_LEVEL_LINE = re.compile(r"^(\S+ \S+) WARNING ddsmc\.agent: drone (\d+): failsafe (\w+) -> (\w+) \((.*)\)$")
_PHASE_LINE = re.compile(r"^(\S+ \S+) INFO ddsmc\.agent: drone (\d+): (\w+) -> (\w+) \((.*)\)$")
_GRAPH_LINE = re.compile(r"^(\S+ \S+) WARNING ddsmc\.agent: drone (\d+): graph epoch (\d+): hears (.*)$")


def _log_time(stamp: str) -> float:
    return dt.datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp()


def graph_events(out: Path) -> list[tuple[float, int, int, str]]:
    """(wall time, drone, epoch, what it hears now) of every re-planned graph an agent adopted."""
    ev = []
    for f in sorted((out / "logs").glob("agent-*.log")):
        for line in f.read_text(errors="replace").splitlines():
            m = _GRAPH_LINE.match(line)
            if m:
                ev.append((_log_time(m.group(1)), int(m.group(2)), int(m.group(3)), m.group(4)))
    return sorted(ev)


def heard_ids(hears: str) -> set[int]:
    """The drone ids in a graph line's "hears [1, 6] and the leader" text."""
    return {int(x) for x in re.findall(r"\d+", hears.split("]")[0])}


def recovered_after(ts: list[float], errs: list[float], below_m: float) -> float | None:
    """The first t from which every error is below `below_m` (None: never, or not at the end)."""
    at = None
    for t, e in zip(ts, errs, strict=True):
        if e >= below_m:
            at = None
        elif at is None:
            at = t
    return at


def level_events(out: Path) -> list[tuple[float, int, str, str, str]]:
    """(wall time, drone, from, to, reason) of every failsafe-level and phase change in the agent logs."""
    ev = []
    for f in sorted((out / "logs").glob("agent-*.log")):
        for line in f.read_text(errors="replace").splitlines():
            m = _LEVEL_LINE.match(line) or _PHASE_LINE.match(line)
            if m:
                ts = _log_time(m.group(1))
                ev.append((ts, int(m.group(2)), m.group(3), m.group(4), m.group(5)))
    return sorted(ev)


def reparented_after(graphs: list[tuple[float, int, int, str]], drones: tuple[int, ...], w0: float,
                     w1: float) -> tuple[float | None, list[int]]:
    """Seconds from w0 until the last of `drones` adopted a re-planned graph within [w0, w1], and the
    drones that did not (None, []: no drones asked for)."""
    if not drones:
        return None, []
    first = {d: ts - w0 for ts, d, _e, _h in reversed(graphs) if w0 - 0.05 <= ts <= w1}
    missing = [d for d in drones if d not in first]
    return (None if missing else max(first[d] for d in drones)), missing


def joined_after(graphs: list[tuple[float, int, int, str]], hears: dict[int, int], w0: float,
                 w1: float) -> tuple[float | None, list[int]]:
    """Seconds from w0 until the last drone of `hears` (drone -> the drone it must hear, e.g. a spare in
    its departed source's place) first adopted a graph in which it does, and the drones whose last
    graph within [w0, w1] does not have it."""
    worst: float | None = None
    missing = []
    for drone, must in hears.items():
        mine = [(ts, h) for ts, d, _e, h in graphs if d == drone and w0 - 0.05 <= ts <= w1]
        if not mine or must not in heard_ids(mine[-1][1]):
            missing.append(drone)
            continue
        first = next(ts - w0 for ts, h in mine if must in heard_ids(h))
        worst = first if worst is None else max(worst, first)
    return worst, missing
