"""Vehicle links: MAVLink telemetry in -> `Measurement`s, controller setpoints out. Message translation only.

A link sits between a `Transport` (datagrams) and the process loop (measurements and setpoints): it owns a
`MavlinkCodec`, knows which messages carry the measurement and which one carries the setpoint, and where the
vehicle is; the loop never sees a MAVLink message, so a new vehicle type is a new link, not a new loop.
`VehicleLink` is the interface; `SitlActuatorLink` speaks to sitl-plant (docs/protocol.md: "Vehicle links",
with what a PX4 or ArduPilot link does). The vehicle is pinned: its address (configured, or learnt once from its
first message) together with its system and component id; messages from anything else are counted in
`ignored` by reason and dropped. Each poll drains the socket and hands on only the newest frame.
"""
from __future__ import annotations

from typing import Protocol

from vehicle_interface.signing import signing_stats
from vehicle_interface.transport import Transport
from vehicle_interface.vehicle import VehicleParams

from .actuators import normalized_controls
from .codec import (COMP_ID_AUTOPILOT, COMP_ID_ONBOARD_COMPUTER, MAV_STATES_ENDED, MISSION_STATE_ACTIVE,
                    MODE_FLAG_ARMED, MSG_ID_HEARTBEAT, MSG_ID_HIGHRES_IMU, MSG_ID_ODOMETRY, MSG_ID_STATUSTEXT,
                    MavlinkCodec)
from .measurement import Measurement


def _time_usec(m: Measurement) -> int:
    return m.time_usec


def _address_text(addr):
    return f"{addr[0]}:{addr[1]}" if isinstance(addr, tuple) else addr


class VehicleLink(Protocol):
    vehicle_address: object
    telemetry_messages: int
    vehicle_ended: str | None         # set when the vehicle says it stops (the loop exits 0 on it)
    vehicle_armed: bool | None        # the vehicle's last HEARTBEAT armed flag (None: none yet)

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
    DRAIN_LIMIT = 256           # datagrams read per poll at most (the loop's housekeeping still runs)

    def __init__(self, transport: Transport, vehicle: VehicleParams, system_id: int = 2,
                 target_system: int = 1, target_component: int = COMP_ID_AUTOPILOT, vehicle_address=None,
                 component_id: int = COMP_ID_ONBOARD_COMPUTER):
        self.transport = transport
        self.vehicle = vehicle
        # the frame's two messages are unpacked, and HEARTBEAT, STATUSTEXT (1 Hz, rare) for the end of the run;
        # the other streams are CRC-checked and counted
        self.codec = MavlinkCodec(system_id, component_id,
                                  wanted=(MSG_ID_HIGHRES_IMU, MSG_ID_ODOMETRY, MSG_ID_HEARTBEAT, MSG_ID_STATUSTEXT))
        self.target_system, self.target_component = target_system, target_component
        self.vehicle_address = vehicle_address
        # the address datagrams must come from (recvfrom's form); None until learnt from the first message
        self.pinned_address = transport.resolve(vehicle_address) if vehicle_address is not None else None
        self.telemetry_messages = 0
        self.ignored = {"wrong_address": 0, "wrong_system": 0, "wrong_component": 0}
        self.superseded_frames = 0      # complete frames not handed on: a newer one came in the same poll
        self.vehicle_armed = None
        self.datagrams = 0
        self._imu = {}                  # time_usec -> specific force (HIGHRES_IMU seen, kept for re-sends)
        self._odom = {}                 # time_usec -> ODOMETRY message still waiting for its HIGHRES_IMU
        self._ready = []
        self.vehicle_ended = None       # the vehicle's last STATUSTEXT (or its state) once it said it stops
        self._last_text = None

    # -- in ------------------------------------------------------------------------------------------------
    @property
    def foreign_messages(self) -> int:
        return sum(self.ignored.values())

    def on_datagram(self, data: bytes, addr) -> None:
        self.datagrams += 1
        pinned = self.pinned_address
        if pinned is not None and addr != pinned:
            self.ignored["wrong_address"] += 1
            return
        from_vehicle = False
        target, target_comp = self.target_system, self.target_component
        for mid, src, comp, msg in self.codec.decode(data):
            if src != target or comp != target_comp:
                self.ignored["wrong_system" if src != target else "wrong_component"] += 1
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
            elif mid == MSG_ID_STATUSTEXT:
                self._last_text = msg.text
            elif mid == MSG_ID_HEARTBEAT:
                self.vehicle_armed = bool(msg.base_mode & MODE_FLAG_ARMED)
                if msg.system_status in MAV_STATES_ENDED:
                    self.vehicle_ended = self._last_text or f"HEARTBEAT system_status {msg.system_status}"
        if from_vehicle and pinned is None:     # learnt once, then pinned
            self.vehicle_address = self.pinned_address = addr

    @staticmethod
    def _measurement(o, sf) -> Measurement:
        """The floats exactly as decoded (float32 on the wire): no further processing."""
        return Measurement(o.time_usec, (o.x, o.y, o.z), (o.vx, o.vy, o.vz), tuple(o.q),
                           (o.rollspeed, o.pitchspeed, o.yawspeed), sf)

    def poll(self, timeout_s: float) -> list[Measurement]:
        """The newest complete frame received (waiting at most timeout_s for a datagram, then draining what is
        queued behind it: the controller never flies on old frames); older ones are counted as superseded."""
        batch = self.transport.recv(timeout_s)
        if batch:
            batch += self.transport.recv_pending(self.DRAIN_LIMIT)
        for data, addr in batch:
            self.on_datagram(data, addr)
        ready, self._ready = self._ready, []
        if len(ready) > 1:
            self.superseded_frames += len(ready) - 1
            ready = [max(ready, key=_time_usec)]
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
                "rejected_datagrams": dict(self.codec.rejected),
                "telemetry_messages": self.telemetry_messages, "foreign_messages": self.foreign_messages,
                "ignored_by_reason": dict(self.ignored), "superseded_frames": self.superseded_frames,
                "vehicle_address": _address_text(self.pinned_address), "signing": signing_stats(self.transport)}

    def close(self) -> None:
        self.transport.close()
