import math

import numpy as np
import pytest

from sitl.plant import PRESETS, PlantParams, PointMassPlant

DT = 0.005
# The PX4 loop with the airframe's lags and drag switched off: a bare PID on a point mass.
BARE = PlantParams(velocity_integral_gain=0.0, velocity_derivative_gain=0.0, attitude_time_constant_s=0.0,
                   thrust_time_constant_s=0.0, drag_per_s=0.0, latency_s=0.0)


def fly(params: PlantParams, v_sp: np.ndarray, seconds: float, wind: np.ndarray | None = None,
        velocity_error: np.ndarray | None = None) -> PointMassPlant:
    plant = PointMassPlant([params], DT)
    w = np.zeros((1, 3)) if wind is None else wind
    for _ in range(round(seconds / DT)):
        plant.step(v_sp[None], w, velocity_error=None if velocity_error is None else velocity_error[None])
    return plant


def test_defaults_are_px4s_default_multicopter_gains() -> None:
    p = PlantParams()
    assert 1.0 / p.velocity_time_constant_s == pytest.approx(1.8)      # MPC_XY_VEL_P_ACC
    assert (p.velocity_integral_gain, p.velocity_derivative_gain) == (0.4, 0.2)
    assert 1.0 / p.vertical_time_constant_s == pytest.approx(4.0)     # MPC_Z_VEL_P_ACC
    assert p.max_acceleration_mps2 == pytest.approx(9.80665)          # g·tan(45°)
    assert (p.max_speed_mps, p.max_vertical_speed_mps, p.max_descent_speed_mps) == (12.0, 3.0, 1.5)
    assert PRESETS["px4"] == p


def test_bare_p_loop_is_first_order() -> None:
    plant = fly(BARE, np.array([1.0, 0, 0]), BARE.velocity_time_constant_s)
    assert plant.velocity[0, 0] == pytest.approx(1 - math.exp(-1), abs=0.01)


def test_attitude_lag_and_derivative_each_slow_the_response() -> None:
    t = BARE.velocity_time_constant_s
    bare = fly(BARE, np.array([1.0, 0, 0]), t).velocity[0, 0]
    lagged = fly(BARE.updated(attitude_time_constant_s=0.2), np.array([1.0, 0, 0]), t).velocity[0, 0]
    damped = fly(BARE.updated(velocity_derivative_gain=0.2), np.array([1.0, 0, 0]), t).velocity[0, 0]
    assert lagged < bare - 0.05
    # With a D term on the acceleration, P e - D a = a: a first-order loop of gain P / (1 + D).
    assert damped == pytest.approx(1 - math.exp(-1 / 1.2), abs=0.01)


def test_tilt_and_speed_limits_and_asymmetric_vertical_limits() -> None:
    p = BARE.updated(max_acceleration_mps2=2.0, max_speed_mps=3.0)
    plant = fly(p, np.array([20.0, 0, 0]), 0.5)
    assert plant.velocity[0, 0] == pytest.approx(1.0, abs=0.02)   # 2 m/s² for 0.5 s
    plant = fly(p, np.array([20.0, 20.0, 0]), 10.0)
    assert np.hypot(*plant.velocity[0, :2]) == pytest.approx(3.0, abs=0.01)
    assert fly(PlantParams(), np.array([0, 0, -9.0]), 15.0).velocity[0, 2] == pytest.approx(-3.0, abs=0.02)
    assert fly(PlantParams(), np.array([0, 0, 9.0]), 15.0).velocity[0, 2] == pytest.approx(1.5, abs=0.02)


def test_latency_delays_the_response() -> None:
    p = BARE.updated(latency_s=0.1)
    assert fly(p, np.array([1.0, 0, 0]), 0.095).velocity[0, 0] == 0.0
    assert fly(p, np.array([1.0, 0, 0]), 0.15).velocity[0, 0] > 0.0


def test_integrator_rejects_steady_wind_and_p_only_does_not() -> None:
    wind = np.array([[3.0, 0.0, 0.0]])
    pid = fly(PlantParams(), np.zeros(3), 60.0, wind)
    p_only = fly(BARE.updated(drag_per_s=0.5), np.zeros(3), 30.0, wind)
    assert abs(pid.velocity[0, 0]) < 0.01
    # P only: Kp (0 - v) + c (w - v) = 0  ->  v = c w / (Kp + c)
    assert p_only.velocity[0, 0] == pytest.approx(0.5 * 3.0 / (1.8 + 0.5), abs=1e-3)


