"""The plant as ArduPilot's physics over its JSON interface (ArduPilot libraries/SITL/SIM_JSON.cpp): the servo
packet codec, ArduCopter's PWM -> rotor thrust map, the frame bookkeeping and the sensor line. Pure (no IO).

Servo packet (ArduPilot -> plant, little-endian): uint16 magic 18458, uint16 frame_rate (Hz), uint32
frame_count, uint16 pwm[16] (us); 40 bytes (magic 29569 and pwm[32], 72 bytes, with SERVO_32_ENABLE).

PWM -> rotor thrust: the inverse of ArduCopter's Thrust_Linearization::thrust_to_actuator (AP_Motors), without
its battery-voltage scaling (the plant models no battery):
    a = (pwm - MOT_PWM_MIN) / (MOT_PWM_MAX - MOT_PWM_MIN)              actuator, 0..1
    t = clip((a - MOT_SPIN_MIN) / (MOT_SPIN_MAX - MOT_SPIN_MIN), 0, 1)  linearised throttle
    T_i / T_max = e t^2 + (1 - e) t,  e = MOT_THST_EXPO                 (the curve ArduCopter inverts)
so ArduCopter's thrust demand is the rotor's thrust fraction exactly; below MOT_SPIN_MIN (MOT_SPIN_ARM idle
included) a rotor gives no thrust. Quad X motor order (FRAME_CLASS 1, FRAME_TYPE 1): servo channel 1 motor 1
front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW -> the rigid body's rotors 3, 1, 0, 2
(sitl_plant.rigid_body: 0 front-left CW, 1 rear-left CCW, 2 rear-right CW, 3 front-right CCW).

Sensor line (plant -> ArduPilot): one compact JSON object and a newline (SITL's parser needs no space after
':'): timestamp (simulated s), imu.gyro (rad/s, body FRD), imu.accel_body (specific force, m/s^2, body FRD:
about [0, 0, -9.81] at rest), position and velocity (m, m/s, NED from home), quaternion [w, x, y, z] (body
FRD -> NED). Spec: docs/protocol.md, "ArduPilot JSON physics".
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Annotated

from vehicle_interface.yamlconfig import ListenPort, NonNegativeInt, Positive, Range

MAGIC_16 = 18458
MAGIC_32 = 29569
_HEADER = struct.Struct("<HHI")
_PACKET_CHANNELS = {MAGIC_16: 16, MAGIC_32: 32}
PACKET_BYTES = {magic: _HEADER.size + 2 * n for magic, n in _PACKET_CHANNELS.items()}   # 40 and 72

QUADX_ROTOR_OF_MOTOR = (3, 1, 0, 2)     # ArduCopter motor i+1 (servo channel i+1) -> rigid-body rotor index

Fraction = Annotated[float, Range(ge=0, le=1)]
Expo = Annotated[float, Range(ge=-1, le=1, why="ArduCopter constrains MOT_THST_EXPO to [-1, 1]")]


@dataclass(frozen=True)
class ArduPilotJsonConfig:
    """plant.yaml `ardupilot_json:`: where the plant listens and ArduCopter's motor parameters (MOT_*) whose
    thrust model the plant's rotors follow (the defaults are ArduCopter's and copter.parm's)."""
    listen_host: str = "127.0.0.1"
    listen_port: ListenPort = 9002          # SITL sends to 9002 + 10 * instance (-I)
    pwm_min_us: Positive = 1000.0           # MOT_PWM_MIN (ArduCopter's 0 means RC3_MIN: 1000 in copter.parm)
    pwm_max_us: Positive = 2000.0           # MOT_PWM_MAX (0 means RC3_MAX: 2000)
    spin_min: Fraction = 0.15               # MOT_SPIN_MIN
    spin_max: Fraction = 0.95               # MOT_SPIN_MAX
    thrust_expo: Expo = 0.65                # MOT_THST_EXPO
    give_up_after_wall_s: Positive = 10.0   # after the first packet: exit 3 after this long without one
    max_messages: NonNegativeInt = 10         # malformed / repeated / restarted packets reported one line each

    def validate(self):
        if not self.pwm_min_us < self.pwm_max_us:
            raise ValueError("pwm_min_us must be < pwm_max_us")
        if not self.spin_min < self.spin_max:
            raise ValueError("spin_min must be < spin_max")


class PacketError(ValueError):
    """A datagram that is not an ArduPilot servo packet (the text says why, in one line)."""


@dataclass(frozen=True)
class ServoPacket:
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple          # 16 or 32 channels, channel 1 first


