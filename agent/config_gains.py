"""Gains checked against the law's own fields before anything is built from them.

A scenario's `controller.gains` is a free mapping (each law has its own names). Every name the law
declares is checked against that field's type: a number is a finite real in [0, MAX_GAIN] (no bool,
no string), an optional number may also be null, `phi_bounds` is two such numbers with
0 < low < high. Names the law does not declare are left to the law's own `from_mapping`, which
names the valid ones (and accepts a retired mode switch at the value the law flies); config
loading builds the law once, so whatever passes here, the agent starts with.
"""

from __future__ import annotations

import math
import typing
from dataclasses import fields
from typing import Any

from agent.control.baseline import BaselineGains
from agent.control.ddsmc import DDSMCGains

MAX_GAIN = 1e4
"""Above every rate, time constant and bound any law here uses by two orders of magnitude."""

GAIN_TYPES: dict[str, type] = {"ddsmc": DDSMCGains, "mfac": DDSMCGains, "baseline": BaselineGains}


def _number_error(value: Any) -> str | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{value!r} is not a number"
    if not math.isfinite(value):
        return f"{value!r} is not finite"
    if not 0.0 <= value <= MAX_GAIN:
        return f"{value!r} outside [0, {MAX_GAIN:g}]"
    return None


def _value_error(name: str, annotation: Any, value: Any) -> str | None:
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            return f"{value!r} is not a list of {len(args)} numbers"
        for v in value:
            err = _number_error(v)
            if err is not None:
                return err
        if name == "phi_bounds" and not 0.0 < float(value[0]) < float(value[1]):
            return f"{list(value)} must satisfy 0 < low < high"
        return None
    if value is None and type(None) in args:
        return None
    return _number_error(value)


def gain_errors(kind: str, gains: dict[str, Any], prefix: str = "formation.controller.gains") -> list[tuple[str, str]]:
    """(field path, message) for every declared gain of law `kind` whose value is unsafe."""
    cls = GAIN_TYPES.get(kind)
    if cls is None:
        return []
    hints = typing.get_type_hints(cls)
    out = []
    for f in fields(cls):
        if f.name in gains:
            err = _value_error(f.name, hints[f.name], gains[f.name])
            if err is not None:
                out.append((f"{prefix}.{f.name}", err))
    return out
