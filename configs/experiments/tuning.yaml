# Tuning scenario: the paper-gust-7 flight on PX4's default plant with PX4 SITL's estimate errors,
# tuning seeds only. Every controller is tuned here with the same procedure and budget
# (sitl/tuning.py); no report uses these seeds.
name: tuning
duration_s: 70
rate_hz: 50
seeds: [1, 2]             # tuning seeds; every report uses other seeds
controller: {type: ddsmc}
leader: {trajectory: {type: circle, radius_m: 20, speed_mps: 1.0, altitude_m: 10}}
drones:
  - {id: 1, offset_m: [0.0, -2.0, 0.0],  start_m: [2.2, -4.4, 0.6],  sees_leader: true}
  - {id: 2, offset_m: [-1.2, -4.0, 0.0], start_m: [-3.6, -5.8, -0.5], neighbours: [1]}
  - {id: 3, offset_m: [1.2, -4.0, 0.0],  start_m: [3.8, -2.4, 0.4],  neighbours: [1]}
  - {id: 4, offset_m: [-2.4, -6.0, 0.0], start_m: [-1.0, -8.8, -0.6], neighbours: [2]}
  - {id: 5, offset_m: [2.4, -6.0, 0.0],  start_m: [4.9, -7.6, 0.5],  neighbours: [3, 2]}
wind: {mean_mps: 2, max_mps: 3, direction_deg: 45, gust: {t_s: 26, duration_s: 0.5, peak_mps: 7}}
variation: {start_m: 0.5, gust_time_s: 2.0}   # the tuning seeds vary starts and gust times too
# The loop the law closes through the agent: PX4's plant plus the agent's own path (a neighbour's
# state one tick old, the sample's age, the setpoint's way to the vehicle). The full stack's error
# is the batch's with 40 ms more latency (decision 0044); tuned here, the gains keep that margin.
plant: {latency_s: 0.105}
