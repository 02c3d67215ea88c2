# Field formation for the paper's three-drone experiment, shared by every drone and the ground station
# (install as /etc/ddsmc/swarm.yaml; each drone-N.yaml points at it).
#
# Topology as in the paper: drone 1 alone sees the (virtual) leader; drones 2 and 3 follow drone 1.
# Offsets are NED metres relative to the leader. Drone 1 sits *on* the leader's point ([0, 0, 0]):
# the planned trajectory is then exactly the path drone 1 flies, which is what the operator checks on
# the map, and the offsets of 2 and 3 ([-1.2, -2, 0] and [1.2, -2, 0]) read the same whether taken
# relative to the leader or to drone 1, so both readings of the paper's table give this formation.
# Closest pair: 2-3 at 2.4 m; 1-2 and 1-3 at 2.33 m (limits.min_separation_m checks >= 1.5 m).
name: field-3
duration_s: 180
rate_hz: 50
controller: {type: ddsmc}
leader:
  # Slow circle at 5 m: big enough to exercise the controller, small enough for one field of view.
  trajectory: {type: circle, radius_m: 10, speed_mps: 1.0, altitude_m: 5}
drones:
  - {id: 1, offset_m: [0.0, 0.0, 0.0],   start_m: [0.0, 0.0, 0.0],   sees_leader: true}
  - {id: 2, offset_m: [-1.2, -2.0, 0.0], start_m: [-1.2, -2.0, 0.0], neighbours: [1]}
  - {id: 3, offset_m: [1.2, -2.0, 0.0],  start_m: [1.2, -2.0, 0.0],  neighbours: [1]}
limits:
  # Field limits are tighter than the simulator's defaults: a first flight, with a safety pilot.
  max_speed_mps: 3.0
  max_vertical_speed_mps: 1.0
  min_separation_m: 1.5
