# Drone 2 on a Raspberry Pi 5 (or Pi 4 with dtoverlay=disable-bt); install as /etc/ddsmc/drone-2.yaml and run ddsmc-agent@2.
# Check it on the ground first: `ddsmc config check configs/field/drone-2.yaml`.
swarm: field
drone_id: 2
mavlink:
  # Flight controller TELEM2 at 921600 baud (PX4: MAV_1_CONFIG=TELEM 2, SER_TEL2_BAUD=921600,
  # MAV_1_MODE=Onboard; MAV_SYS_ID=2: every drone needs its own system id).
  url: serial:///dev/ttyAMA0:921600
  connect_timeout_s: 60
  # `ddsmc preflight`'s rows before arming: a blocking one keeps the agent from arming (exit 3).
  preflight: block
origin:
  # The swarm's common NED origin (set to the take-off field; every drone and the leader use the same).
  lat_deg: 47.397742
  lon_deg: 8.545594
  alt_m: 488.0
zenoh:
  # TLS only (mutual, CN drone-2); the certificate must list 10.42.0.12 (ddsmc certs --host drone-2=10.42.0.12).
  # Every node listens; drone N dials the ground station and drones 1..N-1, so the mesh has one link
  # per pair and drone-to-drone traffic survives the loss of the ground station.
  mode: peer
  listen:
    - tls/0.0.0.0:7447
  connect:
    - tls/10.42.0.1:7447
    - tls/10.42.0.11:7447
rate_hz: 50
timing: {telemetry_rate_hz: 50}
timeouts:
  neighbour_s: 0.5
  own_state_s: 0.3
  leader_s: 0.5
  hold_before_land_s: 20
auto_takeoff: false
safety:
  # Mandatory in a field config: a box in the swarm frame (NED metres about the origin above).
  geofence: {north_m: [-200, 200], east_m: [-200, 200], down_m: [-60, -2]}
on_shutdown: hold
formation:
  scenario: swarm.yaml
