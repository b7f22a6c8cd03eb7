"""Bad input, table-driven: every config file (plant.yaml, controller config, vehicle.yaml), mission file and CLI
flag value that is not usable is ONE line naming the file and the key (or the flag), exit code 2, never a
traceback. And the other side: numbers in any float notation are read as numbers.

Files: the packaged file with one key replaced by a raw YAML value, loaded by the package's loader. Flags: each
CLI's main(argv) in-process (fast); a few as real subprocesses (e2e) to prove stderr has no traceback.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mission.cli import main as mission_main
from offboard_ctrl.cli import main as ctrl_main
from offboard_ctrl.config import default_path as ctrl_default_path
from offboard_ctrl.config import load_controller_config
from offboard_ctrl.targets import load_target, packaged_target_path
from sitl_plant.cli import main as plant_main
from sitl_plant.config import default_path as plant_default_path
from sitl_plant.config import load_plant_config
from vehicle_interface.vehicle import load_vehicle, packaged_vehicle_path
from vehicle_interface.waypoints import MissionError, load_mission
from vehicle_interface.yamlconfig import ConfigError, parse_yaml

MISSION = {"name": "m", "frame": "zup", "start": {"position_m": [0.0, 0.0, 2.0], "yaw_deg": 0.0},
           "acceptance_radius_m": 0.1,
           "waypoints": [{"position_m": [1.0, 0.0, 2.0], "hold_s": 1.0, "yaw_deg": 0.0}]}

KINDS = {   # kind -> (the valid document, its loader, the error it raises)
    "plant": (lambda: yaml.safe_load(plant_default_path("plant.yaml").read_text()), load_plant_config, ConfigError),
    "controller": (lambda: yaml.safe_load(ctrl_default_path("controller.yaml").read_text()), load_controller_config,
                   ConfigError),
    "vehicle": (lambda: yaml.safe_load(packaged_vehicle_path().read_text()), load_vehicle, ConfigError),
    "mission": (lambda: yaml.safe_load(yaml.safe_dump(MISSION)), load_mission, MissionError),
    # ardupilot_json names the packaged vehicle ('default'), so a copy elsewhere still loads
    "target": (lambda: yaml.safe_load(packaged_target_path("ardupilot_json").read_text()), load_target, ConfigError),
}

PLACEHOLDER = "RAW-VALUE-PLACEHOLDER"


def _set(doc, key: str, value):
    """doc with `key` ('a.b', 'waypoints[0].c') set to `value`."""
    parts = key.replace("[", ".[").split(".")
    node = doc
    for part in parts[:-1]:
        node = node[int(part[1:-1])] if part.startswith("[") else node.setdefault(part, {})
    last = parts[-1]
    if last.startswith("["):
        node[int(last[1:-1])] = value
    else:
        node[last] = value
    return doc


def write_with(tmp_path: Path, kind: str, key: str, raw: str) -> Path:
    """The kind's valid file with `key` set to the raw YAML text `raw` (e.g. '1.0e9', 'abc', '[1, 2]')."""
    doc = _set(KINDS[kind][0](), key, PLACEHOLDER)
    text = yaml.safe_dump(doc, sort_keys=False).replace(PLACEHOLDER, raw)
    path = tmp_path / f"{kind}.yaml"
    path.write_text(text)
    return path


