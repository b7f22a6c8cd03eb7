"""The plant as ArduPilot's JSON physics: the servo packet codec, ArduCopter's PWM -> thrust map and motor order,
the reply line, repeated / lost / malformed packets, the lockstep loop over UDP and the CLI's bad inputs
(sitl_plant.ardupilot_json, sitl_plant.json_physics). The real ArduCopter: tests/e2e/test_real_autopilot.py."""
from __future__ import annotations

import gzip
import io
import json
import math
import socket
import struct
import threading
from dataclasses import replace
from pathlib import Path

import pytest

from sitl_plant import ardupilot_json as apj
from sitl_plant.cli import main as plant_main
from sitl_plant.config import ConfigError, load_plant_config
from sitl_plant.json_physics import JsonPhysicsProcess
from sitl_plant.process import RunOptions
from sitl_plant.rigid_body import RigidBody
from vehicle_interface.frames import frd_from_flu
from vehicle_interface.transport import UdpTransport
from vehicle_interface.vehicle import load_vehicle

CFG = apj.ArduPilotJsonConfig()
SRC = ("127.0.0.1", 5501)


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("default")


def hover_pwm(vehicle) -> float:
    return apj.pwm_for_thrust_fraction(vehicle.mass_kg * vehicle.gravity_m_s2 / 4 / vehicle.rotors.max_rotor_thrust_n,
                                       CFG)


def process(tmp_path, vehicle, wind="none", transport=None, **jcfg):
    cfg = load_plant_config().with_wind(wind)
    cfg = replace(cfg, ardupilot_json=replace(cfg.ardupilot_json, **jcfg))
    err = io.StringIO()
    t = transport if transport is not None else type("T", (), {"address": ("127.0.0.1", 9002)})()
    p = JsonPhysicsProcess(cfg, vehicle, RunOptions(start_ned_m=(0.0, 0.0, 0.0), log_dir=tmp_path / "plant"), t,
                           err=err)
    return p, err


# -- the packet ------------------------------------------------------------------------------------------------

def test_servo_packet_round_trip_16_and_32_channels():
    pwm = tuple(range(1000, 1016))
    data = apj.encode_servo_packet(1200, 77, pwm)
    assert len(data) == 40 and struct.unpack_from("<H", data)[0] == 18458
    assert apj.decode_servo_packet(data) == apj.ServoPacket(1200, 77, pwm)
    data32 = apj.encode_servo_packet(400, 2**32 - 1, tuple(range(1100, 1132)))
    assert len(data32) == 72 and apj.decode_servo_packet(data32).pwm_us[31] == 1131


@pytest.mark.parametrize("data, words", [
    (b"", "0-byte datagram"),
    (b"\xfd\x09\x00\x00\x00\x01\x01\x00", "magic 2557"),
    (apj.encode_servo_packet(1200, 1, [1500] * 16)[:-2], "38-byte datagram with magic 18458: expected 40"),
    (apj.encode_servo_packet(1200, 1, [1500] * 16) + b"\x00\x00", "42-byte datagram with magic 18458"),
    (apj.encode_servo_packet(0, 5, [1500] * 16), "frame 5: frame_rate 0 Hz"),
])
def test_not_a_servo_packet_is_a_one_line_packet_error(data, words):
    with pytest.raises(apj.PacketError) as info:
        apj.decode_servo_packet(data)
    assert words in str(info.value) and "\n" not in str(info.value)


# -- the PWM map ------------------------------------------------------------------------------------------------

def test_thrust_curve_is_arducopters_inverted():
    e = CFG.thrust_expo
    assert apj.thrust_fraction(1000, CFG) == 0.0
    assert apj.thrust_fraction(1000 + 1000 * CFG.spin_min, CFG) == 0.0        # MOT_SPIN_MIN: thrust starts
    assert apj.thrust_fraction(1000 + 1000 * CFG.spin_max, CFG) == pytest.approx(1.0, abs=1e-12)
    assert apj.thrust_fraction(2000, CFG) == 1.0                              # above MOT_SPIN_MAX: saturated
    mid = 1000 + 1000 * (CFG.spin_min + 0.5 * (CFG.spin_max - CFG.spin_min))  # linearised throttle 0.5
    assert apj.thrust_fraction(mid, CFG) == pytest.approx(e * 0.25 + (1 - e) * 0.5, abs=1e-12)
    for f in (0.0, 0.05, 0.4, 0.77, 1.0):
        assert apj.thrust_fraction(apj.pwm_for_thrust_fraction(f, CFG), CFG) == pytest.approx(f, abs=1e-12)
    linear = replace(CFG, thrust_expo=0.0)
    assert apj.thrust_fraction(apj.pwm_for_thrust_fraction(0.3, linear), linear) == pytest.approx(0.3, abs=1e-12)


