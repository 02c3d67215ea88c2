"""Swarm commands as levels: which sender's level the drone follows. Pure.

Mode commands (TAKEOFF / START / HOLD / LAND) are levels each sender re-sends. They are ordered per
sender by epoch and sequence (is_newer), so neither a restarted sender nor one forged sequence
number can silence a sender, and the drone's mode follows the latest *change* of any sender's level:
a ground LAND is not undone by the leader re-sending START, and a restarted sender's first level is
a change.
"""

from __future__ import annotations

from agent.runtime.neighbours import is_newer
from agent.runtime.types import CommandKind, CommandMsg, CommandSender


class CommandLevels:
    def __init__(self) -> None:
        self.mode: CommandKind | None = None
        self.source: CommandSender | None = None
        self.changed_t: float | None = None
        """When the mode last changed (receive time): a drone handed to its pilot waits for a change."""
        self._last: dict[CommandSender, CommandMsg] = {}

    def accept(self, msg: CommandMsg, recv_t: float) -> bool:
        """Take a mode command (FORMATION is not a level); False if it is older than its sender's last."""
        prev = self._last.get(msg.sender)
        if prev is not None and not is_newer(msg, prev):
            return False
        self._last[msg.sender] = msg
        if prev is not None and prev.kind is msg.kind and prev.epoch == msg.epoch:
            return True  # the same level re-sent
        self.mode, self.source, self.changed_t = msg.kind, msg.sender, recv_t
        return True
