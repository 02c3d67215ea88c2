import numpy as np
import pytest

from sitl.plant import PlantParams, PointMassPlant

DT = 0.005


def fly(params: PlantParams, v_sp: np.ndarray, seconds: float, wind: np.ndarray | None = None) -> PointMassPlant:
    plant = PointMassPlant([params], DT)
    w = np.zeros((1, 3)) if wind is None else wind
    for _ in range(round(seconds / DT)):
        plant.step(v_sp[None], w)
    return plant


def test_first_order_velocity_response() -> None:
    p = PlantParams(velocity_time_constant_s=0.25, velocity_integral_gain=0.0, drag_per_s=0.0, latency_s=0.0,
                    max_acceleration_mps2=100.0)
    plant = fly(p, np.array([1.0, 0, 0]), 0.25)
    assert plant.velocity[0, 0] == pytest.approx(1 - np.exp(-1), abs=0.01)
    plant = fly(p, np.array([1.0, 0, 0]), 4.0)
    # position after 4 s of a first-order lag: 4 - τ (1 - e^{-16})
    assert plant.position[0, 0] == pytest.approx(4.0 - 0.25, abs=0.01)


def test_acceleration_and_speed_limits() -> None:
    p = PlantParams(max_acceleration_mps2=2.0, max_speed_mps=3.0, drag_per_s=0.0, latency_s=0.0)
    plant = fly(p, np.array([20.0, 0, 0]), 0.5)
    assert plant.velocity[0, 0] == pytest.approx(1.0, abs=0.02)   # 2 m/s² for 0.5 s
    plant = fly(p, np.array([20.0, 20.0, 0]), 10.0)
    assert np.hypot(*plant.velocity[0, :2]) == pytest.approx(3.0, abs=0.01)


def test_latency_delays_the_response() -> None:
    p = PlantParams(latency_s=0.1, drag_per_s=0.0)
    plant = fly(p, np.array([1.0, 0, 0]), 0.095)
    assert plant.velocity[0, 0] == 0.0
    plant = fly(p, np.array([1.0, 0, 0]), 0.15)
    assert plant.velocity[0, 0] > 0.0


def test_integrator_rejects_steady_wind_and_p_only_does_not() -> None:
    wind = np.array([[3.0, 0.0, 0.0]])
    pi = fly(PlantParams(drag_per_s=0.5, velocity_integral_gain=1.0), np.zeros(3), 30.0, wind)
    p_only = fly(PlantParams(drag_per_s=0.5, velocity_integral_gain=0.0), np.zeros(3), 30.0, wind)
    assert abs(pi.velocity[0, 0]) < 0.01
    # P only: Kp (0 - v) + c (w - v) = 0  ->  v = c w / (Kp + c)
    assert p_only.velocity[0, 0] == pytest.approx(0.5 * 3.0 / (4.0 + 0.5), abs=1e-3)


def test_plant_change_in_flight_and_nan_setpoint_holds() -> None:
    plant = PointMassPlant([PlantParams(), PlantParams()], DT)
    plant.set_params([PlantParams(drag_per_s=0.9)], [1])
    assert plant.params[1].drag_per_s == 0.9 and plant.params[0].drag_per_s == 0.3
    plant.step(np.array([[np.nan, 0, 0], [1.0, 0, 0]]), np.zeros((2, 3)), substeps=400)
    assert abs(plant.velocity[0, 0]) < 1e-12 and plant.velocity[1, 0] > 0.8


def test_invalid_parameters_are_rejected() -> None:
    with pytest.raises(ValueError, match="velocity_time_constant_s"):
        PlantParams(velocity_time_constant_s=0.0)
    with pytest.raises(ValueError, match="drag_per_s"):
        PlantParams(drag_per_s=-1.0)


