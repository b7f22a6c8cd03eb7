"""Setpoints only from the pinned controller: MAVLink 2, its system AND component id, its source address (the
first valid sender's, or the configured one); everything else ignored and counted by reason."""
from __future__ import annotations

import dataclasses

from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink

from sitl_plant import codec as mc
from sitl_plant.config import load_plant_config
from sitl_plant.link import PlantLink
from sitl_plant.logs import TlogWriter
from vehicle_interface.transport import MemoryTransport

from test_plant_wire import Vehicle

CFG = load_plant_config()


def _link(tmp_path, **mav):
    cfg = dataclasses.replace(CFG, mavlink=dataclasses.replace(CFG.mavlink, controller_address="ctrl:2",
                                                               gcs_address="none", **mav))
    plant = MemoryTransport("plant")
    return PlantLink(cfg, plant, mc.PlantCodec(cfg.mavlink), TlogWriter(tmp_path / "t.tlog", now_us=lambda: 0),
                     Vehicle())


def _setpoint(dialect=mavlink, sysid=2, compid=191, t=1000):
    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return dialect.MAVLink_set_actuator_control_target_message(t, 0, 1, 1, [0.0, 0.0, 0.0, 0.5] + [0.0] * 4
                                                               ).pack(mav)


def test_the_default_controller_component_is_what_offboard_ctrl_sends():
    from offboard_ctrl.codec import COMP_ID_ONBOARD_COMPUTER
    assert CFG.mavlink.controller_component_id == COMP_ID_ONBOARD_COMPUTER == 191
    assert CFG.mavlink.listen_host == "127.0.0.1"


def test_forged_setpoints_are_ignored_and_counted_by_reason(tmp_path):
    link = _link(tmp_path)
    assert link.handle_datagram(_setpoint(compid=1), ("ctrl", 2)) == ()           # wrong component
    assert link.handle_datagram(_setpoint(mavlink1), ("ctrl", 2)) == ()           # MAVLink 1
    assert link.handle_datagram(_setpoint(sysid=7), ("ctrl", 2)) == ()            # wrong system
    assert link.ignored["wrong_component"] == 1 and link.ignored["mavlink1"] == 1
    assert link.ignored["wrong_system"] == 1
    assert link.ctrl_source is None                                                # nothing valid yet: not pinned
    (sp,) = link.handle_datagram(_setpoint(), "ctrl")                             # the first valid sender pins
    assert sp.controls[3] == 0.5 and link.ctrl_source == "ctrl"
    assert link.handle_datagram(_setpoint(), "forger") == ()                      # right ids, wrong address
    assert link.ignored["wrong_address"] == 1
    assert len(link.handle_datagram(_setpoint(t=3000), "ctrl")) == 1              # the controller still gets in
    assert sum(link.ignored.values()) == 4


def test_a_configured_source_address_is_the_only_one_accepted(tmp_path):
    link = _link(tmp_path, controller_source_address="127.0.0.1:14540")
    assert link.handle_datagram(_setpoint(), ("127.0.0.1", 14541)) == ()
    assert link.ignored["wrong_address"] == 1
    assert len(link.handle_datagram(_setpoint(), ("127.0.0.1", 14540))) == 1


def test_the_ignored_counts_reach_the_summary(tmp_path):
    from sitl_plant.process import PlantProcess, RunOptions
    from vehicle_interface.vehicle import load_vehicle
    cfg = dataclasses.replace(CFG, mavlink=dataclasses.replace(CFG.mavlink, controller_address="ctrl:2",
                                                               gcs_address="none"))
    proc = PlantProcess(cfg, load_vehicle(), RunOptions(duration_s=0.01, log_dir=tmp_path), MemoryTransport("p"))
    proc.link.handle_datagram(_setpoint(mavlink1), "ctrl")
    s = proc.summary(0)
    assert s["setpoints"]["ignored_by_reason"]["mavlink1"] == 1 and s["setpoints"]["ignored"] == 1
    proc._close(0)
