# Uncertainty suite: PX4-like airframes that differ from each other and from the default plant
# every controller was tuned on: velocity-loop time constants (1 / MPC_XY_VEL_P_ACC) 0.35-0.9 s,
# effective dead time (latency + attitude lag) 0.10-0.30 s, drag x0.5-x2, one autopilot tune
# without a velocity integrator. Gains stay the ones tuned on tuning.yaml.
name: uncertainty-heterogeneous
duration_s: 70
rate_hz: 50
seeds: [3, 4, 5, 6, 7]        # report seeds; tuning uses seeds 1-2 only (sitl/tuning.py)
controller: {type: ddsmc}
leader: {trajectory: {type: circle, radius_m: 20, speed_mps: 1.0, altitude_m: 10}}
drones:
  - {id: 1, offset_m: [0.0, -2.0, 0.0],  start_m: [2.2, -4.4, 0.6],  sees_leader: true, plant: {velocity_time_constant_s: 0.45, latency_s: 0.05, attitude_time_constant_s: 0.12}}
  - {id: 2, offset_m: [-1.2, -4.0, 0.0], start_m: [-3.6, -5.8, -0.5], neighbours: [1], plant: {velocity_time_constant_s: 0.9, latency_s: 0.1, attitude_time_constant_s: 0.2, drag_per_s: 1.88}}
  - {id: 3, offset_m: [1.2, -4.0, 0.0],  start_m: [3.8, -2.4, 0.4],  neighbours: [1], plant: {velocity_time_constant_s: 0.35, latency_s: 0.03, attitude_time_constant_s: 0.07, drag_per_s: 0.47, velocity_integral_gain: 0.0}}
  - {id: 4, offset_m: [-2.4, -6.0, 0.0], start_m: [-1.0, -8.8, -0.6], neighbours: [2], plant: {velocity_time_constant_s: 0.7, latency_s: 0.15, attitude_time_constant_s: 0.15, drag_per_s: 1.41}}
  - {id: 5, offset_m: [2.4, -6.0, 0.0],  start_m: [4.9, -7.6, 0.5],  neighbours: [3, 2], plant: {velocity_time_constant_s: 0.55, latency_s: 0.08, drag_per_s: 0.47, velocity_integral_gain: 0.2}}
wind: {mean_mps: 2, max_mps: 3, direction_deg: 45, gust: {t_s: 26, duration_s: 0.5, peak_mps: 7}}
variation: {start_m: 0.5, gust_time_s: 2.0}   # each report seed its own starts and gust time
