# Fig. 4: starts at (0, 0, 333) m; each slot a random yaw change and pitch within +-15 deg (seeded).
trajectory:
  name: random
  speed_mps: 10.0
  start_m: [0.0, 0.0, 333.0]
  max_turn_deg: 15.0
  max_pitch_deg: 15.0
