"""Shared by the bench scripts: results.json (each script updates its own key), the table they print,
and what they read of other processes (/proc) and of the machine (a free port)."""

from __future__ import annotations

import json
import os
import platform
import socket
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results.json"
ROOT = RESULTS.parents[1]
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def update_results(key: str, figures: dict[str, Any]) -> None:
    data: dict[str, Any] = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    figures = dict(figures)
    figures["measured_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    figures["machine"] = f"{platform.machine()} {platform.python_implementation()} {platform.python_version()}"
    data[key] = figures
    RESULTS.write_text(json.dumps(data, indent=2, sort_keys=True))


def print_table(title: str, rows: list[tuple[str, str, str, str]]) -> None:
    print(f"\n{title}")
    w = [max(len(r[i]) for r in [("figure", "measured", "goal", "met"), *rows]) for i in range(4)]
    for r in [("figure", "measured", "goal", "met"), *rows]:
        print("  " + "  ".join(c.ljust(w[i]) for i, c in enumerate(r)))


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (NaN once it is gone)."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(f[11]) + int(f[12])) / CLOCK_TICKS


def rss_mb(pid: int) -> float:
    """Resident memory of a process (NaN once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A loopback port nobody holds right now (TCP by default)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
