"""A CPU quota per process, as an emulated Raspberry Pi: one cgroup per agent limited to a share of a core.

cgroup v2 (`cpu.max` = "quota period") where the unified hierarchy has the cpu controller, else cgroup
v1's `cpu.cfs_quota_us` / `cpu.cfs_period_us` (this machine mounts v1: the same CFS bandwidth limit
under another file name). Writing a pid to `cgroup.procs` moves all of its threads. `CpuLimit` is a
context manager: leaving it moves the processes back to the root group and removes its groups.

    with CpuLimit(0.25, "bench-agent") as lim:
        lim.add(pid)      # that process may use 25 ms of CPU per 100 ms period from now on
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

CGROUP = Path("/sys/fs/cgroup")
PERIOD_US = 100_000


class CpuLimitError(RuntimeError):
    pass


def _hierarchy() -> tuple[Path, bool]:
    """(root of the cpu controller, is_v2)."""
    controllers = CGROUP / "cgroup.controllers"
    if controllers.exists() and "cpu" in controllers.read_text().split():
        return CGROUP, True
    if (CGROUP / "cpu" / "cpu.cfs_quota_us").exists():
        return CGROUP / "cpu", False
    raise CpuLimitError("no cgroup cpu controller mounted (neither v2 cpu.max nor v1 cpu.cfs_quota_us)")


class CpuLimit:
    def __init__(self, cores: float, name: str) -> None:
        if not 0 < cores <= os.cpu_count():  # type: ignore[operator]
            raise ValueError(f"cores must be in (0, {os.cpu_count()}]: {cores}")
        self.cores = cores
        self.root, self.v2 = _hierarchy()
        if self.v2:
            # v2: a child may only use cpu if the parent delegates it.
            with contextlib.suppress(OSError):
                (self.root / "cgroup.subtree_control").write_text("+cpu")
        self.name = f"{name}-{os.getpid()}"
        self.groups: list[Path] = []

    def add(self, pid: int) -> Path:
        """Put pid (all its threads) in a new group of its own, limited to `cores`."""
        g = self.root / f"{self.name}-{pid}"
        try:
            g.mkdir()
            quota = int(self.cores * PERIOD_US)
            if self.v2:
                (g / "cpu.max").write_text(f"{quota} {PERIOD_US}")
            else:
                (g / "cpu.cfs_period_us").write_text(str(PERIOD_US))
                (g / "cpu.cfs_quota_us").write_text(str(quota))
            (g / "cgroup.procs").write_text(str(pid))
        except OSError as exc:
            raise CpuLimitError(f"cannot limit pid {pid} in {g}: {exc}") from exc
        self.groups.append(g)
        return g

    def throttled_s(self) -> dict[str, float]:
        """Per group: total time its processes were throttled (waited for the next period)."""
        out: dict[str, float] = {}
        for g in self.groups:
            with contextlib.suppress(OSError):
                stat = dict(line.split() for line in (g / "cpu.stat").read_text().splitlines())
                out[g.name] = int(stat["throttled_usec"]) / 1e6 if "throttled_usec" in stat \
                    else int(stat.get("throttled_time", 0)) / 1e9
        return out

    def close(self) -> None:
        for g in self.groups:
            with contextlib.suppress(OSError):
                for pid in (g / "cgroup.procs").read_text().split():
                    with contextlib.suppress(OSError):
                        (self.root / "cgroup.procs").write_text(pid)
            for _ in range(50):  # rmdir fails while the group still holds a task that is exiting
                try:
                    g.rmdir()
                    break
                except FileNotFoundError:
                    break
                except OSError:
                    time.sleep(0.1)
        self.groups.clear()

    def __enter__(self) -> CpuLimit:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