def decode_servo_packet(data: bytes) -> ServoPacket:
    """The servo packet in `data`; PacketError naming what is wrong (size, magic, frame rate)."""
    if len(data) < _HEADER.size:
        raise PacketError(f"{len(data)}-byte datagram: a servo packet has 40 bytes (72 with 32 channels)")
    magic, rate, count = _HEADER.unpack_from(data)
    n = _PACKET_CHANNELS.get(magic)
    if n is None:
        raise PacketError(f"magic {magic}: a servo packet starts with {MAGIC_16} (or {MAGIC_32}, 32 channels)")
    if len(data) != PACKET_BYTES[magic]:
        raise PacketError(f"{len(data)}-byte datagram with magic {magic}: expected {PACKET_BYTES[magic]} bytes")
    if rate == 0:
        raise PacketError(f"frame {count}: frame_rate 0 Hz (the physics step is 1 / frame_rate)")
    return ServoPacket(rate, count, struct.unpack_from(f"<{n}H", data, _HEADER.size))


def encode_servo_packet(frame_rate_hz: int, frame_count: int, pwm_us) -> bytes:
    """The packet ArduPilot sends (16 channels, or 32 when given 32): for tests and tools."""
    magic = MAGIC_32 if len(pwm_us) == 32 else MAGIC_16
    pwm = tuple(pwm_us) + (0,) * (_PACKET_CHANNELS[magic] - len(pwm_us))
    return _HEADER.pack(magic, frame_rate_hz, frame_count) + struct.pack(f"<{len(pwm)}H", *pwm)


def thrust_fraction(pwm_us: float, cfg: ArduPilotJsonConfig) -> float:
    """T / T_max of one rotor at `pwm_us` (module docstring: ArduCopter's thrust curve inverted), in [0, 1]."""
    a = (pwm_us - cfg.pwm_min_us) / (cfg.pwm_max_us - cfg.pwm_min_us)
    t = (a - cfg.spin_min) / (cfg.spin_max - cfg.spin_min)
    t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
    e = cfg.thrust_expo
    return e * t * t + (1.0 - e) * t


def pwm_for_thrust_fraction(fraction: float, cfg: ArduPilotJsonConfig) -> float:
    """ArduCopter's thrust_to_actuator (no battery scaling) as PWM (us): the inverse of thrust_fraction."""
    f = min(max(fraction, 0.0), 1.0)
    e = cfg.thrust_expo
    t = f if e == 0.0 else ((e - 1.0) + ((1.0 - e) ** 2 + 4.0 * e * f) ** 0.5) / (2.0 * e)
    a = cfg.spin_min + (cfg.spin_max - cfg.spin_min) * t
    return cfg.pwm_min_us + (cfg.pwm_max_us - cfg.pwm_min_us) * a


def rotor_thrusts_n(pwm_us, cfg: ArduPilotJsonConfig, max_rotor_thrust_n: float) -> tuple:
    """The four rotor thrust commands (N) in the rigid body's rotor order from the quad-X servo channels 1-4."""
    out = [0.0, 0.0, 0.0, 0.0]
    for motor, rotor in enumerate(QUADX_ROTOR_OF_MOTOR):
        out[rotor] = thrust_fraction(pwm_us[motor], cfg) * max_rotor_thrust_n
    return tuple(out)


_LINE = ('{"timestamp":%r,"imu":{"gyro":[%r,%r,%r],"accel_body":[%r,%r,%r]},"position":[%r,%r,%r],'
         '"velocity":[%r,%r,%r],"quaternion":[%r,%r,%r,%r]}\n')


def sensor_line(time_s: float, frame) -> bytes:
    """The JSON reply for a TelemetryFrame-like `frame` (NED / FRD fields) at simulated `time_s`: one compact
    line, what json.dumps(separators=(",", ":")) writes (floats as repr: exact), formatted in one step (2.5x
    faster than json.dumps: this is on the lockstep's critical path)."""
    return (_LINE % tuple(float(x) for x in (time_s, *frame.omega_frd_rad_s, *frame.specific_force_frd_m_s2,
                                             *frame.pos_ned_m, *frame.vel_ned_m_s, *frame.q_wxyz))).encode()


@dataclass
class FrameCounts:
    """What the frame counts of the packets so far said (the `frames` section of summary.json)."""
    stepped: int = 0        # new frames: each one physics frame of 1 / frame_rate
    repeated: int = 0       # the last frame again (ArduPilot resends while waiting): answered, not stepped
    skipped: int = 0        # frame counts jumped over (lost packets); the next one is still one step
    restarts: int = 0       # the count went back (ArduPilot restarted): stepped, the physics carries on


def classify_frame(last_count: int | None, count: int) -> str:
    """'new', 'repeat' (count == last_count) or 'restart' (count < last_count) for a packet's frame_count."""
    if last_count is None or count > last_count:
        return "new"
    return "repeat" if count == last_count else "restart"
