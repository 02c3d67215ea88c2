# Drone 1 of the demo swarm (configs/swarm-demo.yaml), against PX4 SITL instance 0
# (`make px4_sitl` multi-vehicle: instance k sends MAVLink to 127.0.0.1:14540+k).
# Zenoh: peer mode, scouting off, explicit loopback endpoints: it listens on its own port and
# connects to the leader (7450) and to the neighbours it hears, so nothing else can join by accident.
# For a field deployment replace the endpoints with the drones' radio addresses or a router
# (mode: client, connect: [tcp/ROUTER:7447]).
swarm: demo
drone_id: 1
mavlink: {url: "udpin://0.0.0.0:14540"}
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
zenoh:
  mode: peer
  listen: ["tcp/127.0.0.1:7451"]
  connect: ["tcp/127.0.0.1:7450"]
  multicast: false
rate_hz: 50
timing: {telemetry_rate_hz: 50}
timeouts: {neighbour_s: 0.5, own_state_s: 0.3, leader_s: 0.5, loop_stall_s: 0.25, hold_before_land_s: 30}
limits: {max_speed_mps: 5.0, max_vertical_speed_mps: 2.0}
takeoff_altitude_m: 10
auto_takeoff: false
on_shutdown: hold
formation: {scenario: swarm-demo.yaml}