def test_quadx_motor_order_gives_arducopters_torque_signs(vehicle):
    """Motor 1 (front right, CCW) alone: roll left, nose up, yaw right (FRD); motor 3 (front left, CW): roll
    right, nose up, yaw left; 2 (rear left, CCW) and 4 (rear right, CW) the mirror images."""
    rb = RigidBody(vehicle)
    expect = {1: (-1, 1, 1), 2: (1, -1, 1), 3: (1, 1, -1), 4: (-1, -1, -1)}
    for motor, signs in expect.items():
        pwm = [1000] * 16
        pwm[motor - 1] = 1700
        u = rb.totals(apj.rotor_thrusts_n(pwm, CFG, rb.t_max))
        torque_frd = frd_from_flu(u[1:4])
        assert u[0] > 0 and [math.copysign(1, x) for x in torque_frd] == list(signs), (motor, torque_frd)


# -- the loop's per-packet rules --------------------------------------------------------------------------------

def test_first_reply_is_the_vehicle_at_rest_on_the_ground(tmp_path, vehicle):
    p, _ = process(tmp_path, vehicle)
    line = p.handle(apj.encode_servo_packet(1200, 0, [1000] * 16), SRC)
    assert line.endswith(b"\n") and line.count(b"\n") == 1 and b": " not in line and b", " not in line
    r = json.loads(line)
    assert r["timestamp"] == pytest.approx(1 / 1200, abs=1e-6)
    assert r["position"] == [0.0, 0.0, 0.0] and r["velocity"] == [0.0, 0.0, 0.0]
    assert r["quaternion"] == [1.0, 0.0, 0.0, 0.0] and r["imu"]["gyro"] == [0.0, 0.0, 0.0]
    assert r["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -vehicle.gravity_m_s2])


def test_repeated_frame_gets_the_same_answer_and_no_step(tmp_path, vehicle):
    p, _ = process(tmp_path, vehicle, wind="light")
    up = [round(hover_pwm(vehicle) + 80)] * 4 + [0] * 12
    for k in range(100):
        line = p.handle(apj.encode_servo_packet(1200, k, up), SRC)
    t = p.plant.time_us
    again = p.handle(apj.encode_servo_packet(1200, 99, up), SRC)
    assert again == line and p.plant.time_us == t and p.counts.repeated == 1 and p.counts.stepped == 100
    nxt = json.loads(p.handle(apj.encode_servo_packet(1200, 100, up), SRC))
    assert nxt["timestamp"] > json.loads(line)["timestamp"] and nxt["position"][2] < 0      # climbing (NED)


def test_lost_and_restarted_frames_are_counted_and_stepped_once(tmp_path, vehicle):
    p, err = process(tmp_path, vehicle)
    idle = [1000] * 16
    p.handle(apj.encode_servo_packet(1200, 10, idle), SRC)
    p.handle(apj.encode_servo_packet(1200, 14, idle), SRC)      # 11-13 lost
    p.handle(apj.encode_servo_packet(1200, 2, idle), SRC)       # ArduPilot restarted
    assert (p.counts.stepped, p.counts.skipped, p.counts.restarts) == (3, 3, 1)
    assert p.plant.time_us == 3 * round(1e6 / 1200)
    assert "frame_count went back from 14 to 2: ArduPilot restarted" in err.getvalue()


def test_malformed_datagram_is_counted_reported_once_each_and_ignored(tmp_path, vehicle):
    p, err = process(tmp_path, vehicle, max_messages=2)
    for junk in (b"hello", b"\x00" * 40, b"x" * 7):
        assert p.handle(junk, SRC) is None
    assert p.malformed == 3 and p.plant is None                  # nothing stepped, nothing started
    lines = err.getvalue().splitlines()
    assert len(lines) == 2 and "ignored a datagram from 127.0.0.1:5501: 5-byte datagram" in lines[0]
    assert lines[1].endswith("further reports only counted")
    assert p.handle(apj.encode_servo_packet(1200, 0, [1000] * 16), SRC) is not None


def test_physics_runs_whole_steps_per_frame_at_least_the_configured_rate(tmp_path, vehicle):
    p, err = process(tmp_path, vehicle)
    p.handle(apj.encode_servo_packet(400, 0, [1000] * 16), SRC)
    assert p.plant.cfg.physics_rate_hz == 1200.0 and p.plant.cfg.physics_steps_per_frame == 3
    assert "frame_rate 400 Hz, physics 1200 Hz (3 step(s) per frame)" in err.getvalue()


# -- the loop over UDP ------------------------------------------------------------------------------------------

def test_lockstep_over_udp_answers_each_packet_and_logs_the_ground_truth(tmp_path, vehicle):
    transport = UdpTransport(0)
    p, _ = process(tmp_path, vehicle, transport=transport)
    runner = threading.Thread(target=p.run)
    runner.start()
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    ap.settimeout(5.0)
    try:
        ap.sendto(b"junk", transport.address)
        pwm = [round(hover_pwm(vehicle) + 50)] * 4 + [0] * 12
        times = []
        for k in range(600):
            ap.sendto(apj.encode_servo_packet(1200, k, pwm), transport.address)
            times.append(json.loads(ap.recv(4096))["timestamp"])
    finally:
        p.request_stop()
        runner.join(10.0)
        ap.close()
        transport.close()
    assert not runner.is_alive() and p.exit_reason == "signal"
    assert times == sorted(times) and times[-1] == pytest.approx(600 / 1200, abs=1e-3)
    s = json.loads((tmp_path / "plant" / "summary.json").read_text())
    assert s["frames"]["stepped"] == 600 and s["malformed_datagrams"] == 1 and s["frame_rate_hz"] == 1200
    with gzip.open(tmp_path / "plant" / "groundtruth.csv.gz", "rt") as f:
        rows = f.read().splitlines()
    assert len(rows) == 1 + 601 and s["groundtruth_rows"] == 601                 # header, t_0 .. t_600
    last = dict(zip(rows[0].split(","), map(float, rows[-1].split(","))))
    assert last["time_s"] == pytest.approx(times[-1]) and last["pos_d_m"] < 0        # lifted off


# -- CLI and config ----------------------------------------------------------------------------------------------

def test_port_in_use_is_exit_2_and_one_line(tmp_path, capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 0))
        port = held.getsockname()[1]
        code = plant_main(["--physics-for", "ardupilot-json", "--listen-port", str(port),
                           "--log-dir", str(tmp_path / "p")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert f"cannot listen on UDP 127.0.0.1:{port}: address already in use" in err[0]


@pytest.mark.parametrize("flag", [["--dialect", "ardupilot"], ["--clock", "realtime"], ["--mission", "hover"],
                                  ["--controller-address", "127.0.0.1:1"]])
def test_mavlink_only_flag_is_exit_2_and_one_line(tmp_path, capsys, flag):
    code = plant_main(["--physics-for", "ardupilot-json", *flag, "--log-dir", str(tmp_path / "p")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and f"{flag[0]} apply to the MAVLink vehicle only" in err[0]


def test_packaged_config_has_arducopters_motor_defaults():
    assert load_plant_config().ardupilot_json == apj.ArduPilotJsonConfig()


@pytest.mark.parametrize("key, value, words", [("spin_min", 0.96, "spin_min must be < spin_max"),
                                                ("thrust_expo", 1.5, "thrust_expo"),
                                                ("pwm_max_us", 900.0, "pwm_min_us must be < pwm_max_us")])
def test_bad_motor_parameters_name_the_key_and_file(tmp_path, key, value, words):
    from sitl_plant.config import default_path
    text = Path(default_path("plant.yaml")).read_text()
    old = next(line for line in text.splitlines() if line.strip().startswith(f"{key}:"))
    path = tmp_path / "plant.yaml"
    path.write_text(text.replace(old, f"  {key}: {value}"))
    with pytest.raises(ConfigError) as info:
        load_plant_config(path)
    assert str(path) in str(info.value) and "ardupilot_json" in str(info.value) and words in str(info.value)
