"""The plant's MAVLink 2 codec: its message set and domain records, the ONE place on the plant side touching bytes.

`PlantCodec(cfg, params)`: encoders for the telemetry frame (HIGHRES_IMU + ODOMETRY), the streams and the
replies (fast path where it matters: vehicle_interface.mavlink2, byte for byte pymavlink's); decode(datagram) ->
[Setpoint | Command | ParamRequest | MissionRequest | Other], or None if the datagram is not exactly a sequence
of valid MAVLink messages (the caller counts it). No sockets, no clock. Fields and frames: docs/protocol.md.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from vehicle_interface.geo import FlatEarth
from vehicle_interface.mavlink2 import FastMessage, Mavlink2Decoder, fast_packing

from . import mission_protocol as mp
from .commander import SetAttitudeTarget, SetPositionTargetLocal  # the records the commander consumes
from .config import MavlinkConfig
from .parameters import ParamValue
from .telemetry import TelemetryFields

_NAN = float("nan")
_COV_UNKNOWN = [_NAN] + [0.0] * 20

SENSORS_PRESENT = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
HIGHRES_IMU_ACCEL_GYRO = 0b111111

# Read-only parameters a GCS gets for PARAM_REQUEST_LIST (names <= 16 characters).
PARAM_NAMES = ("SIM_FRAME_HZ", "SIM_PHYS_HZ", "SIM_CTRL_SYSID")

_IMU = FastMessage(mavlink.MAVLink_highres_imu_message,
               ("time_usec", "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag", "abs_pressure",
                "diff_pressure", "pressure_alt", "temperature", "fields_updated", "id"))
_ODOM = FastMessage(mavlink.MAVLink_odometry_message,
                ("time_usec", "x", "y", "z", "q", "vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed",
                 "pose_covariance", "velocity_covariance", "frame_id", "child_frame_id", "reset_counter",
                 "estimator_type", "quality"))
_ODOM_TAIL = (*_COV_UNKNOWN, *_COV_UNKNOWN, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED, 0,
              mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 0)
_ATT = FastMessage(mavlink.MAVLink_attitude_message,
               ("time_boot_ms", "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"))
_ATTQ = FastMessage(mavlink.MAVLink_attitude_quaternion_message,
                ("time_boot_ms", "q1", "q2", "q3", "q4", "rollspeed", "pitchspeed", "yawspeed", "repr_offset_q"))
_LPOS = FastMessage(mavlink.MAVLink_local_position_ned_message, ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz"))
_GPOS = FastMessage(mavlink.MAVLink_global_position_int_message,
                ("time_boot_ms", "lat", "lon", "alt", "relative_alt", "vx", "vy", "vz", "hdg"))
_HB = FastMessage(mavlink.MAVLink_heartbeat_message,
              ("custom_mode", "type", "autopilot", "base_mode", "system_status", "mavlink_version"))

_ACT = FastMessage(mavlink.MAVLink_set_actuator_control_target_message,
                   ("time_usec", "controls", "group_mlx", "target_system", "target_component"))


def is_mavlink2(raw: bytes) -> bool:
    """The message bytes `raw` are a MAVLink 2 frame (start marker 0xFD; MAVLink 1's is 0xFE)."""
    return raw[:1] == b"\xfd"


# ---------------------------------------------------------------------------------------------------------------
# Decoded events. `raw` is the message's bytes as received (for the telemetry log).
# ---------------------------------------------------------------------------------------------------------------

class Setpoint(NamedTuple):
    """SET_ACTUATOR_CONTROL_TARGET: controls[0:3] roll/pitch/yaw torque -1..1 (FRD), controls[3] thrust 0..1."""
    sysid: int
    compid: int
    time_usec: int
    group_mlx: int
    target_system: int
    controls: list
    raw: bytes


class Command(NamedTuple):
    sysid: int
    compid: int
    command: int
    params: tuple           # param1..param7
    target_system: int
    target_component: int
    raw: bytes
    frame: int | None = None    # COMMAND_INT: its MAV_FRAME (params[4:6] are then x, y as integers, params[6] z)


class ParamRequest(NamedTuple):
    kind: str               # "list", "read" or "set"
    sysid: int
    compid: int
    target_system: int
    param_id: str
    param_index: int
    raw: bytes
    param_value: float = _NAN     # "set": the wire float (decode with parameters.ParamStore.set_wire)
    param_type: int = 0           # "set": the MAV_PARAM_TYPE the sender gave


class MissionRequest(NamedTuple):
    sysid: int
    compid: int
    target_system: int
    mission_type: int
    raw: bytes


class Other(NamedTuple):
    """A valid MAVLink message the plant does not act on (HEARTBEAT of a peer, MISSION_ACK, ...)."""
    sysid: int
    compid: int
    msgname: str
    raw: bytes


def controls_finite(controls) -> bool:
    """True if the 4 group-0 controls used (roll, pitch, yaw torque, thrust) are finite numbers."""
    isfinite = math.isfinite
    return isfinite(controls[0]) and isfinite(controls[1]) and isfinite(controls[2]) and isfinite(controls[3])


# ---------------------------------------------------------------------------------------------------------------
# The vehicle's wire (issue 9): the streams a GCS needs, COMMAND_INT, offboard setpoints, SET_MODE, and the
# controller's status messages the plant relays to the GCS. Spec: docs/protocol.md, "Streams and replies".
# ---------------------------------------------------------------------------------------------------------------

GENERIC_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
# a dialect that obeys offboard attitude/position setpoints adds these (and its PARAM_ENCODE_* bit)
OFFBOARD_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                         | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)

