# Uncertainty suite: the plant changes in flight. At 35 s drones 2 and 4 pick up a payload (drag x2,
# a slower and later velocity loop) and drone 5's velocity integrator saturates out (modelled as
# none). Gains stay the ones tuned on tuning.yaml.
name: uncertainty-plant-change
duration_s: 70
rate_hz: 50
seeds: [3, 4, 5, 6, 7]        # report seeds; tuning uses seeds 1-2 only (sitl/tuning.py)
controller: {type: ddsmc}
leader: {trajectory: {type: circle, radius_m: 20, speed_mps: 1.0, altitude_m: 10}}
drones:
  - {id: 1, offset_m: [0.0, -2.0, 0.0],  start_m: [2.2, -4.4, 0.6],  sees_leader: true}
  - {id: 2, offset_m: [-1.2, -4.0, 0.0], start_m: [-3.6, -5.8, -0.5], neighbours: [1]}
  - {id: 3, offset_m: [1.2, -4.0, 0.0],  start_m: [3.8, -2.4, 0.4],  neighbours: [1]}
  - {id: 4, offset_m: [-2.4, -6.0, 0.0], start_m: [-1.0, -8.8, -0.6], neighbours: [2]}
  - {id: 5, offset_m: [2.4, -6.0, 0.0],  start_m: [4.9, -7.6, 0.5],  neighbours: [3, 2]}
wind: {mean_mps: 2, max_mps: 3, direction_deg: 45, gust: {t_s: 26, duration_s: 0.5, peak_mps: 7}}
plant_changes:
  - {t_s: 35, drones: [2, 4], plant: {drag_per_s: 1.88, velocity_time_constant_s: 0.9, latency_s: 0.15}}
  - {t_s: 35, drones: [5], plant: {velocity_integral_gain: 0.0}}
variation: {start_m: 0.5, gust_time_s: 2.0}   # each report seed its own starts and gust time
