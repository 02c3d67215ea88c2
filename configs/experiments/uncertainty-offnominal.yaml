# Uncertainty suite: every drone off-nominal in the same way: twice the drag, a slower and
# later velocity loop with a weak integrator (a heavier airframe flying the nominal tune).
name: uncertainty-offnominal
duration_s: 70
rate_hz: 50
seeds: [3, 4, 5, 6, 7]        # report seeds; tuning uses seeds 1-2 only (bench/tune.py)
controller: {type: ddsmc}
leader: {trajectory: {type: circle, radius_m: 20, speed_mps: 1.0, altitude_m: 10}}
drones:
  - {id: 1, offset_m: [0.0, -2.0, 0.0],  start_m: [2.2, -4.4, 0.6],  sees_leader: true, plant: {drag_per_s: 0.6, velocity_time_constant_s: 0.4, latency_s: 0.04, velocity_integral_gain: 0.2}}
  - {id: 2, offset_m: [-1.2, -4.0, 0.0], start_m: [-3.6, -5.8, -0.5], neighbours: [1], plant: {drag_per_s: 0.6, velocity_time_constant_s: 0.4, latency_s: 0.04, velocity_integral_gain: 0.2}}
  - {id: 3, offset_m: [1.2, -4.0, 0.0],  start_m: [3.8, -2.4, 0.4],  neighbours: [1], plant: {drag_per_s: 0.6, velocity_time_constant_s: 0.4, latency_s: 0.04, velocity_integral_gain: 0.2}}
  - {id: 4, offset_m: [-2.4, -6.0, 0.0], start_m: [-1.0, -8.8, -0.6], neighbours: [2], plant: {drag_per_s: 0.6, velocity_time_constant_s: 0.4, latency_s: 0.04, velocity_integral_gain: 0.2}}
  - {id: 5, offset_m: [2.4, -6.0, 0.0],  start_m: [4.9, -7.6, 0.5],  neighbours: [3, 2], plant: {drag_per_s: 0.6, velocity_time_constant_s: 0.4, latency_s: 0.04, velocity_integral_gain: 0.2}}
plant: {velocity_time_constant_s: 0.25, max_acceleration_mps2: 5, max_speed_mps: 8, drag_per_s: 0.3, latency_s: 0.02}
wind: {mean_mps: 2, max_mps: 3, direction_deg: 45, gust: {t_s: 26, duration_s: 0.5, peak_mps: 7}}
