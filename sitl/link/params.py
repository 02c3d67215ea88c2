"""The MAVLink parameter protocol over a vehicle's ParamStore (PX4's bytewise encoding).

PX4 advertises PARAM_ENCODE_BYTEWISE: an INT32 parameter travels as its four bytes inside the float
field of PARAM_VALUE / PARAM_SET, not as a float value.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from sitl.params import PARAM_INT32, ParamStore

log = logging.getLogger("sitl.vehicle")


def encode_value(value: float, ptype: int) -> float:
    """A parameter's value as it travels in the float field."""
    if ptype == PARAM_INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return value


def decode_value(raw: float, ptype: int) -> float:
    if ptype == PARAM_INT32:
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return raw


def param_name(raw: str | bytes) -> str:
    return raw.rstrip("\x00") if isinstance(raw, str) else raw.decode()


class ParamServer:
    """Answers PARAM_REQUEST_READ / _LIST / PARAM_SET addressed to this vehicle from `store`."""

    def __init__(self, store: ParamStore, mav: mavlink.MAVLink, sysid: int,
                 warn: Callable[[str, str], None]) -> None:
        self.store = store
        self.mav = mav
        self.sysid = sysid
        self.warn = warn

    def send(self, name: str) -> None:
        names = self.store.names()
        ptype = self.store.type_of(name)
        self.mav.param_value_send(name.encode(), encode_value(self.store.get(name), ptype), ptype, len(names),
                                  names.index(name))

    def on_request_read(self, msg: mavlink.MAVLink_param_request_read_message) -> None:
        names = self.store.names()
        name = param_name(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                self.warn("param", f"vehicle {self.sysid}: param index {msg.param_index} out of range")
                return
            name = names[msg.param_index]
        if name not in self.store:
            self.warn("param", f"vehicle {self.sysid}: unknown param {name!r} requested")
            return
        self.send(name)

    def on_request_list(self, msg: mavlink.MAVLink_param_request_list_message) -> None:
        for name in self.store.names():
            self.send(name)

    def on_set(self, msg: mavlink.MAVLink_param_set_message) -> None:
        name = param_name(msg.param_id)
        if name not in self.store:
            self.warn("param", f"vehicle {self.sysid}: PARAM_SET of unknown param {name!r} ignored")
            return
        value = decode_value(msg.param_value, self.store.type_of(name))
        if not math.isfinite(value):
            self.warn("param", f"vehicle {self.sysid}: PARAM_SET {name} to non-finite value ignored")
        else:
            self.store.set(name, value)
            log.info("vehicle %d: param %s = %s", self.sysid, name, value)
        self.send(name)  # PX4 answers with the (possibly unchanged) current value
