"""Malformed input never crashes the stub; fault hooks work from Python and the control socket."""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port_block
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pymavlink.dialects.v20 import common as mavlink
from sitl_helpers import count_for, first, latest, mavsdk_vehicle, takeoff, wait_healthy

from sitl.faults import GPS_JUMP_M, ControlClient
from sitl.launcher import Launcher, VehicleSpec
from sitl.link.streams import stream_phase_offsets
from sitl.modes import FlightMode
from sitl.truth import LatestTruth
from sitl.wind import WindParams

REPO = Path(__file__).resolve().parents[2]


class RawGcs:
    """A pymavlink 'GCS' bound where the vehicle sends (udpin), talking back to its socket."""

    def __init__(self, launcher: Launcher, sysid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", launcher.port_of(sysid)))
        self.sock.settimeout(0.2)
        self.vehicle = launcher.links[launcher.ids.index(sysid)].sock.getsockname()
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.vehicle)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.send_raw(msg.pack(self.mav))

    def recv(self, mtype: str, timeout_s: float = 2.0, pred=lambda m: True) -> mavlink.MAVLink_message | None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() == mtype and pred(m):
                    return m
        return None

    def command(self, cmd: int, *params: float) -> int | None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        ack = self.recv("COMMAND_ACK", pred=lambda m: m.command == cmd)
        return None if ack is None else ack.result

    def drain(self) -> None:
        self.sock.setblocking(False)
        try:
            while True:
                self.sock.recv(65536)
        except BlockingIOError:
            pass
        finally:
            self.sock.settimeout(0.2)

    def close(self) -> None:
        self.sock.close()


@pytest.mark.timeout(60)
def test_garbage_and_bad_commands_are_ignored_or_nacked(make_launcher, caplog) -> None:
    launcher = make_launcher(1)
    gcs = RawGcs(launcher)
    try:
        assert gcs.recv("HEARTBEAT") is not None
        rng = np.random.default_rng(1234)
        for n in (1, 7, 64, 280, 2000):  # random bytes of every size, some with a MAVLink magic
            gcs.send_raw(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
            gcs.send_raw(b"\xfd" + rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        good = mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs.mav)
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        gcs.send_raw(bytes(bad_crc))  # would arm if the CRC were not checked
        truncated = good[: len(good) // 2]
        gcs.send_raw(truncated)
        # A syntactically valid MAVLink 2 frame of a message id nobody defines (crc_extra unknown).
        unknown = bytearray(good)
        unknown[7:10] = (0xABCDE).to_bytes(3, "little")
        gcs.send_raw(bytes(unknown))
        # Out-of-range and unknown commands get a NACK, not silence and not a crash.
        assert gcs.command(31337) == mavlink.MAV_RESULT_UNSUPPORTED
        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 5.0) == mavlink.MAV_RESULT_DENIED
        assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 99, 0) == mavlink.MAV_RESULT_UNSUPPORTED
        assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 0, 4, 3) == mavlink.MAV_RESULT_UNSUPPORTED
        assert gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1000) == mavlink.MAV_RESULT_FAILED
        assert gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, -5) == mavlink.MAV_RESULT_DENIED
        assert gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 4242) == mavlink.MAV_RESULT_DENIED
        assert gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), -100.0) == mavlink.MAV_RESULT_DENIED
        # NaN/inf everywhere in a setpoint and in a parameter must not poison the state.
        gcs.send(mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, 1, 0, math.nan, math.nan, math.nan, math.inf, math.nan, 0, 0, 0, 0, 0, 0))
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", math.nan, 9))
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, 9))
        gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"", 10_000))
        # Commands addressed to another system are not ours to answer.
        gcs.send(mavlink.MAVLink_command_long_message(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        time.sleep(0.3)
        state = launcher.state(1)
        assert not state["armed"] and state["mode"] == "HOLD"
        assert state["rx"]["rx_bad"] >= 3
        assert launcher._thread is not None and launcher._thread.is_alive()
        assert launcher.cores[0].p("COM_OF_LOSS_T") == 1.0
        assert any("bad MAVLink" in r.message or "unknown" in r.message for r in caplog.records)
        # The drop_commands fault swallows commands whole: no ACK, no effect.
        launcher.set_fault(1, "drop_commands")
        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) is None
        assert not launcher.state(1)["armed"]
        launcher.set_fault(1, "drop_commands", on=False)
        # Still fully functional for a proper client afterwards.
        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == mavlink.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()


@pytest.mark.timeout(60)
def test_parameter_protocol(make_launcher) -> None:
    launcher = make_launcher(1)
    gcs = RawGcs(launcher)
    try:
        gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1))
        pv = gcs.recv("PARAM_VALUE", pred=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert pv is not None and pv.param_value == pytest.approx(2.5) and pv.param_type == 9
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.5, 9))
        pv = gcs.recv("PARAM_VALUE", pred=lambda m: m.param_id == "COM_OF_LOSS_T")
        assert pv is not None and pv.param_value == pytest.approx(0.5)
        assert launcher.cores[0].p("COM_OF_LOSS_T") == 0.5
        gcs.send(mavlink.MAVLink_param_request_list_message(1, 1))
        names = set()
        while (m := gcs.recv("PARAM_VALUE", timeout_s=0.5)) is not None:
            names.add(m.param_id)
        assert {"COM_DISARM_LAND", "MPC_LAND_SPEED", "NAV_DLL_ACT"} <= names
    finally:
        gcs.close()


