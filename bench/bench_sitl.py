"""Benchmark of the MAVLink SITL stub: launcher CPU per vehicle, setpoint-to-effect latency,
MAVSDK connect time. Prints a table and merges its figures into bench/results.json["sitl"].

    .venv/bin/python -m bench.bench_sitl [--count 9] [--window 10]

CPU: the launcher runs as its own process (`python -m sitl`, exactly as `ddsmc sitl`), with
200 Hz physics and LOCAL_POSITION_NED / GLOBAL_POSITION_INT / ATTITUDE_QUATERNION at 50 Hz per
vehicle, every vehicle hovering in offboard with a 50 Hz velocity setpoint stream from one MAVSDK
instance per vehicle (in this process; MAVSDK's own cost is not counted). CPU share is
(utime + stime) of the launcher process over the window, from /proc/PID/stat. Goal: 9 vehicles
<= 25 % of one core.

Latency (in-process launcher, so both ends share one clock):
* link: MAVSDK set_velocity_ned() call -> the vehicle core holding the new setpoint;
* effect: the call -> first LOCAL_POSITION_NED (50 Hz) showing >= 0.1 m/s of a 1 m/s step
  (includes the plant's 20 ms actuation latency, its dynamics and the telemetry period).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import statistics
import subprocess
import sys
import time
from typing import Any

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from bench.common import RESULTS, ROOT, cpu_seconds, print_table, update_results
from sitl.launcher import Launcher, line_specs
from sitl.ports import free_port_block


def free_base(n: int) -> int:
    return free_port_block(n, 31000, 60000, udp=True)


async def connect(url: str) -> tuple[Mavsdk, Any, float, float]:
    t0 = time.perf_counter()
    d = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await d.add_any_connection(url)
    system = await d.first_autopilot(timeout_s=15)
    if system is None:
        d.destroy()
        raise TimeoutError(url)
    t_conn = time.perf_counter() - t0
    tel = TelemetryAsync(system)
    async for h in tel.subscribe_health():
        if h.is_global_position_ok and h.is_local_position_ok and h.is_home_position_ok and h.is_armable:
            break
    return d, system, t_conn, time.perf_counter() - t0


async def cpu_bench(count: int, window_s: float, physics_hz: float) -> dict[str, Any]:
    base = free_base(count)
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "--count", str(count), "--base-port", str(base),
                             "--physics-hz", str(physics_hz), "--log-level", "WARNING"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    conns: list[tuple[Mavsdk, Any, float, float]] = []
    assert proc.stdout is not None  # stdout=PIPE
    try:
        for _ in range(count):
            proc.stdout.readline()
        await asyncio.sleep(0.5)
        c0, w0 = cpu_seconds(proc.pid), time.perf_counter()
        await asyncio.sleep(3.0)
        idle = (cpu_seconds(proc.pid) - c0) / (time.perf_counter() - w0)

        conns = list(await asyncio.gather(*(connect(f"udpin://0.0.0.0:{base + i}") for i in range(count))))

        async def fly(system: Any) -> None:
            tel, action = TelemetryAsync(system), ActionAsync(system)
            await tel.set_rate_position_velocity_ned(50.0)
            await tel.set_rate_position(50.0)
            await tel.set_rate_attitude_quaternion(50.0)
            await action.set_takeoff_altitude(3.0)
            await action.arm()
            await action.takeoff()
            async for p in tel.subscribe_position():
                if p.relative_altitude_m > 2.7:
                    break
            ob = OffboardAsync(system)
            await ob.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await ob.start()

        await asyncio.gather(*(fly(s) for _, s, _, _ in conns))
        offboards = [OffboardAsync(s) for _, s, _, _ in conns]
        stop = asyncio.Event()

        async def stream() -> None:  # what 9 agents at 50 Hz send
            k = 0
            while not stop.is_set():
                v = 0.2 if (k // 50) % 2 else -0.2
                for ob in offboards:
                    await ob.set_velocity_ned(VelocityNedYaw(v, 0.0, 0.0, 0.0))
                k += 1
                await asyncio.sleep(0.02)

        task = asyncio.create_task(stream())
        await asyncio.sleep(1.0)
        c0, w0 = cpu_seconds(proc.pid), time.perf_counter()
        await asyncio.sleep(window_s)
        flying = (cpu_seconds(proc.pid) - c0) / (time.perf_counter() - w0)
        stop.set()
        await task
        return {"vehicles": count, "physics_hz": physics_hz, "telemetry_hz": 50.0, "setpoint_hz": 50.0,
                "cpu_idle_core_fraction": round(idle, 4), "cpu_flying_core_fraction": round(flying, 4),
                "cpu_per_vehicle_core_fraction": round(flying / count, 4),
                "connect_s_median": round(statistics.median(c[2] for c in conns), 3),
                "connect_s_max": round(max(c[2] for c in conns), 3),
                "healthy_s_median": round(statistics.median(c[3] for c in conns), 3)}
    finally:
        for d, *_ in conns:
            d.destroy()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


async def latency_bench(samples: int) -> dict[str, Any]:
    base = free_base(1)
    launcher = Launcher(line_specs(1), base_port=base).start()
    received: list[tuple[float, float]] = []
    core = launcher.cores[0]

    def on_sp() -> None:
        sp = core.offboard_sp
        if sp is not None and sp.velocity is not None:
            received.append((time.perf_counter(), sp.velocity[0]))

    launcher.links[0].on_setpoint = on_sp
    d, system, _, _ = await connect(launcher.urls[0])
    link_ms: list[float] = []
    effect_ms: list[float] = []
    try:
        tel, action, ob = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        await tel.set_rate_position_velocity_ned(50.0)
        await action.set_takeoff_altitude(3.0)
        await action.arm()
        await action.takeoff()
        async for p in tel.subscribe_position():
            if p.relative_altitude_m > 2.7:
                break
        await ob.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await ob.start()
        await asyncio.sleep(1.0)
        for k in range(samples):
            v = 1.0 if k % 2 == 0 else 0.0
            received.clear()
            t0 = time.perf_counter()
            await ob.set_velocity_ned(VelocityNedYaw(v, 0.0, 0.0, 0.0))
            async for pv in tel.subscribe_position_velocity_ned():
                moved = pv.velocity.north_m_s >= 0.1 if v else pv.velocity.north_m_s <= 0.9
                if moved:
                    effect_ms.append((time.perf_counter() - t0) * 1e3)
                    break
            hit = next((t for t, x in received if x == v), None)
            if hit is not None:
                link_ms.append((hit - t0) * 1e3)
            await asyncio.sleep(1.5)  # settle before the next step
        await ob.stop()
    finally:
        d.destroy()
        launcher.stop()

    def pct(xs: list[float], q: float) -> float:
        xs = sorted(xs)
        return round(xs[min(len(xs) - 1, int(q * len(xs)))], 2)

    return {"samples": samples, "link_ms_median": pct(link_ms, 0.5), "link_ms_p95": pct(link_ms, 0.95),
            "effect_ms_median": pct(effect_ms, 0.5), "effect_ms_p95": pct(effect_ms, 0.95)}


async def main_async(args: argparse.Namespace) -> dict[str, Any]:
    runs = [await cpu_bench(n, args.window, 200.0) for n in sorted({1, args.count})]
    lat = await latency_bench(args.samples)
    return {"cpu": runs, "latency": lat, "goal": "9 vehicles <= 0.25 of one core",
            "goal_met": any(r["vehicles"] == 9 and r["cpu_flying_core_fraction"] <= 0.25 for r in runs),
            "host_cpus": os.cpu_count()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=9)
    ap.add_argument("--window", type=float, default=10.0, help="CPU measurement window, s")
    ap.add_argument("--samples", type=int, default=10, help="latency steps")
    args = ap.parse_args()
    figures = asyncio.run(main_async(args))
    rows: list[tuple[str, str, str, str]] = []
    for r in figures["cpu"]:
        n = r["vehicles"]
        goal = "<= 25 % core" if n == 9 else ""
        met = ("yes" if r["cpu_flying_core_fraction"] <= 0.25 else "NO") if n == 9 else ""
        rows += [
            (f"launcher CPU, {n} idle (no clients)", f"{100 * r['cpu_idle_core_fraction']:.1f} % core", "", ""),
            (f"launcher CPU, {n} flying offboard", f"{100 * r['cpu_flying_core_fraction']:.1f} % core", goal, met),
            (f"  per vehicle ({n})", f"{100 * r['cpu_per_vehicle_core_fraction']:.2f} % core", "", ""),
            (f"MAVSDK connect ({n} at once)", f"median {r['connect_s_median']:.2f} s, max {r['connect_s_max']:.2f} s",
             "", ""),
            (f"connect -> healthy ({n})", f"median {r['healthy_s_median']:.2f} s", "", ""),
        ]
    lat = figures["latency"]
    rows += [
        ("setpoint -> vehicle core", f"median {lat['link_ms_median']} ms, p95 {lat['link_ms_p95']} ms", "", ""),
        ("setpoint -> 0.1 m/s in telemetry", f"median {lat['effect_ms_median']} ms, p95 {lat['effect_ms_p95']} ms",
         "", ""),
    ]
    print_table("SITL stub (200 Hz physics, 50 Hz telemetry and setpoints)", rows)
    update_results("sitl", figures)
    print(f"merged into {RESULTS.relative_to(ROOT)} ['sitl']")


if __name__ == "__main__":
    main()
