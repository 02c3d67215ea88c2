"""Soak: 9 drones in formation for a long time (default 30 min), full stack, not in CI.

    .venv/bin/python -m bench.soak --drones 9 --minutes 30 --out out/soak     # `make soak`
    .venv/bin/python -m bench.soak --minutes 3                                 # the short version

Pass criteria (exit 1 otherwise), from each agent's --stats file, its log and /proc:
* missed control deadlines <= MAX_MISSED_RATE of all deadlines, per agent;
* memory flat: RSS growth from minute 1 (after start-up) to the end <= MAX_RSS_GROWTH_MB per agent
  (the slope is printed too, so a 30 min run can be judged against a 3 min one);
* logs complete: every agent log ends with its exit summary ("loop N ticks ...") and has no ERROR;
* every drone came up, flew, landed, exit code 0.
The runs: docs/decisions/0028.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time
from pathlib import Path
from typing import Any

from bench.common import rss_mb
from sitl.demo import DEFAULT_SCENARIO
from sitl.scenario import load_scenario, resize_scenario, with_duration
from sitl.stack import StackFlight

MAX_MISSED_RATE = 0.01
"""1 % of 50 Hz deadlines: 9 agents + the SITL + the leader share 2 cores here."""
MAX_RSS_GROWTH_MB = 8.0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drones", type=int, default=9)
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--out", default="out/soak")
    ap.add_argument("--no-log", action="store_true",
                    help="Agents without flight logs: tells the logger's memory apart.")
    a = ap.parse_args()
    out = Path(a.out)
    scn = with_duration(resize_scenario(load_scenario(DEFAULT_SCENARIO), a.drones), a.minutes * 60.0)
    mem: dict[int, list[tuple[float, float]]] = {}
    last = [0.0]

    t0 = time.monotonic()
    with StackFlight(scn, out, swarm=f"soak{int(time.time())}", stats=True, flight_log=not a.no_log) as flight:

        def on_tick(core: Any, now: float) -> None:
            if core.t0 is None or now - last[0] < 5.0:
                return
            last[0] = now
            for i, p in flight.agents.items():
                r = rss_mb(p.pid) if p.pid is not None else float("nan")
                if r == r:  # not NaN: the process is alive
                    mem.setdefault(i, []).append((now - core.t0, r))

        summary = asyncio.run(flight.fly(on_tick))
        codes = list(flight.stop_agents().values())
    rec = flight.truth
    wall = time.monotonic() - t0
    reasons: list[str] = []
    rows = []
    for i in scn.ids:
        st_path = out / f"stats-{i}.json"
        st = json.loads(st_path.read_text()) if st_path.exists() else {}
        deadlines = (st.get("ticks") or 0) + (st.get("missed") or 0)
        rate = (st.get("missed") or 0) / deadlines if deadlines else float("nan")
        m = [x for x in mem.get(i, []) if x[0] >= 60.0] or mem.get(i, [])
        growth = (m[-1][1] - m[0][1]) if len(m) >= 2 else float("nan")
        slope = growth / max(1e-9, (m[-1][0] - m[0][0]) / 60.0) if len(m) >= 2 else float("nan")
        log = (out / "logs" / f"agent-{i}.log").read_text(errors="replace")
        complete = "loop " in log.splitlines()[-1] if log.strip() else False
        errors = sum(" ERROR " in line for line in log.splitlines())
        rows.append({"drone": i, "ticks": st.get("ticks"), "missed": st.get("missed"), "missed_rate": rate,
                     "jitter_p99_ms": st.get("jitter_p99_ms"), "rss_start_mb": m[0][1] if m else None,
                     "rss_end_mb": m[-1][1] if m else None, "rss_growth_mb": growth, "rss_mb_per_min": slope,
                     "log_complete": complete, "log_errors": errors})
        if not deadlines or rate > MAX_MISSED_RATE:
            reasons.append(f"drone {i}: missed rate {rate:.4f}")
        if not growth <= MAX_RSS_GROWTH_MB:
            reasons.append(f"drone {i}: RSS grew {growth:.1f} MB")
        if not complete or errors:
            reasons.append(f"drone {i}: log incomplete or {errors} ERROR lines")
    if summary.get("t0") is None or not summary.get("landed"):
        reasons.append(f"flight: t0 {summary.get('t0')}, landed {summary.get('landed')}")
    if any(c != 0 for c in codes):
        reasons.append(f"exit codes {codes}")
    res = {"drones": a.drones, "minutes": a.minutes, "wall_s": wall, "formation_samples": len(rec.t),
           "error_last_m": rec.errors[-1] if rec.errors else None, "agents": rows, "passed": not reasons,
           "reasons": reasons,
           # Every 5 s: (formation time s, RSS MB) per drone, so a slope can be told from a level-off.
           "rss_series": {str(i): [(round(t, 1), round(r, 2)) for t, r in mem.get(i, [])] for i in scn.ids}}
    (out / "soak.json").write_text(json.dumps(res, indent=2))
    for r in rows:
        print(r)
    print("PASS" if not reasons else f"FAIL: {reasons}")
    return 0 if not reasons else 1


if __name__ == "__main__":
    raise SystemExit(main())