# (kind, key, raw YAML value, what the error says after '<file>: <key>')
BAD_VALUES = [
    # plant.yaml: rates, ids, ports, noise, wind, finite numbers
    ("plant", "frame_rate_hz", "0", "must be > 0"),
    ("plant", "frame_rate_hz", "-500", "must be > 0"),
    ("plant", "physics_rate_hz", ".nan", "expected a finite number"),
    ("plant", "physics_rate_hz", ".inf", "expected a finite number"),
    ("plant", "physics_rate_hz", "abc", "expected a finite number"),
    ("plant", "physics_rate_hz", "[1, 2]", "expected a finite number"),
    ("plant", "seed", "-1", "must be >= 0"),
    ("plant", "seed", "1.5", "expected an integer"),
    ("plant", "fidelity", "quantum", "is not one of paper, rigid_body"),
    ("plant", "mavlink.system_id", "300", "must be between 1 and 255"),
    ("plant", "mavlink.system_id", "0", "must be between 1 and 255"),
    ("plant", "mavlink.component_id", "256", "must be between 1 and 255"),
    ("plant", "mavlink.controller_system_id", "-5", "must be between 1 and 255"),
    ("plant", "mavlink.listen_port", "70000", "must be between 0 and 65535 (0: a free port the OS picks)"),
    ("plant", "mavlink.listen_port", "-1", "must be between 0 and 65535"),
    ("plant", "mavlink.listen_port", "true", "expected an integer"),
    ("plant", "mavlink.heartbeat_rate_hz", "-1", "must be >= 0 (0 disables it)"),
    ("plant", "mavlink.attitude_rate_hz", "-50", "must be >= 0 (0 disables it)"),
    ("plant", "mavlink.position_rate_hz", ".nan", "expected a finite number"),
    ("plant", "mavlink.sys_status_rate_hz", "-0.5", "must be >= 0"),
    ("plant", "mavlink.home_lat_deg", "91", "must be between -90 and 90"),
    ("plant", "mavlink.home_lon_deg", "-181", "must be between -180 and 180"),
    ("plant", "mavlink.home_alt_m", ".inf", "expected a finite number"),
    ("plant", "wind.mean_speed_m_s", "-1", "must be >= 0"),
    ("plant", "wind.airspeed_floor_m_s", "0", "must be > 0"),
    ("plant", "wind.w20_kt", "-3", "must be >= 0"),
    ("plant", "wind.drag_n_s_m", "[0.25, 0.25]", "needs 3 numbers"),
    ("plant", "wind.drag_n_s_m", "[-1, 0.25, 0.25]", "[0]: must be >= 0"),
    ("plant", "wind.constant_force_ned_n", "[0, .nan, 0]", "[1]: expected a finite number"),
    ("plant", "wind.sine_force_frequency_hz", "-1", "must be >= 0"),
    ("plant", "wind.matched_thrust_leak_rad_s", "-0.5", "must be >= 0"),
    ("plant", "imu.accel_noise_std_m_s2", "-0.1", "must be >= 0"),
    ("plant", "imu.gyro_noise_std_rad_s", "-1e-3", "must be >= 0"),
    ("plant", "imu.accel_bias_frd_m_s2", "[.inf, 0, 0]", "[0]: expected a finite number"),
    ("plant", "clock.resend_after_wall_s", "0", "resend_after_wall_s must be > 0"),
    ("plant", "clock.setpoint_timeout_sim_s", "-1", "setpoint_timeout_sim_s must be > 0"),
    # controller config: the signs the stability proof needs
    ("controller", "gains.k_xyz", "[-16, 32, 24, 8]", "[0]: must be > 0"),
    ("controller", "gains.k_xyz", "[16, 32, 24, 0]", "[3]: must be > 0"),
    ("controller", "gains.k_xyz", "[1, 1, 1, 1]", "closed-loop pole"),     # positive, but s^4+s^3+s^2+s+1 unstable
    ("controller", "gains.k_xyz", "[16, 32, 24]", "needs 4 numbers"),
    ("controller", "gains.g_xyz", "0", "must be > 0"),
    ("controller", "gains.g_psi", "-1", "must be > 0"),
    ("controller", "gains.k_psi", "[-1, 2]", "[0]: must be > 0"),
    ("controller", "observer.l_d_xyz", "0", "must be > 0"),
    ("controller", "observer.l_d_psi", "-10", "must be > 0"),
    ("controller", "observer.jerk_filter_time_constant_s", "0", "must be > 0"),
    ("controller", "rbf.lambda_xyz", "0", "must be > 0"),
    ("controller", "rbf.lambda_psi", "-1000", "must be > 0"),
    ("controller", "rbf.q_diag_psi", "[1, 0]", "[1]: must be > 0"),
    ("controller", "rbf.neurons", "0", "must be >= 1"),
    ("controller", "rbf.width_floor", "0", "must be > 0"),
    ("controller", "rbf.sigma", "-0.1", "must be >= 0"),
    ("controller", "rbf.theta_max", "0", "must be > 0"),
    ("controller", "rbf.kmeans_seed_offset", "-1", "must be >= 0"),
    ("controller", "guard.min_thrust_n", "-0.3", "must be > 0"),
    ("controller", "guard.min_thrust_n", "0", "must be > 0"),
    ("controller", "guard.max_tilt_deg", "90", "must be > 0 and < 90"),
    ("controller", "guard.max_tilt_deg", "-5", "must be > 0 and < 90"),
    ("controller", "guard.stale_after_s", "-1", "must be > 0"),
    # vehicle.yaml: physical quantities
    ("vehicle", "mass_kg", "0", "must be > 0"),
    ("vehicle", "mass_kg", "-1", "must be > 0"),
    ("vehicle", "inertia_kg_m2.x", "0", "must be > 0"),
    ("vehicle", "gravity_m_s2", "-9.81", "must be > 0"),
    ("vehicle", "max_thrust_n", "1e300", "100 x the weight"),
    ("vehicle", "max_thrust_n", "1.0", "must exceed the weight"),
    ("vehicle", "max_torque_nm.roll", "-0.5", "must be > 0"),
    ("vehicle", "rotors.arm_length_m", "0", "must be > 0"),
    ("vehicle", "rotors.body_drag_n_s_m", "[0.25, -1, 0.25]", "[1]: must be >= 0"),
    ("vehicle", "rotors.max_rotor_thrust_n", "1e300", "100 x the weight"),
    # missions: finite numbers, above ground, inside the box
    ("mission", "start.yaw_deg", "abc", "expected a finite number"),
    ("mission", "acceptance_radius_m", "[1, 2]", "expected a finite number"),
    ("mission", "acceptance_radius_m", "0", "must be > 0"),
    ("mission", "waypoints[0].position_m", "[.nan, 0, 2]", "[0]: expected a finite number"),
    ("mission", "waypoints[0].position_m", "[0, .inf, 2]", "[1]: expected a finite number"),
    ("mission", "waypoints[0].position_m", "[1.0e9, 0, 2]", "outside the flight box"),
    ("mission", "waypoints[0].position_m", "[0, 0, 1e9]", "outside the flight box"),
    ("mission", "waypoints[0].position_m", "[0, 0, -1]", "below the ground"),
    ("mission", "waypoints[0].position_m", "[1, 2]", "needs 3 numbers"),
    ("mission", "start.position_m", "[0, 0, -0.5]", "below the ground"),
    ("mission", "waypoints[0].hold_s", "0", "must be > 0"),
    ("mission", "waypoints[0].hold_s", ".inf", "expected a finite number"),
    ("mission", "waypoints[0].yaw_deg", ".nan", "expected a finite number"),
    ("mission", "flight_box", "{up_m: -1}", "must be > 0"),
    ("mission", "name", "[1]", "expected a string"),
    ("mission", "start.speed_m_s", "1", "unknown key 'start.speed_m_s'"),
    # target: a telemetry section that leaves out a part of the measurement (ardupilot_json streams no ODOMETRY)
    ("target", "telemetry.attitude_quaternion_hz", "0", "must be > 0: ATTITUDE_QUATERNION stamps each measurement"),
    ("target", "telemetry.local_position_ned_hz", "0", "must be > 0: LOCAL_POSITION_NED gives"),
    ("target", "telemetry.scaled_imu_hz", "0", "must be > 0: an IMU message gives the specific force"),
    ("target", "handshake.takeoff_altitude_m", "5.0", "unknown key 'handshake.takeoff_altitude_m'"),
]


