"""Shared by the bench scripts: a results.json that each script updates under its own key."""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results.json"


def update_results(key: str, figures: dict[str, Any]) -> None:
    data: dict[str, Any] = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    figures = dict(figures)
    figures["measured_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    figures["machine"] = f"{platform.machine()} {platform.python_implementation()} {platform.python_version()}"
    data[key] = figures
    RESULTS.write_text(json.dumps(data, indent=2, sort_keys=True))


def print_table(title: str, rows: list[tuple[str, str, str, str]]) -> None:
    print(f"\n{title}")
    w = [max(len(r[i]) for r in [("figure", "measured", "goal", "met"), *rows]) for i in range(4)]
    for r in [("figure", "measured", "goal", "met"), *rows]:
        print("  " + "  ".join(c.ljust(w[i]) for i, c in enumerate(r)))
