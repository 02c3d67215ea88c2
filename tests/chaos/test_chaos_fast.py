"""The fast part of the fault catalogue in CI: one 3-drone full-stack SITL flight with four faults
(malformed burst, NaN position on drone 3, 30 % Zenoh loss, drone 3's agent SIGKILLed), each judged
from SITL truth: separation >= the configured minimum, no vehicle on a setpoint older than
COM_OF_LOSS_T, the hit drone safe within its bound, the healthy drones' formation error bounded."""

from __future__ import annotations

import pytest

from sitl.chaos.catalogue import ci_programme
from sitl.chaos.runner import MIN_SEPARATION_M, ChaosFlight

pytestmark = [pytest.mark.sitl, pytest.mark.slow]


@pytest.mark.timeout(90)
def test_fast_fault_programme_passes_every_row(tmp_path, monkeypatch):
    # A relative out, as `ddsmc chaos`'s default out/chaos: it was resolved twice in the agents'
    # scenario path, and no agent started (the runner now makes it absolute).
    monkeypatch.chdir(tmp_path)
    results, summary = ChaosFlight(ci_programme(), drones=3, out="chaos-out").run()
    assert summary["t0"] is not None, summary
    table = "\n".join(f"{r.name}: {'pass' if r.passed else r.reasons} ({r.observed})" for r in results)
    assert [r.name for r in results] == [f.name for f in ci_programme()], table
    assert all(r.passed for r in results), table
    for r in results:
        assert r.min_separation_m >= MIN_SEPARATION_M, table
    nan = results[1]
    assert nan.detect_s is not None and nan.detect_s < 0.5, table
    assert "FAILSAFE_HOLD" in nan.observed and "FORMATION" in nan.observed, table  # held, then re-joined
    killed = results[3]
    assert killed.safe_s is not None and 0.8 < killed.safe_s < 1.4, table  # PX4's COM_OF_LOSS_T caught it
