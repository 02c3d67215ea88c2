"""`make bench`: run every bench.bench_* module in turn (each prints its table and updates results.json)."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    only = sys.argv[1:]
    failed: list[str] = []
    for script in sorted(HERE.glob("bench_*.py")):
        if only and script.stem.removeprefix("bench_") not in only:
            continue
        print(f"== {script.name}", flush=True)
        try:
            runpy.run_module(f"bench.{script.stem}", run_name="__main__", alter_sys=True)
        except SystemExit as exc:  # a bench's own exit code must not end the others
            if exc.code not in (0, None):
                failed.append(script.name)
    print(f"\nresults: {HERE / 'results.json'}" + (f"; failed: {failed}" if failed else ""))
    sys.exit(1 if failed else 0)
