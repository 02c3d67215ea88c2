"""Logs that survive (issue 17, item 7): a full disk is reported once and the writer survives it and
closes everything; new segments and their directory are fsynced; retention by size and age."""

from __future__ import annotations

import errno
import logging
import os
import time
from pathlib import Path

import pytest

from agent.io import durable
from agent.io.durable import FlightFolder, apply_retention, retention_plan
from tests.observability.flights import in_formation, open_log

pytestmark = pytest.mark.timeout(60)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_is_reported_once_and_the_writer_survives_it(tmp_path, caplog):
    swarm = in_formation()
    lg = open_log(tmp_path, swarm.cores[1], "full", rrd=False, flush_interval_s=0.05)
    # From now on every write of the segment fails with ENOSPC, as on a full card.
    lg.replay._fh = open("/dev/full", "w", encoding="utf-8")  # noqa: SIM115
    with caplog.at_level(logging.WARNING, logger="ddsmc.flightlog"):
        for _ in range(150):  # 3 s of 50 Hz ticks
            swarm.step()
            lg.put(swarm.outputs[1])
            time.sleep(0.02)
        assert lg._thread.is_alive()
        assert lg.problem is not None and "No space left" in lg.problem
        lg.close()
    assert not lg._thread.is_alive() and lg.replay._fh is None  # closed, not left open
    reports = [r for r in caplog.records if "flight log not written" in r.getMessage()]
    assert len(reports) == 1 and lg.write_errors > 10, (len(reports), lg.write_errors)
    assert all(r.exc_info is None for r in reports)  # no traceback per record into the journal


def test_a_full_disk_is_a_warning_in_the_tick_record(tmp_path):
    from agent.records.tick import TickInputs

    swarm = in_formation()
    core = swarm.cores[1]
    rec = core.tick(TickInputs(swarm.now, swarm.now, swarm.inputs(1).vehicle,
                               log_problem="flight log not written: OSError: No space left on device"))
    assert "flight log not written: OSError: No space left on device" in rec.failsafe.warnings


def test_a_new_segment_and_its_directory_are_fsynced(tmp_path, monkeypatch):
    synced: list[str] = []
    real_fsync = os.fsync

    def spy(fd: int) -> None:
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", spy)
    swarm = in_formation()
    lg = open_log(tmp_path, swarm.cores[1], "sync", rrd=False)
    lg.close()
    d = str(tmp_path / "drone-1")
    assert d in synced and any(p.endswith("replay-00000.jsonl") for p in synced)


def test_retention_plan_keeps_the_newest_within_size_and_age():
    now = 1_000_000.0
    day = 86400.0
    f = [FlightFolder(Path(f"/f/{k}"), now - k * day, 3 * 2**30) for k in range(6)]  # 0 = newest
    keep = frozenset({Path("/f/5")})  # the flight being written is never deleted, however old
    plan = retention_plan(f, now, max_bytes=8 * 2**30, max_age_s=3.5 * day, keep=keep)
    # /f/4 is too old; then oldest first until the rest fit in 8 GB: 0 and the kept 5 stay (6 GB).
    assert plan == [Path("/f/4"), Path("/f/3"), Path("/f/2"), Path("/f/1")]


def test_apply_retention_deletes_old_flights_but_never_the_current(tmp_path):
    flights = tmp_path / "flights"
    for name, age_days in (("old", 40), ("recent", 1), ("current", 60)):
        d = flights / name / "drone-1"
        d.mkdir(parents=True)
        p = d / "replay-00000.jsonl"
        p.write_text("x" * 1000)
        t = time.time() - age_days * 86400
        for q in (p, d, d.parent):
            os.utime(q, (t, t))
    deleted = apply_retention(flights, flights / "current", time.time(), 10**9, 30 * 86400.0)
    assert deleted == [flights / "old"]
    assert sorted(p.name for p in flights.iterdir()) == ["current", "recent"]
    assert durable.scan_flights(tmp_path / "nothing") == []


class _FullDisk:
    """A segment file on which every write and flush fails with ENOSPC (no buffer in between)."""

    def write(self, text: str) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    flush = write

    def fileno(self) -> int:
        raise OSError(errno.ENOSPC, "No space left on device")

    def close(self) -> None:
        pass


def test_on_a_full_disk_the_diag_goes_on_and_carries_the_warning(tmp_path):
    from agent.io.messages import decode_diag
    from agent.records.tick import TickInputs

    swarm = in_formation()
    sent: list[bytes] = []
    lg = open_log(tmp_path, swarm.cores[1], "full-diag", rrd=False, flush_interval_s=0.05, publish=sent.append,
                  diag_rate_hz=1000.0)
    lg.replay._fh = _FullDisk()  # type: ignore[assignment]
    n = 100
    for _ in range(n):  # 2 s of 50 Hz ticks, each carrying the log's problem as the agent does
        swarm.step()
        core = swarm.cores[1]
        rec = core.tick(TickInputs(swarm.now, swarm.now, swarm.inputs(1).vehicle, log_problem=lg.problem))
        lg.put(rec)
        time.sleep(0.02)
    lg.close()
    diags = [decode_diag(b) for b in sent]
    # Every tick reached the diag although none reached the disk, and the writer kept pace with them.
    assert len(diags) >= n - 2, len(diags)
    warned = [d for d in diags if "flight log not written" in d.warnings]
    assert warned and all("flight log not written" in d.warnings for d in diags[diags.index(warned[0]):])
