# Target: ArduCopter SITL (../shared/autopilots/ardupilot-copter-sitl.tgz) flying this project's plant as its
# physics (sitl-plant --physics-for ardupilot-json, rigid_body fidelity), GUIDED_NOGPS with GUID_OPTIONS = 8.
# Sources of the numbers: comments here, docs/real_autopilot.md.
name: ardupilot-json
autopilot: ardupilot
vehicle: default                    # the plant's own vehicle (vehicle_interface/data/vehicle.yaml, rigid_body rotors)
setpoint:
  kind: rates                       # rates | attitude: see docs/real_autopilot.md for the measured difference
  horizon_s: [0.041, 0.041, 0.233]   # T per axis (roll, pitch, yaw) = J / (K_P tau_unit), setpoint_path.matched_horizon_s:
                                    # ATC_RAT_RLL_P 0.135, ATC_RAT_YAW_P 0.3 (copter.parm); AP_MotorsMatrix's quad X
                                    # factors are +-0.5 of each rotor's thrust, so a unit roll torque is 4 x 0.5 x
                                    # 3.67875 N x 0.1414 m = 1.04 N m, a unit yaw torque 4 x 0.5 x 3.67875 N x 0.02 m
                                    # = 0.147 N m (the plant's rotors): 0.005796 / (0.135 x 1.04), 0.010296 / (0.3 x 0.147)
  thrust_curve:
    # GUID_OPTIONS bit 3: the thrust goes to AP_Motors as throttle, which linearises it with MOT_THST_EXPO onto
    # MOT_SPIN_MIN..MAX (AP_MotorsMulticopter::thrust_to_actuator; battery scaling at nominal voltage);
    # the plant's rotor model takes the PWM back through the same curve on the same range, so thrust is linear
    # in t. If the plant's PWM -> thrust map changes, motor_expo / motor_actuator_range_01 change with it.
    hover_thrust_01: 0.4            # m g / max_thrust_n = 0.6 x 9.81 / 14.715: what MOT_HOVER_LEARN 2 learns
                                    # (copter.parm starts MOT_THST_HOVER at 0.39; the firmware default is 0.35)
    firmware_expo: 0.65             # MOT_THST_EXPO (copter.parm and firmware default)
    spin_min_01: 0.15               # MOT_SPIN_MIN (firmware default)
    spin_max_01: 0.95               # MOT_SPIN_MAX (firmware default)
    motor_expo: 0.65
    motor_actuator_range_01: [0.15, 0.95]
    angle_boost: true               # mode_guided.cpp: set_throttle_out(thrust, apply_angle_boost = true), and
                                    # ATC_ANGLE_BOOST = 1: the firmware divides by cos(tilt)
envelope:
  max_tilt_deg: 60.0                # beyond ANGLE_MAX (30), which GUIDED_NOGPS attitude / rate targets do not apply
  max_body_rate_deg_s: 360.0
  max_thrust_01: 0.95
  geofence_half_width_m: 20.0
  geofence_max_up_m: 15.0
  geofence_max_down_m: 1.0
handshake:
  heartbeat_timeout_s: 30.0
  step_timeout_s: 120.0             # ArduCopter streams no LOCAL_POSITION_NED until its EKF has a position: ~45 s of
                                    # simulated time after boot (GPS checks, gyro bias), slower than real time with
                                    # JSON physics on a busy machine
  stream_before_switch_s: 1.0
  link_loss_timeout_s: 1.0
telemetry:                          # ArduCopter's main loop runs at 400 Hz; streams are asked for at 200 Hz
  local_position_ned_hz: 200.0
  attitude_quaternion_hz: 200.0
  highres_imu_hz: 0.0
  scaled_imu_hz: 200.0
  odometry_hz: 0.0
imu:                                # the accelerometer's path: docs/real_autopilot.md, "Noisy IMUs on real autopilots"
  accel_filter: complementary       # off | lowpass | complementary (f_model from the commanded thrust)
  accel_cutoff_hz: 2.0
  accel_filter_order: 2
