# The paper's 3-drone field experiment (paper-field-3.yaml) as flown on PX4 SITL's SIH quadrotor:
# the default (PX4) plant and estimate, calm air (SIH simulates no wind). tests/sitl/test_px4_formation.py
# and `ddsmc demo --px4` fly it on real PX4 instances; the batch simulator's prediction is the same file.
name: px4-sih-field-3
duration_s: 70
rate_hz: 50
seeds: [3, 4, 5, 6, 7]
controller: {type: ddsmc}
leader: {trajectory: {type: circle, radius_m: 10, speed_mps: 0.8, altitude_m: 3}}
drones:
  - {id: 1, offset_m: [0.0, 0.0, 0.0],   start_m: [-1.8, 1.5, 0.5], sees_leader: true}
  - {id: 2, offset_m: [-1.2, -2.0, 0.0], start_m: [-3.2, -3.9, 0.4], neighbours: [1]}
  - {id: 3, offset_m: [1.2, -2.0, 0.0],  start_m: [3.5, -3.8, -0.4], neighbours: [1]}
limits: {max_speed_mps: 5, max_vertical_speed_mps: 2, min_separation_m: 1.0}
