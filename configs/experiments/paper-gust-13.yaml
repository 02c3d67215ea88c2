# The paper's simulation (Section "Performance Under Uncertain Disturbances"): 5 followers, a
# directed topology with a spanning tree in which only drone 1 sees the leader, continuous wind
# 2 m/s mean / 3 m/s max, a 13 m/s gust at 26 s for 0.5 s.
name: paper-gust-13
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
wind: {mean_mps: 2, max_mps: 3, direction_deg: 45, gust: {t_s: 26, duration_s: 0.5, peak_mps: 13}}
variation: {start_m: 0.5, gust_time_s: 2.0}   # each report seed its own starts and gust time
