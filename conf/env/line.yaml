# Fig. 4: straight line from (500, 500, 100) to (789, 500, 116) m over the episode (about 9.65 m/s at V = 30).
trajectory:
  name: line
  speed_mps: null   # null: reach end_m at the last slot; a number: that speed along start->end
  start_m: [500.0, 500.0, 100.0]
  end_m: [789.0, 500.0, 116.0]
