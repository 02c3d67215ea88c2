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
