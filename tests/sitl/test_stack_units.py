"""The full-stack harness's parts without a flight: truth frames and their observers, the formation
truth, a backend without truth, and the agent process wrapper."""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agent.leader import LeaderCore
from sitl.metrics import formation_error
from sitl.scenario import parse_scenario
from sitl.stack import AgentProcess
from sitl.truth import FormationTruth, Observers, TruthFrame
from sitl.vehicles import ExternalVehicles

SCN = parse_scenario({"name": "t", "duration_s": 1.0,
                      "leader": {"trajectory": {"type": "line", "speed_mps": 2.0, "altitude_m": 5}},
                      "drones": [{"id": 1, "offset_m": [0, -2, 0], "sees_leader": True},
                                 {"id": 2, "offset_m": [0, 2, 0], "neighbours": [1]}]})


def frame(t: float | None, ids: tuple[int, ...], p: np.ndarray) -> TruthFrame:
    n = len(ids)
    return TruthFrame(t=t, sim_t=0.0 if t is None else t, ids=ids, position=p, velocity=np.zeros((n, 3)),
                      modes=("OFFBOARD",) * n, armed=(True,) * n, setpoint_velocity=(None,) * n,
                      setpoint_age_s=(np.inf,) * n)


def test_formation_truth_compares_each_state_with_the_reference_of_its_own_instant() -> None:
    truth = FormationTruth(SCN)
    core = LeaderCore(SCN, SCN.duration_s)
    core.t0 = 100.0
    ids = (2, 1)                                 # the backend's own row order
    p = np.array([[0.5, 2.0, -5.0], [0.4, -2.0, -5.0]])
    for t in (99.5, 100.25, 100.25, 100.5, 101.0, 101.2, 101.4):
        truth.observe(frame(t, ids, p))
        truth.sample(core)
    # before t = 0 and the repeated instant dropped; the first sample at/after duration_s kept, then none
    assert truth.t == pytest.approx([0.25, 0.5, 1.0])
    p0, _ = core.traj.state(0.5)
    want = formation_error(p[[1, 0]], p0, SCN.formation().offsets(0.5))
    assert truth.errors[1] == pytest.approx(float(want))
    arr = truth.arrays()
    assert arr["deviation"].shape == (3, 2, 3) and list(arr["ids"]) == [1, 2]


def test_no_sample_without_a_real_time_stamp() -> None:
    truth = FormationTruth(SCN)
    core = LeaderCore(SCN, SCN.duration_s)
    core.t0 = 0.0
    truth.observe(frame(None, (1, 2), np.zeros((2, 3))))  # Launcher.advance(): no instant to compare at
    truth.sample(core)
    assert truth.t == [] and truth.current() is None


def test_an_observer_that_raises_is_dropped_and_the_others_still_hear() -> None:
    obs = Observers()
    heard: list[TruthFrame] = []

    def bad(f: TruthFrame) -> None:
        raise RuntimeError("observer bug")

    obs.add(bad)
    remove = obs.add(heard.append)
    f = frame(1.0, (1,), np.zeros((1, 3)))
    obs.emit(f)
    obs.emit(f)
    assert heard == [f, f]
    remove()
    assert not obs


def test_external_vehicles_hand_their_truth_source_the_observers() -> None:
    registered: list[object] = []

    def source(fn: object) -> object:
        registered.append(fn)
        return lambda: registered.remove(fn)

    ext = ExternalVehicles({1: "udpin://0.0.0.0:14541"}, truth=source)  # type: ignore[arg-type]
    remove = ext.add_observer(print)
    assert ext.url_of(1) == "udpin://0.0.0.0:14541" and registered == [print]
    remove()
    assert registered == []
    assert ExternalVehicles({1: "x"}).add_observer(print)() is None  # no truth: nothing registered


def test_agent_process_restarts_into_the_same_log_and_reports_its_exit(tmp_path: Path) -> None:
    log = tmp_path / "agent.log"
    log.write_text("a previous flight\n")
    cmd = [sys.executable, "-c", "import sys, time; print('up', flush=True); time.sleep(30)"]
    a = AgentProcess(1, cmd, {}, log)
    def started(n: int) -> None:
        deadline = time.monotonic() + 10
        while log.read_text().count("up") < n and time.monotonic() < deadline:
            time.sleep(0.02)

    a.start()
    assert a.running and a.pid is not None
    started(1)
    a.kill()
    assert a.returncode == -signal.SIGKILL and not a.running
    a.start()                                     # a restart appends: the crash stays in the log
    started(2)
    a.send_signal(signal.SIGTERM)
    assert a.wait(time.monotonic() + 5) == -signal.SIGTERM
    a.close()
    text = log.read_text()
    assert "previous flight" not in text and text.count("up") == 2