def _key_in_message(key: str) -> str:
    """How an error names `key`: its dotted path (list items [i])."""
    return key


@pytest.mark.parametrize("kind, key, raw, expected", BAD_VALUES, ids=[f"{k}:{key}={v}" for k, key, v, _ in BAD_VALUES])
def test_a_bad_value_is_one_line_naming_the_file_and_the_key(tmp_path, kind, key, raw, expected):
    path = write_with(tmp_path, kind, key, raw)
    _, load, error = KINDS[kind]
    with pytest.raises(error) as info:
        load(path)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: "), text
    assert _key_in_message(key) in text and expected in text, text


def test_the_mission_flight_box_is_the_missions_own(tmp_path):
    """flight_box shrinks (or grows) the default 10 km / 1 km box; its numbers name the key."""
    doc = yaml.safe_load(yaml.safe_dump(MISSION))
    doc["flight_box"] = {"horizontal_m": 0.5, "up_m": 3.0}
    path = tmp_path / "box.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(MissionError, match=r"waypoints\[0\]\.position_m \[1\.0, 0\.0, 2\.0\] is 1 m from home "
                                           r"horizontally, outside the flight box \(flight_box\.horizontal_m = 0\.5\)"):
        load_mission(path)
    doc["flight_box"] = {"horizontal_m": 20_000.0, "up_m": 2_000.0}
    doc["waypoints"][0]["position_m"] = [15_000.0, 0.0, 1_500.0]
    path.write_text(yaml.safe_dump(doc))
    assert load_mission(path).waypoints[0].pos_m == (15_000.0, 0.0, 1_500.0)


