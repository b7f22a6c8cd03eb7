"""The offboard-ctrl process against a scripted fake vehicle (tests/vehiclepeer.py), plus its layers.

Process tests start `python -m offboard_ctrl.cli` on a free port and always kill it afterwards.
"""
from __future__ import annotations

import errno
import io
import json
import math
import signal
import socket
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink2

from offboard_ctrl.actuators import normalized_controls
from offboard_ctrl.codec import MavlinkCodec
from offboard_ctrl.config import load_controller_config
from offboard_ctrl.controllers import FeedbackLinearizingController, RbfCentres, Reference
from offboard_ctrl.links import SitlActuatorLink
from offboard_ctrl.process import CONTROLLER_FILE, EXIT_LOG_ERROR, ControllerProcess, LoopOptions, RunLog
from vehicle_interface.logformat import FLUSH_PERIOD_S, open_log_read
from vehicle_interface.waypoints import load_mission
from vehicle_interface.transport import MemoryTransport

from vehiclepeer import (HOVER_MISSION, REPO, VehiclePeer, f32, frame_datagrams, free_udp_port, pack,
                         hover_measurement, start_controller, stop)
from vehicle_interface.vehicle import load_vehicle

DT_US = 2000                                     # 500 Hz frames
VEHICLE = load_vehicle()
HOVER_THRUST = VEHICLE.mass_kg * VEHICLE.gravity_m_s2 / VEHICLE.max_thrust_n
PLAN = load_mission(HOVER_MISSION)


def in_process_controls(kind, measurements, centres=None):
    """What the process must answer: the controller built and driven exactly as offboard_ctrl.process does."""
    ctrl = FeedbackLinearizingController(load_controller_config(), VEHICLE, kind, centres, 500.0)
    out = []
    for m in measurements:
        pos, yaw = PLAN.reference_at(m.time_usec * 1e-6)
        sp = ctrl.step(m, Reference(pos, yaw))
        try:
            controls = normalized_controls(sp.thrust_n, sp.torque_nm, VEHICLE)
        except ValueError:
            sp = ctrl.hover_setpoint("non-finite setpoint")
            controls = normalized_controls(sp.thrust_n, sp.torque_nm, VEHICLE)
        out.append(f32(controls))
    return out


class Stepwise:
    """A transport handing the controller one scripted frame per recv, as a lockstep vehicle sends them (then the
    wrapped transport's own datagrams)."""

    def __init__(self, transport, frames, source="vehicle"):
        self.inner, self.frames, self.source = transport, list(frames), source
        self.address = transport.address

    def recv(self, timeout_s):
        if self.frames:
            return [(d, self.source) for d in self.frames.pop(0)]
        return self.inner.recv(timeout_s)

    def recv_pending(self, limit):
        return []

    def send(self, data, addr=None):
        self.inner.send(data, addr)

    def resolve(self, addr):
        return addr

    def close(self):
        self.inner.close()


def read_summary(log_dir: Path) -> dict:
    return json.loads((log_dir / "summary.json").read_text())


def run_cli(*args, log_dir, timeout_s=20.0):
    proc = start_controller(*args, log_dir=log_dir, capture=True)
    try:
        _, err = proc.communicate(timeout=timeout_s)
    finally:
        stop(proc)
    return proc.returncode, err


def texts(peer, severity=None):
    return [m.text for m in peer.messages("STATUSTEXT") if severity is None or m.severity == severity]