class _ReferencePlant:
    """The plant's step as first written (one fresh array per operation): what the tuned step() in
    sitl/plant.py must reproduce bit for bit."""

    def __init__(self, params: list[PlantParams], dt: float) -> None:
        self.dt, self.m = dt, len(params)
        self.position, self.velocity = np.zeros((self.m, 3)), np.zeros((self.m, 3))
        self.integrator, self.acceleration_command = np.zeros((self.m, 3)), np.zeros((self.m, 3))
        self.acceleration = np.zeros((self.m, 3))
        self.params = list(params)
        self._buffer = np.zeros((1, self.m, 3))
        self._head = 0
        self.set_params(self.params, list(range(self.m)))

    def set_params(self, params: list[PlantParams], idx: list[int]) -> None:
        for i, p in zip(idx, params, strict=True):
            self.params[i] = p
        ps = self.params
        self._kp = np.array([1.0 / p.velocity_time_constant_s for p in ps])[:, None]
        self._ki = np.array([p.velocity_integral_gain for p in ps])[:, None]
        self._a_xy = np.array([p.max_acceleration_mps2 for p in ps])
        self._a_z = np.array([p.max_vertical_acceleration_mps2 for p in ps])
        self._v_xy = np.array([p.max_speed_mps for p in ps])
        self._v_z = np.array([p.max_vertical_speed_mps for p in ps])
        self._drag = np.array([p.drag_per_s for p in ps])[:, None]
        self._qdrag = np.array([p.quadratic_drag_per_m for p in ps])[:, None]
        jerk = [p.max_jerk_mps3 for p in ps]
        self._jerk = None if all(j is None for j in jerk) else np.array([np.inf if j is None else j for j in jerk])
        delay = np.array([round(p.latency_s / self.dt) for p in ps], dtype=np.int64)
        if int(delay.max()) + 1 > self._buffer.shape[0]:
            self._buffer = np.repeat(self._buffer[self._head][None], int(delay.max()) + 1, axis=0)
            self._head = 0
        self._delay = delay

    def _limit(self, a: np.ndarray) -> np.ndarray:
        h = np.hypot(a[:, 0], a[:, 1])
        out = a * np.minimum(1.0, self._a_xy / np.maximum(h, 1e-12))[:, None]
        out[:, 2] = np.minimum(np.maximum(a[:, 2], -self._a_z), self._a_z)
        return out

    def step(self, v_sp: np.ndarray, wind: np.ndarray, substeps: int) -> None:
        v = np.where(np.isfinite(v_sp), v_sp, 0.0)
        h = np.hypot(v[:, 0], v[:, 1])
        scale = np.minimum(1.0, self._v_xy / np.maximum(h, 1e-12))
        sp = np.stack([v[:, 0] * scale, v[:, 1] * scale, np.clip(v[:, 2], -self._v_z, self._v_z)], axis=1)
        n_buf, dt = self._buffer.shape[0], self.dt
        for _ in range(substeps):
            self._head = (self._head + 1) % n_buf
            self._buffer[self._head] = sp
            delayed = self._buffer[(self._head - self._delay) % n_buf, np.arange(self.m)] if n_buf > 1 else sp
            err = delayed - self.velocity
            raw = self._kp * err + self.integrator
            acc = self._limit(raw)
            if self._jerk is not None:
                dj = (self._jerk * dt)[:, None]
                prev = self.acceleration_command
                acc = self._limit(prev + np.minimum(np.maximum(acc - prev, -dj), dj))
            self.integrator += np.where(np.abs(acc - raw) < 1e-9, self._ki * err * dt, 0.0)
            self.acceleration_command = acc
            air = self.velocity - wind
            drag = self._drag * air
            if np.any(self._qdrag > 0):
                drag += self._qdrag * np.linalg.norm(air, axis=1, keepdims=True) * air
            self.acceleration = acc - drag
            self.velocity = self.velocity + self.acceleration * dt
            self.position = self.position + self.velocity * dt


@pytest.mark.parametrize("uniform", [True, False])
def test_step_is_bit_identical_to_the_reference_formulas(uniform: bool) -> None:
    # Saturating setpoints, NaN setpoints, jerk and quadratic drag, in-flight changes that grow the
    # delay buffer and switch between one delay for all and one per vehicle.
    rng = np.random.default_rng(11)
    base = PlantParams(latency_s=0.02, velocity_integral_gain=0.7)
    params = [base] * 6 if uniform else [
        base, PlantParams(latency_s=0.0, max_jerk_mps3=15.0), PlantParams(latency_s=0.06, velocity_integral_gain=0.0),
        PlantParams(quadratic_drag_per_m=0.08, max_acceleration_mps2=2.0), base, PlantParams(latency_s=0.01)]
    new, ref = PointMassPlant(params, DT), _ReferencePlant(params, DT)
    for k in range(400):
        sp = rng.normal(size=(6, 3)) * (1.0 if k % 50 < 40 else 12.0)
        if k % 97 == 5:
            sp[2, 1] = np.nan
        wind = rng.normal(size=(6, 3)) * 3.0
        if k == 150:
            change = ([PlantParams(latency_s=0.1, drag_per_s=0.9)], [3])
            new.set_params(*change)
            ref.set_params(*change)
        if k == 300:
            change = ([PlantParams(latency_s=0.0)] * 6, list(range(6)))
            new.set_params(*change)
            ref.set_params(*change)
        new.step(sp, wind, substeps=4)
        ref.step(sp, wind, 4)
        for name in ("position", "velocity", "integrator", "acceleration", "acceleration_command"):
            assert getattr(new, name).tobytes() == getattr(ref, name).tobytes(), (k, name)
