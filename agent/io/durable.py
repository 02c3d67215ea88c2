"""Files that survive a power cut, and flight folders that do not fill the card.

* `fsync_file`, `fsync_dir`: a closed segment's data and its directory entry on disk (a new file's
  name lives in its directory: without the directory's fsync a crash can lose the whole file).
* `retention_plan` (pure) and `apply_retention`: delete whole flight folders, oldest first, that
  are older than `max_age_s` or beyond `max_bytes` in total; the current flight is never deleted.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("ddsmc.flightlog")


def fsync_file(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@dataclass(frozen=True)
class FlightFolder:
    path: Path
    mtime: float
    """Newest modification time of anything in it (seconds since 1970)."""
    bytes: int


def retention_plan(folders: list[FlightFolder], now: float, max_bytes: int, max_age_s: float,
                   keep: frozenset[Path] = frozenset()) -> list[Path]:
    """The folders to delete, oldest first: every one older than max_age_s, then the oldest until the
    rest fit in max_bytes. Folders in `keep` (the flight being written) are never deleted."""
    out: list[Path] = []
    total = sum(f.bytes for f in folders)
    for f in sorted(folders, key=lambda f: f.mtime):
        if f.path in keep:
            continue
        if now - f.mtime > max_age_s or total > max_bytes:
            out.append(f.path)
            total -= f.bytes
    return out


def scan_flights(flights_root: Path) -> list[FlightFolder]:
    out = []
    for d in sorted(flights_root.iterdir()) if flights_root.is_dir() else []:
        if not d.is_dir():
            continue
        size, mtime = 0, d.stat().st_mtime
        for p in d.rglob("*"):
            with contextlib.suppress(OSError):
                st = p.stat()
                size += st.st_size
                mtime = max(mtime, st.st_mtime)
        out.append(FlightFolder(d, mtime, size))
    return out


def apply_retention(flights_root: Path, current: Path, now: float, max_bytes: int, max_age_s: float) -> list[Path]:
    """Delete what `retention_plan` says under flights_root; returns what was deleted (never raises)."""
    try:
        plan = retention_plan(scan_flights(flights_root), now, max_bytes, max_age_s, frozenset({current}))
    except OSError as exc:
        log.warning("flight log retention: cannot scan %s: %s", flights_root, exc)
        return []
    for p in plan:
        try:
            shutil.rmtree(p)
            log.info("flight log retention: deleted %s", p)
        except OSError as exc:
            log.warning("flight log retention: cannot delete %s: %s", p, exc)
    return plan