# ---------------------------------------------------------------------------------------------------------
# The SITL link over an in-memory transport
# ---------------------------------------------------------------------------------------------------------
def test_sitl_link_pairs_frames_and_encodes_setpoints():
    ctrl_t, veh_t = MemoryTransport.pair("ctrl", "vehicle")
    link = SitlActuatorLink(ctrl_t, VEHICLE)
    veh_mav = mavlink2.MAVLink(None, 1, 1)
    m0 = hover_measurement(PLAN, 0)
    m1 = hover_measurement(PLAN, DT_US, pos_ned_m=(1.25, -2.5, -3.125), omega_frd_rad_s=(0.1, -0.2, 0.3))
    imu0, odo0 = frame_datagrams(veh_mav, m0)
    imu1, odo1 = frame_datagrams(veh_mav, m1)
    veh_t.send(imu0)
    assert link.poll(0.0) == []                                  # half a frame: nothing yet
    assert link.vehicle_address == "vehicle"                     # learnt from the datagram's source
    veh_t.send(odo0)
    veh_t.send(odo1)                                             # ODOMETRY before its HIGHRES_IMU
    veh_t.send(imu1)
    assert link.poll(0.0) == [m1]                                # the newest frame, exactly the floats on the wire
    assert link.superseded_frames == 1                           # m0 came in the same poll: not handed on
    veh_t.send(b"\xfd\x09garbage-not-mavlink")                  # malformed: counted, ignored
    veh_t.send(odo1[:30])                                        # truncated
    other = mavlink2.MAVLink(None, 7, 1)                         # another system: ignored
    veh_t.send(mavlink2.MAVLink_highres_imu_message(5, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(other))
    veh_t.send(odo1)                                             # a re-sent frame is produced again
    assert link.poll(0.0) == [m1]
    assert link.stats()["malformed_datagrams"] == 2
    assert link.foreign_messages == 1 and link.ignored["wrong_system"] == 1

    rx = mavlink2.MAVLink(None, 255, 0)
    sent = link.send_setpoint(1234, 6.0, (0.01, -0.02, 0.003))
    (data, _), = veh_t.recv(0.0)
    msg, = rx.parse_buffer(data)
    assert msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET"
    assert (msg.time_usec, msg.group_mlx, msg.target_system, msg.target_component) == (1234, 0, 1, 1)
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (2, 191)
    assert tuple(msg.controls) == f32(sent) == f32(normalized_controls(6.0, (0.01, -0.02, 0.003), VEHICLE))
    with pytest.raises(ValueError):
        link.send_setpoint(1236, math.nan, (0.0, 0.0, 0.0))
    assert veh_t.recv(0.0) == []                                 # nothing sent for a NaN


def test_codec_counts_malformed_and_keeps_good_messages():
    codec = MavlinkCodec(2, 191)
    good = mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mavlink2.MAVLink(None, 1, 1))
    assert len(codec.decode(good)) == 1 and codec.malformed == 0
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    assert codec.decode(bad_crc) == [] and codec.malformed == 1
    assert codec.decode(b"\x00\x01\x02") == [] and codec.malformed == 2
    assert len(codec.decode(good[:5])) == 0 and codec.malformed == 3
    assert len(codec.decode(good)) == 1                          # the parser was not left confused


def test_codec_setpoint_bytes_equal_pymavlink():
    codec = MavlinkCodec(2, 191)
    ref = mavlink2.MAVLink(None, 2, 191)
    for i, controls in enumerate([(0.1, -0.2, 0.3, 0.4, 0.0, 0.0, 0.0, 0.0), (0.0,) * 8,
                                  (1.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)] * 100):
        t, tgt = i * 2000 + 2 ** 33, (1, 1) if i % 2 else (0, 0)  # incl. trailing zeros to truncate
        expected = pack(ref, mavlink2.MAVLink_set_actuator_control_target_message(t, 0, *tgt, list(controls)))
        assert codec.actuator_control_target(t, 0, *tgt, controls) == expected     # seq wraps at 256 too


