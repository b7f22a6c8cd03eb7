# The paper's quadrotor (its parameters, taken from its ref. [6]). Read by both the plant and the controller.
name: paper-quadrotor
mass_kg: 0.6
inertia_kg_m2: {x: 0.005796, y: 0.005796, z: 0.010296}
gravity_m_s2: 9.81
# Actuator limits used to scale SET_ACTUATOR_CONTROL_TARGET (thrust 0..1, torques -1..1).
# 2.5 m g of thrust; torques of a 0.2 m-arm X frame with that thrust (documented in README).
max_thrust_n: 14.715
max_torque_nm: {roll: 0.5, pitch: 0.5, yaw: 0.1}
# Rotors, for the plant's rigid_body fidelity only (the paper fidelity and the controller ignore them; see
# sitl_plant/rigid_body.py). X frame, rotors at +-45 degrees, spins alternating. Derived from the numbers above:
# - arm 0.2 m: with each rotor (motor, prop, ESC, arm tip) a point mass m_r at the arm's end, Iz = 4 m_r arm^2
#   gives m_r = 0.064 kg, whose share of Ix is 2 m_r arm^2 = 0.00515 of 0.005796 (the rest: the 0.34 kg body);
# - 4 x 3.67875 N = max_thrust_n; at hover (1.4715 N each) the 0.5 N m roll/pitch limit needs 0.88 N of
#   differential thrust per rotor: reachable without clipping;
# - c_q 0.02 m (k_m / k_f; 0.01-0.025 m for small props): the 0.1 N m yaw limit needs 1.25 N per rotor at hover
#   (c_q >= 0.017 m keeps it inside [0, T_max]); the most yaw the rotors can give is 2 c_q T_max = 0.147 N m;
# - motor lag 0.03 s on each rotor's thrust; body drag 0.25 N s/m per body axis, the paper fidelity's drag_n_s_m.
rotors:
  arm_length_m: 0.2
  max_rotor_thrust_n: 3.67875
  torque_to_thrust_m: 0.02
  motor_time_constant_s: 0.03
  body_drag_n_s_m: [0.25, 0.25, 0.25]
