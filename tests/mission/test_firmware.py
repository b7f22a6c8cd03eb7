"""Finding and starting a real autopilot's SITL (mission.firmware), the launcher's helpers for it, and scoring a
mission flown relative to where it switched (mission.metrics.mission_frame_log). No firmware runs here."""
from __future__ import annotations

import socket

import numpy as np
import pytest

from mission import firmware as fw
from mission.autopilot_flight import tcp_port_listening
from mission.cli import main
from mission.metrics import iae_per_axis, mission_frame_log
from vehicle_interface.mission_files import resolve_mission


def _exe(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n")
    path.chmod(0o755)
    return path


def test_ardupilot_found_with_its_parameter_files_beside_it(tmp_path):
    binary = _exe(tmp_path / "arducopter")
    for name in fw.ARDUPILOT_DEFAULTS:
        (tmp_path / name).write_text("FRAME_CLASS 1\n")
    found = fw.find_firmware("ardupilot", binary)
    assert found.binary == binary.resolve()
    assert [p.name for p in found.defaults] == ["copter.parm", "json_quadx.parm"]


def test_ardupilot_without_its_parameter_files_names_them(tmp_path):
    binary = _exe(tmp_path / "arducopter")
    (tmp_path / "copter.parm").write_text("")
    with pytest.raises(fw.FirmwareError, match="json_quadx.parm not beside the binary") as info:
        fw.find_firmware("ardupilot", binary)
    assert "\n" not in str(info.value)


def test_px4_found_from_path_through_a_symlink_with_its_rootfs(tmp_path):
    real = _exe(tmp_path / "px4-build" / "bin" / "px4")
    rcs = tmp_path / "px4-build" / "etc" / "init.d-posix" / "rcS"
    rcs.parent.mkdir(parents=True)
    rcs.write_text("")
    link = tmp_path / "on-path" / "px4"
    link.parent.mkdir()
    link.symlink_to(real)
    found = fw.find_firmware("px4", which=lambda name: str(link) if name == "px4" else None)
    assert found.binary == real.resolve() and found.rootfs_etc == (tmp_path / "px4-build" / "etc").resolve()


@pytest.mark.parametrize("kind", ["ardupilot", "px4"])
def test_firmware_not_on_path_is_one_line_saying_how_to_get_it(kind):
    with pytest.raises(fw.FirmwareError) as info:
        fw.find_firmware(kind, which=lambda name: None)
    text = str(info.value)
    assert "\n" not in text and repr(fw.EXECUTABLE[kind]) in text and "docs/real_autopilot.md" in text


def test_px4_without_rootfs_and_a_non_executable_are_errors(tmp_path):
    binary = _exe(tmp_path / "bin" / "px4")
    with pytest.raises(fw.FirmwareError, match="no PX4 rootfs"):
        fw.find_firmware("px4", binary)
    binary.chmod(0o644)
    with pytest.raises(fw.FirmwareError, match="not executable"):
        fw.find_firmware("px4", binary)


def test_px4_ports_shift_per_instance_and_a_busy_instance_is_skipped():
    assert fw.px4_ports(3)[:3] == [14543, 14583, 18573]
    busy = {fw.px4_ports(1)[2], fw.px4_ports(2)[5]}
    assert fw.free_px4_instance(is_free=lambda port, kind: port not in busy) == 3
    assert fw.free_px4_instance(is_free=lambda port, kind: True) == 1      # never 0: 14540 is everyone's default
    assert fw.px4_connect(3) == "udpin:127.0.0.1:14543"
    with pytest.raises(fw.FirmwareError, match="no free PX4 SITL instance below 3"):
        fw.free_px4_instance(is_free=lambda port, kind: False, limit=3)


def test_ardupilot_ports_are_free_now_and_all_on_its_command_line(tmp_path):
    ports = fw.ArduPilotPorts.free()
    for port in (ports.mavlink, ports.mavlink + 2, ports.mavlink + 3):
        assert fw.port_free(port, socket.SOCK_STREAM)
    assert len({ports.physics, ports.sim_in, ports.rc_in, ports.irlock}) == 4
    ap = fw.Firmware("ardupilot", tmp_path / "arducopter", (tmp_path / "a.parm", tmp_path / "b.parm"))
    cmd = fw.ardupilot_command(ap, ports, (47.5, 8.25, 488.0))
    flags = {flag: cmd[cmd.index(flag) + 1] for flag in ("--base-port", "--sim-port-out", "--sim-port-in",
                                                          "--rc-in-port", "--irlock-port", "--model", "--home",
                                                          "--defaults")}
    assert flags == {"--base-port": str(ports.mavlink), "--sim-port-out": str(ports.physics),
                     "--sim-port-in": str(ports.sim_in), "--rc-in-port": str(ports.rc_in),
                     "--irlock-port": str(ports.irlock), "--model": "JSON:127.0.0.1", "--home": "47.5,8.25,488.0,0",
                     "--defaults": f"{tmp_path / 'a.parm'},{tmp_path / 'b.parm'}"}
    assert "-w" in cmd and ports.mavlink_url == f"tcp:127.0.0.1:{ports.mavlink}"
    px4 = fw.Firmware("px4", tmp_path / "bin" / "px4", rootfs_etc=tmp_path / "etc")
    assert fw.px4_command(px4, 4) == [str(tmp_path / "bin" / "px4"), "-d", "-i", "4", str(tmp_path / "etc")]


def test_tcp_listening_is_told_without_connecting():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        assert tcp_port_listening(port) is False       # bound, not listening
        s.listen(1)
        assert tcp_port_listening(port) is True


def test_a_mission_flown_from_elsewhere_and_later_scores_as_flown_at_its_start():
    plan = resolve_mission("square")
    t = np.arange(0.0, plan.duration_s + 1e-9, 0.01)
    refs = np.array([plan.reference_at(tk)[0] for tk in t])      # z-up
    wobble = 0.05 * np.sin(t)[:, None]
    own = {"time_s": t, "pos_n_m": refs[:, 0] + wobble[:, 0], "pos_e_m": -refs[:, 1], "pos_d_m": -refs[:, 2],
           "yaw_rad": np.zeros_like(t)}
    expected = iae_per_axis(own, plan, include_psi=False)
    start, offset = 12.34, np.array([3.0, -2.0, -0.5])
    pad = np.arange(0.0, start, 0.01)                              # the takeoff before the switch: not scored
    moved = {"time_s": np.concatenate([pad, t + start]),
             "pos_n_m": np.concatenate([np.zeros_like(pad), own["pos_n_m"] + offset[0]]),
             "pos_e_m": np.concatenate([np.zeros_like(pad), own["pos_e_m"] + offset[1]]),
             "pos_d_m": np.concatenate([np.zeros_like(pad), own["pos_d_m"] + offset[2]]),
             "yaw_rad": np.zeros(len(pad) + len(t))}
    got = iae_per_axis(mission_frame_log(moved, start, -offset, plan.duration_s), plan, include_psi=False)
    assert got == pytest.approx(expected, abs=1e-9)
    # a real score: x = 0.05 * integral |sin t| over 31 s plus the two 3 m x steps' half frames (2 * 3 * 0.01 / 2)
    abs_sin = 2 * 9 + 1 - np.cos(31.0 - 9 * np.pi)
    assert expected["x"] == pytest.approx(0.05 * abs_sin + 0.03, rel=1e-3)


def test_fly_with_a_missing_autopilot_binary_is_one_line_and_exit_2(tmp_path, capsys):
    code = main(["fly", "square", "--controller", "SF", "--autopilot", "px4", "--autopilot-binary",
                 str(tmp_path / "no-px4"), "--log-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--autopilot-binary" in err[0] and "no such file" in err[0]


@pytest.mark.parametrize("argv, says", [
    (["--autopilot", "px4", "--clock", "realtime"], "--clock: for the native plant only"),
    (["--autopilot", "ardupilot", "--no-signing", "--tlog-frames"], "--tlog-frames, --no-signing: for the native"),
    (["--target", "px4_sih"], "--target and --autopilot-binary need --autopilot"),
])
def test_fly_flags_of_the_other_kind_of_flight_are_one_line_and_exit_2(argv, says, tmp_path, capsys):
    code = main(["fly", "square", "--controller", "SF", "--log-dir", str(tmp_path / "run"), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and says in err[0], err