def test_codec_fast_path_equals_pymavlink():
    """HIGHRES_IMU / ODOMETRY take the codec's own decoder: same fields as pymavlink's, CRC checked,
    MAVLink 2 trailing-zero truncation undone, several messages per datagram, signed packets still read."""
    tx = mavlink2.MAVLink(None, 1, 1)
    odo = mavlink2.MAVLink_odometry_message(123456789, 1, 12, 1.5, -2.25, -3.0, [0.9, 0.1, -0.2, 0.3],
                                            0.5, -0.25, 0.125, 0.01, -0.02, 0.03, [0.5] * 21, [0.25] * 21,
                                            7, 2, 99)
    imu = mavlink2.MAVLink_highres_imu_message(42, 0.1, -0.2, -9.81, 0.01, 0.02, -0.03, 0, 0, 0, 0, 0, 0, 0, 0)
    imu_bytes = pack(tx, imu)
    assert len(imu_bytes) < 12 + imu.unpacker.size                # the payload really is truncated
    both = imu_bytes + pack(tx, odo)
    codec = MavlinkCodec(2, 191)
    got = codec.decode(both)
    assert [(mid, src, comp) for mid, src, comp, _ in got] == [(105, 1, 1), (331, 1, 1)]
    ref = mavlink2.MAVLink(None, 255, 0).parse_buffer(both)
    for (_, _, _, fast), slow in zip(got, ref):
        assert not isinstance(fast, mavlink2.MAVLink_message)    # the fast path, not pymavlink's parser
        for name in slow.get_fieldnames():
            a, b = getattr(fast, name), getattr(slow, name)
            assert (list(a) if isinstance(a, tuple) else a) == b, name
    assert codec.malformed == 0
    corrupt = bytearray(both)
    corrupt[len(imu_bytes) + 20] ^= 0x01                          # a flipped bit in ODOMETRY's payload
    assert [m[0] for m in codec.decode(bytes(corrupt))] == [105] and codec.malformed == 1
    signer = mavlink2.MAVLink(None, 1, 1)
    signer.signing.secret_key, signer.signing.sign_outgoing, signer.signing.link_id = bytes(32), True, 0
    signed = odo.pack(signer)
    (mid, _, _, msg), = codec.decode(signed)
    assert mid == 331 and msg.x == 1.5 and codec.malformed == 1


