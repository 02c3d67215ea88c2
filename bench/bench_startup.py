"""Agent start-up to READY=1 and resident memory. Prints a table, writes results.json["startup"].

A real `ddsmc agent` process (the systemd ExecStart) against one SITL vehicle, with a fake
NOTIFY_SOCKET: start-up is process spawn -> READY=1 (MAVSDK connected, Zenoh up, config valid);
memory is the agent's VmRSS after 5 s of running (the vehicle already up, so connect is ~0.4 s).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from bench.common import ROOT, free_port, print_table, rss_mb, update_results


def one_run(tmp: Path) -> tuple[float, float]:
    port = free_port(socket.SOCK_DGRAM)
    cfg = {"swarm": "startup", "drone_id": 1, "mavlink": {"url": f"udpin://0.0.0.0:{port}"},
           "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"]},
           "formation": {"drones": [{"id": 1, "offset_m": [0, 0, 0], "sees_leader": True}]}}
    cfg_path = tmp / "drone-1.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    sock_path = tmp / f"notify-{port}.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(sock_path))
    sitl = subprocess.Popen([sys.executable, "-m", "sitl", "--count", "1", "--base-port", str(port)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.5)
    env = {**os.environ, "NOTIFY_SOCKET": str(sock_path)}
    t0 = time.monotonic()
    agent = subprocess.Popen([str(Path(sys.executable).parent / "ddsmc"), "agent", "--config", str(cfg_path)],
                             cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ready = float("nan")
    try:
        sock.settimeout(20)
        while True:
            msg = sock.recv(4096).decode()
            if "READY=1" in msg:
                ready = time.monotonic() - t0
                break
        time.sleep(5.0)
        mem = rss_mb(agent.pid)
    finally:
        agent.send_signal(signal.SIGTERM)
        try:
            agent.wait(15)
        except subprocess.TimeoutExpired:
            agent.kill()
        sitl.send_signal(signal.SIGINT)
        sitl.wait(15)
        sock.close()
    return ready, mem


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        runs = [one_run(Path(d)) for _ in range(3)]
    ready = sorted(r for r, _ in runs)
    mem = max(m for _, m in runs)
    rows = [("start-up to READY=1, median of 3 (s)", f"{ready[1]:.2f}", "<= 3", "yes" if ready[1] <= 3 else "no"),
            ("start-up to READY=1, worst (s)", f"{ready[-1]:.2f}", "", ""),
            ("agent resident memory (MB)", f"{mem:.0f}", "<= 150", "yes" if mem <= 150 else "no")]
    print_table("Agent start-up and memory", rows)
    update_results("startup", {"ready_s_median": ready[1], "ready_s_worst": ready[-1], "rss_mb_max": mem})


if __name__ == "__main__":
    main()
