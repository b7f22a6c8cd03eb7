# The paper's Experiment 1 (Section 4.1): hover at [1, -1, 2] (z-up) with R_psi = 0, 31 s.
# It starts at the hover point (the paper's small x, y, z IAE rule out an initial position error) and at
# psi0 = pi/4 (its psi IAE 1.571 = pi/2 = 2 psi0 for the (s + 1)^2 yaw loop).
name: hover
frame: zup
start: {position_m: [1.0, -1.0, 2.0], yaw_deg: 45.0}
acceptance_radius_m: 0.1
waypoints:
  - {position_m: [1.0, -1.0, 2.0], hold_s: 31.0, yaw_deg: 0.0}
