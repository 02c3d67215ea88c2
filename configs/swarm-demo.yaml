# The demo swarm: the paper's 5-drone topology (only drone 1 hears the leader), flying a 20 m
# circle at 1 m/s, 10 m above the swarm origin. Every configs/drone-N.yaml points here, so all
# agents (and `ddsmc experiment`) fly one definition. Calm air: wind belongs to the simulator.
name: swarm-demo
duration_s: 60
rate_hz: 50
controller: {type: ddsmc}
leader: {trajectory: {type: circle, radius_m: 20, speed_mps: 1.0, altitude_m: 10}}
drones:
  - {id: 1, offset_m: [0.0, -2.0, 0.0],  start_m: [2.2, -4.4, 0.0],  sees_leader: true}
  - {id: 2, offset_m: [-1.2, -4.0, 0.0], start_m: [-3.6, -5.8, 0.0], neighbours: [1]}
  - {id: 3, offset_m: [1.2, -4.0, 0.0],  start_m: [3.8, -2.4, 0.0],  neighbours: [1]}
  - {id: 4, offset_m: [-2.4, -6.0, 0.0], start_m: [-1.0, -8.8, 0.0], neighbours: [2]}
  - {id: 5, offset_m: [2.4, -6.0, 0.0],  start_m: [4.9, -7.6, 0.0],  neighbours: [3, 2]}
