# The paper's 3-drone field experiment (paper-field-3.yaml) for real PX4 with its default
# velocity-loop gains: the plant `ddsmc identify` fitted to PX4 SITL (SIH), and the gains the
# standard tuning procedure found on that plant (configs/experiments/tuning-px4-sih.yaml ->
# bench/tuning-px4-sih.json). tests/sitl/test_px4_formation.py flies it on 3 PX4 SITL instances.
name: px4-sih-field-3
duration_s: 70
rate_hz: 50
seeds: [3, 4, 5, 6, 7]
controller:
  type: ddsmc
  gains: {k1p: 4.6244, k1q: 3.1523, h_p: 0.04, eta: 0.2828, lam: 0.1, learn_gate_m: 1.0}
leader: {trajectory: {type: circle, radius_m: 10, speed_mps: 0.8, altitude_m: 3}}
drones:
  - {id: 1, offset_m: [0.0, 0.0, 0.0],   start_m: [-1.8, 1.5, 0.5], sees_leader: true}
  - {id: 2, offset_m: [-1.2, -2.0, 0.0], start_m: [-3.2, -3.9, 0.4], neighbours: [1]}
  - {id: 3, offset_m: [1.2, -2.0, 0.0],  start_m: [3.5, -3.8, -0.4], neighbours: [1]}
plant: {velocity_time_constant_s: 0.5783, velocity_integral_gain: 0.2923, drag_per_s: 0.7776, latency_s: 0.2064,
        max_acceleration_mps2: 4, max_speed_mps: 5}
wind: {mean_mps: 1, max_mps: 2, direction_deg: 120}
limits: {max_speed_mps: 5, max_vertical_speed_mps: 2, min_separation_m: 1.0}
