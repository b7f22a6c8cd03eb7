"""sitl-plant's command line: flags, exit codes, error messages, default log folder, and `sitl-plant wind`."""
from __future__ import annotations

import contextlib
import math
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
import yaml

from mavpeer import REPO, MavPeer, f32, free_udp_port, plant_command, stop_process
from sitl_plant.cli import WIND_COLUMNS, default_drag_n_s_m, sample_wind
from sitl_plant.config import default_path
from vehicle_interface.vehicle import packaged_vehicle_path
from sitl_plant.groundtruth import COLUMNS
from sitl_plant.logs import GROUNDTRUTH_FILE
from vehicle_interface.logformat import open_log_read
from sitl_plant import wind as dryden

pytestmark = pytest.mark.e2e    # every test here runs the sitl-plant command


def run_cli(args, cwd=REPO, timeout=30):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "sitl_plant.cli", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_help_lists_the_flags():
    r = run_cli(["--help"])
    assert r.returncode == 0
    for flag in ("--config", "--seed", "--wind", "--coupling", "--clock", "--start-ned", "--start-yaw-deg",
                 "--duration-s", "--listen-port", "--controller-address", "--gcs-address", "--log-dir",
                 "--give-up-after-wall-s"):
        assert flag in r.stdout
    assert run_cli(["wind", "--help"]).returncode == 0


def test_port_in_use_is_a_one_line_error_and_exit_2(tmp_path):
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        port = busy.getsockname()[1]
        r = run_cli(["--listen-port", port, "--gcs-address", "none", "--log-dir", tmp_path / "x",
                     "--duration-s", "0.1"], timeout=10)
    finally:
        busy.close()
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "already in use" in lines[0] and str(port) in lines[0]
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("edit, key", [
    (lambda d: d.update(frame_rate_hz="fast"), "frame_rate_hz"),
    (lambda d: d["mavlink"].update(bogus_key=1), "mavlink.bogus_key"),
    (lambda d: d.pop("coupling"), "coupling"),
    (lambda d: d["wind"].update(turbulence="hurricane"), "wind.turbulence"),
    (lambda d: d["clock"].update(spin_wait_wall_s=-0.001), "spin_wait_wall_s"),
    (lambda d: d["clock"].update(spin_wait_wall_s=1.0), "spin_wait_wall_s"),      # longer than the resend
    (lambda d: d["clock"].update(resend_after_wall_s=0.0), "resend_after_wall_s"),
])
def test_bad_config_names_key_and_file_and_exits_2(tmp_path, edit, key):
    data = yaml.safe_load(default_path("plant.yaml").read_text())
    edit(data)
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(data))
    r = run_cli(["--config", path, "--listen-port", free_udp_port(), "--log-dir", tmp_path / "logs"], timeout=10)
    assert r.returncode == 2
    assert str(path) in r.stderr and key in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_poll_longer_than_the_files_resend_names_the_flag_and_the_file(tmp_path):
    data = yaml.safe_load(default_path("plant.yaml").read_text())
    data["clock"]["resend_after_wall_s"] = 0.001
    path = tmp_path / "fast-resend.yaml"
    path.write_text(yaml.safe_dump(data))
    r = run_cli(["--config", path, "--spin-wait-wall-s", "0.002", "--listen-port", free_udp_port(),
                 "--log-dir", tmp_path / "l"], timeout=10)
    assert r.returncode == 2
    assert "--spin-wait-wall-s" in r.stderr and str(path) in r.stderr and "resend_after_wall_s" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bad_flags_exit_2(tmp_path):
    for args in (["--controller-address", "nowhere"], ["--start-ned", "1,2"], ["--wind", "hurricane"],
                 ["--controller-address", "none"], ["--spin-wait-wall-s", "-1"], ["--spin-wait-wall-s", "nan"],
                 ["--spin-wait-wall-s", "5"]):
        r = run_cli(args + ["--listen-port", free_udp_port(), "--log-dir", tmp_path / "l"], timeout=10)
        assert r.returncode == 2, args
        assert r.stderr.strip()


@pytest.mark.parametrize("args,msg", [
    (["--mission", "nope"], "nope: no such mission file, and not a packaged mission"),
    (["--mission", "hover", "--start-ned", "0,0,-1"], "give --mission or --start-ned/--start-yaw-deg, not both"),
    (["--give-up-after-wall-s", "soon"], "expected a number"),
])
def test_bad_mission_and_give_up_are_one_line_errors(args, msg, tmp_path, capsys):
    from sitl_plant.cli import main
    with pytest.raises(SystemExit) if "--give-up-after-wall-s" in args else contextlib.nullcontext():
        assert main(args + ["--listen-port", "0", "--log-dir", str(tmp_path / "l")]) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and "Traceback" not in err
    assert not (tmp_path / "l").exists()


