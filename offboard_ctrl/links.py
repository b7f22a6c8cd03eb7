"""Vehicle links: MAVLink telemetry in -> `Measurement`s, controller setpoints out. Message translation only.

A link sits between a `Transport` (datagrams) and the process loop (measurements and setpoints). It owns a
`MavlinkCodec`, knows which MAVLink messages carry the measurement and which one carries the setpoint, and
where the vehicle is. The loop never sees a MAVLink message; a new vehicle type is a new link, not a new
loop.

The interface (`VehicleLink`):
    poll(timeout_s) -> list[Measurement]       receive (at most timeout_s of waiting), decode, pair, return
    on_datagram(data, addr) -> None             feed one datagram (poll calls it; tests may call it directly)
    send_setpoint(time_usec, thrust_n, torque_flu_nm) -> tuple   thrust N, torques N m about body
                                                forward-left-up (the controller's frame); returns what went on
                                                the wire; ValueError (nothing sent) if it is not finite
    send_status(text, severity) -> None          STATUSTEXT
    send_mission_current(seq, total, state=ACTIVE) -> None
    send_heartbeat() -> bool                     the controller's own HEARTBEAT (call at 1 Hz); False if the
                                                vehicle's address is not known yet (nothing sent)
    vehicle_address                              where setpoints go (None until known)
    telemetry_messages                           count of messages from the vehicle (liveness)
    stats() -> dict                              counters for the summary
    close()

`SitlActuatorLink` (this project's sitl-plant, lockstep): a frame is HIGHRES_IMU + ODOMETRY with the same
time_usec from (target_system, any component); the answer is SET_ACTUATOR_CONTROL_TARGET (139) group 0,
stamped with the frame's time_usec: controls = actuators.normalized_controls (roll, pitch, yaw torque about
FRD in -1..1, thrust 0..1 of max_thrust_n). The vehicle address is learnt from the source of the datagrams
that carry its messages (MAVSDK's udp-server behaviour) unless given.

What a real-autopilot link would do (not written; the interface above is the one it implements):

- PX4 v1.14+ / ArduPilot Copter have no thrust/torque input over MAVLink; the lowest is SET_ATTITUDE_TARGET
  (82) with type_mask 128 (ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE: use body_roll/pitch/yaw_rate, FRD,
  rad/s, and thrust 0..1). `send_setpoint` would turn (thrust_n, torque_flu_nm) into a rate setpoint by
  integrating Euler's equation over a short horizon T from the last measured rates, converted to FRD
  (omega_sp = omega + T J^-1 (tau - omega x J omega)), and thrust_n / max_thrust_n (or the vehicle's
  hover-thrust calibration) as `thrust`; q = [1, 0, 0, 0] (ignored). Telemetry: the same ODOMETRY +
  HIGHRES_IMU, requested with MAV_CMD_SET_MESSAGE_INTERVAL (511) at the control rate; frames are not
  lockstep (answer the newest, never re-send, time_usec is the autopilot's boot clock: the mission time base
  is the first frame's time).
- PX4 OFFBOARD: stream setpoints (>= 2 Hz, MAVSDK uses 20 Hz) before switching, then MAV_CMD_DO_SET_MODE
  (176) with param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1), custom main mode 6 (custom_mode = 6 << 16, i.e.
  param2 = 6), then arm with MAV_CMD_COMPONENT_ARM_DISARM (400); keep streaming: a gap longer than
  COM_OF_LOSS_T (1 s) triggers the offboard-loss failsafe. The link would stream the last (or the hover)
  setpoint from its own timer when the controller is stale.
- ArduPilot Copter: mode GUIDED_NOGPS (custom_mode 20) via MAV_CMD_DO_SET_MODE, parameter GUID_OPTIONS with
  bit 3 (value 8) set so `thrust` is thrust rather than a climb rate; all three body rates given together
  (type_mask 128 satisfies this); resend faster than GUID_TIMEOUT (3 s).
- Both: HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER from MAV_COMP_ID_ONBOARD_COMPUTER, target the autopilot's
  (system, component 1); optionally MAVLink 2 signing (codec.mav.setup_signing).
"""
from __future__ import annotations

from typing import Protocol

from vehicle_interface.transport import Transport

from .actuators import normalized_controls
from .codec import (COMP_ID_AUTOPILOT, COMP_ID_ONBOARD_COMPUTER, MISSION_STATE_ACTIVE, MSG_ID_HIGHRES_IMU,
                    MSG_ID_ODOMETRY, MavlinkCodec)
from .config import VehicleModel
from .measurement import Measurement


