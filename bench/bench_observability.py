"""Observability benchmark: what the flight log costs the control thread, and what the dashboard costs.

  log overhead / tick   FlightLog.put of the tick's record (the control thread's whole share of the
                        log: the record exists for every consumer anyway), median and p99 (µs); goal <= 50 µs
  record size           one tick record as a log line (bytes; x 50 Hz = the log's disk rate)
  loop jitter p99       a real-time 50 Hz loop ticking a stepped 5-drone swarm in formation, tick start −
                        deadline, without and with drone 2's flight log (.rrd on) (ms)
  writer CPU            the flight log's CPU share during that 50 Hz run, minus the bare loop's (% of a core)
  dashboard CPU         `run_dashboard --save` in its own process, 9 drones at 50 Hz (+ 10 Hz diag) on
                        Zenoh loopback: utime + stime / wall (% of one core)
  publish -> stream     a state's sender wall stamp -> the dashboard's flush that hands it to the viewer
                        stream, p50 / p99 (ms): the dashboard's share of "drone publish -> drawn"
  publisher jitter p99  the 9-drone publisher's 50 Hz loop, dashboard absent vs running (ms): a
                        subscriber must not slow the senders down
Prints a table and merges the figures into bench/results.json under the key "observability".

    .venv/bin/python -m bench.bench_observability [--seconds 10]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from agent.io.log_format import to_line
from bench.common import ROOT, cpu_seconds, free_port, print_table, update_results
from tests.observability.flights import in_formation, open_log

DT = 0.02
DRONE = 2


def control_loop(seconds: float, tmp: Path | None) -> dict[str, float]:
    """A real-time 50 Hz loop over a stepped swarm in formation, bare or with drone 2's flight log (.rrd on,
    writer thread running as in flight). The log's cost on the control thread is FlightLog.put."""
    swarm = in_formation()
    lg = None if tmp is None else open_log(tmp / "paced", swarm.cores[DRONE], "bench")
    late, put = [], []
    pc = time.perf_counter
    cpu0, t0 = time.process_time(), time.monotonic()
    k = 0
    while (now := time.monotonic()) - t0 < seconds:
        late.append(now - (t0 + k * DT))
        swarm.step()
        if lg is not None:
            a = pc()
            lg.put(swarm.outputs[DRONE])
            put.append(pc() - a)
        k += 1
        time.sleep(max(0.0, t0 + k * DT - time.monotonic()))
    if lg is not None:
        lg.close()
    cpu = (time.process_time() - cpu0) / (time.monotonic() - t0)
    r = {"jitter_p99_ms": float(np.percentile(late, 99) * 1e3), "cpu_pct": 100 * cpu, "ticks": k,
         "record_bytes": len(to_line(swarm.outputs[DRONE])) + 1}
    if put:
        o = np.array(put) * 1e6
        r.update(log_overhead_us_median=float(np.median(o)), log_overhead_us_p99=float(np.percentile(o, 99)),
                 log_overhead_us_max=float(o.max()), dropped=lg.dropped if lg else 0)
    return r


def warm_overhead(ticks: int, tmp: Path) -> dict[str, float]:
    """The same per-tick cost in a tight loop (caches and clocks warm, writer thread running): the cost
    of the code itself, without the idle-wakeup slowdown that a 50 Hz loop sees on a VM."""
    swarm = in_formation()
    lg = open_log(tmp / "warm", swarm.cores[DRONE], "bench", queue_size=100_000)
    put = []
    pc = time.perf_counter
    for _ in range(ticks):
        swarm.step()
        a = pc()
        lg.put(swarm.outputs[DRONE])
        put.append(pc() - a)
    lg.close()
    o = np.array(put) * 1e6
    return {"log_overhead_us_median_warm": float(np.median(o)), "log_overhead_us_p99_warm": float(np.percentile(o, 99))}


DASH = """
import sys, threading
from agent.observability.dashboard import DashboardOptions, run_dashboard
opts = DashboardOptions(swarm="bench", flight_id="bench", connect=[sys.argv[1]], save=sys.argv[2],
                        duration_s=float(sys.argv[3]))
d = run_dashboard(opts, on_ready=lambda d: print("ready", flush=True))
lat = sorted(d.stream_latency_s) or [float("nan")]
print(d.received, d.dropped, d.malformed, lat[len(lat) // 2], lat[min(len(lat) - 1, int(0.99 * len(lat)))],
      flush=True)
"""


def publisher_jitter(session: object, seconds: float) -> tuple[float, int]:
    from agent.observability.synthetic import publish_swarm

    ends: list[float] = []
    t0 = time.monotonic()
    sent = publish_swarm(session, "bench", 9, seconds, on_tick=lambda k: ends.append(time.monotonic()))
    # End of tick k vs its deadline t0 + k*dt: start lateness + time spent publishing.
    busy = [e - (t0 + k * DT) for k, e in enumerate(ends)]
    return float(np.percentile(busy, 99) * 1e3), sent


