"""SIGKILL an agent-like writer process mid-flight: its log up to the last second is readable and replays."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agent.io.log_format import read_records, segments
from agent.observability.replay import load_drone, verify_drone
from agent.observability.rrd import read_rrd, series
from agent.records.tick import TickRecord

ROOT = Path(__file__).resolve().parents[2]
RATE_HZ = 50

pytestmark = pytest.mark.timeout(60)


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "tests.observability.crash_writer", str(tmp_path), "30"],
                         cwd=ROOT, stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert p.stdout is not None
    last = 0
    t_end = time.monotonic() + 30
    while last < 4 * RATE_HZ:  # ~4 s of flight, then kill without warning
        line = p.stdout.readline()
        assert line, "writer died early"
        last = int(line.split()[1])
        assert time.monotonic() < t_end
    p.send_signal(signal.SIGKILL)
    p.wait(10)
    assert p.returncode == -signal.SIGKILL

    d = tmp_path / "drone-2"
    steps = [r.control for s in segments(d) for r in read_records(s) if isinstance(r, TickRecord) and r.control]
    walls = [r.wall for s in segments(d) for r in read_records(s) if isinstance(r, TickRecord) and r.control]
    # Up to the last second: at least every tick older than 1 s before the kill is on disk.
    assert len(steps) >= last - RATE_HZ, (len(steps), last)
    n0 = steps[0].n
    assert [s.n for s in steps] == list(range(n0, n0 + len(steps)))  # no hole, torn line skipped
    r = verify_drone(load_drone(d))
    assert r.ok and r.verified == len(steps) and r.max_abs_diff == 0.0

    # The .rrd has no footer (the writer never closed it) but reads back up to its last flush.
    ent = read_rrd(d / "flight-00000.rrd")
    t, cmd = series(ent, "/series/command/2")
    assert len(t) >= last - 2 * RATE_HZ, (len(t), last)
    w = np.array(walls)
    k = len(t) // 2
    j = int(np.argmin(np.abs(w - t[k])))  # the timeline keeps ns: match the step by nearest time
    assert abs(w[j] - t[k]) < 1e-6
    assert np.array_equal(cmd[k], steps[j].output.velocity)