def test_px4_controls_its_estimate_not_the_truth() -> None:
    """A velocity estimate that reads 0.3 m/s too high: PX4 holds the estimate at the setpoint, so the
    vehicle truly flies 0.3 m/s slower."""
    plant = fly(PlantParams(), np.array([1.0, 0, 0]), 40.0, velocity_error=np.array([0.3, 0.0, 0.0]))
    assert plant.velocity[0, 0] == pytest.approx(0.7, abs=0.01)


def test_tracking_anti_windup_bounds_the_integrator_under_saturation() -> None:
    """Against a wind the tilt limit cannot hold, PX4's tracking term (gain 2/P) settles the integrator
    where P e + I - (2/P)-weighted excess balance; plain integration would grow it by Ki·e per second."""
    wind = np.array([[30.0, 0.0, 0.0]])
    after_20 = fly(PlantParams(), np.zeros(3), 20.0, wind)
    after_40 = fly(PlantParams(), np.zeros(3), 40.0, wind)
    assert after_20.acceleration_command[0, 0] == pytest.approx(-PlantParams().max_acceleration_mps2, rel=1e-6)
    assert after_40.integrator[0, 0] == pytest.approx(after_20.integrator[0, 0], abs=0.01)
    # plain integration: 0.4 / s² x 20 m/s of error x 20 s = 160 m/s²
    assert abs(after_20.integrator[0, 0]) < 10.0


def test_stiff_preset_is_the_earlier_plant() -> None:
    """The earlier nominal plant: a 0.25 s P+I loop, no attitude lag, 20 ms dead time."""
    p = PRESETS["stiff"].updated(drag_per_s=0.0, velocity_integral_gain=0.0, latency_s=0.0)
    assert fly(p, np.array([1.0, 0, 0]), 0.25).velocity[0, 0] == pytest.approx(1 - math.exp(-1), abs=0.01)
    assert PRESETS["stiff"].latency_s == 0.02 and PRESETS["stiff"].attitude_time_constant_s == 0.0


def test_px4_responds_slower_than_the_stiff_plant() -> None:
    """Against a 1 m/s step: PX4 (0.55 s loop, attitude lag, dead time) against the earlier plant."""
    px4 = fly(PlantParams(), np.array([1.0, 0, 0]), 0.5).velocity[0, 0]
    stiff = fly(PRESETS["stiff"], np.array([1.0, 0, 0]), 0.5).velocity[0, 0]
    assert px4 < 0.6 * stiff


def test_plant_change_in_flight_and_nan_setpoint_holds() -> None:
    plant = PointMassPlant([PlantParams(), PlantParams()], DT)
    plant.set_params([PlantParams(drag_per_s=0.9, latency_s=0.3)], [1])
    assert plant.params[1].drag_per_s == 0.9 and plant.params[0].drag_per_s == PlantParams().drag_per_s
    plant.step(np.array([[np.nan, 0, 0], [1.0, 0, 0]]), np.zeros((2, 3)), substeps=800)
    assert abs(plant.velocity[0, 0]) < 1e-12 and plant.velocity[1, 0] > 0.5


def test_hold_still_clears_motion_and_controller_state() -> None:
    plant = fly(PlantParams(), np.array([1.0, 0, 0]), 1.0, np.array([[2.0, 0, 0]]))
    plant.hold_still(np.array([True]))
    for a in (plant.velocity, plant.integrator, plant.acceleration, plant.thrust_acceleration):
        assert not a.any()


@pytest.mark.parametrize("field, value", [("velocity_time_constant_s", 0.0), ("drag_per_s", -1.0),
                                          ("latency_s", math.inf), ("max_speed_mps", math.nan),
                                          ("attitude_time_constant_s", -0.1), ("anti_windup", "none")])
def test_invalid_parameters_are_rejected(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        PlantParams(**{field: value})  # type: ignore[arg-type]
