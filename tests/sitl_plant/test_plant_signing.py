"""The plant with a signing key (the transport layer sitl-plant wires in): only setpoints and commands signed
with the key are accepted; forged ones (wrong key, unsigned, replayed) are counted in the summary and never
applied; an unsigned GCS may read (parameters, mission count) but not command."""
from __future__ import annotations

import io
import json

from pymavlink.dialects.v20 import common as mavlink

from sitl_plant.groundtruth import COLUMNS
from sitl_plant.process import EXIT_OK, PlantProcess, RunOptions
from vehicle_interface import signing as sg
from vehicle_interface.transport import MemoryTransport

from test_plant_loop import CTRL_ADDR, PLANT_ADDR, VEHICLE, Controller, _cfg, gt_text, varying

KEY, OTHER_KEY = bytes(range(32)), bytes(range(1, 33))


def test_signed_plant_applies_only_signed_setpoints(tmp_path):
    plant_t, ctrl_raw = MemoryTransport.pair(PLANT_ADDR, CTRL_ADDR)
    ctrl_t = sg.signed(ctrl_raw, KEY)
    box = {}

    def policy(t, repeat):
        c, k, sp = box["c"], t // 2000, varying(t)
        if k == 5:
            full = c.setpoint(t, [0.0, 0.0, 0.0, 1.0])
            ctrl_raw.send(sg.Signer(OTHER_KEY).sign(full), PLANT_ADDR)     # the wrong key
            ctrl_raw.send(full, PLANT_ADDR)                                # unsigned
            ctrl_raw.send(box["captured"], PLANT_ADDR)                     # a replay of a genuine one
            mav1 = mavlink.MAVLink(None, srcSystem=2, srcComponent=191)
            ctrl_raw.send(bytes(mavlink.MAVLink_set_actuator_control_target_message(
                t, 0, 1, 1, [0.0, 0.0, 0.0, 1.0] + [0.0] * 4).pack(mav1, force_mavlink1=True)), PLANT_ADDR)
        if k == 2:
            box["captured"] = ctrl_t.signer.sign(c.setpoint(t, sp))
            return [box["captured"]]                                       # sent as it is (already signed)
        return sp

    ctrl = box["c"] = Controller(ctrl_t, policy)
    proc = PlantProcess(_cfg(), VEHICLE, RunOptions(duration_s=0.1, log_dir=tmp_path),
                        sg.signed(plant_t, KEY, accept_unsigned=sg.GCS_READ_ONLY_MSG_IDS), err=io.StringIO())
    ctrl.start()
    try:
        assert proc.run() == EXIT_OK
    finally:
        ctrl.stop.set()
        ctrl.join(5)
    s = json.loads((tmp_path / "summary.json").read_text())
    rej = s["signing"]["rejected_by_reason"]
    assert s["signing"]["enabled"] and rej["bad_signature"] == 1 and rej["unsigned"] == 1 and rej["replayed"] == 1
    assert rej["malformed"] == 1                                           # the MAVLink 1 setpoint
    assert s["setpoints"]["accepted"] == 50 and s["setpoints"]["ignored"] == 0
    assert s["signing"]["signed_sent"] > 100                               # every frame went out signed
    assert all(m.get_msgbuf()[2] & 1 for m in ctrl.received)
    thrust = [float(r.split(",")[COLUMNS.index("thrust_n")]) for r in gt_text(tmp_path).splitlines()[1:]]
    assert max(thrust) < 0.5 * VEHICLE.max_thrust_n                         # the full-thrust forgery never flew


def test_unsigned_gcs_reads_but_cannot_command(tmp_path):
    plant_raw, ctrl_t = MemoryTransport.pair(PLANT_ADDR, CTRL_ADDR)
    gcs = MemoryTransport(("127.0.0.1", 14550))
    gcs._network = plant_raw._network
    plant_raw._network[gcs.address] = gcs
    plant_t = sg.signed(plant_raw, KEY, accept_unsigned=sg.GCS_READ_ONLY_MSG_IDS)
    proc = PlantProcess(_cfg(), VEHICLE, RunOptions(duration_s=0.1, log_dir=tmp_path), plant_t, err=io.StringIO())
    g = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def exchange(msg, mav=g):
        data = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        gcs.send(data, PLANT_ADDR)
        for d, src in proc.link.recv(0.0):
            proc.link.handle_datagram(d, src)
        p = mavlink.MAVLink(None, 1, 1)
        return [m for d, _ in gcs.recv(0.0) for m in p.parse_buffer(d)]

    disarm = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
    assert exchange(disarm) == [] and proc.plant.armed                     # unsigned command: ignored
    forger = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    forger.signing.secret_key, forger.signing.sign_outgoing = OTHER_KEY, True
    forger.signing.timestamp = sg.now_units()
    assert exchange(disarm, forger) == [] and proc.plant.armed             # signed with another key: ignored
    params = exchange(mavlink.MAVLink_param_request_list_message(1, 1))
    assert [m.param_id for m in params] == ["SIM_FRAME_HZ", "SIM_PHYS_HZ", "SIM_CTRL_SYSID"]
    assert all(m.get_msgbuf()[2] & 1 for m in params)                     # the replies are signed
    signed_gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    signed_gcs.signing.secret_key, signed_gcs.signing.sign_outgoing = KEY, True
    signed_gcs.signing.timestamp = sg.now_units()
    ack, = exchange(disarm, signed_gcs)                                    # signed with the key: obeyed
    assert ack.get_type() == "COMMAND_ACK" and not proc.plant.armed
    rej = plant_t.signing_stats()["rejected_by_reason"]
    assert rej["unsigned"] == 1 and rej["bad_signature"] == 1
    proc.gt.close()
    proc.tlog.close()
    proc.status.close()


def test_a_bad_key_is_a_one_line_error_and_exit_2(tmp_path, capsys, monkeypatch):
    from sitl_plant.cli import main
    monkeypatch.setenv(sg.KEY_ENV, "not-hex")
    assert main(["--listen-port", "0", "--log-dir", str(tmp_path / "l")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "sitl-plant: $SITL_SIGNING_KEY: a signing key is 32 raw bytes or 64 hex digits, got 7 bytes"
    assert not (tmp_path / "l").exists()
