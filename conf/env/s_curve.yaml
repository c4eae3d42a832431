# Figs. 4-10, 12: two opposite arcs ("S") [D]; speed is the x-axis of Fig. 5.
trajectory:
  name: s_curve
  speed_mps: 10.0
  start_m: [500.0, 500.0, 100.0]
  sweep_deg: 180.0
  heading_deg: 0.0
