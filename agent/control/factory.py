"""Build a formation law by name: `ddsmc`, `baseline` or `mfac` (DDSMC with the standard estimator)."""

from __future__ import annotations

from typing import Any

from agent.control.baseline import BaselineGains, ConsensusPD
from agent.control.ddsmc import DDSMC, DDSMCGains
from agent.control.law import CommandLimits, FormationLaw

CONTROLLER_TYPES = ("ddsmc", "baseline", "mfac")


def make_law(kind: str, gains: dict[str, Any] | None, m: int, dt: float,
             limits: CommandLimits | None = None) -> FormationLaw:
    """A fresh law for m drones at sample period dt; unknown kinds or gain names raise ValueError."""
    if kind == "ddsmc":
        return DDSMC(DDSMCGains.from_mapping(gains), m, dt, limits)
    if kind == "mfac":
        g = dict(gains or {})
        g.setdefault("estimator", "mfac")
        if g["estimator"] != "mfac":
            raise ValueError("controller type mfac uses estimator: mfac")
        law = DDSMC(DDSMCGains.from_mapping(g), m, dt, limits)
        law.name = "mfac"
        return law
    if kind == "baseline":
        return ConsensusPD(BaselineGains.from_mapping(gains), m, dt, limits)
    raise ValueError(f"unknown controller type {kind!r}; choose one of {CONTROLLER_TYPES}")
