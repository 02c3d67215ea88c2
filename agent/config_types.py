"""What every config and scenario model shares: strict, finite fields and a YAML reader without aliases.

* `STRICT` and `no_bool_numbers`, the body of each module's strict base model: unknown keys
  rejected by name, frozen, every float finite (no `.inf`, `.nan`), and no bool where a number is
  expected (YAML's `true` would otherwise pass as 1).
* `read_yaml`: `yaml.safe_load` that refuses aliases (`*name`): a few hundred bytes of nested
  aliases expand to gigabytes when a validator walks them (a "billion laughs" document hangs
  start-up), and a flight config has no use for them.
"""

from __future__ import annotations

import types
import typing
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator


def _numeric(annotation: Any) -> bool:
    """True for float, int, their Optionals and tuples of them (where YAML's bool must not go)."""
    if annotation in (float, int):
        return True
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType, tuple, list):
        args = [a for a in typing.get_args(annotation) if a is not type(None) and a is not Ellipsis]
        return bool(args) and all(_numeric(a) for a in args)
    if origin is typing.Annotated:
        return _numeric(typing.get_args(annotation)[0])
    return False


def _has_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    return isinstance(value, (list, tuple)) and any(isinstance(v, bool) for v in value)


STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
"""A model's `model_config`: unknown keys refused, frozen, every float finite."""


def _refuse_bool(cls: type[BaseModel], value: Any, info: ValidationInfo) -> Any:
    f = cls.model_fields.get(info.field_name or "")
    if f is not None and _has_bool(value) and _numeric(f.annotation):
        raise ValueError(f"{value!r}: a boolean where a number is expected")
    return value


no_bool_numbers = field_validator("*", mode="before")(classmethod(_refuse_bool))
"""Put in a model's body (`_no_bool = no_bool_numbers`): no bool where a number goes."""


class _NoAliasLoader(yaml.SafeLoader):
    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(None, None, f"YAML alias *{event.anchor} refused (write the value out)",
                                              event.start_mark)
        return super().compose_node(parent, index)


def parse_yaml(text: str) -> Any:
    """`yaml.safe_load` without aliases; raises yaml.YAMLError."""
    return yaml.load(text, Loader=_NoAliasLoader)


def read_yaml(path: str | Path) -> Any:
    """One YAML file through `parse_yaml`; raises OSError or yaml.YAMLError."""
    return parse_yaml(Path(path).read_text())