STATUSTEXT_CHUNK_CHARS = 50
GPS_SATELLITES = 12             # a healthy simulated 3D fix: satellites, HDOP/VDOP and accuracies
GPS_HDOP, GPS_VDOP = 0.7, 1.0
GPS_H_ACC_MM, GPS_V_ACC_MM, GPS_VEL_ACC_MM_S = 300, 500, 100
UINT16_UNKNOWN = 65535



class BatteryState(NamedTuple):
    """What `vehicle.battery()` returns when a battery is modelled (None: no battery)."""
    voltage_v: float
    current_a: float            # < 0: not measured
    remaining_pct: int          # 0..100, -1: not estimated
    consumed_mah: float         # < 0: not measured


class SetMode(NamedTuple):
    sysid: int
    compid: int
    target_system: int
    base_mode: int
    custom_mode: int
    raw: bytes


class StatusText(NamedTuple):
    sysid: int
    compid: int
    severity: int
    text: str
    id: int
    chunk_seq: int
    raw: bytes


class MissionCurrent(NamedTuple):
    sysid: int
    compid: int
    seq: int
    total: int
    mission_state: int
    raw: bytes


class Heartbeat(NamedTuple):
    sysid: int
    compid: int
    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    raw: bytes


SETPOINT_RECORDS = (SetAttitudeTarget, SetPositionTargetLocal)      # returned by the link like Setpoint
RELAYED_RECORDS = (StatusText, MissionCurrent, Heartbeat)           # the controller's, forwarded to the GCS


def _set_attitude_target(m, src, comp, raw):
    tb = getattr(m, "thrust_body", None)
    return SetAttitudeTarget(m.type_mask, tuple(m.q), (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate),
                             m.thrust, sysid=src, compid=comp, time_boot_ms=m.time_boot_ms,
                             target_system=m.target_system, target_component=m.target_component,
                             thrust_body_frd_01=tuple(tb) if tb is not None else None, raw=raw)