@pytest.mark.timeout(90)
@pytest.mark.asyncio
async def test_fault_hooks_python_api(make_launcher) -> None:
    launcher = make_launcher(2)
    async with mavsdk_vehicle(launcher.urls[0]) as drone:
        tel, action = TelemetryAsync(drone), ActionAsync(drone)
        await wait_healthy(tel)
        await takeoff(action, tel, 3.0)

        launcher.set_fault(1, "freeze_telemetry")
        launcher.set_wind(WindParams(mean_mps=3.0, max_mps=3.0, direction_deg=90.0))  # pushes east
        await asyncio.sleep(1.5)
        a = await latest(tel.subscribe_position_velocity_ned())
        await asyncio.sleep(0.5)
        b = await latest(tel.subscribe_position_velocity_ned())
        assert a.position.east_m == b.position.east_m  # frozen: same stale values keep coming
        launcher.set_fault(1, "freeze_telemetry", on=False)
        launcher.set_wind(WindParams(mean_mps=0.0, max_mps=0.0))

        launcher.set_fault(1, "drop_telemetry")
        await asyncio.sleep(0.3)
        assert await count_for(tel.subscribe_position_velocity_ned(), 1.0) == 0
        launcher.set_fault(1, "drop_telemetry", on=False)
        assert await count_for(tel.subscribe_position_velocity_ned(), 1.0) > 10

        launcher.set_fault(1, "nan_position")
        pv = await first(tel.subscribe_position_velocity_ned(), lambda p: math.isnan(p.position.north_m), 3.0)
        assert math.isnan(pv.position.down_m)
        await first(tel.subscribe_health(), lambda h: not h.is_global_position_ok, 3.0)
        launcher.set_fault(1, "nan_position", on=False)
        await first(tel.subscribe_health(), lambda h: h.is_global_position_ok, 3.0)

        launcher.set_fault(1, "sever")
        for _ in range(60):  # MAVSDK declares the link lost after its heartbeat timeout (~3 s)
            await asyncio.sleep(0.1)
            if not await drone.is_connected():
                break
        assert not await drone.is_connected()
        assert launcher.state(1)["armed"]  # the vehicle itself keeps flying its mode
        launcher.set_fault(1, "sever", on=False)
        await first(tel.subscribe_armed(), lambda a: a, 5.0)

        launcher.set_fault(1, "drop_commands")
        launcher.set_fault(1, "drop_commands", on=False)  # (a dropped command would hang destroy())
        await action.land()
        launcher.kill(2)
        await asyncio.sleep(0.5)
        assert launcher.state(2)["faults"]["killed"]
        await first(tel.subscribe_armed(), lambda a: not a, 30.0)
    with pytest.raises(ValueError):
        launcher.set_fault(1, "no_such_fault")


