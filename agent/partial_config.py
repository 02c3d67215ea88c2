"""A drone config that fails validation, parsed as far as it goes: what `ddsmc config check` judges on.

pydantic, and agent/config.py's cross-field checks after it, stop at the first bad section: a typo in
`timeouts` hid an origin 11 km off or slots closer than the guard allows. `parse_partially` removes every
field an error names (a list's element: the whole list), lets the defaults stand in, and parses again,
until the rest is valid or nothing more can be removed. The semantic checks (separation, TLS, the
swarm-wide ones) then run on that rest; `defaulted` names the top-level sections where a default stands
in, and a check that reads one of them skips the drone instead of judging a default.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agent.config import ConfigError, SwarmPlan, parse_config

MAX_ROUNDS = 8
"""Each round removes every field the last parse named; cross-field checks only speak after pydantic."""
REQUIRED = frozenset({"swarm", "drone_id", "formation"})
"""Without these there is no drone (or no formation) to judge: a partial parse stops there."""


@dataclass
class PartialParse:
    errors: list[tuple[str, str]] = field(default_factory=list)
    """Every (field path, message) found on the way, in the order found."""
    plan: SwarmPlan | None = None
    """The rest of the config, parsed (None: nothing judgeable was left)."""
    defaulted: set[str] = field(default_factory=set)
    """Top-level sections where a removed field left defaults standing in."""


def remove_field(data: dict[str, Any], loc: str) -> str | None:
    """Delete the field `loc` names (a.b.c; a.b.0 deletes the list a.b) or else its top-level section;
    returns that section (None: not in the data, e.g. '(top level)')."""
    parts = loc.split(".")
    while len(parts) > 1 and parts[-1].isdigit():
        parts.pop()
    top = parts[0]
    if top not in data:
        return None
    node: Any = data
    for p in parts[:-1]:
        node = node.get(p) if isinstance(node, dict) else None
    if len(parts) > 1 and isinstance(node, dict) and parts[-1] in node:
        del node[parts[-1]]
    else:
        del data[top]
    return top


def parse_partially(data: Any, base_dir: Path = Path("."), source: str = "<config>") -> PartialParse:
    out = PartialParse()
    if not isinstance(data, dict):
        out.errors.append(("(top level)", f"expected a mapping, got {type(data).__name__}"))
        return out
    work = copy.deepcopy(data)
    for _ in range(MAX_ROUNDS):
        try:
            out.plan = parse_config(work, base_dir, source)
            return out
        except ConfigError as exc:
            out.errors += [e for e in exc.errors if e not in out.errors]
            removed = {s for s in (remove_field(work, loc) for loc, _ in exc.errors) if s is not None}
            if not removed or removed & REQUIRED:
                return out
            out.defaulted |= removed
    return out