def _set_position_target(m, src, comp, raw):
    return SetPositionTargetLocal(m.type_mask, (m.x, m.y, m.z), (m.vx, m.vy, m.vz), m.yaw, m.yaw_rate,
                                  frame=m.coordinate_frame, acc_ned_m_s2=(m.afx, m.afy, m.afz), sysid=src,
                                  compid=comp, time_boot_ms=m.time_boot_ms, target_system=m.target_system,
                                  target_component=m.target_component, raw=raw)


def _command_int(m, src, comp, raw):
    return Command(src, comp, m.command, (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z),
                   m.target_system, m.target_component, raw, m.frame)


def _set_mode(m, src, comp, raw):
    return SetMode(src, comp, m.target_system, m.base_mode, m.custom_mode, raw)


def _statustext(m, src, comp, raw):
    return StatusText(src, comp, m.severity, _param_name(m.text), m.id, m.chunk_seq, raw)


def _mission_current(m, src, comp, raw):
    return MissionCurrent(src, comp, m.seq, m.total, m.mission_state, raw)


def _heartbeat(m, src, comp, raw):
    return Heartbeat(src, comp, m.type, m.autopilot, m.base_mode, m.custom_mode, m.system_status, raw)


WIRE_DECODERS = {
    mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _set_attitude_target,
    mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: _set_position_target,
    mavlink.MAVLINK_MSG_ID_COMMAND_INT: _command_int,
    mavlink.MAVLINK_MSG_ID_SET_MODE: _set_mode,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT: _statustext,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: _mission_current,
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat,
}


def statustext_chunks(text: str) -> list:
    """`text` as ASCII in 50-byte STATUSTEXT chunks (common.xml: a chunk shorter than 50 ends the text; a text
    of a whole number of chunks gets an empty last chunk)."""
    data = text.encode("ascii", "replace")
    n = STATUSTEXT_CHUNK_CHARS
    chunks = [data[i:i + n] for i in range(0, len(data), n)] or [b""]
    if len(chunks) > 1 and len(chunks[-1]) == n:
        chunks.append(b"")
    return chunks


