"""Plots and markdown tables for experiments (also used by replay reports).

Matplotlib runs on the Agg backend: no display needed, PNGs only.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sitl.metrics import ERROR_TIMES_S

# The paper's formation-error table (m) by gust peak (m/s), t = 2/5/10/30/50/70 s.
PAPER_TABLE: dict[int, tuple[float, ...]] = {
    7: (1.842, 0.760, 0.098, 0.089, 0.085, 0.082),
    10: (2.010, 1.136, 0.138, 0.075, 0.086, 0.088),
    13: (1.910, 1.490, 0.152, 0.078, 0.084, 0.096),
    15: (2.590, 1.785, 0.236, 0.143, 0.118, 0.125),
}


def fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float | int | np.floating):
        return f"{float(x):.{digits}f}"
    return str(x)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(fmt(c) if not isinstance(c, str) else c for c in r) + " |")
    return "\n".join(lines)


def error_row(metrics: dict[str, Any]) -> list[Any]:
    return [metrics["error_at_s"].get(str(t)) for t in ERROR_TIMES_S]


def plot_error(path: Path, t: np.ndarray, curves: dict[str, np.ndarray], title: str,
               paper: Sequence[float] | None = None, events: Sequence[float] = ()) -> None:
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for label, e in curves.items():
        ax.semilogy(t, np.maximum(e, 1e-4), label=label, lw=1.2)
    if paper is not None:
        ax.semilogy(list(ERROR_TIMES_S), paper, "ko", ms=6, label="paper (Table)")
    for ev in events:
        ax.axvline(ev, color="grey", ls=":", lw=1)
    ax.axhline(0.1, color="r", ls="--", lw=0.8, label="0.1 m")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("formation error (m)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_trajectories(path: Path, positions: np.ndarray, leader: np.ndarray, offsets: np.ndarray,
                      ids: Sequence[int], title: str) -> None:
    """Top view (east right, north up) of the true trajectories, leader and final desired slots."""
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    ax.plot(leader[:, 1], leader[:, 0], "k--", lw=1, label="leader")
    for k, i in enumerate(ids):
        ax.plot(positions[:, k, 1], positions[:, k, 0], lw=1, label=f"drone {i}")
        slot = leader[-1] + offsets[-1, k]
        ax.plot(slot[1], slot[0], "x", color="k", ms=5)
        ax.plot(positions[0, k, 1], positions[0, k, 0], "o", ms=4, color="grey")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_estimates(path: Path, t: np.ndarray, phi: np.ndarray, d_hat: np.ndarray, ids: Sequence[int],
                   title: str) -> None:
    """Φ̂ (normalised, position-row x) and d̂ (position-row x, m/s) for every drone of seed 0."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for k, i in enumerate(ids):
        a1.plot(t, phi[:, k, 0], lw=1, label=f"drone {i}")
        a2.plot(t, d_hat[:, k, 0], lw=1, label=f"drone {i}")
    a1.set_ylabel("Φ̂ / Φ0 (p, x)")
    a2.set_ylabel("d̂ (p, x) [m/s]")
    a2.set_xlabel("t (s)")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    a1.legend(fontsize=7, ncol=3)
    a1.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