@pytest.mark.timeout(60)
def test_cli_process_control_channel_and_sigint() -> None:
    base = free_port_block(2)
    ctrl = free_port_block(1)
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "--count", "2", "--base-port", str(base),
                             "--control-port", str(ctrl)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        lines = [proc.stdout.readline() for _ in range(3)]  # type: ignore[union-attr]
        assert f"udpin://0.0.0.0:{base}" in lines[0] and f"udpin://0.0.0.0:{base + 1}" in lines[1], lines
        with ControlClient(ctrl) as c:
            st = c.request(cmd="status")
            assert st["ok"] and [v["sysid"] for v in st["vehicles"]] == [1, 2]
            assert c.request(cmd="fault", vehicle=2, fault="drop_telemetry", on=True)["ok"]
            assert c.request(cmd="status")["vehicles"][1]["faults"]["drop_telemetry"]
            assert c.request(cmd="wind", mean_mps=2.0, direction_deg=45)["ok"]
            assert c.request(cmd="gust", peak_mps=3.0, duration_s=1.0)["ok"]
            assert c.request(cmd="param", vehicle=1, name="COM_OF_LOSS_T", value=0.5)["ok"]
            assert c.request(cmd="kill", vehicle=2)["ok"]
            bad = c.request(cmd="fault", vehicle=9, fault="sever")
            assert not bad["ok"] and "9" in bad["error"]
            c.sock.sendto(b"{not json", c.addr)
            assert not json.loads(c.sock.recvfrom(65536)[0])["ok"]
            assert c.request(cmd="status")["ok"]  # still alive
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == 0, out
        assert "stopped" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.timeout(30)
def test_sigterm_stops_cleanly() -> None:
    base = free_port_block(3)
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "--count", "3", "--base-port", str(base)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert "udpin" in proc.stdout.readline()  # type: ignore[union-attr]
        time.sleep(0.5)
        proc.terminate()
        out, _ = proc.communicate(timeout=10)
        assert proc.returncode == 0, out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_streams_of_one_rate_go_out_in_the_same_physics_step() -> None:
    """Rates requested at different instants still share one grid (anchored at the vehicle's phase): an agent's
    position and velocity samples are then from the same instant, as PX4's (one estimator output).
    Anchored at the request, MAVSDK's two back-to-back requests split them by a physics step."""
    launcher = Launcher([VehicleSpec(1, (0.0, 0.0, 0.0))], base_port=free_port_block(1), physics_hz=200.0)
    try:
        gcs = RawGcs(launcher)
        gcs.sock.settimeout(0.0)
        link = launcher.links[0]
        gpi, lpn = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
        steps: dict[str, list[int]] = {"GLOBAL_POSITION_INT": [], "LOCAL_POSITION_NED": []}

        def request(mid: int) -> None:
            msg = gcs.mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 20_000, 0, 0, 0, 0, 0)
            link.on_datagram(msg.pack(gcs.mav))

        def collect(step: int) -> None:
            while True:
                try:
                    data = gcs.sock.recv(65536)
                except (BlockingIOError, TimeoutError):
                    return
                for m in gcs.rx.parse_buffer(data) or []:
                    if m.get_type() in steps:
                        steps[m.get_type()].append(step)

        launcher.advance(0.0137)          # off every grid point
        request(gpi)
        launcher.advance(0.005)           # the second request one physics step later
        request(lpn)
        for k in range(40):
            launcher.advance(launcher.dt)
            collect(k)
        assert len(steps["GLOBAL_POSITION_INT"]) >= 9
        assert steps["GLOBAL_POSITION_INT"][-8:] == steps["LOCAL_POSITION_NED"][-8:]
        assert np.all(np.diff(steps["GLOBAL_POSITION_INT"][-8:]) == 4)  # 50 Hz: every 4th 200 Hz step
    finally:
        launcher.close()