class _VehicleWireEncoders:
    """PlantCodec's encoders for the vehicle's streams and replies (mixed into PlantCodec; rare messages:
    pymavlink packs them)."""

    def gps_raw_int(self, f: TelemetryFields) -> bytes:
        """A 3D fix at the simulated position (flat earth around home), stamped with the simulated time."""
        lat, lon, alt = self._geo.global_from_ned(*f.pos_ned_m)
        vn, ve, _ = f.vel_ned_m_s
        speed = math.hypot(vn, ve)
        cog = round(math.degrees(math.atan2(ve, vn)) * 100.0) % 36000 if speed >= 0.01 else UINT16_UNKNOWN
        alt_mm = _scaled_int(alt, 1000.0, -2**31, 2**31 - 1)
        return self._pack(mavlink.MAVLink_gps_raw_int_message(
            f.time_usec, mavlink.GPS_FIX_TYPE_3D_FIX, _scaled_int(lat, 1e7, -900000000, 900000000),
            _scaled_int(lon, 1e7, -1800000000, 1800000000), alt_mm, round(GPS_HDOP * 100), round(GPS_VDOP * 100),
            _scaled_int(speed, 100.0, 0, UINT16_UNKNOWN - 1), cog, GPS_SATELLITES, alt_mm, GPS_H_ACC_MM,
            GPS_V_ACC_MM, GPS_VEL_ACC_MM_S, 0, 0))

    def home_position(self, time_usec: int = 0) -> bytes:
        """The configured home: the local NED origin, level."""
        c = self.cfg
        return self._pack(mavlink.MAVLink_home_position_message(
            _scaled_int(c.home_lat_deg, 1e7, -900000000, 900000000),
            _scaled_int(c.home_lon_deg, 1e7, -1800000000, 1800000000),
            _scaled_int(c.home_alt_m, 1000.0, -2**31, 2**31 - 1), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0, time_usec))

    def extended_sys_state(self, landed_state: int,
                           vtol_state: int = mavlink.MAV_VTOL_STATE_UNDEFINED) -> bytes:
        return self._pack(mavlink.MAVLink_extended_sys_state_message(vtol_state, landed_state))

    def battery_status(self, b: BatteryState) -> bytes:
        """One cell group at b.voltage_v (voltages[0], mV; the others UINT16_MAX), current cA, consumed mAh."""
        return self._pack(mavlink.MAVLink_battery_status_message(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767,
            [_scaled_int(b.voltage_v, 1000.0, 0, UINT16_UNKNOWN - 1)] + [UINT16_UNKNOWN] * 9,
            _scaled_int(b.current_a, 100.0, -1, 32767) if b.current_a >= 0 else -1,
            _scaled_int(b.consumed_mah, 1.0, -1, 2**31 - 1) if b.consumed_mah >= 0 else -1, -1,
            int(b.remaining_pct)))

    def sys_status_battery(self, healthy: bool, b: BatteryState | None) -> bytes:
        """SYS_STATUS; with a battery its voltage (mV), current (cA), remaining (%) and the battery sensor bit."""
        if b is None:
            return self.sys_status(healthy)
        present = SENSORS_PRESENT | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        health = present if healthy else 0
        return self._pack(mavlink.MAVLink_sys_status_message(
            present, present, health, 0, _scaled_int(b.voltage_v, 1000.0, 0, UINT16_UNKNOWN - 1),
            _scaled_int(b.current_a, 100.0, -1, 32767) if b.current_a >= 0 else -1, int(b.remaining_pct),
            0, 0, 0, 0, 0, 0))

    def statustexts(self, text: str, severity: int = mavlink.MAV_SEVERITY_NOTICE) -> list:
        """STATUSTEXT messages of `text`: one (id 0) up to 50 characters, else chunks with one id (1..65535) and
        chunk_seq 0, 1, ... (common.xml STATUSTEXT)."""
        chunks = statustext_chunks(text)
        if len(chunks) == 1:
            return [self._pack(mavlink.MAVLink_statustext_message(severity, chunks[0], 0, 0))]
        self._statustext_id = self._statustext_id % 65535 + 1
        return [self._pack(mavlink.MAVLink_statustext_message(severity, c, self._statustext_id, i))
                for i, c in enumerate(chunks)]

    def message_interval(self, msg_id: int, interval_us: int) -> bytes:
        """MESSAGE_INTERVAL: interval_us > 0 the period, -1 disabled, 0 not available."""
        return self._pack(mavlink.MAVLink_message_interval_message(msg_id, interval_us))