QGC_HEAD = "QGC WPL 110\n0\t1\t1\t16\t0\t0\t0\t0\t0\t0\t-2\t1\n"


@pytest.mark.parametrize("row, expected", [
    ("1\t0\t1\t16\t1\t0\t0\t0\tnan\t0\t-2\t1", "line 3: the position must be finite numbers"),
    ("1\t0\t1\t16\t1\t0\t0\t0\t0\t0\t5\t1", "line 3: the position (NED (0.0, 0.0, 5.0) m) is 5 m below the ground"),
    ("1\t0\t1\t16\t1\t0\t0\t0\t1e9\t0\t-2\t1", "outside the flight box"),
    ("1\t0\t1\t16\tnan\t0\t0\t0\t0\t0\t-2\t1", "line 3: param1 (hold time, s) must be positive"),
    ("1\t0\t1\t16\tinf\t0\t0\t0\t0\t0\t-2\t1", "line 3: param1 (hold time, s) must be positive"),
    ("1\t0\t1\t16\t1\t0\t0\tnan\t0\t0\t-2\t1", "line 3: param4 (yaw, deg) must be a finite number"),
])
def test_bad_qgc_rows_name_the_line(tmp_path, row, expected):
    path = tmp_path / "m.waypoints"
    path.write_text(QGC_HEAD + row + "\n")
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert str(info.value).startswith(f"{path}: ") and expected in str(info.value) and "\n" not in str(info.value)


# (file content, what the error says): the kinds of file that are no config at all
BAD_FILES = [
    (bytes(range(256)) * 4, "not a UTF-8 text file"),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "not a UTF-8 text file"),
    (b"a: 1\n\x00b: 2\n", "holds a NUL byte"),
    ("name: caf\u00e9\n".encode("latin-1"), "not a UTF-8 text file"),
    (b"- 1\n- 2\n", "expected a mapping at top level, got list"),
    (b"42\n", "expected a mapping at top level, got int"),
    (b"", "expected a mapping at top level, got NoneType"),
    (b"a: [1, 2\n", "not valid YAML"),
    (b"a: 1\n\ta: 2\n", "not valid YAML"),
    (b"\x07bell: 1\n", "not valid YAML"),
]


