# The ground station (install as /etc/ddsmc/ground.yaml): what `ddsmc dashboard --config` joins with.
# The leader runs on this machine (ddsmc-leader.service, listening on tls/0.0.0.0:7447); the dashboard
# and `ddsmc logs collect` dial it and every drone as the `ground` identity (TLS files in tls_dir: ca.pem,
# ground.pem, ground-key.pem): the leader exits after each mission, and the logs are collected after it.
# The leader's certificate must list 10.42.0.1:
#   ddsmc certs --swarm field --drones 1-3 --host leader=10.42.0.1 --host ground=10.42.0.1 ...
swarm: field
scenario: swarm.yaml
zenoh:
  mode: peer
  # It also listens (port 7448: the leader has 7447), so drones that come up after it dial it themselves
  # (they learn of it by gossip): Zenoh 1.10 does not keep dialling a peer endpoint that was down when the
  # session opened once another link is up, and drone states forwarded by the leader are refused by the
  # ACL (only drone-i may put drone/i/state). docs/decisions/0122.
  listen:
    - tls/0.0.0.0:7448
  connect:
    - tls/10.42.0.1:7447
    - tls/10.42.0.11:7447
    - tls/10.42.0.12:7447
    - tls/10.42.0.13:7447
  tls_dir: /etc/ddsmc/tls
dashboard:
  # A tablet on the field network opens http://10.42.0.1:9090/ (the command prints the full URL).
  bind: 10.42.0.1
  web_port: 9090
  grpc_port: 9876
