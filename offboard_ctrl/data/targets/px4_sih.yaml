# Target: PX4 SITL with its SIH quadrotor (../shared/autopilots/px4-sitl-sih.tgz), OFFBOARD mode.
# Sources of the numbers: comments here, px4_sih_vehicle.yaml, docs/real_autopilot.md.
name: px4-sih
autopilot: px4
vehicle: px4_sih_vehicle.yaml       # relative to this file
setpoint:
  kind: rates                       # rates | attitude: see docs/real_autopilot.md for the measured difference
  horizon_s: [0.059, 0.059, 0.375]   # T per axis (roll, pitch, yaw) = J / (K_P tau_unit), setpoint_path.matched_horizon_s:
                                    # MC_ROLLRATE_P 0.15, MC_YAWRATE_P 0.2; PX4's allocator scales a unit roll torque
                                    # to motor outputs +-1/sqrt(2) (ControlAllocationPseudoInverse), 4 x 0.707 x
                                    # SIH_L_ROLL SIH_T_MAX = 2.83 N m, a unit yaw torque to +-1, 4 SIH_Q_MAX = 0.4 N m:
                                    # 0.025 / (0.15 x 2.83) and 0.03 / (0.2 x 0.4)
  thrust_curve:
    # PX4 takes the collective thrust as linear in force; THR_MDL_FAC 0 (default, unset for SIH) maps it to the
    # motor output unchanged, and SIH's rotors are linear in that output: the chain is linear.
    hover_thrust_01: 0.4903325      # m g / (4 SIH_T_MAX) = 9.80665 / 20: what the hover thrust estimator
                                    # (MPC_USE_HTE 1) learns; the parameter MPC_THR_HOVER starts at 0.5
    firmware_expo: 0.0              # THR_MDL_FAC
    spin_min_01: 0.0                # PX4's multicopter outputs span 0..1 of the motor range
    spin_max_01: 1.0
    motor_expo: 0.0                 # SIH: thrust = SIH_T_MAX u
    motor_actuator_range_01: [0.0, 1.0]
    angle_boost: false              # PX4 offboard passes the thrust through (no 1 / cos(tilt))
envelope:
  max_tilt_deg: 60.0                # beyond MPC_TILTMAX_AIR (45), which offboard rate / attitude modes do not apply
  max_body_rate_deg_s: 360.0        # MC_ROLLRATE_MAX is 220
  max_thrust_01: 0.95
  geofence_half_width_m: 20.0       # north and east of the takeoff point
  geofence_max_up_m: 15.0
  geofence_max_down_m: 1.0          # below the takeoff point (estimator drift on the ground)
handshake:
  heartbeat_timeout_s: 30.0         # PX4 SITL boots in a few seconds
  step_timeout_s: 30.0
  stream_before_switch_s: 1.5       # PX4 needs > 2 Hz for > 1 s before it accepts OFFBOARD
  link_loss_timeout_s: 1.0          # COM_OF_LOSS_T is 1.0 s on the autopilot's side
telemetry:                          # SIH runs at 250 Hz
  local_position_ned_hz: 250.0
  attitude_quaternion_hz: 250.0
  highres_imu_hz: 250.0
  scaled_imu_hz: 0.0
  odometry_hz: 0.0
imu:                                # the accelerometer's path: docs/real_autopilot.md, "Noisy IMUs on real autopilots"
  accel_filter: complementary       # off | lowpass | complementary (f_model from the commanded thrust)
  accel_cutoff_hz: 2.0
  accel_filter_order: 2