def test_stream_phase_offsets_are_per_vehicle_whole_steps_and_deterministic() -> None:
    dt = 0.005
    assert stream_phase_offsets("aligned", 3, dt, 7) == [0.0, 0.0, 0.0]
    a = stream_phase_offsets("random", 8, dt, 7)
    assert a == stream_phase_offsets("random", 8, dt, 7)           # a seed gives one draw
    assert a != stream_phase_offsets("random", 8, dt, 8)
    assert all(0.0 <= x < 1.0 and abs(x / dt - round(x / dt)) < 1e-9 for x in a)
    assert len({round(x / dt) % 4 for x in a}) > 1                  # not all in one 50 Hz slot
    assert stream_phase_offsets([0.0, 0.0121], 2, dt, 0) == [0.0, 0.010]
    for bad in ("staggered", [0.0], [0.0, -0.005], [0.0, math.nan]):
        with pytest.raises(ValueError, match="stream_phases"):
            stream_phase_offsets(bad, 2, dt, 0)


def test_sitl_command_refuses_an_unknown_stream_phases_mode(capsys: pytest.CaptureFixture[str]) -> None:
    from sitl.cli import sitl_command

    assert sitl_command(1, free_port_block(1), None, 1, 200.0, None, stream_phases="staggered") == 2
    assert "stream_phases must be one of random, aligned" in capsys.readouterr().err


def test_each_vehicle_samples_on_its_own_phase() -> None:
    """Two vehicles, telemetry phases 0 and 10 ms: each sends its 50 Hz position in every 4th
    physics step, two steps apart, as two autopilots with unrelated clocks do; "aligned" puts
    both in the same step (one physics thread steps every stub vehicle)."""
    for phases, gap in (([0.0, 0.010], 2), ("aligned", 0)):
        base = free_port_block(2)
        launcher = Launcher([VehicleSpec(1, (0.0, 0.0, 0.0)), VehicleSpec(2, (0.0, 3.0, 0.0))], base_port=base,
                            physics_hz=200.0, stream_phases=phases)
        try:
            gcss = [RawGcs(launcher, sysid) for sysid in (1, 2)]
            steps: list[list[int]] = [[], []]
            for g, link in zip(gcss, launcher.links, strict=True):
                g.sock.settimeout(0.0)
                msg = g.mav.command_long_encode(link.sysid, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20_000, 0, 0, 0, 0, 0)
                link.on_datagram(msg.pack(g.mav))
            for k in range(40):
                launcher.advance(launcher.dt)
                for g, got in zip(gcss, steps, strict=True):
                    while True:
                        try:
                            data = g.sock.recv(65536)
                        except (BlockingIOError, TimeoutError):
                            break
                        got += [k for m in g.rx.parse_buffer(data) or [] if m.get_type() == "GLOBAL_POSITION_INT"]
            assert all(len(got) >= 9 and np.all(np.diff(got[-8:]) == 4) for got in steps), steps
            assert (steps[1][-1] - steps[0][-1]) % 4 == gap, (phases, steps)
        finally:
            launcher.close()
            for g in gcss:
                g.sock.close()