class VehicleLink(Protocol):
    vehicle_address: object
    telemetry_messages: int

    def on_datagram(self, data: bytes, addr) -> None: ...

    def poll(self, timeout_s: float) -> list[Measurement]: ...

    def send_setpoint(self, time_usec: int, thrust_n: float, torque_flu_nm) -> tuple: ...

    def send_status(self, text: str, severity: int) -> None: ...

    def send_mission_current(self, seq: int, total: int, state: int = MISSION_STATE_ACTIVE) -> None: ...

    def send_heartbeat(self) -> bool: ...

    def stats(self) -> dict: ...

    def close(self) -> None: ...


class SitlActuatorLink:
    """The sitl-plant vehicle: ODOMETRY + HIGHRES_IMU frames in, SET_ACTUATOR_CONTROL_TARGET group 0 out."""

    PENDING_FRAMES = 8          # unmatched half-frames kept (by time_usec)

    def __init__(self, transport: Transport, vehicle: VehicleModel, system_id: int = 2,
                 target_system: int = 1, target_component: int = COMP_ID_AUTOPILOT, vehicle_address=None,
                 component_id: int = COMP_ID_ONBOARD_COMPUTER):
        self.transport = transport
        self.vehicle = vehicle
        # only the frame's two messages are unpacked; the vehicle's streams are CRC-checked and counted
        self.codec = MavlinkCodec(system_id, component_id, wanted=(MSG_ID_HIGHRES_IMU, MSG_ID_ODOMETRY))
        self.target_system, self.target_component = target_system, target_component
        self.vehicle_address = vehicle_address
        self._learn_address = vehicle_address is None
        self.telemetry_messages = 0
        self.foreign_messages = 0       # from other systems: ignored
        self.datagrams = 0
        self._imu = {}                  # time_usec -> specific force (HIGHRES_IMU seen, kept for re-sends)
        self._odom = {}                 # time_usec -> ODOMETRY message still waiting for its HIGHRES_IMU
        self._ready = []

    # -- in ------------------------------------------------------------------------------------------------
    def on_datagram(self, data: bytes, addr) -> None:
        self.datagrams += 1
        from_vehicle = False
        target = self.target_system
        for mid, src, _comp, msg in self.codec.decode(data):
            if src != target:
                self.foreign_messages += 1
                continue
            from_vehicle = True
            self.telemetry_messages += 1
            if mid == MSG_ID_HIGHRES_IMU:
                t = msg.time_usec
                sf = self._imu[t] = (msg.xacc, msg.yacc, msg.zacc)
                odom = self._odom.pop(t, None)
                if odom is not None:
                    self._ready.append(self._measurement(odom, sf))
                if len(self._imu) > self.PENDING_FRAMES:
                    del self._imu[next(iter(self._imu))]
            elif mid == MSG_ID_ODOMETRY:
                t = msg.time_usec
                sf = self._imu.get(t)
                if sf is not None:
                    self._ready.append(self._measurement(msg, sf))
                else:
                    self._odom[t] = msg
                    if len(self._odom) > self.PENDING_FRAMES:
                        del self._odom[next(iter(self._odom))]
        if from_vehicle and self._learn_address:
            self.vehicle_address = addr

    @staticmethod
    def _measurement(o, sf) -> Measurement:
        """The floats exactly as decoded (float32 on the wire): no further processing."""
        return Measurement(o.time_usec, (o.x, o.y, o.z), (o.vx, o.vy, o.vz), tuple(o.q),
                           (o.rollspeed, o.pitchspeed, o.yawspeed), sf)

    def poll(self, timeout_s: float) -> list[Measurement]:
        for data, addr in self.transport.recv(timeout_s):
            self.on_datagram(data, addr)
        ready, self._ready = self._ready, []
        return ready

    # -- out -----------------------------------------------------------------------------------------------
    def _send(self, data: bytes) -> bool:
        if self.vehicle_address is None:
            return False
        self.transport.send(data, self.vehicle_address)
        return True

    def send_setpoint(self, time_usec: int, thrust_n: float, torque_flu_nm) -> tuple:
        controls = normalized_controls(thrust_n, torque_flu_nm, self.vehicle)    # ValueError if not finite
        self._send(self.codec.actuator_control_target(time_usec, 0, self.target_system, self.target_component,
                                                      controls))
        return controls

    def send_status(self, text: str, severity: int) -> None:
        self._send(self.codec.statustext(text, severity))

    def send_mission_current(self, seq: int, total: int, state: int = MISSION_STATE_ACTIVE) -> None:
        self._send(self.codec.mission_current(seq, total, state))

    def send_heartbeat(self) -> bool:
        return self._send(self.codec.heartbeat())

    def stats(self) -> dict:
        return {"datagrams": self.datagrams, "malformed_datagrams": self.codec.malformed,
                "telemetry_messages": self.telemetry_messages, "foreign_messages": self.foreign_messages}

    def close(self) -> None:
        self.transport.close()