class PlantCodec(_VehicleWireEncoders):
    """Encoder/decoder bound to one vehicle identity (system id, component id, home position)."""

    def __init__(self, cfg: MavlinkConfig, params: dict | None = None):
        self.cfg = cfg
        self.sysid, self.compid = cfg.system_id, cfg.component_id
        self._mav = mavlink.MAVLink(None, srcSystem=cfg.system_id, srcComponent=cfg.component_id)
        self._decoder = Mavlink2Decoder(mavlink.MAVLink(None, srcSystem=cfg.system_id, srcComponent=cfg.component_id),
                                        fast=(_ACT,))
        self._geo = FlatEarth(cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_m)
        self.params = dict(params or {})        # name -> float (read-only)
        # Pre-created messages: per frame only their fields change.
        self._imu = mavlink.MAVLink_highres_imu_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                        0.0, 0.0, HIGHRES_IMU_ACCEL_GYRO, 0)
        self._odom = mavlink.MAVLink_odometry_message(
            0, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, _COV_UNKNOWN, _COV_UNKNOWN, 0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 0)
        self._att = mavlink.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._attq = mavlink.MAVLink_attitude_quaternion_message(0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._lpos = mavlink.MAVLink_local_position_ned_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._gpos = mavlink.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0)
        self._hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
                                                     0, 0, mavlink.MAV_STATE_STANDBY, 3)
        self._dispatch = {
            mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET: self._setpoint,
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: self._command,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._param_list,
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._param_read,
            mavlink.MAVLINK_MSG_ID_PARAM_SET: self._param_set,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._mission_list,
        }
        self._dispatch.update(WIRE_DECODERS)
        self._dispatch.update(_SERVICE_DECODERS)     # parameters and mission protocol: the section at the end
        self.capabilities = GENERIC_CAPABILITIES     # AUTOPILOT_VERSION's; a dialect sets its own
        self._statustext_id = 0

    # -- encoding --------------------------------------------------------------------------------------------------

    def _pack(self, msg) -> bytes:
        mav = self._mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    @property
    def _fast(self) -> bool:
        """The precompiled packers apply (fastcrc installed, no signing); else pymavlink packs."""
        return fast_packing(self._mav)

    def encode_frame(self, f: TelemetryFields) -> tuple:
        """(HIGHRES_IMU bytes, ODOMETRY bytes) of one telemetry frame, both stamped f.time_usec."""
        if self._fast:
            mav, t, om = self._mav, f.time_usec, f.omega_frd_rad_s
            return (_IMU.pack(mav, t, *f.specific_force_frd_m_s2, *om, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              HIGHRES_IMU_ACCEL_GYRO, 0),
                    _ODOM.pack(mav, t, *f.pos_ned_m, *f.q_wxyz, *f.vel_ned_m_s, *om, *_ODOM_TAIL))
        imu = self._imu
        imu.time_usec = f.time_usec
        imu.xacc, imu.yacc, imu.zacc = f.specific_force_frd_m_s2
        imu.xgyro, imu.ygyro, imu.zgyro = f.omega_frd_rad_s
        odom = self._odom
        odom.time_usec = f.time_usec
        odom.x, odom.y, odom.z = f.pos_ned_m
        odom.q = f.q_wxyz
        odom.vx, odom.vy, odom.vz = f.vel_ned_m_s
        odom.rollspeed, odom.pitchspeed, odom.yawspeed = f.omega_frd_rad_s
        return self._pack(imu), self._pack(odom)

    def heartbeat(self, armed: bool, state: int | None = None) -> bytes:
        """HEARTBEAT; `state` a MAV_STATE (default ACTIVE when armed, STANDBY when not)."""
        hb = self._hb
        hb.base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        hb.custom_mode = 0
        if state is None:
            state = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
        hb.system_status = state
        if self._fast:
            return _HB.pack(self._mav, hb.custom_mode, hb.type, hb.autopilot, hb.base_mode, state, hb.mavlink_version)
        return self._pack(hb)

    def heartbeat_of(self, hb) -> bytes:
        """HEARTBEAT with a dialect's fields (dialects.HeartbeatFields: type, autopilot, base_mode, custom_mode,
        system_status)."""
        return self._pack(mavlink.MAVLink_heartbeat_message(hb.type, hb.autopilot, hb.base_mode, hb.custom_mode,
                                                            hb.system_status, 3))

    def sys_status_bits(self, present: int, enabled: int, health: int, b: BatteryState | None) -> bytes:
        """SYS_STATUS with a dialect's sensor bits (MAV_SYS_STATUS_SENSOR); the battery's fields when modelled."""
        volt, cur, rem = (65535, -1, -1) if b is None else (
            _scaled_int(b.voltage_v, 1000.0, 0, UINT16_UNKNOWN - 1),
            _scaled_int(b.current_a, 100.0, -1, 32767) if b.current_a >= 0 else -1, int(b.remaining_pct))
        return self._pack(mavlink.MAVLink_sys_status_message(present, enabled, health, 0, volt, cur, rem,
                                                             0, 0, 0, 0, 0, 0))

    def attitude(self, f: TelemetryFields) -> bytes:
        if self._fast:
            return _ATT.pack(self._mav, (f.time_usec // 1000) & 0xFFFFFFFF, *f.euler_ned_rad, *f.omega_frd_rad_s)
        m = self._att
        m.time_boot_ms = (f.time_usec // 1000) & 0xFFFFFFFF
        m.roll, m.pitch, m.yaw = f.euler_ned_rad
        m.rollspeed, m.pitchspeed, m.yawspeed = f.omega_frd_rad_s
        return self._pack(m)

    def attitude_quaternion(self, f: TelemetryFields) -> bytes:
        if self._fast:
            return _ATTQ.pack(self._mav, (f.time_usec // 1000) & 0xFFFFFFFF, *f.q_wxyz, *f.omega_frd_rad_s,
                              *self._attq.repr_offset_q)
        m = self._attq
        m.time_boot_ms = (f.time_usec // 1000) & 0xFFFFFFFF
        m.q1, m.q2, m.q3, m.q4 = f.q_wxyz
        m.rollspeed, m.pitchspeed, m.yawspeed = f.omega_frd_rad_s
        return self._pack(m)

    def local_position_ned(self, f: TelemetryFields) -> bytes:
        if self._fast:
            return _LPOS.pack(self._mav, (f.time_usec // 1000) & 0xFFFFFFFF, *f.pos_ned_m, *f.vel_ned_m_s)
        m = self._lpos
        m.time_boot_ms = (f.time_usec // 1000) & 0xFFFFFFFF
        m.x, m.y, m.z = f.pos_ned_m
        m.vx, m.vy, m.vz = f.vel_ned_m_s
        return self._pack(m)

    def global_position_int(self, f: TelemetryFields) -> bytes:
        """Flat-earth around home (vehicle_interface.geo); relative_alt = -d."""
        d = f.pos_ned_m[2]
        lat, lon, alt = self._geo.global_from_ned(*f.pos_ned_m)
        m = self._gpos
        m.time_boot_ms = (f.time_usec // 1000) & 0xFFFFFFFF
        m.lat = _scaled_int(lat, 1e7, -900000000, 900000000)
        m.lon = _scaled_int(lon, 1e7, -1800000000, 1800000000)
        m.alt = _scaled_int(alt, 1000.0, -2**31, 2**31 - 1)
        m.relative_alt = _scaled_int(-d, 1000.0, -2**31, 2**31 - 1)
        vn, ve, vd = f.vel_ned_m_s
        m.vx = _scaled_int(vn, 100.0, -32768, 32767)
        m.vy = _scaled_int(ve, 100.0, -32768, 32767)
        m.vz = _scaled_int(vd, 100.0, -32768, 32767)
        yaw = f.euler_ned_rad[2]
        m.hdg = round(math.degrees(yaw) * 100.0) % 36000 if math.isfinite(yaw) else 65535   # UINT16_MAX: unknown
        if self._fast:
            return _GPOS.pack(self._mav, m.time_boot_ms, m.lat, m.lon, m.alt, m.relative_alt, m.vx, m.vy, m.vz, m.hdg)
        return self._pack(m)

    def sys_status(self, healthy: bool = True) -> bytes:
        health = SENSORS_PRESENT if healthy else 0
        # battery: voltage UINT16_MAX, current -1 and remaining -1 mean "not measured"
        return self._pack(mavlink.MAVLink_sys_status_message(SENSORS_PRESENT, SENSORS_PRESENT, health, 0,
                                                             65535, -1, -1, 0, 0, 0, 0, 0, 0))

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_NOTICE) -> bytes:
        """STATUSTEXT (ASCII, cut to its 50 characters)."""
        return self._pack(mavlink.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50], 0, 0))

    def end_of_run(self, text: str, armed: bool) -> tuple:
        """The run is over: (STATUSTEXT `text`, HEARTBEAT with MAV_STATE_POWEROFF: common.xml's "System just
        initialized its power-down sequence, will shut down now"). Spec: docs/protocol.md."""
        return self.statustext(text), self.heartbeat(armed, mavlink.MAV_STATE_POWEROFF)

    def command_ack(self, command: int, result: int, target_system: int, target_component: int) -> bytes:
        return self._pack(mavlink.MAVLink_command_ack_message(command, result, 0, 0, target_system, target_component))

    def autopilot_version(self) -> bytes:
        return self._pack(mavlink.MAVLink_autopilot_version_message(
            self.capabilities, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid))

    def param_value(self, index: int) -> bytes:
        name = PARAM_NAMES[index]
        return self._pack(mavlink.MAVLink_param_value_message(
            name.encode(), float(self.params.get(name, 0.0)), mavlink.MAV_PARAM_TYPE_REAL32, len(PARAM_NAMES), index))

    def param_index(self, name: str) -> int | None:
        try:
            return PARAM_NAMES.index(name)
        except ValueError:
            return None

    def mission_count(self, target_system: int, target_component: int, mission_type: int) -> bytes:
        return self._pack(mavlink.MAVLink_mission_count_message(target_system, target_component, 0, mission_type))

    # -- decoding --------------------------------------------------------------------------------------------------

    def decode(self, datagram: bytes):
        """Events of one datagram, or None if it is not exactly a sequence of valid MAVLink messages."""
        msgs, ok = self._decoder.decode(datagram)
        if not ok or not msgs:
            return None
        events = []
        for mid, src, comp, m, raw in msgs:
            handler = self._dispatch.get(mid)
            if handler is not None:
                events.append(handler(m, src, comp, raw))
            elif isinstance(m, mavlink.MAVLink_unknown):
                return None      # unknown ids are not CRC-checked: treat as garbage
            else:
                events.append(Other(src, comp, m.msgname, raw))
        return events

    @staticmethod
    def _setpoint(m, src, comp, raw):
        """m: the fast path's record (controls a tuple) or pymavlink's message (a list)."""
        return Setpoint(src, comp, m.time_usec, m.group_mlx, m.target_system, list(m.controls), raw)

    @staticmethod
    def _command(m, src, comp, raw):
        return Command(src, comp, m.command,
                       (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7),
                       m.target_system, m.target_component, raw)

    @staticmethod
    def _param_list(m, src, comp, raw):
        return ParamRequest("list", src, comp, m.target_system, "", -1, raw)

    @staticmethod
    def _param_read(m, src, comp, raw):
        return ParamRequest("read", src, comp, m.target_system, _param_name(m.param_id),
                            m.param_index, raw)

    @staticmethod
    def _param_set(m, src, comp, raw):
        return ParamRequest("set", src, comp, m.target_system, _param_name(m.param_id), -1,
                            raw, m.param_value, m.param_type)

    @staticmethod
    def _mission_list(m, src, comp, raw):
        return MissionRequest(src, comp, m.target_system, m.mission_type, raw)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        return raw.rstrip(b"\x00").decode("ascii", "replace")
    return str(raw).rstrip("\x00")


def _scaled_int(x: float, scale: float, lo: int, hi: int) -> int:
    """round(x * scale) clipped to [lo, hi] (an integer field); 0 for NaN."""
    v = x * scale
    if v != v:
        return 0
    return lo if v <= lo else hi if v >= hi else int(round(v))


# ---------------------------------------------------------------------------------------------------------------
# Services: PARAM_VALUE from parameters.ParamValue, the mission protocol's records (sitl_plant.mission_protocol)
# to and from bytes. Encoders take the record and the codec (its sequence number and identity).
# ---------------------------------------------------------------------------------------------------------------

PARAM_ENCODING_CAPABILITY = {"bytewise": mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                             "cast": mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST}


def encode_param_value(codec: PlantCodec, rec: ParamValue) -> bytes:
    """PARAM_VALUE of a parameters.ParamValue (its value already the wire float)."""
    return codec._pack(mavlink.MAVLink_param_value_message(rec.param_id.encode("ascii"), rec.value, rec.param_type,
                                                           rec.param_count, rec.param_index))


def _mission_item_message(rec: mp.MissionItemMsg):
    it = rec.item
    if rec.int_variant:
        return mavlink.MAVLink_mission_item_int_message(
            rec.target_system, rec.target_component, it.seq, it.frame, it.command, it.current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, it.mission_type)
    x, y = mp.float_xy(it)
    return mavlink.MAVLink_mission_item_message(
        rec.target_system, rec.target_component, it.seq, it.frame, it.command, it.current, it.autocontinue,
        it.param1, it.param2, it.param3, it.param4, x, y, it.z, it.mission_type)


def _mission_request_message(rec: mp.MissionRequestItem):
    cls = mavlink.MAVLink_mission_request_int_message if rec.int_variant else mavlink.MAVLink_mission_request_message
    return cls(rec.target_system, rec.target_component, rec.seq, rec.mission_type)


_MISSION_ENCODERS = {
    mp.MissionCount: lambda r: mavlink.MAVLink_mission_count_message(r.target_system, r.target_component, r.count,
                                                                     r.mission_type),
    mp.MissionRequestItem: _mission_request_message,
    mp.MissionItemMsg: _mission_item_message,
    mp.MissionAck: lambda r: mavlink.MAVLink_mission_ack_message(r.target_system, r.target_component, r.result,
                                                                 r.mission_type),
    mp.MissionCurrent: lambda r: mavlink.MAVLink_mission_current_message(r.seq, r.total, r.mission_state, 0),
    mp.MissionItemReached: lambda r: mavlink.MAVLink_mission_item_reached_message(r.seq),
    mp.MissionClearAll: lambda r: mavlink.MAVLink_mission_clear_all_message(r.target_system, r.target_component,
                                                                           r.mission_type),
    mp.MissionSetCurrent: lambda r: mavlink.MAVLink_mission_set_current_message(r.target_system, r.target_component,
                                                                               r.seq),
}


def encode_mission(codec: PlantCodec, rec) -> bytes:
    """The bytes of one mission_protocol record (MissionCount, MissionRequestItem, MissionItemMsg, MissionAck,
    MissionCurrent, MissionItemReached, ...)."""
    return codec._pack(_MISSION_ENCODERS[type(rec)](rec))


def _decode_count(m, src, comp, raw):
    return mp.MissionCount(src, comp, m.target_system, m.target_component, m.count, m.mission_type, raw)


def _decode_request(int_variant: bool):
    def decode(m, src, comp, raw):
        return mp.MissionRequestItem(src, comp, m.target_system, m.target_component, m.seq, m.mission_type,
                                     int_variant, raw)
    return decode


def _decode_item_int(m, src, comp, raw):
    it = mp.MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3,
                        m.param4, m.x, m.y, m.z, m.mission_type)
    return mp.MissionItemMsg(src, comp, m.target_system, m.target_component, it, True, raw)


def _decode_item_float(m, src, comp, raw):
    it = mp.item_from_float(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3,
                            m.param4, m.x, m.y, m.z, m.mission_type)
    return mp.MissionItemMsg(src, comp, m.target_system, m.target_component, it, False, raw)


_SERVICE_DECODERS = {
    mavlink.MAVLINK_MSG_ID_MISSION_COUNT: _decode_count,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT: _decode_request(True),
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST: _decode_request(False),
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT: _decode_item_int,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM: _decode_item_float,
    mavlink.MAVLINK_MSG_ID_MISSION_ACK: lambda m, src, comp, raw: mp.MissionAck(
        src, comp, m.target_system, m.target_component, m.type, m.mission_type, raw),
    mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: lambda m, src, comp, raw: mp.MissionClearAll(
        src, comp, m.target_system, m.target_component, m.mission_type, raw),
    mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT: lambda m, src, comp, raw: mp.MissionSetCurrent(
        src, comp, m.target_system, m.target_component, m.seq, raw),
}
