# The paper's Experiment 2 (Section 4.2): the square, from [-1, -1, 5] (z-up), 31 s.
name: square
frame: zup            # the paper's frame: x north, y west, z up (metres)
start: {position_m: [-1.0, -1.0, 5.0], yaw_deg: 0.0}
acceptance_radius_m: 0.1
waypoints:
  - {position_m: [0.0, 0.0, 5.0], hold_s: 5.0}     # 0 < t <= 5
  - {position_m: [-3.0, 0.0, 5.0], hold_s: 8.0}    # 5 < t <= 13
  - {position_m: [-3.0, -3.0, 5.0], hold_s: 8.0}   # 13 < t <= 21
  - {position_m: [0.0, -3.0, 5.0], hold_s: 8.0}    # 21 < t <= 29
  - {position_m: [0.0, 0.0, 5.0], hold_s: 2.0}     # 29 < t <= 31
