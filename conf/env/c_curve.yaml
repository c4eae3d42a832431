# Fig. 4 / 9 / 11: constant-turn arc sweeping 180 deg over the episode [D].
trajectory:
  name: c_curve
  speed_mps: 10.0
  start_m: [500.0, 500.0, 100.0]
  sweep_deg: 180.0
  heading_deg: 0.0
