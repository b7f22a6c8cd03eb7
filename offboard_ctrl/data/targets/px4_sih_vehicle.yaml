# PX4's SIH quadrotor X (SIH_VEHICLE_TYPE 0), from the parameter defaults of the shipped build
# (../shared/autopilots/px4-sitl-sih.tgz: etc/extras/parameters.json.xz; etc/init.d-posix/airframes/10040_sihsim_quadx
# sets none of them). SIH's model (src/modules/simulation/simulator_sih/sih.cpp): each rotor i gives SIH_T_MAX u_i
# along body -z (u_i the motor output 0..1, lagged by SIH_T_TAU 0.05 s); M_x = SIH_L_ROLL SIH_T_MAX (-u0 + u1 + u2 - u3),
# M_y = SIH_L_PITCH SIH_T_MAX (u0 - u1 + u2 - u3), M_z = SIH_Q_MAX (u0 + u1 - u2 - u3); drag -SIH_KDV v
# (1 N per m/s), angular damping -SIH_KDW omega (0.025 N m per rad/s). No rotors section: the controller does not
# read one.
name: px4-sih-quadx
mass_kg: 1.0                                   # SIH_MASS
inertia_kg_m2: {x: 0.025, y: 0.025, z: 0.03}   # SIH_IXX, SIH_IYY, SIH_IZZ (SIH_IXY = IXZ = IYZ = 0)
gravity_m_s2: 9.80665                          # CONSTANTS_ONE_G, what SIH integrates with
max_thrust_n: 20.0                             # 4 x SIH_T_MAX (5 N)
# the most each axis can give: roll/pitch 2 SIH_L_ROLL SIH_T_MAX = 2 x 0.2 m x 5 N, yaw 2 SIH_Q_MAX = 2 x 0.1 N m
max_torque_nm: {roll: 2.0, pitch: 2.0, yaw: 0.2}
