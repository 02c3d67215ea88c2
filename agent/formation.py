"""The formation error: the one definition every figure uses.

    error = mean over drones of |p_i - p_0 - d_i|      (positions p_i, leader p_0, offsets d_i; metres)

The batch simulator, the full-stack demo and the chaos runner (sitl/metrics.py, on true states),
replay's report and every view (the onboard .rrd, the live dashboard, the merged replay, on what
the drones report) call this function, so they cannot disagree about what it means. One drone's
error is the same call on a swarm of one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def formation_error(p: ArrayLike, p0: ArrayLike, d: ArrayLike) -> FloatArray:
    """Mean over drones of |p_i - p0 - d_i|. p: (..., n, 3), p0: (..., 3), d: (..., n, 3) or (n, 3)."""
    out: FloatArray = np.linalg.norm(np.asarray(p) - np.expand_dims(np.asarray(p0), -2) - np.asarray(d),
                                     axis=-1).mean(axis=-1)
    return out