def dashboard_cpu(seconds: float, tmp: Path) -> dict[str, float]:
    import zenoh

    from agent.config import ZenohSpec
    from agent.io.zenoh_bus import zenoh_config

    port = free_port()
    pub = zenoh.open(zenoh_config(ZenohSpec(listen=[f"tcp/127.0.0.1:{port}"])))
    try:
        time.sleep(0.5)
        j_absent, _ = publisher_jitter(pub, min(5.0, seconds))
        p = subprocess.Popen([sys.executable, "-c", DASH, f"tcp/127.0.0.1:{port}", str(tmp / "dash.rrd"),
                              str(seconds + 3.0)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
        assert p.stdout is not None
        assert p.stdout.readline().strip() == "ready"
        time.sleep(0.8)
        pid = p.pid
        c0, w0 = cpu_seconds(pid), time.monotonic()
        j_present, sent = publisher_jitter(pub, seconds)
        c1, w1 = cpu_seconds(pid), time.monotonic()
        fields = p.stdout.readline().split()
        received, dropped, malformed = (int(x) for x in fields[:3])
        lat50, lat99 = (1e3 * float(x) for x in fields[3:5])
        p.wait(30)
    finally:
        pub.close()
    return {"dashboard_cpu_pct": 100 * (c1 - c0) / (w1 - w0), "dashboard_received": received,
            "dashboard_dropped": dropped, "dashboard_malformed": malformed,
            "dashboard_publish_to_stream_ms_p50": lat50, "dashboard_publish_to_stream_ms_p99": lat99,
            "messages_sent": sent * (1 + 9 + 9 / 5),
            "publisher_jitter_p99_ms_absent": j_absent, "publisher_jitter_p99_ms_present": j_present}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-obs-"))
    warm = warm_overhead(2000, tmp)
    bare = control_loop(a.seconds, None)
    ov = logged = control_loop(a.seconds, tmp)
    dash = dashboard_cpu(a.seconds, tmp)
    figures = {**warm, "record_bytes": ov["record_bytes"], "log_overhead_us_median": ov["log_overhead_us_median"],
               "log_overhead_us_p99": ov["log_overhead_us_p99"], "log_overhead_us_max": ov["log_overhead_us_max"],
               "log_dropped": ov["dropped"], "loop_jitter_p99_ms_bare": bare["jitter_p99_ms"],
               "loop_jitter_p99_ms_logged": logged["jitter_p99_ms"],
               "writer_cpu_pct": logged["cpu_pct"] - bare["cpu_pct"], **dash,
               "drones": 9, "rate_hz": 50, "cpus": os.cpu_count()}
    update_results("observability", figures)
    ok = warm["log_overhead_us_median_warm"] <= 50
    paced_ok = figures["log_overhead_us_median"] <= 50
    print_table("observability", [
        ("log overhead / tick, warm (median)", f"{warm['log_overhead_us_median_warm']:.1f} µs", "<= 50 µs",
         "yes" if ok else "NO"),
        ("log overhead / tick, warm (p99)", f"{warm['log_overhead_us_p99_warm']:.1f} µs", "-", "-"),
        ("log overhead / tick, 50 Hz (median)", f"{ov['log_overhead_us_median']:.1f} µs", "<= 50 µs",
         "yes" if paced_ok else "NO"),
        ("log overhead / tick, 50 Hz (p99)", f"{ov['log_overhead_us_p99']:.1f} µs", "-", "-"),
        ("log overhead / tick, 50 Hz (max)", f"{ov['log_overhead_us_max']:.1f} µs", "-", "-"),
        ("tick record as a log line", f"{ov['record_bytes']} B", "-", "-"),
        ("50 Hz loop jitter p99 bare / logged", f"{bare['jitter_p99_ms']:.2f} / {logged['jitter_p99_ms']:.2f} ms",
         "-", "-"),
        ("flight log CPU (control + writer thread)", f"{figures['writer_cpu_pct']:.1f} %", "-", "-"),
        ("dashboard CPU, 9 drones @ 50 Hz", f"{dash['dashboard_cpu_pct']:.1f} %", "-", "-"),
        ("dashboard publish -> viewer stream p50 / p99",
         f"{dash['dashboard_publish_to_stream_ms_p50']:.0f} / {dash['dashboard_publish_to_stream_ms_p99']:.0f} ms",
         "<= 500 ms p99 end to end", "-"),
        ("dashboard samples received / dropped", f"{dash['dashboard_received']} / {dash['dashboard_dropped']}",
         "0 dropped", "yes" if dash["dashboard_dropped"] == 0 else "NO"),
        ("publisher tick p99 absent / present",
         f"{dash['publisher_jitter_p99_ms_absent']:.2f} / {dash['publisher_jitter_p99_ms_present']:.2f} ms", "-", "-"),
    ])
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
