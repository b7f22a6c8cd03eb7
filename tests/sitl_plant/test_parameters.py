"""The parameter store and tables: types, ranges, read-only, wire encodings through the real codec bytes."""
from __future__ import annotations

import math
import struct
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_plant import codec as mc
from sitl_plant import parameters as pm
from sitl_plant.config import MavlinkConfig, load_plant_config
from sitl_plant.dynamics import hover_state
from sitl_plant.plant import PlantSim
from vehicle_interface.vehicle import load_vehicle


def _gcs():
    return mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def _parse(data: bytes):
    return _gcs().parse_buffer(data)


def test_param_type_constants_are_common_xml():
    assert (pm.UINT8, pm.INT8, pm.UINT16, pm.INT16, pm.UINT32, pm.INT32, pm.REAL32) == (
        mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT16,
        mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT32, mavlink.MAV_PARAM_TYPE_INT32,
        mavlink.MAV_PARAM_TYPE_REAL32)


@pytest.mark.parametrize("value", [0, 3, -1, 2**31 - 1, -2**31])
def test_px4_int32_bytewise_round_trip_through_codec_bytes(value):
    d = pm.ParamDef("TEST_I", pm.INT32, 0, -2**31, 2**31 - 1)
    store = pm.ParamStore([d], "bytewise")
    assert store.set("TEST_I", value) == (True, "")
    codec = mc.PlantCodec(MavlinkConfig())
    (msg,) = _parse(mc.encode_param_value(codec, store.value_record("TEST_I")))
    assert msg.param_id == "TEST_I" and msg.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.pack("<f", msg.param_value) == struct.pack("<i", value)     # the integer's bytes, not float
    # the GCS writes it back bytewise in PARAM_SET; the plant decodes it to the integer
    wire = struct.unpack("<f", struct.pack("<i", value))[0]
    store2 = pm.ParamStore([d], "bytewise")
    (ev,) = codec.decode(_gcs().param_set_encode(1, 1, b"TEST_I", wire, mavlink.MAV_PARAM_TYPE_INT32).pack(_gcs()))
    assert ev.kind == "set" and ev.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert store2.set_wire(ev.param_id, ev.param_value) == (True, "")
    assert store2.get("TEST_I") == value


@pytest.mark.parametrize("ptype,value", [(pm.INT8, -5), (pm.UINT8, 200), (pm.INT16, -30000), (pm.UINT16, 60000)])
def test_bytewise_small_integers_use_low_bytes(ptype, value):
    wire = pm.encode_wire(value, ptype, "bytewise")
    raw = struct.pack("<f", wire)
    fmt = {pm.INT8: "<b", pm.UINT8: "<B", pm.INT16: "<h", pm.UINT16: "<H"}[ptype]
    assert raw == struct.pack(fmt, value).ljust(4, b"\x00")
    assert pm.decode_wire(wire, ptype, "bytewise") == value


def test_ardupilot_cast_sends_float_values():
    store = pm.ParamStore(pm.ardupilot_params(), "cast")
    codec = mc.PlantCodec(MavlinkConfig())
    (msg,) = _parse(mc.encode_param_value(codec, store.value_record("FS_OPTIONS")))
    assert msg.param_value == 16.0 and msg.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert msg.param_count == store.count and msg.param_index == store.index("FS_OPTIONS")
    (ev,) = codec.decode(_gcs().param_set_encode(1, 1, b"GUID_OPTIONS", 8.0, mavlink.MAV_PARAM_TYPE_INT32)
                         .pack(_gcs()))
    assert store.set_wire(ev.param_id, ev.param_value) == (True, "")
    assert store.get("GUID_OPTIONS") == 8
    (msg,) = _parse(mc.encode_param_value(codec, store.value_record("GUID_OPTIONS")))
    assert msg.param_value == 8.0


def test_firmware_defaults_named_by_the_issue():
    px4 = pm.ParamStore(pm.px4_params())
    assert (px4.get("COM_OF_LOSS_T"), px4.get("COM_OBL_RC_ACT"), px4.get("MPC_THR_HOVER")) == (1.0, 0, 0.5)
    ap = pm.ParamStore(pm.ardupilot_params())
    assert (ap.get("GUID_OPTIONS"), ap.get("GUID_TIMEOUT"), ap.get("MOT_THST_HOVER")) == (0, 3.0, 0.39)
    assert px4.definition("COM_OBL_RC_ACT").param_type == pm.INT32
    assert ap.definition("FS_GCS_ENABLE").param_type == pm.INT8


def test_generic_answers_as_today():
    """The generic dialect's three read-only parameters give the bytes today's codec gives."""
    values = {"SIM_FRAME_HZ": 250.0, "SIM_PHYS_HZ": 1000.0, "SIM_CTRL_SYSID": 2.0}
    old = mc.PlantCodec(MavlinkConfig(), values)
    new = mc.PlantCodec(MavlinkConfig())
    store = pm.ParamStore(pm.generic_params(250.0, 1000.0, 2))
    for i in range(3):
        assert mc.encode_param_value(new, store.value_record(i)) == old.param_value(i)
    assert store.set("SIM_FRAME_HZ", 100.0) == (False, "SIM_FRAME_HZ: read-only")
    assert store.get("SIM_FRAME_HZ") == 250.0


