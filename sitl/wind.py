"""Wind: a seeded, continuous turbulent field plus discrete 1-cosine gusts.

Pure: `WindField.velocity(positions, t)` is a deterministic function of position, time and the
seed, with no hidden state. That is what lets the batch simulator and the MAVLink stub (which
steps vehicles one at a time, in real time) see exactly the same wind.

Turbulence is a sum of random Fourier modes ("band-limited turbulence") whose amplitudes follow
a Dryden-like spectrum S(k) ~ 1 / (1 + (L k)^2), frozen into the mean flow (Taylor's hypothesis)
and slowly evolving in time, so two drones a few metres apart feel correlated but not equal wind.
Its intensity is chosen so that the horizontal wind speed stays near `mean_mps` and is clipped at
`max_mps`, the way the paper describes its field ("average 2 m/s, maximum 3 m/s").

Gusts follow the standard 1-cosine shape (MIL-F-8785C discrete gust):
    w_g(t) = peak / 2 * (1 - cos(2 pi (t - t0) / duration)),  t0 <= t <= t0 + duration,
added on top of the continuous field along the gust direction (the mean wind's by default).
Directions are the meteorological-free "towards" convention in NED: direction_deg = 0 blows
towards north (+x), 90 towards east (+y).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Gust:
    t_s: float
    duration_s: float
    peak_mps: float
    direction_deg: float | None = None
    """None: along the mean wind."""

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError("gust duration_s must be > 0")


@dataclass(frozen=True)
class WindParams:
    mean_mps: float = 0.0
    max_mps: float | None = None
    """Cap on the continuous field's horizontal speed; None: mean + 1.5 m/s."""
    direction_deg: float = 0.0
    turbulence_mps: float | None = None
    """Standard deviation of each horizontal turbulence component; None: (max - mean) / 2."""
    length_scale_m: float = 30.0
    vertical_ratio: float = 0.3
    """Vertical turbulence intensity relative to horizontal."""
    gusts: tuple[Gust, ...] = field(default_factory=tuple)

    @property
    def effective_max(self) -> float:
        return self.mean_mps + 1.5 if self.max_mps is None else self.max_mps

    @property
    def sigma(self) -> float:
        if self.turbulence_mps is not None:
            return self.turbulence_mps
        return max(0.0, (self.effective_max - self.mean_mps) / 2.0)

    def updated(self, **changes: object) -> WindParams:
        return replace(self, **changes)  # type: ignore[arg-type]


def _unit(direction_deg: float) -> FloatArray:
    a = np.deg2rad(direction_deg)
    return np.array([np.cos(a), np.sin(a), 0.0])