def test_truth_frames_hold_the_state_of_the_step_they_are_stamped_with() -> None:
    """The demo's formation error compares each true state with the leader at the instant the state
    is of. A truth frame is stamped anchor + steps x dt and must hold exactly that step's positions,
    also while the loop thread keeps stepping (read here from another thread during a climb)."""
    launcher = Launcher([VehicleSpec(1, (0.0, 0.0, 0.0))], base_port=free_port_block(1), physics_hz=200.0,
                        record=True)
    latest = LatestTruth()
    launcher.add_observer(latest)
    launcher.advance(launcher.dt)
    assert latest.frame is not None and latest.frame.t is None  # not paced in real time: no instant to stamp
    launcher.start()
    try:
        core = launcher.cores[0]

        def cmd(c: int, *p: float) -> int:
            p7 = (*p, *([math.nan] * (7 - len(p))))
            return core.command(launcher.sim_time, c, p7, tuple(launcher.plant.position[0].tolist()))

        assert launcher._call(lambda: cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)) == mavlink.MAV_RESULT_ACCEPTED
        assert launcher._call(lambda: cmd(mavlink.MAV_CMD_NAV_TAKEOFF)) == mavlink.MAV_RESULT_ACCEPTED
        climbing = time.monotonic() + 8.0  # PX4's spool-up and thrust ramp: liftoff ~4 s after arming
        while launcher.state(1)["velocity_ned"][2] > -0.3 and time.monotonic() < climbing:
            time.sleep(0.05)
        snaps = []
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            f = latest.frame
            assert f is not None and f.t is not None
            snaps.append((f.t, f.sim_t, f.position[0], time.monotonic()))
            time.sleep(0.0007)
    finally:
        launcher.stop()
    by_step = {step + 1: pos[0].copy() for step, _, pos, _ in launcher.trace}  # state after step = at steps
    anchor = snaps[0][0] - snaps[0][1]
    assert all(abs(at - sim_t - anchor) < 1e-6 for at, sim_t, _, _ in snaps)  # every stamp anchor + steps x dt
    zs = []
    for at, sim_t, p, read_t in snaps:
        steps = sim_t / launcher.dt
        assert abs(steps - round(steps)) < 1e-6          # on the step grid
        assert at <= read_t + 1e-9                        # a state is never stamped later than its read
        np.testing.assert_array_equal(p, by_step[round(steps)] + launcher.offsets[0])
        zs.append(p[2])
    assert zs[-1] < zs[0] - 0.05  # it was climbing: the snapshots saw different states


@pytest.mark.timeout(60)
def test_px4_own_mode_changes_gps_jump_battery_and_offboard_refusal_hooks(make_launcher) -> None:
    """The hooks of the issue-17 chaos rows, seen on the wire as MAVSDK would see them."""
    launcher = make_launcher(1)
    gcs = RawGcs(launcher)

    def heartbeat_mode() -> FlightMode | None:
        hb = gcs.recv("HEARTBEAT", pred=lambda m: m.get_srcSystem() == 1)
        assert hb is not None
        return FlightMode.from_main_sub((hb.custom_mode >> 16) & 0xFF, hb.custom_mode >> 24)

    def offboard_sp() -> None:
        gcs.send(mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))

    try:
        true_n = launcher.state(1)["local_ned"][0]
        launcher.set_fault(1, "gps_jump")
        lp = gcs.recv("LOCAL_POSITION_NED", pred=lambda m: m.x > true_n + 20)
        assert lp is not None and abs(lp.x - true_n - GPS_JUMP_M) < 0.1
        assert abs(launcher.state(1)["local_ned"][0] - true_n) < 0.1  # the truth did not move
        launcher.set_fault(1, "gps_jump", on=False)
        assert gcs.recv("LOCAL_POSITION_NED", pred=lambda m: abs(m.x - true_n) < 0.1) is not None

        launcher.set_battery(1, 10.0)
        st = gcs.recv("SYS_STATUS", pred=lambda m: m.battery_remaining <= 10)
        assert st is not None and st.voltage_battery < 15200
        with pytest.raises(ValueError):
            launcher.set_battery(1, 120.0)

        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == mavlink.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 20
        while launcher.state(1)["mode"] != "HOLD" and time.monotonic() < end:
            time.sleep(0.2)
        gcs.drain()  # what queued up during the climb
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        launcher.set_fault(1, "refuse_offboard")
        offboard_sp()
        assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, base, 6, 0) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        launcher.set_fault(1, "refuse_offboard", on=False)
        offboard_sp()
        assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, base, 6, 0) == mavlink.MAV_RESULT_ACCEPTED

        launcher.pilot_takeover(1)  # from OFFBOARD, as the RC switch does it
        assert launcher.state(1)["mode"] == "POSCTL"
        assert any(heartbeat_mode() is FlightMode.POSCTL for _ in range(3))
        launcher.px4_return(1)
        assert launcher.state(1)["mode"] == "RTL" and launcher.state(1)["failsafe"]
        assert any(heartbeat_mode() is FlightMode.RTL for _ in range(3))
    finally:
        gcs.close()
