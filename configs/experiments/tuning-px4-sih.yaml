# Tuning scenario for real PX4 (default MPC_XY_VEL_* gains, SIH airframe): tuning.yaml with the
# plant that `ddsmc identify` fitted to PX4 SITL's velocity response (docs/controller.md, "Tuning
# for a different airframe"): a 0.58 s velocity loop with 0.21 s of dead time, against the nominal
# 0.25 s / 0.02 s. Same procedure, budget and seeds as the nominal tuning; gains in
# bench/tuning-px4-sih.json, used by configs/experiments/px4-sih-field-3.yaml.
name: tuning-px4-sih
duration_s: 70
rate_hz: 50
seeds: [1, 2]             # tuning seeds; every report uses other seeds
controller: {type: ddsmc}
leader: {trajectory: {type: circle, radius_m: 20, speed_mps: 1.0, altitude_m: 10}}
drones:
  - {id: 1, offset_m: [0.0, -2.0, 0.0],  start_m: [2.2, -4.4, 0.6],  sees_leader: true}
  - {id: 2, offset_m: [-1.2, -4.0, 0.0], start_m: [-3.6, -5.8, -0.5], neighbours: [1]}
  - {id: 3, offset_m: [1.2, -4.0, 0.0],  start_m: [3.8, -2.4, 0.4],  neighbours: [1]}
  - {id: 4, offset_m: [-2.4, -6.0, 0.0], start_m: [-1.0, -8.8, -0.6], neighbours: [2]}
  - {id: 5, offset_m: [2.4, -6.0, 0.0],  start_m: [4.9, -7.6, 0.5],  neighbours: [3, 2]}
plant: {velocity_time_constant_s: 0.5783, velocity_integral_gain: 0.2923, drag_per_s: 0.7776, latency_s: 0.2064,
        max_acceleration_mps2: 5, max_speed_mps: 8}
wind: {mean_mps: 2, max_mps: 3, direction_deg: 45, gust: {t_s: 26, duration_s: 0.5, peak_mps: 7}}
