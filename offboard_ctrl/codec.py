"""The controller side's MAVLink 2 codec: its message set, and the ONE place on this side that touches bytes.

`MavlinkCodec(system_id, component_id, wanted)`: decode(datagram) -> [(msg_id, src_system, src_component,
message)] (message None for ids outside `wanted`: CRC-checked, not unpacked; HIGHRES_IMU and ODOMETRY as
fast-path records with pymavlink's field names); MAVLink 2 only, strict: a datagram over MAX_DATAGRAM_BYTES or
starting with the MAVLink 1 marker is rejected by its size or first byte before any parse (counted in
`rejected`), and a datagram with any part that does not parse counts once in `malformed` (junk costs O(1)).
Encoders for HEARTBEAT, SET_ACTUATOR_CONTROL_TARGET (fast path), MISSION_CURRENT, STATUSTEXT, and for the
autopilot links (offboard_ctrl.autopilot_links): SET_ATTITUDE_TARGET, COMMAND_LONG, PARAM_REQUEST_READ, PARAM_SET
(the float field encoded as the firmware reads it: `param_wire` / `param_value`).
The framing is vehicle_interface.mavlink2's; the wire is specified in docs/protocol.md.
"""
from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink2

from vehicle_interface.mavlink2 import MAX_DATAGRAM_BYTES, FastMessage, Mavlink2Decoder, fast_packing

# Names the rest of the package uses, so that nothing else needs to import pymavlink's dialect.
MSG_ID_HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_ODOMETRY = mavlink2.MAVLINK_MSG_ID_ODOMETRY
MSG_ID_HIGHRES_IMU = mavlink2.MAVLINK_MSG_ID_HIGHRES_IMU
MSG_ID_STATUSTEXT = mavlink2.MAVLINK_MSG_ID_STATUSTEXT
# what a real autopilot streams and answers (offboard_ctrl.autopilot_links)
MSG_ID_LOCAL_POSITION_NED = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_ID_ATTITUDE_QUATERNION = mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
MSG_ID_SCALED_IMU = mavlink2.MAVLINK_MSG_ID_SCALED_IMU
MSG_ID_RAW_IMU = mavlink2.MAVLINK_MSG_ID_RAW_IMU
MSG_ID_COMMAND_ACK = mavlink2.MAVLINK_MSG_ID_COMMAND_ACK
MSG_ID_PARAM_VALUE = mavlink2.MAVLINK_MSG_ID_PARAM_VALUE
MSG_ID_EXTENDED_SYS_STATE = mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
MSG_ID_MESSAGE_INTERVAL = mavlink2.MAVLINK_MSG_ID_MESSAGE_INTERVAL
CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL
CMD_COMPONENT_ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
CMD_NAV_TAKEOFF = mavlink2.MAV_CMD_NAV_TAKEOFF
CMD_NAV_LAND = mavlink2.MAV_CMD_NAV_LAND
CMD_DO_SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE
MODE_FLAG_CUSTOM_MODE_ENABLED = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_AUTOPILOT_INVALID = mavlink2.MAV_AUTOPILOT_INVALID
MAV_RESULT_ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
MAV_RESULT_IN_PROGRESS = mavlink2.MAV_RESULT_IN_PROGRESS
LANDED_STATE_ON_GROUND = mavlink2.MAV_LANDED_STATE_ON_GROUND
PARAM_TYPE_REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
MAV_RESULT_NAMES = {k: v.name.replace("MAV_RESULT_", "") for k, v in mavlink2.enums["MAV_RESULT"].items()}
# a vehicle's HEARTBEAT system_status that ends the run (common.xml MAV_STATE): powering down, terminating
MAV_STATES_ENDED = (mavlink2.MAV_STATE_POWEROFF, mavlink2.MAV_STATE_FLIGHT_TERMINATION)
SEVERITY_WARNING = mavlink2.MAV_SEVERITY_WARNING
SEVERITY_INFO = mavlink2.MAV_SEVERITY_INFO
MISSION_STATE_ACTIVE = mavlink2.MISSION_STATE_ACTIVE
MISSION_STATE_COMPLETE = mavlink2.MISSION_STATE_COMPLETE
COMP_ID_AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1
COMP_ID_ONBOARD_COMPUTER = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
MODE_FLAG_ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED       # HEARTBEAT base_mode: the vehicle is armed
_MV1 = bytes((mavlink2.PROTOCOL_MARKER_V1,))
_PARAM_INT_FORMAT = {mavlink2.MAV_PARAM_TYPE_UINT8: "<B", mavlink2.MAV_PARAM_TYPE_INT8: "<b",
                     mavlink2.MAV_PARAM_TYPE_UINT16: "<H", mavlink2.MAV_PARAM_TYPE_INT16: "<h",
                     mavlink2.MAV_PARAM_TYPE_UINT32: "<I", mavlink2.MAV_PARAM_TYPE_INT32: "<i"}
STATUSTEXT_MAX_CHARS = 50

FAST_MESSAGES = (mavlink2.MAVLink_highres_imu_message, mavlink2.MAVLink_odometry_message)
_ACT = FastMessage(mavlink2.MAVLink_set_actuator_control_target_message,
                   ("time_usec", "controls", "group_mlx", "target_system", "target_component"))


