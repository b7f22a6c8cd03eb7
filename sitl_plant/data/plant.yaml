# Default plant configuration. Copy it, edit it and pass it with --config: a user's file replaces this one whole.
vehicle: default          # the packaged vehicle.yaml, or a path to your own
fidelity: paper           # paper: the paper's model, Eqs. (1)-(7); rigid_body: quaternion rigid body, 4 rotors
                          # (mixer, clipping, motor lag, body drag; needs the vehicle file's rotors: section)
physics_rate_hz: 1000.0   # fixed-step RK4
frame_rate_hz: 500.0      # one ODOMETRY + HIGHRES_IMU frame (and one setpoint) per control step
coupling: force           # force: wind force in Eqs. (1)-(3); matched: q'''' = v + d with d = F/m (README; paper only)
seed: 1
wind:
  turbulence: none        # none | light | moderate | severe | custom  (W20 15, 30, 45 kt)
  airspeed_floor_m_s: 1.0
  advection: mean_wind    # mean_wind: the field passes at max(mean wind, floor), the same gusts for every
                          # controller; air_relative: at the vehicle's speed relative to the mean wind
  mean_speed_m_s: 0.0
  mean_from_deg: 0.0
  drag_n_s_m: [0.25, 0.25, 0.25]   # paper fidelity; rigid_body uses the vehicle file's rotors.body_drag_n_s_m
  constant_force_ned_n: [0.0, 0.0, 0.0]
  sine_force_amplitude_ned_n: [0.0, 0.0, 0.0]
  sine_force_frequency_hz: 0.0
  matched_thrust_leak_rad_s: 0.5   # matched coupling: the thrust channel of Delta^-1 d is high-passed below this
ground:                   # touchdown limits (docs/ground.md): above either, a touchdown is a crash
  crash_speed_m_s: 3.0    # impact speed |v|: a 0.46 m free fall, ~4x the firmwares' landing speeds
  crash_tilt_deg: 60.0    # tilt of body up from vertical: PX4's failure detector FD_FAIL_R / FD_FAIL_P
crash:                    # the run ends "crashed" (exit 4) past any of these (sitl_plant.crash), or on a crash
  max_tilt_deg: 60.0      # touchdown or a non-finite state; tilt of body up from vertical: PX4's FD_FAIL_R / _P
  box:                    # the flight box around home: a fly-away or a kilometre slide, never a mission
    horizontal_m: 10000.0
    up_m: 1000.0
imu:
  accel_noise_std_m_s2: 0.0
  gyro_noise_std_rad_s: 0.0
  accel_bias_frd_m_s2: [0.0, 0.0, 0.0]
  gyro_bias_frd_rad_s: [0.0, 0.0, 0.0]
mavlink:
  system_id: 1
  component_id: 1
  controller_system_id: 2
  controller_component_id: 191      # setpoints only from this system AND component (offboard-ctrl's 191)
  controller_source_address: none   # HOST:PORT setpoints must come from; none: pinned to the first valid sender
  listen_host: 127.0.0.1            # the interface to bind; 0.0.0.0 (every interface) is an explicit choice
  listen_port: 14560
  controller_address: 127.0.0.1:14540
  gcs_address: 127.0.0.1:14550
  home_lat_deg: 47.397742
  home_lon_deg: 8.545594
  home_alt_m: 488.0
  heartbeat_rate_hz: 1.0
  attitude_rate_hz: 50.0
  position_rate_hz: 50.0
  sys_status_rate_hz: 1.0
  gps_rate_hz: 5.0                  # GPS_RAW_INT (the pymavlink tools' flight time needs it)
  extended_sys_state_rate_hz: 1.0   # landed state, as PX4 streams it
  home_position_rate_hz: 0.5        # PX4's rate; 0: on request only (ArduPilot's way)
  battery_status_rate_hz: 1.0       # only when a battery is modelled
  dialect: generic                  # generic (the paper's native thrust/torque, today's), px4 or ardupilot
  gcs_system_ids: [255, 245]        # may command besides the controller: QGC/MAVProxy 255, MAVSDK 245
  # every stream's rate (Hz, in simulated time; in wall time before the controller's first answer); 0
  # disables it; MAV_CMD_SET_MESSAGE_INTERVAL changes them at run time (docs/protocol.md)
clock:
  mode: lockstep
  resend_after_wall_s: 0.05
  give_up_after_wall_s: 10.0
  setpoint_timeout_sim_s: 1.0
  # realtime: a setpoint whose time_usec is older than this (simulated s) is stale, not applied; 3 frames at
  # 500 Hz: the answer to frame k may arrive during frame k+1 on a loaded machine, never 3 frames late on a
  # healthy link, while 6 ms of a raw torque cannot tip the vehicle far (docs/protocol.md, Clocks)
  max_setpoint_age_sim_s: 0.006
  hold_after_sim_s: 0.006   # realtime: no fresh setpoint for this long: position hold until the timeout
  # lockstep: after sending a frame, poll the socket this long (wall seconds) before sleeping in select().
  # Worth it only when the controller has a CPU of its own (a sleeping CPU takes ~0.1 ms to wake on a VM);
  # never on one shared CPU. sitl-mission fly sets it itself (README: "How a lockstep pair waits").
  spin_wait_wall_s: 0.0
# px4 / ardupilot dialects only (the generic dialect never reads them):
# fence: a box around home, breached -> the dialect's GF_ACTION / FENCE_ACTION; null: no fence (both firmwares
#   ship with the fence off). Example: {north_m: [-100, 100], east_m: [-100, 100], max_height_m: 50}
fence: null
# battery: a constant-current battery (sitl_plant.battery); null: not modelled (no BATTERY_STATUS, no battery
#   failsafe), because the paper's experiments have no battery. Example: {capacity_mah: 5000, cells: 4,
#   full_cell_v: 4.2, empty_cell_v: 3.5, armed_current_a: 20, idle_current_a: 0.5, start_remaining_01: 1.0}
battery: null
# sitl-plant --physics-for ardupilot-json only (docs/protocol.md, "ArduPilot JSON physics"): where the plant
#   listens for ArduPilot SITL's servo packets, and ArduCopter's MOT_* values whose thrust curve the rotors follow
#   (the PWM -> thrust map inverts ArduCopter's; keep them equal to the firmware's parameters)
ardupilot_json:
  listen_host: 127.0.0.1
  listen_port: 9002           # SITL sends to 9002 + 10 * instance (arducopter -I N)
  pwm_min_us: 1000.0          # MOT_PWM_MIN (ArduCopter's 0 means RC3_MIN: 1000 in copter.parm)
  pwm_max_us: 2000.0          # MOT_PWM_MAX (0: RC3_MAX, 2000)
  spin_min: 0.15              # MOT_SPIN_MIN
  spin_max: 0.95              # MOT_SPIN_MAX
  thrust_expo: 0.65           # MOT_THST_EXPO
  give_up_after_wall_s: 10.0  # after the first packet: exit 3 after this long without one
  max_messages: 10            # malformed / restarted packets: the first this many reported, the rest counted