@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize("content, expected", BAD_FILES, ids=[e for _, e in BAD_FILES])
def test_a_file_that_is_no_config_is_one_line_naming_it(tmp_path, kind, content, expected):
    path = tmp_path / f"bad-{kind}.yaml"
    path.write_bytes(content)
    _, load, error = KINDS[kind]
    with pytest.raises(error) as info:
        load(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and expected in text and "\n" not in text, text


def test_a_missing_or_unreadable_file_names_it(tmp_path):
    for kind, (_, load, error) in KINDS.items():
        with pytest.raises(error, match=rf"{tmp_path}/nope.yaml: cannot read: No such file"):
            load(tmp_path / "nope.yaml")
        with pytest.raises(error, match=rf"{tmp_path}: cannot read: Is a directory"):
            load(tmp_path)


# ---------------------------------------------------------------------------------------------------------------
# Numbers in any float notation
# ---------------------------------------------------------------------------------------------------------------

FLOATS = [("1.0e9", 1e9), ("1e9", 1e9), ("1E9", 1e9), (".5", 0.5), ("-.5", -0.5), ("+.5", 0.5), ("-1E-3", -1e-3),
          ("1.5e+2", 150.0), ("2.", 2.0), ("-0.0", 0.0), ("1_000.5", 1000.5), ("6.02e23", 6.02e23), ("7", 7),
          ("-1e-3", -1e-3), (".5e1", 5.0)]


@pytest.mark.parametrize("raw, value", FLOATS, ids=[r for r, _ in FLOATS])
def test_every_float_notation_is_a_number(tmp_path, raw, value):
    assert parse_yaml(f"x: {raw}", "t")["x"] == value and not isinstance(parse_yaml(f"x: {raw}", "t")["x"], str)
    path = write_with(tmp_path, "plant", "wind.mean_from_deg", raw)     # any finite number fits
    assert load_plant_config(path).wind.mean_from_deg == value


@pytest.mark.parametrize("raw", ["1e", "e5", "1.2.3", "1e9x", "0x1p3"])
def test_what_is_no_number_stays_a_string_and_is_refused(tmp_path, raw):
    assert isinstance(parse_yaml(f"x: {raw}", "t")["x"], str)
    with pytest.raises(ConfigError, match=r"wind\.mean_from_deg: expected a finite number"):
        load_plant_config(write_with(tmp_path, "plant", "wind.mean_from_deg", raw))


def test_float_notations_in_every_kind_of_file(tmp_path):
    assert load_vehicle(write_with(tmp_path, "vehicle", "mass_kg", "6e-1")).mass_kg == 0.6
    assert load_controller_config(write_with(tmp_path, "controller", "rbf.lambda_xyz", "1e3")).rbf.lambda_xyz == 1e3
    assert load_plant_config(write_with(tmp_path, "plant", "physics_rate_hz", "1.0e3")).physics_rate_hz == 1e3
    plan = load_mission(write_with(tmp_path, "mission", "waypoints[0].position_m", "[1e1, -.5, 2E0]"))
    assert plan.waypoints[0].pos_m == (10.0, -0.5, 2.0)


# ---------------------------------------------------------------------------------------------------------------
# Flags: in-process main(argv), exit 2 and one line on stderr
# ---------------------------------------------------------------------------------------------------------------

def _plain_file(tmp_path) -> Path:
    """A regular file: a folder 'inside' it can never be created, even by root."""
    p = tmp_path / "a-file"
    p.write_text("x")
    return p


def _bin(tmp_path) -> str:
    p = tmp_path / "binary.yaml"
    p.write_bytes(bytes(range(256)))
    return str(p)


MAINS = {"sitl-plant": plant_main, "offboard-ctrl": ctrl_main, "sitl-mission": mission_main}

# (command, argv (with {tmp}, {bin} and {file} filled in), what stderr says)
BAD_FLAGS = [
    ("sitl-plant", ["--listen-port", "70000"], "argument --listen-port: must be between 0 and 65535 (0: a free port the OS picks), got 70000"),
    ("sitl-plant", ["--listen-port", "-1"], "argument --listen-port: must be between 0 and 65535 (0: a free port"),
    ("sitl-plant", ["--listen-port", "abc"], "argument --listen-port: expected an integer, got 'abc'"),
    ("sitl-plant", ["--seed", "-1"], "argument --seed: must be >= 0"),
    ("sitl-plant", ["--seed", "1.5"], "argument --seed: expected an integer"),
    ("sitl-plant", ["--duration-s", "0"], "argument --duration-s: must be > 0"),
    ("sitl-plant", ["--duration-s", "nan"], "argument --duration-s: expected a finite number"),
    ("sitl-plant", ["--spin-wait-wall-s", "-1"], "argument --spin-wait-wall-s: must be >= 0"),
    ("sitl-plant", ["--spin-wait-wall-s", "1"], "--spin-wait-wall-s 1.0: spin_wait_wall_s must be"),
    ("sitl-plant", ["--give-up-after-wall-s", "-1"], "argument --give-up-after-wall-s: must be > 0"),
    ("sitl-plant", ["--start-ned", "0,0,5"], "--start-ned 0,0,5: the start is 5 m below the ground"),
    ("sitl-plant", ["--start-ned", "1e9,0,-2"], "outside the flight box"),
    ("sitl-plant", ["--start-ned", "1,2"], "argument --start-ned: expected three numbers"),
    ("sitl-plant", ["--start-yaw-deg", "inf"], "argument --start-yaw-deg: expected a finite number"),
    ("sitl-plant", ["--config", "{bin}"], "binary.yaml: not a UTF-8 text file"),
    ("sitl-plant", ["--mission", "{bin}"], "binary.yaml: not a UTF-8 text file"),
    ("sitl-plant", ["--gcs-address", "nohost"], "--gcs-address: expected HOST:PORT or 'none', got 'nohost'"),
    ("sitl-plant", ["--controller-address", "127.0.0.1:0"], "--controller-address: port out of range"),
    ("sitl-plant", ["--controller-address", "none"], "the controller address cannot be 'none'"),
    ("sitl-plant", ["--wind", "hurricane"], "argument --wind: invalid choice"),
    ("sitl-plant", ["wind", "--altitude-m", "10", "--w20-kt", "15", "--airspeed-m-s", "1", "--dt", "0",
                    "--seconds", "1", "--seed", "1", "--out", "{tmp}/w.csv"], "argument --dt: must be > 0"),
    ("sitl-plant", ["wind", "--altitude-m", "10", "--w20-kt", "-15", "--airspeed-m-s", "1", "--dt", "0.1",
                    "--seconds", "1", "--seed", "1", "--out", "{tmp}/w.csv"], "argument --w20-kt: must be >= 0"),
    ("sitl-plant", ["wind", "--altitude-m", "10", "--w20-kt", "15", "--airspeed-m-s", "1", "--dt", "0.1",
                    "--seconds", "1", "--seed", "-1", "--out", "{tmp}/w.csv"], "argument --seed: must be >= 0"),
    ("sitl-plant", ["wind", "--altitude-m", "10", "--w20-kt", "15", "--airspeed-m-s", "1", "--dt", "0.1",
                    "--seconds", "0.2", "--seed", "1", "--out", "{file}/sub/w.csv"], "a-file/sub/w.csv: cannot write"),
    ("offboard-ctrl", ["--mission", "hover", "--listen-port", "70000"], "argument --listen-port: must be between 0"),
    ("offboard-ctrl", ["--mission", "hover", "--system-id", "300"], "argument --system-id: must be between 1 and 255"),
    ("offboard-ctrl", ["--mission", "hover", "--system-id", "0"], "argument --system-id: must be between 1 and 255"),
    ("offboard-ctrl", ["--mission", "hover", "--target-system", "-1"], "argument --target-system: must be between"),
    ("offboard-ctrl", ["--mission", "hover", "--seed", "-1"], "argument --seed: must be >= 0"),
    ("offboard-ctrl", ["--mission", "hover", "--peer-timeout-s", "0"], "argument --peer-timeout-s: must be > 0"),
    ("offboard-ctrl", ["--mission", "hover", "--nominal-rate-hz", "-500"], "argument --nominal-rate-hz: must be > 0"),
    ("offboard-ctrl", ["--mission", "hover", "--spin-wait-wall-s", "1"], "--spin-wait-wall-s must be between 0"),
    ("offboard-ctrl", ["--mission", "{bin}"], "binary.yaml: not a UTF-8 text file"),
    ("offboard-ctrl", ["--mission", "hover", "--config", "{bin}"], "binary.yaml: not a UTF-8 text file"),
    ("offboard-ctrl", ["--mission", "hover", "--centres", "{bin}"], "binary.yaml: not a UTF-8 text file"),
    ("offboard-ctrl", ["--mission", "hover", "--vehicle-address", "nohost"], "--vehicle-address must be HOST:PORT"),
    ("offboard-ctrl", [], "the following arguments are required: --mission"),
    ("offboard-ctrl", ["--mission", "hover", "--controller", "SF", "--link", "px4", "--connect", "14540"],
     "--connect: connection '14540': expected udpin:HOST:PORT"),
    ("offboard-ctrl", ["--mission", "hover", "--controller", "SF", "--link", "ardupilot", "--connect",
                       "tcp:127.0.0.1:1"], "--connect tcp:127.0.0.1:1: cannot connect to TCP 127.0.0.1:1"),
    ("offboard-ctrl", ["--mission", "hover", "--controller", "SF", "--link", "px4", "--connect",
                       "/dev/no-such-tty,57600"], "cannot open serial /dev/no-such-tty at 57600 baud"),
    ("offboard-ctrl", ["--mission", "hover", "--controller", "SF", "--connect", "udpin:0.0.0.0:14540"],
     "--connect and --target are for --link px4 / ardupilot"),
    ("sitl-mission", ["fly", "hover", "--seed", "-1"], "argument --seed: must be >= 0"),
    ("sitl-mission", ["fly", "hover", "--timeout-s", "0"], "argument --timeout-s: must be > 0"),
    ("sitl-mission", ["fly", "hover", "--log-dir", "{file}/run"], "--log-dir {file}/run: cannot write the run folder"),
    ("sitl-mission", ["fly", "hover", "--log-dir", "{tmp}/a\0b"], "cannot write the run folder"),
    ("sitl-mission", ["fly", "{bin}"], "binary.yaml: not a UTF-8 text file"),
    ("sitl-mission", ["fly", "hover", "--plant-config", "{bin}"], "binary.yaml: not a UTF-8 text file"),
    ("sitl-mission", ["fly", "nosuch-mission"], "nosuch-mission: no such mission file"),
    ("sitl-mission", ["repro", "--jobs", "0"], "argument --jobs: must be >= 1"),
    ("sitl-mission", ["repro", "--duration-s", "-1"], "argument --duration-s: must be > 0"),
    ("sitl-mission", ["repro", "--seeds", "-1"], "argument --seeds: bad seeds"),
    ("sitl-mission", ["repro", "--controller-config", "{bin}"], "binary.yaml: not a UTF-8 text file"),
    ("sitl-mission", ["compare", "hover", "--jobs", "0"], "argument --jobs: must be >= 1"),
    ("sitl-mission", ["compare", "hover", "--chunksize", "0"], "argument --chunksize: must be >= 1"),
    ("sitl-mission", ["compare", "hover", "--duration-s", "nan"], "argument --duration-s: expected a finite number"),
    ("sitl-mission", ["train-centres", "hover", "--seed", "-1", "--out", "{tmp}/c.yaml"], "argument --seed: must be"),
    ("sitl-mission", ["report", "--dpi", "0"], "argument --dpi: must be >= 1"),
    ("sitl-mission", ["report", "--trajectory-seed", "-3"], "argument --trajectory-seed: must be >= 0"),
    ("sitl-mission", ["plot", "{tmp}", "--dpi", "-1"], "argument --dpi: must be >= 1"),
    ("sitl-mission", ["export", "hover", "--out", "{file}/sub/m.waypoints"], "cannot write"),
]


def _fill(argv, tmp_path):
    names = {"tmp": str(tmp_path), "bin": _bin(tmp_path), "file": str(_plain_file(tmp_path))}
    return [a.format(**names) for a in argv], names


@pytest.mark.parametrize("cmd, argv, expected", BAD_FLAGS, ids=[f"{c} {' '.join(a)}" for c, a, _ in BAD_FLAGS])
def test_a_bad_flag_is_exit_2_and_one_line(tmp_path, capsys, monkeypatch, cmd, argv, expected):
    argv, names = _fill(argv, tmp_path)
    monkeypatch.chdir(tmp_path)                     # nothing a failed command might write lands in the checkout
    try:
        code = MAINS[cmd](argv)
    except SystemExit as exc:                       # argparse
        code = exc.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1, err
    assert expected.format(**names) in lines[0], lines[0]
    assert "Traceback" not in err


# ---------------------------------------------------------------------------------------------------------------
# The real console scripts: no traceback on stderr (subprocesses)
# ---------------------------------------------------------------------------------------------------------------

E2E = [
    (["sitl_plant.cli", "--config", "{bin}"], "not a UTF-8 text file"),
    (["sitl_plant.cli", "--listen-port", "70000"], "must be between 0 and 65535"),
    (["offboard_ctrl.cli", "--mission", "{nan_mission}"], "expected a finite number"),
    (["mission.cli", "fly", "{nan_mission}"], "expected a finite number"),
    (["mission.cli", "fly", "hover", "--log-dir", "{file}/run"], "cannot write the run folder"),
    (["mission.cli", "fly", "hover", "--seed", "-1"], "must be >= 0"),
]


@pytest.mark.e2e
@pytest.mark.parametrize("argv, expected", E2E, ids=[" ".join(a) for a, _ in E2E])
def test_console_scripts_print_no_traceback(tmp_path, argv, expected):
    nan_mission = write_with(tmp_path, "mission", "waypoints[0].position_m", "[.nan, 0, 2]")
    names = {"bin": _bin(tmp_path), "file": str(_plain_file(tmp_path)), "nan_mission": str(nan_mission)}
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(Path(__file__).parents[1]),
                                                                    os.environ.get("PYTHONPATH")])))
    done = subprocess.run([sys.executable, "-m", *[a.format(**names) for a in argv]], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr and len(lines) == 1 and expected in lines[0], done.stderr


def test_the_packaged_files_pass_the_rules():
    """The rules reject none of what ships (every packaged mission too)."""
    from vehicle_interface.mission_files import packaged_missions, resolve_mission
    assert load_plant_config().frame_rate_hz > 0 and load_controller_config().gains.g_xyz > 0
    assert load_vehicle("default").max_thrust_n < 100 * 0.6 * 9.81
    for name in packaged_missions():
        assert all(math.isfinite(v) and w.pos_m[2] >= 0 for w in resolve_mission(name).waypoints for v in w.pos_m)


def test_a_bad_address_in_the_plant_file_names_the_file_and_the_key(tmp_path, capsys):
    path = write_with(tmp_path, "plant", "mavlink.controller_address", "nohost")
    assert plant_main(["--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"sitl-plant: {path}: mavlink.controller_address: expected HOST:PORT or 'none', got 'nohost'"
