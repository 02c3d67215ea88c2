"""Build a formation law by name: `ddsmc`, `baseline` or `mfac` (DDSMC with the standard estimator)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from agent.control.baseline import BaselineGains, ConsensusPD
from agent.control.ddsmc import DDSMC, DDSMCGains
from agent.control.law import CommandLimits, FormationLaw
from agent.control.mfac import standard_mfac

CONTROLLER_TYPES = ("ddsmc", "baseline", "mfac")

LawFactory = Callable[[str, dict[str, Any] | None, int, float, CommandLimits | None], FormationLaw]
"""What builds a law: `make_law`, or a research variant's builder (sitl/ablation.py)."""


def make_law(kind: str, gains: dict[str, Any] | None, m: int, dt: float,
             limits: CommandLimits | None = None) -> FormationLaw:
    """A fresh law for m drones at sample period dt; unknown kinds or gain names raise ValueError."""
    if kind == "ddsmc":
        return DDSMC(DDSMCGains.from_mapping(gains), m, dt, limits)
    if kind == "mfac":
        g = dict(gains or {})
        if g.get("estimator", "mfac") == "mfac":
            g.pop("estimator", None)  # what an older config or flight log of this law names
        return standard_mfac(g, m, dt, limits)
    if kind == "baseline":
        return ConsensusPD(BaselineGains.from_mapping(gains), m, dt, limits)
    raise ValueError(f"unknown controller type {kind!r}; choose one of {CONTROLLER_TYPES}")