def test_default_log_dir_start_pose_and_a_vehicle_beside_the_config(tmp_path):
    """Default ./runs/plant-<UTC>, --start-ned with negatives, --start-yaw-deg, vehicle path relative to config."""
    vehicle = yaml.safe_load(packaged_vehicle_path().read_text())
    vehicle["mass_kg"], vehicle["max_thrust_n"] = 0.8, 20.0
    (tmp_path / "heavy.yaml").write_text(yaml.safe_dump(vehicle))
    cfg = yaml.safe_load(default_path("plant.yaml").read_text())
    cfg["vehicle"] = "heavy.yaml"
    (tmp_path / "plant.yaml").write_text(yaml.safe_dump(cfg))
    work = tmp_path / "work"
    work.mkdir()
    peer = MavPeer(thrust_01=0.5)
    port = free_udp_port()
    cmd = plant_command(["--config", tmp_path / "plant.yaml", "--duration-s", "0.02", "--start-ned", "-1,2,-3",
                         "--start-yaw-deg", "90"], peer, "UNUSED", port)
    i = cmd.index("--log-dir")
    del cmd[i:i + 2]                                       # use the default log folder
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(cmd, cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peer.plant_addr = ("127.0.0.1", port)
    try:
        peer.serve(proc, lambda f: peer.hover_controls, timeout_s=15)
    finally:
        out, err = stop_process(proc)
        peer.close()
    assert proc.returncode == 0, err
    runs = list((work / "runs").iterdir())
    assert len(runs) == 1 and runs[0].name.startswith("plant-") and runs[0].name.endswith("Z")
    assert f"groundtruth: runs/{runs[0].name}/{GROUNDTRUTH_FILE}" in out
    with open_log_read(runs[0] / GROUNDTRUTH_FILE) as f:
        lines = f.read().splitlines()
    assert len(lines) == 1 + 10 + 1
    row = dict(zip(COLUMNS, map(float, lines[1].split(","))))
    assert (row["pos_n_m"], row["pos_e_m"], row["pos_d_m"]) == (-1.0, 2.0, -3.0)
    assert row["yaw_rad"] == math.radians(90.0)
    assert row["thrust_n"] == f32(0.5) * 20.0             # scaled by the vehicle file beside the config


# ---------------------------------------------------------------------------------------------------------------
# sitl-plant wind
# ---------------------------------------------------------------------------------------------------------------

def test_wind_subcommand_writes_the_dryden_sample(tmp_path):
    out = tmp_path / "sub" / "wind.csv"
    r = run_cli(["wind", "--altitude-m", 30, "--w20-kt", 15, "--airspeed-m-s", 5, "--dt", 0.01, "--seconds", 2,
                 "--seed", 4, "--out", out])
    assert r.returncode == 0, r.stderr
    lines = out.read_text().splitlines()
    assert tuple(lines[0].split(",")) == WIND_COLUMNS
    rows = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert rows.shape == (201, 7)
    assert np.allclose(np.diff(rows[:, 0]), 0.01, rtol=0, atol=1e-12) and rows[0, 0] == 0.0
    drag = np.array(default_drag_n_s_m())
    assert np.array_equal(rows[:, 4:7], rows[:, 1:4] * drag)             # F = drag * gust, gust axes
    # exactly the in-process sample (same seed), and the seed matters
    ref = np.array(sample_wind(30, 15, 5, 0.01, 2, 4))
    assert np.array_equal(rows, ref)
    assert not np.array_equal(ref, np.array(sample_wind(30, 15, 5, 0.01, 2, 5)))
    # the first row is the stationary initial state drawn from the seeded generator
    p = dryden.mil_f_8785c_low_altitude(30, 15 * dryden.KNOT_M_S)
    s0 = dryden.dryden_initial_state(p, np.random.Generator(np.random.PCG64(4)))
    assert tuple(rows[0, 1:4]) == dryden.dryden_gust(s0, p)


def test_wind_sample_has_the_mil_f_8785c_intensities():
    """Long sample: standard deviations near sigma_u, sigma_v, sigma_w (distance flown >> scale lengths)."""
    alt, w20, v, dt = 30.0, 30.0, 20.0, 0.1
    rows = np.array(sample_wind(alt, w20, v, dt, 6000.0, 11))
    p = dryden.mil_f_8785c_low_altitude(alt, w20 * dryden.KNOT_M_S)
    for col, sigma in ((1, p.sigma_u_m_s), (2, p.sigma_v_m_s), (3, p.sigma_w_m_s)):
        assert abs(rows[:, col].std() / sigma - 1.0) < 0.12
    assert abs(p.sigma_w_m_s - 0.1 * w20 * dryden.KNOT_M_S) < 1e-12


def test_wind_rejects_negative_airspeed(tmp_path):
    r = run_cli(["wind", "--altitude-m", 30, "--w20-kt", 15, "--airspeed-m-s", -1, "--dt", 0.01, "--seconds", 1,
                 "--seed", 1, "--out", tmp_path / "w.csv"])
    assert r.returncode == 2 and "airspeed" in r.stderr