def test_process_loop_in_memory_replaces_a_nan_setpoint_with_hover(tmp_path):
    """The loop itself, over MemoryTransport: a control law that returns NaN never reaches the wire."""

    class NanOnce(FeedbackLinearizingController):
        def step(self, meas, ref):
            sp = super().step(meas, ref)
            if meas.time_usec == DT_US:
                sp.thrust_n = math.nan
            return sp

    mission = tmp_path / "m.yaml"
    mission.write_text(YAML_1S)
    plan = load_mission(mission)
    ctrl_t, veh_t = MemoryTransport.pair("ctrl", "vehicle")
    veh_mav = mavlink2.MAVLink(None, 1, 1)
    frames = [frame_datagrams(veh_mav, hover_measurement(plan, k * DT_US)) for k in (0, 1, 1, 500)]  # 1 re-sent
    link = SitlActuatorLink(Stepwise(ctrl_t, frames), VEHICLE)
    ctrl = NanOnce(load_controller_config(), VEHICLE, "SF", None, 500.0)
    proc = ControllerProcess(link, ctrl, plan, RunLog(tmp_path / "logs"),
                             LoopOptions(listen_port=0, max_time_jump_s=1.0), stderr=io.StringIO())
    assert proc.run() == 0 and proc.exit_reason == "mission complete"
    rx = mavlink2.MAVLink(None, 255, 0)
    msgs = [m for data, _ in veh_t.recv(0.0) for m in rx.parse_buffer(data)]
    answers = [m for m in msgs if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET"]
    assert [a.time_usec for a in answers] == [0, DT_US, DT_US, 500 * DT_US]
    hover = f32((0.0, 0.0, 0.0, HOVER_THRUST, 0.0, 0.0, 0.0, 0.0))
    assert tuple(answers[1].controls) == tuple(answers[2].controls) == hover
    assert any(m.get_type() == "STATUSTEXT" and "non-finite setpoint" in m.text for m in msgs)
    s = read_summary(tmp_path / "logs")
    assert (s["frames_answered"], s["resends_answered"], s["held_steps"]) == (3, 1, 1)


# ---------------------------------------------------------------------------------------------------------
# The process: one scripted session (SF-DOBC, hover mission), asserted on by several tests
# ---------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def session(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("session")
    port = free_udp_port()
    log_dir = tmp / "logs"
    proc = start_controller("--mission", HOVER_MISSION, "--controller", "SF-DOBC", "--listen-port", port,
                            log_dir=log_dir, stderr_path=tmp / "stderr.txt")
    peer = VehiclePeer(port)
    rec = SimpleNamespace(peer=peer, log_dir=log_dir, fed=[], answers=[], stale_usec=None)
    try:
        def fly(k, **override):
            m = hover_measurement(PLAN, k * DT_US, **override)
            rec.fed.append(m)
            rec.answers.append(peer.exchange(m))
            return rec.answers[-1]

        fly(0)                                                    # also waits for the controller to start
        t0 = time.perf_counter()
        for k in range(1, 150):
            fly(k)
        rec.resent_first = rec.answers[-1]
        rec.resent_again = peer.exchange(rec.fed[-1])             # a re-sent frame
        rec.resent_count = len(peer.answers[rec.fed[-1].time_usec])
        imu, odo = peer.frame_datagrams(hover_measurement(PLAN, 150 * DT_US))
        peer.send_raw(b"\x00\x01 not mavlink at all")            # malformed datagrams
        peer.send_raw(odo[:40])
        peer.send_raw(odo[:-1] + bytes([odo[-1] ^ 0x5A]))
        peer.send_raw(b"\xfd" + bytes(range(60)))
        fly(150)
        rec.stale_usec = 150 * DT_US - 700                        # never seen, older than the newest
        peer.send_frame(hover_measurement(PLAN, rec.stale_usec))
        time.sleep(0.1)                                           # polled alone (else superseded by the next)
        fly(151, pos_ned_m=(math.nan, 1.0, -2.0))                 # non-finite telemetry
        rec.nan_answer = rec.answers[-1]
        for k in range(152, 300):
            fly(k)
        rec.frames_wall_s = time.perf_counter() - t0
        rec.heartbeat = peer.wait_for(lambda m: m.get_type() == "HEARTBEAT", 3.0)
        peer.collect(0.1)
        proc.send_signal(signal.SIGTERM)
        rec.rc = proc.wait(10)
        peer.collect(0.1)
        rec.summary = read_summary(log_dir)
        rec.stderr = (tmp / "stderr.txt").read_text()
        yield rec
    finally:
        stop(proc)
        peer.close()


@pytest.mark.e2e
def test_every_frame_answered_with_its_time_group0_finite_near_hover(session):
    assert len(session.answers) == len(session.fed) == 300
    for m, a in zip(session.fed, session.answers):
        assert a.time_usec == m.time_usec
        assert a.group_mlx == 0 and a.target_system == 1 and a.target_component == 1
        assert (a.get_srcSystem(), a.get_srcComponent()) == (2, 191)
        assert len(a.controls) == 8 and all(math.isfinite(c) for c in a.controls)
        assert abs(a.controls[3] - HOVER_THRUST) < 0.05            # hovering vehicle: about m g / max thrust
        assert all(c == 0.0 for c in a.controls[4:])
    assert session.summary["frames_answered"] == 300


def test_resent_frame_gets_identical_answer_without_stepping(session):
    a, b = session.resent_first, session.resent_again
    assert b.time_usec == a.time_usec and list(b.controls) == list(a.controls)
    assert session.summary["resends_answered"] >= 1
    # the controller was not stepped by the re-send: later answers still equal the in-process controller
    # (test_answers_equal_in_process_controller), and only new frames were logged
    rows = controller_csv(session.log_dir).splitlines()
    assert len(rows) == 1 + 300


def test_answers_equal_in_process_controller(session):
    expected = in_process_controls("SF-DOBC", session.fed)
    got = [tuple(a.controls) for a in session.answers]
    assert got == expected                                        # to float32 precision: bit for bit
    assert any(abs(c[2]) > 1e-3 for c in got)                     # the yaw loop acts (start yaw 45 deg)


def test_out_of_order_frame_ignored_and_counted(session):
    assert session.stale_usec not in session.peer.answers
    assert session.summary["stale_frames_ignored"] == 1


def test_nan_telemetry_holds_finite_hover_and_warns(session):
    a = session.nan_answer
    assert all(math.isfinite(c) for c in a.controls)
    assert tuple(a.controls) == f32((0.0, 0.0, 0.0, HOVER_THRUST, 0.0, 0.0, 0.0, 0.0))
    warnings = texts(session.peer, mavlink2.MAV_SEVERITY_WARNING)
    assert any("hover" in t and "non-finite" in t for t in warnings), warnings
    assert session.summary["held_steps"] == 1
    assert "non-finite" in session.stderr


def test_malformed_datagrams_ignored(session):
    assert session.summary["link"]["malformed_datagrams"] >= 4
    assert session.answers[150].time_usec == 150 * DT_US          # the next frame was answered normally


def test_heartbeat_is_an_onboard_controller(session):
    hb = session.heartbeat
    assert hb is not None
    assert hb.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (2, mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER)


def test_mission_current_and_waypoint_reached(session):
    mc = session.peer.messages("MISSION_CURRENT")
    assert mc and all(m.seq == 0 and m.total == 1 for m in mc)
    assert mc[0].mission_state == mavlink2.MISSION_STATE_ACTIVE
    assert texts(session.peer).count("waypoint 0 reached") == 1


def test_sigterm_exits_0_and_writes_logs(session):
    assert session.rc == 0
    s = session.summary
    assert "SIGTERM" in s["exit_reason"] and s["exit_code"] == 0
    header, *rows = controller_csv(session.log_dir).splitlines()
    cols = header.split(",")
    for c in ("time_s", "x_d_hat", "z_v_nn", "psi_theta_norm", "held", "guarded"):
        assert c in cols
    held = [r.split(",")[cols.index("held")] for r in rows]
    assert held.count("1") == 1
    assert float(rows[-1].split(",")[0]) == pytest.approx(299 * DT_US * 1e-6)


def test_io_cost_per_frame(session):
    """Lockstep round trips of the scripted vehicle: generous bound, the number is in the summary."""
    per_frame_ms = 1e3 * session.frames_wall_s / 299
    assert per_frame_ms < 5.0
    assert session.summary["other_cpu_us_per_frame"] is not None


# ---------------------------------------------------------------------------------------------------------
# Other process behaviours, one process each
# ---------------------------------------------------------------------------------------------------------
def _centres_file(path: Path) -> Path:
    data = {ch: {"centres": [[0.01 * (i + 1) * (-1) ** j for j in range(2 if ch == "psi" else 4)]
                             for i in range(5)], "widths": [0.5] * 5}
            for ch in ("x", "y", "z", "psi")}
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.e2e
@pytest.mark.parametrize("kind", ["SF", "SF-iDOBC"])
def test_other_controllers_match_in_process(tmp_path, kind):
    port = free_udp_port()
    extra = ("--centres", _centres_file(tmp_path / "centres.yaml")) if kind == "SF-iDOBC" else ()
    proc = start_controller("--mission", HOVER_MISSION, "--controller", kind, "--listen-port", port, *extra,
                            log_dir=tmp_path / "logs")
    peer = VehiclePeer(port)
    try:
        fed = [hover_measurement(PLAN, k * DT_US) for k in range(100)]
        got = [tuple(peer.exchange(m).controls) for m in fed]
    finally:
        stop(proc)
        peer.close()
    centres = RbfCentres.from_dict(yaml.safe_load((tmp_path / "centres.yaml").read_text())) if extra else None
    assert got == in_process_controls(kind, fed, centres)


WPL_1S = ("QGC WPL 110\n"
          "0\t1\t1\t16\t0\t0\t0\t0\t1.0\t1.0\t-2.0\t1\n"
          "1\t0\t1\t16\t0.5\t0\t0\t0\t1.0\t1.0\t-2.0\t1\n"
          "2\t0\t1\t16\t0.5\t0\t0\t0\t3.0\t1.0\t-2.0\t1\n")
YAML_1S = """
name: one-second
frame: zup
start: {position_m: [1.0, -1.0, 2.0], yaw_deg: 0.0}
acceptance_radius_m: 0.1
waypoints:
  - {position_m: [1.0, -1.0, 2.0], hold_s: 0.5}
  - {position_m: [3.0, -1.0, 2.0], hold_s: 0.5}
"""


@pytest.mark.e2e
@pytest.mark.parametrize("fmt", ["yaml", "waypoints"])
def test_short_mission_completes_and_exits_0(tmp_path, fmt):
    mission = tmp_path / f"m.{fmt}"
    mission.write_text(YAML_1S if fmt == "yaml" else WPL_1S)
    plan = load_mission(mission)
    assert plan.duration_s == 1.0 and plan.start_pos_m == (1.0, -1.0, 2.0)
    port = free_udp_port()
    proc = start_controller("--mission", mission, "--controller", "SF", "--listen-port", port,
                            log_dir=tmp_path / "logs")
    peer = VehiclePeer(port)
    try:
        for k in range(501):                                      # t = 0 .. 1.000 s
            a = peer.exchange(hover_measurement(plan, k * DT_US))
            assert a.time_usec == k * DT_US
        rc = proc.wait(10)
        peer.collect(0.2)
    finally:
        stop(proc)
        peer.close()
    assert rc == 0
    mc = peer.messages("MISSION_CURRENT")
    active = [m.seq for m in mc if m.mission_state == mavlink2.MISSION_STATE_ACTIVE]
    assert active[0] == 0 and 1 in active and all(m.total == 2 for m in mc)
    assert active.index(1) > 0 and set(active) == {0, 1}
    t = texts(peer)
    assert "waypoint 0 reached" in t and "waypoint 1 reached" not in t   # it never left waypoint 0
    assert t[-1] == "mission complete"
    s = read_summary(tmp_path / "logs")
    assert s["exit_reason"] == "mission complete" and s["frames_answered"] == 501


@pytest.mark.e2e
def test_vehicle_address_flag_pins_the_vehicle(tmp_path):
    """--vehicle-address: frames from any other address are ignored (counted), setpoints go to the vehicle only."""
    port = free_udp_port()
    vehicle = VehiclePeer(port)
    forger = VehiclePeer(port)                                    # same system and component, other address
    addr = vehicle.sock.getsockname()
    proc = start_controller("--mission", HOVER_MISSION, "--controller", "SF", "--listen-port", port,
                            "--vehicle-address", f"{addr[0]}:{addr[1]}", "--peer-timeout-s", "3",
                            log_dir=tmp_path / "logs")
    try:
        assert vehicle.exchange(hover_measurement(PLAN, 0)).time_usec == 0     # the controller is up
        m1 = hover_measurement(PLAN, DT_US)
        for _ in range(10):
            forger.send_frame(m1)
            time.sleep(0.02)
        vehicle.collect(0.3)
        assert forger.collect(0.1) == [] and DT_US not in vehicle.answers      # the forger's frames: not answered
        assert vehicle.exchange(m1).time_usec == DT_US
        proc.send_signal(signal.SIGINT)                           # exits 0 with its summary written
        assert proc.wait(15) == 0
    finally:
        stop(proc)
        forger.close()
        vehicle.close()
    s = read_summary(tmp_path / "logs")
    assert s["link"]["ignored_by_reason"]["wrong_address"] >= 20
    assert s["link"]["vehicle_address"] == f"{addr[0]}:{addr[1]}"


@pytest.mark.e2e
def test_dead_peer_before_first_frame_exits_3(tmp_path):
    port = free_udp_port()
    t0 = time.monotonic()
    rc, err = run_cli("--mission", HOVER_MISSION, "--controller", "SF", "--listen-port", port,
                      "--peer-timeout-s", "1", log_dir=tmp_path / "logs")
    elapsed = time.monotonic() - t0
    assert rc == 3
    assert elapsed < 1.0 + 4.0
    assert f"waiting for vehicle on udp port {port}" in err
    assert "no telemetry" in err
    assert read_summary(tmp_path / "logs")["exit_code"] == 3


@pytest.mark.e2e
def test_vehicle_going_silent_warns_stale_then_exits_3(tmp_path):
    port = free_udp_port()
    proc = start_controller("--mission", HOVER_MISSION, "--controller", "SF", "--listen-port", port,
                            "--peer-timeout-s", "1", log_dir=tmp_path / "logs")
    peer = VehiclePeer(port)
    try:
        for k in range(5):
            peer.exchange(hover_measurement(PLAN, k * DT_US))
        t0 = time.monotonic()
        stale = peer.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "stale" in m.text, 2.0)
        rc = proc.wait(5)
        elapsed = time.monotonic() - t0
    finally:
        stop(proc)
        peer.close()
    assert stale is not None and stale.severity == mavlink2.MAV_SEVERITY_WARNING
    assert rc == 3 and elapsed < 1.0 + 2.0
    assert "vehicle silent" in read_summary(tmp_path / "logs")["exit_reason"]