class WindField:
    """Deterministic wind field for one seed. Call `velocity(positions (m,3), t)` -> (m,3)."""

    N_MODES = 24

    def __init__(self, params: WindParams, seed: int = 0) -> None:
        self.params = params
        self.seed = int(seed)
        rng = np.random.default_rng([0x57494E44, self.seed])
        L = params.length_scale_m
        k = np.geomspace(0.05 / L, 40.0 / L, self.N_MODES)  # rad/m
        dk = np.gradient(k)
        spectrum = 1.0 / (1.0 + (L * k) ** 2)
        amp = np.sqrt(spectrum * dk)
        amp /= np.sqrt(np.sum(amp**2) / 2.0)  # each unit-amplitude cosine has variance 1/2
        dirs = rng.normal(size=(self.N_MODES, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        self._wavevec = k[:, None] * dirs  # (K, 3)
        # Eddies also evolve: a slow phase drift so a hovering swarm in calm mean wind still sees turbulence.
        self._omega = k * 0.6 + rng.uniform(0.0, 0.05, self.N_MODES)
        self._phase = rng.uniform(0.0, 2 * np.pi, (3, self.N_MODES))
        # Each velocity component gets its own random set of mode phases and a shuffle of amplitudes.
        self._amp = np.stack([rng.permutation(amp) for _ in range(3)])  # (3, K)
        self._amp[2] *= params.vertical_ratio
        self._mean = params.mean_mps * _unit(params.direction_deg)

    def turbulence(self, positions: FloatArray, t: float) -> FloatArray:
        p = np.asarray(positions, float).reshape(-1, 3)
        advected = p - self._mean * t
        arg = advected @ self._wavevec.T + self._omega * t  # (m, K)
        out = np.empty((p.shape[0], 3))
        for c in range(3):
            out[:, c] = np.cos(arg + self._phase[c]) @ self._amp[c]
        return out * self.params.sigma

    def gust(self, t: float) -> FloatArray:
        total = np.zeros(3)
        for g in self.params.gusts:
            tau = t - g.t_s
            if 0.0 <= tau <= g.duration_s:
                mag = 0.5 * g.peak_mps * (1.0 - np.cos(2.0 * np.pi * tau / g.duration_s))
                d = self.params.direction_deg if g.direction_deg is None else g.direction_deg
                total += mag * _unit(d)
        return total

    def velocity(self, positions: FloatArray, t: float) -> FloatArray:
        """Wind velocity (NED, m/s) at each position at time t."""
        p = np.asarray(positions, float).reshape(-1, 3)
        w = self.turbulence(p, t)
        w[:, :2] += self._mean[:2]
        cap = self.params.effective_max
        h = np.hypot(w[:, 0], w[:, 1])
        scale = np.minimum(1.0, cap / np.maximum(h, 1e-12))
        w[:, 0] *= scale
        w[:, 1] *= scale
        return w + self.gust(t)


class WindBatch:
    """Several seeds' WindFields evaluated at once: positions (S, n, 3) -> wind (S, n, 3).

    Gives exactly WindField.velocity per seed (a test checks it) with a handful of array
    operations instead of a Python loop over seeds, which is what makes the batch simulator fast.
    """

    def __init__(self, fields_: Sequence[WindField]) -> None:
        self.fields = list(fields_)
        self._wavevec = np.stack([f._wavevec for f in self.fields])      # (S, K, 3)
        self._omega = np.stack([f._omega for f in self.fields])          # (S, K)
        self._phase = np.stack([f._phase for f in self.fields])          # (S, 3, K)
        self._amp = np.stack([f._amp * f.params.sigma for f in self.fields])  # (S, 3, K)
        self._mean = np.stack([f._mean for f in self.fields])            # (S, 3)
        self._cap = np.array([f.params.effective_max for f in self.fields])
        self._cache: dict[int, _Broadcast] = {}
        # Gusts depend on time only: with one set of gust parameters, evaluate them once per call.
        self._shared_gusts = all(f.params.gusts == self.fields[0].params.gusts and
                                 f.params.direction_deg == self.fields[0].params.direction_deg for f in self.fields)

    def velocity(self, positions: FloatArray, t: float) -> FloatArray:
        # The operations and their order are those of WindField.velocity (outputs are pinned bit for
        # bit by tests/sim/test_batch_identical.py). What is tuned is NumPy's cost per call: every
        # per-seed constant is repeated once over the drone axis, so each step's arithmetic runs on
        # same-shape arrays (NumPy's fast loop; a broadcast costs several times more at this size).
        # What remains is the cos over (S, n, 3, K), about half the call, and it is libm's: any
        # other way of computing it would change the numbers.
        c = self._broadcast(positions.shape[1])
        p = positions - c.mean * t
        arg = np.einsum("snc,skc->snk", p, self._wavevec)
        arg += c.omega * t
        waves = c.waves
        np.copyto(waves, arg[:, :, None, :])
        waves += c.phase
        # One cos over (S, n, 3, K): every velocity component with its own phases at once.
        np.cos(waves, out=waves)
        w = np.einsum("snck,sck->snc", waves, self._amp)
        w[..., :2] += c.mean_xy
        h = np.hypot(w[..., 0], w[..., 1])
        np.maximum(h, 1e-12, out=h)
        scale = np.minimum(1.0, np.divide(c.cap, h, out=h), out=h)
        w[..., 0] *= scale
        w[..., 1] *= scale
        if self._shared_gusts:
            g = self.fields[0].gust(t)
            # w + (0, 0, 0) is w + 0.0 element by element: the scalar form takes the fast loop.
            return w + 0.0 if not g.any() else w + g
        return w + np.stack([f.gust(t) for f in self.fields])[:, None, :]

    def _broadcast(self, n: int) -> _Broadcast:
        """The per-seed constants repeated over n drones (and the cos buffer), made once per n."""
        c = self._cache.get(n)
        if c is None:
            S, K = self._omega.shape
            rep = lambda a, shape: np.ascontiguousarray(np.broadcast_to(a, shape))  # noqa: E731
            c = _Broadcast(mean=rep(self._mean[:, None, :], (S, n, 3)),
                           mean_xy=rep(self._mean[:, None, :2], (S, n, 2)),
                           omega=rep(self._omega[:, None, :], (S, n, K)),
                           phase=rep(self._phase[:, None, :, :], (S, n, 3, K)),
                           cap=rep(self._cap[:, None], (S, n)),
                           waves=np.empty((S, n, 3, K)))
            self._cache[n] = c
        return c


@dataclass(frozen=True)
class _Broadcast:
    mean: FloatArray      # (S, n, 3)
    mean_xy: FloatArray   # (S, n, 2)
    omega: FloatArray     # (S, n, K)
    phase: FloatArray     # (S, n, 3, K)
    cap: FloatArray       # (S, n)
    waves: FloatArray     # (S, n, 3, K) scratch, overwritten by every call
