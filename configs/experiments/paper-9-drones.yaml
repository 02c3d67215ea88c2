# The paper's scalability check: the same flight with 9 followers (two chains off drone 1 plus
# cross links), 7 m/s gust at 26 s.
name: paper-9-drones
duration_s: 70
rate_hz: 50
seeds: [3, 4, 5, 6, 7]
controller: {type: ddsmc}
leader: {trajectory: {type: circle, radius_m: 20, speed_mps: 1.0, altitude_m: 10}}
drones:
  - {id: 1, offset_m: [0.0, -2.0, 0.0],  start_m: [2.2, -4.4, 0.6],  sees_leader: true}
  - {id: 2, offset_m: [-1.5, -4.0, 0.0], start_m: [-3.6, -5.8, -0.5], neighbours: [1]}
  - {id: 3, offset_m: [1.5, -4.0, 0.0],  start_m: [3.8, -2.4, 0.4],  neighbours: [1]}
  - {id: 4, offset_m: [-3.0, -6.0, 0.0], start_m: [-1.0, -8.8, -0.6], neighbours: [2]}
  - {id: 5, offset_m: [3.0, -6.0, 0.0],  start_m: [4.9, -7.6, 0.5],  neighbours: [3, 2]}
  - {id: 6, offset_m: [0.0, -6.0, 0.0],  start_m: [1.8, -9.1, -0.4], neighbours: [2, 3]}
  - {id: 7, offset_m: [-4.5, -8.0, 0.0], start_m: [-6.9, -9.8, 0.5],  neighbours: [4]}
  - {id: 8, offset_m: [4.5, -8.0, 0.0],  start_m: [7.1, -10.4, -0.5], neighbours: [5]}
  - {id: 9, offset_m: [0.0, -8.0, 0.0],  start_m: [-2.3, -11.2, 0.3], neighbours: [6, 4]}
wind: {mean_mps: 2, max_mps: 3, direction_deg: 45, gust: {t_s: 26, duration_s: 0.5, peak_mps: 7}}
variation: {start_m: 0.5, gust_time_s: 2.0}   # each report seed its own starts and gust time