@pytest.mark.e2e
def test_port_in_use_exits_2(tmp_path):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    try:
        rc, err = run_cli("--mission", HOVER_MISSION, "--controller", "SF", "--listen-port", port,
                          log_dir=tmp_path / "logs")
    finally:
        s.close()
    assert rc == 2
    assert str(port) in err and "in use" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.e2e
@pytest.mark.parametrize("value", ["nan", "-0.001", "1"])
def test_bad_spin_wait_exits_2(tmp_path, value):
    rc, err = run_cli("--mission", HOVER_MISSION, "--controller", "SF", "--listen-port", free_udp_port(),
                      "--spin-wait-wall-s", value, log_dir=tmp_path / "logs")
    assert rc == 2 and "--spin-wait-wall-s" in err and len(err.strip().splitlines()) == 1


@pytest.mark.e2e
def test_sf_idobc_without_centres_trains_its_own_then_waits_for_a_vehicle(tmp_path):
    """No --centres: the training flight runs first (said on the console, centres.yaml in the log folder); with no
    vehicle the controller then ends as a dead peer (exit 3), as any controller does."""
    rc, err = run_cli("--mission", HOVER_MISSION, "--controller", "SF-iDOBC", "--listen-port", free_udp_port(),
                      "--peer-timeout-s", "1", log_dir=tmp_path / "logs", timeout_s=120.0)
    assert "no --centres given: training the RBF centres" in err, err
    assert (tmp_path / "logs" / "centres.yaml").is_file() and rc == 3, err