def test_rejections_keep_the_value_and_say_why():
    store = pm.ParamStore(pm.px4_params() + pm.ardupilot_params(), "bytewise")
    seen = []
    store.add_listener(lambda *a: seen.append(a))
    cases = {("MPC_THR_HOVER", 0.9): "outside 0.1..0.8", ("COM_OBL_RC_ACT", 1.5): "not an integer",
             ("FS_GCS_ENABLE", 300): "outside its type's range -128..127", ("NO_SUCH", 1.0): "no such parameter",
             ("COM_OF_LOSS_T", math.nan): "not finite", ("COM_OF_LOSS_T", "x"): "not a number"}
    for (name, value), why in cases.items():
        ok, reason = store.set(name, value)
        assert not ok and why in reason and name in reason
    assert store.get("MPC_THR_HOVER") == 0.5 and store.get("COM_OBL_RC_ACT") == 0
    assert seen == []
    assert store.set("MPC_THR_HOVER", 0.42) == (True, "")
    assert store.set("MPC_THR_HOVER", 0.42) == (True, "")       # unchanged: no second notification
    assert seen == [("MPC_THR_HOVER", 0.5, 0.42)]


def test_definitions_checked():
    with pytest.raises(ValueError, match="1..16"):
        pm.ParamDef("A_NAME_LONGER_THAN_16", pm.REAL32, 0.0)
    with pytest.raises(ValueError, match="twice"):
        pm.ParamStore([pm.ParamDef("A", pm.REAL32, 0.0), pm.ParamDef("A", pm.REAL32, 1.0)])
    with pytest.raises(ValueError, match="encoding"):
        pm.ParamStore([], "ieee")
    for table in (pm.px4_params(pm.sim_params()), pm.ardupilot_params(pm.sim_params())):
        for d in table:          # every default fits its own definition
            assert pm.check_value(d, d.default) == "", d


def test_extra_definitions_merge_in_one_line():
    base = pm.px4_params(pm.sim_params())
    merged = pm.px4_params(pm.sim_params(), {"MC_ROLLRATE_P": 0.15, "MPC_THR_HOVER": pm.ParamDef(
        "MPC_THR_HOVER", pm.REAL32, 0.3, 0.1, 0.8)})
    store = pm.ParamStore(merged)
    assert store.count == len(base) + 1
    assert store.get("MC_ROLLRATE_P") == 0.15 and store.index("MC_ROLLRATE_P") == len(base)
    assert store.get("MPC_THR_HOVER") == 0.3
    assert store.index("MPC_THR_HOVER") == pm.ParamStore(base).index("MPC_THR_HOVER")


def _plant(cfg=None):
    cfg = cfg or load_plant_config()
    return PlantSim(cfg, load_vehicle(), hover_state((0.0, 0.0, 5.0)), 1)


def test_sim_wind_parameter_changes_the_force_on_a_plant():
    cfg = load_plant_config()
    plant = _plant(cfg)
    store = pm.ParamStore(pm.px4_params(pm.sim_params_from(cfg)), "bytewise")
    assert store.get("SIM_WIND_SPD") == cfg.wind.mean_speed_m_s == 0.0
    assert plant.wind.state.force_zup_n == (0.0, 0.0, 0.0)

    def apply(name, old, new):
        if name.startswith("SIM_WIND"):
            plant.set_wind(store.get("SIM_WIND_SPD"), store.get("SIM_WIND_DIR"),
                           pm.TURBULENCE_LEVELS[int(store.get("SIM_WIND_TURB"))])
    store.add_listener(apply)
    assert store.set("SIM_WIND_SPD", 4.0) == (True, "")
    # from the north: blows toward south, -x in z-up (x north); F = drag * wind
    kx = cfg.wind.drag_n_s_m[0]
    fx, fy, fz = plant.wind.state.force_zup_n
    assert fx == pytest.approx(-kx * 4.0) and fy == pytest.approx(0.0, abs=1e-12) and fz == 0.0
    assert store.set("SIM_WIND_DIR", 90.0) == (True, "")      # from the east: toward west = +y in z-up
    fx, fy, _ = plant.wind.state.force_zup_n
    assert fx == pytest.approx(0.0, abs=1e-12) and fy == pytest.approx(cfg.wind.drag_n_s_m[1] * 4.0)
    assert plant.wind.params is None
    assert store.set("SIM_WIND_TURB", 2) == (True, "")
    assert plant.wind.params is not None and plant.wind.cfg.turbulence == "moderate"
    plant.step_frame()
    gust = plant.wind.state.gust_uvw_m_s
    assert any(abs(g) > 0 for g in gust)
    assert store.set("SIM_WIND_TURB", 0) == (True, "")
    assert plant.wind.params is None and plant.wind.state.gust_uvw_m_s == (0.0, 0.0, 0.0)


def test_sim_imu_noise_changes_the_samples():
    plant = _plant()
    quiet = plant.sensors().omega_flu_rad_s
    assert quiet == plant.sensors().omega_flu_rad_s
    plant.set_imu_noise(0.5, 0.05)
    a, b = plant.sensors(), plant.sensors()
    assert a.omega_flu_rad_s != b.omega_flu_rad_s
    assert plant.cfg.imu.accel_noise_std_m_s2 == 0.5 and plant.cfg.imu.gyro_noise_std_rad_s == 0.05


def test_custom_turbulence_reports_4_and_is_not_settable():
    cfg = load_plant_config()
    w = replace(cfg.wind, turbulence="custom", sigma_uvw_m_s=(1.0, 1.0, 0.5), length_uvw_m=(100.0, 100.0, 50.0))
    store = pm.ParamStore(pm.sim_params_from(replace(cfg, wind=w)))
    assert store.get("SIM_WIND_TURB") == 4
    assert store.set("SIM_WIND_TURB", 4)[0] is False
