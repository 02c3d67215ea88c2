# The paper's physical experiment: UAV 1 follows the virtual leader, UAVs 2 and 3 follow UAV 1,
# offsets [-1.2, -2, 0] and [1.2, -2, 0] (UAV 1 flies on the leader's position), light wind.
name: paper-field-3
duration_s: 70
rate_hz: 50
seeds: [3, 4, 5, 6, 7]
controller: {type: ddsmc}
leader: {trajectory: {type: circle, radius_m: 10, speed_mps: 0.8, altitude_m: 3}}
drones:
  - {id: 1, offset_m: [0.0, 0.0, 0.0],   start_m: [-1.8, 1.5, 0.5], sees_leader: true}
  - {id: 2, offset_m: [-1.2, -2.0, 0.0], start_m: [-3.2, -3.9, 0.4], neighbours: [1]}
  - {id: 3, offset_m: [1.2, -2.0, 0.0],  start_m: [3.5, -3.8, -0.4], neighbours: [1]}
wind: {mean_mps: 1, max_mps: 2, direction_deg: 120}
limits: {max_speed_mps: 5, max_vertical_speed_mps: 2, min_separation_m: 1.0}
variation: {start_m: 0.5, gust_time_s: 2.0}   # each report seed its own starts and gust time