@pytest.mark.e2e
@pytest.mark.parametrize("content", ["frame: sideways\nstart: {}\nwaypoints: []\n", None], ids=["invalid", "missing"])
def test_bad_mission_file_exits_2_naming_it(tmp_path, content):
    mission = tmp_path / "bad-mission.yaml"
    if content is not None:
        mission.write_text(content)
    rc, err = run_cli("--mission", mission, "--controller", "SF", "--listen-port", free_udp_port(),
                      log_dir=tmp_path / "logs")
    assert rc == 2 and str(mission) in err and len(err.strip().splitlines()) == 1


@pytest.mark.e2e
def test_config_error_exits_2_naming_key_and_file(tmp_path):
    cfg = yaml.safe_load((REPO / "offboard_ctrl" / "data" / "controller.yaml").read_text())
    del cfg["guard"]["stale_after_s"]
    path = tmp_path / "ctrl.yaml"
    path.write_text(yaml.safe_dump(cfg))
    rc, err = run_cli("--config", path, "--mission", HOVER_MISSION, "--controller", "SF",
                      "--listen-port", free_udp_port(), log_dir=tmp_path / "logs")
    assert rc == 2 and str(path) in err and "guard.stale_after_s" in err


def test_codec_checks_but_does_not_unpack_unwanted_messages():
    tx = mavlink2.MAVLink(None, 1, 1)
    att = pack(tx, mavlink2.MAVLink_attitude_message(10, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    codec = MavlinkCodec(2, 191, wanted=(mavlink2.MAVLINK_MSG_ID_ODOMETRY,))
    assert codec.decode(att) == [(mavlink2.MAVLINK_MSG_ID_ATTITUDE, 1, 1, None)]
    assert codec.decode(att[:-2] + bytes([att[-2] ^ 1, att[-1]])) == [] and codec.malformed == 1
    (mid, _, _, msg), = MavlinkCodec(2, 191).decode(att)          # wanted=None: everything decoded
    assert mid == mavlink2.MAVLINK_MSG_ID_ATTITUDE and msg.roll == pytest.approx(0.1)


@pytest.mark.parametrize("text", ["localhost", "host:0", "host:70000", ":14560", "none", "host:abc"])
def test_bad_vehicle_address_is_a_usage_error(text):
    """--vehicle-address goes through the one shared address parser; a bad one is a one-line usage error."""
    from offboard_ctrl.cli import UsageError, vehicle_address
    with pytest.raises(UsageError, match="--vehicle-address must be HOST:PORT"):
        vehicle_address(text)
    assert vehicle_address("127.0.0.1:14560") == ("127.0.0.1", 14560) and vehicle_address(None) is None


def controller_csv(log_dir) -> str:
    with open_log_read(log_dir / CONTROLLER_FILE) as f:
        return f.read()


# ---------------------------------------------------------------------------------------------------------
# Crash-safe logs: what is on disk while the controller runs, and a full disk
# ---------------------------------------------------------------------------------------------------------

def _memory_session(tmp_path, controller_class, frames, log=None):
    """The loop over MemoryTransport with `frames` (frame indices) queued; returns (code, stderr, log dir)."""
    mission = tmp_path / "m.yaml"
    mission.write_text(YAML_1S)
    plan = load_mission(mission)
    ctrl_t, veh_t = MemoryTransport.pair("ctrl", "vehicle")
    veh_mav = mavlink2.MAVLink(None, 1, 1)
    scripted = [frame_datagrams(veh_mav, hover_measurement(plan, k * DT_US)) for k in frames]
    log_dir = tmp_path / "logs"
    log = log or RunLog(log_dir)
    err = io.StringIO()
    proc = ControllerProcess(SitlActuatorLink(Stepwise(ctrl_t, scripted), VEHICLE), controller_class(load_controller_config(), VEHICLE,
                                                                                  "SF", None, 500.0),
                             plan, log, LoopOptions(listen_port=0), stderr=err)
    return proc.run(), err.getvalue(), log_dir


def test_controller_rows_and_summary_are_on_disk_during_the_run(tmp_path):
    """At each step, the rows on disk reach within FLUSH_PERIOD_S + one frame of the frame being answered, and
    summary.json parses, complete false, from the first frame on; at the end complete true."""
    seen = []
    plain = tmp_path / "logs" / CONTROLLER_FILE.removesuffix(".gz")

    class Watching(FeedbackLinearizingController):
        def step(self, meas, ref):
            rows = plain.read_text().splitlines()[1:]
            summary = json.loads((tmp_path / "logs" / "summary.json").read_text())
            seen.append((meas.time_usec * 1e-6, float(rows[-1].split(",")[0]) if rows else None, summary))
            return super().step(meas, ref)

    code, err, log_dir = _memory_session(tmp_path, Watching, range(501))
    assert code == 0, err
    final = read_summary(log_dir)
    assert final["complete"] is True and final["log_errors"] == [] and final["frames_answered"] == 501
    assert len(seen) == 501
    for t, last, summary in seen:
        assert summary["complete"] is False and summary["mission"] == "one-second"
        assert summary["options"]["listen_port"] == 0 and summary["mission_duration_s"] == 1.0
        if t > FLUSH_PERIOD_S:
            assert last is not None and t - last <= FLUSH_PERIOD_S + DT_US * 1e-6 + 1e-9, (t, last)
    assert max(t - last for t, last, _ in seen if last is not None) > FLUSH_PERIOD_S - 2 * DT_US * 1e-6
    assert seen[0][2]["frames_answered"] == 0                       # written at start


def test_controller_full_disk_is_one_line_and_exit_74(tmp_path):
    log = RunLog(tmp_path / "logs")
    log._csv.inject_error(errno.ENOSPC)
    code, err, log_dir = _memory_session(tmp_path, FeedbackLinearizingController, range(20), log=log)
    line = f"cannot write {log_dir / 'controller.csv'}: No space left on device"
    assert code == EXIT_LOG_ERROR == 74 and err.splitlines().count(f"offboard-ctrl: {line}") == 1
    assert "Traceback" not in err
    s = read_summary(log_dir)
    assert s["complete"] is False and s["log_errors"] == [line] and s["exit_code"] == 74
    assert s["exit_reason"] == f"log error: {line}"