class MavlinkCodec:
    """Bytes <-> messages for one endpoint identity (srcSystem, srcComponent)."""

    def __init__(self, system_id: int, component_id: int, wanted=None, skip_unknown: bool = False):
        """`wanted`: message ids to decode; others (CRC-checked like every message) come back with message
        None, which saves pymavlink's 10-20 us on each stream message a link ignores. None: decode all.
        `skip_unknown`: messages of another dialect are stepped over (counted in `unknown`), not malformed."""
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._decoder = Mavlink2Decoder(self.mav, fast=[FastMessage(cls) for cls in FAST_MESSAGES], wanted=wanted,
                                        raw=False, strict=True, skip_unknown=skip_unknown)
        self.malformed = 0                      # datagrams with anything that did not parse
        self.rejected = {"oversized": 0, "mavlink1": 0}     # datagrams rejected unparsed
        self.decoded = 0                        # messages decoded
        self._heartbeat = mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE, 3)
        self._actuators = mavlink2.MAVLink_set_actuator_control_target_message(0, 0, 0, 0, [0.0] * 8)
        self._mission_current = mavlink2.MAVLink_mission_current_message(0, 0, MISSION_STATE_ACTIVE, 0)

    @property
    def unknown(self) -> int:
        """Messages of another dialect stepped over (skip_unknown)."""
        return self._decoder.unknown

    # -- decoding ------------------------------------------------------------------------------------------
    def decode(self, datagram: bytes) -> list:
        """[(msg_id, src_system, src_component, message)] of one datagram. A datagram with any unparseable
        part counts once as malformed; the messages before it are still returned."""
        if len(datagram) > MAX_DATAGRAM_BYTES:
            self.rejected["oversized"] += 1
            return []
        if datagram[:1] == _MV1:
            self.rejected["mavlink1"] += 1
            return []
        msgs, ok = self._decoder.decode(datagram)
        if not ok:
            self.malformed += 1
        self.decoded += len(msgs)
        return msgs

    # -- encoding ------------------------------------------------------------------------------------------
    def _pack(self, msg) -> bytes:
        mav = self.mav
        data = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF          # what MAVLink.send would do; we own the socket, not pymavlink
        return data

    def heartbeat(self) -> bytes:
        return self._pack(self._heartbeat)

    def actuator_control_target(self, time_usec: int, group: int, target_system: int, target_component: int,
                                controls) -> bytes:
        """SET_ACTUATOR_CONTROL_TARGET, byte for byte what pymavlink packs (a test checks), in ~2 us."""
        if not fast_packing(self.mav):
            m = self._actuators
            m.time_usec, m.group_mlx = time_usec, group
            m.target_system, m.target_component = target_system, target_component
            m.controls = controls
            return self._pack(m)
        return _ACT.pack(self.mav, time_usec, *controls, group, target_system, target_component)

    def mission_current(self, seq: int, total: int, state: int = MISSION_STATE_ACTIVE) -> bytes:
        m = self._mission_current
        m.seq, m.total, m.mission_state = seq, total, state
        return self._pack(m)

    def statustext(self, text: str, severity: int) -> bytes:
        # rare: a fresh object (pymavlink packs a private raw copy of char fields)
        raw = text.encode("ascii", "replace")[:STATUSTEXT_MAX_CHARS]
        return self._pack(mavlink2.MAVLink_statustext_message(severity, raw, 0, 0))

    # -- the autopilot links' messages (rare, pymavlink's packer) --------------------------------------------
    def set_attitude_target(self, time_boot_ms: int, target_system: int, target_component: int, type_mask: int,
                            q_wxyz, body_rates_frd_rad_s, thrust_01: float) -> bytes:
        """SET_ATTITUDE_TARGET: q body FRD -> local NED, body rates FRD rad/s, thrust 0..1 (type_mask bits: 1|2|4
        ignore the body rates, 64 thrust, 128 attitude)."""
        r = body_rates_frd_rad_s
        return self._pack(mavlink2.MAVLink_set_attitude_target_message(
            int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component, type_mask, list(q_wxyz),
            r[0], r[1], r[2], thrust_01))

    def command_long(self, target_system: int, target_component: int, command: int, *params) -> bytes:
        p = list(params) + [0.0] * (7 - len(params))
        return self._pack(mavlink2.MAVLink_command_long_message(target_system, target_component, command, 0, *p))

    def param_request_read(self, target_system: int, target_component: int, name: str) -> bytes:
        return self._pack(mavlink2.MAVLink_param_request_read_message(target_system, target_component,
                                                                      name.encode("ascii"), -1))

    def param_set(self, target_system: int, target_component: int, name: str, value: float, param_type: int,
                  bytewise: bool) -> bytes:
        return self._pack(mavlink2.MAVLink_param_set_message(target_system, target_component, name.encode("ascii"),
                                                             param_wire(value, param_type, bytewise), param_type))


def param_wire(value: float, param_type: int, bytewise: bool) -> float:
    """PARAM_SET/PARAM_VALUE's float field for `value` (mavlink.io "Parameter encoding"): bytewise (PX4) copies an
    integer's little-endian bytes into the float, C cast (ArduPilot) sends float(value); REAL32 is itself."""
    fmt = _PARAM_INT_FORMAT.get(param_type)
    if bytewise and fmt is not None:
        return struct.unpack("<f", struct.pack(fmt, int(value)).ljust(4, b"\0"))[0]
    return float(value)


def param_value(wire: float, param_type: int, bytewise: bool) -> float:
    """The value a PARAM_VALUE float field carries (the inverse of `param_wire`)."""
    fmt = _PARAM_INT_FORMAT.get(param_type)
    if bytewise and fmt is not None:
        return float(struct.unpack(fmt, struct.pack("<f", wire)[:struct.calcsize(fmt)])[0])
    return float(wire)
