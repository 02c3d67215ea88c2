"""A dead time on the data model's input: the velocity loop answers a setpoint only after it.

`InputDelay(n, m)` holds the last n inputs (m, 6) of m drones; `push(u, restart)` stores u(k) and
returns u(k - n). A drone restarting its history (after a gap or topology change) fills its line
with its current input, so its first delayed inputs are that input, not zeros. With n = 0 it is the
identity. The per-drone law (agent/control/scalar.py) keeps the same line in plain lists.
"""

from __future__ import annotations

import numpy as np

from agent.control.law import BoolArray, FloatArray


class InputDelay:
    """n samples of dead time for m drones' (m, 6) inputs."""

    def __init__(self, n: int, m: int) -> None:
        self.n = max(0, n)
        self.m = m
        self.reset()

    def reset(self) -> None:
        self.line = np.zeros((self.n, self.m, 6))

    def push(self, u: FloatArray, restart: BoolArray | bool | None) -> FloatArray:
        """Store u(k); return u(k - n). `restart`: (m, 1) rows that fill their line with u, True for
        every drone, None for none."""
        if self.n == 0:
            return u
        line = np.concatenate([self.line, u[None]])
        if restart is True:
            line[:] = u
        elif isinstance(restart, np.ndarray) and restart.any():
            line = np.where(restart[None], u[None], line)
        self.line = line[1:]
        out: FloatArray = line[0]
        return out

    def snapshot(self) -> FloatArray:
        return self.line.copy()

    def restore(self, line: FloatArray) -> None:
        self.line = np.array(line, float).reshape(self.n, self.m, 6)
