"""Target configs (offboard_ctrl.targets): the packaged ones load with the firmware's numbers, and every key
missing or unknown is one clear error naming the key and the file."""
import math

import pytest
import yaml

from offboard_ctrl.setpoint_path import matched_horizon_s
from offboard_ctrl.targets import TARGET_NAMES, load_target, packaged_target_path
from vehicle_interface.yamlconfig import ConfigError


def _leaf_paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _leaf_paths(v, prefix + (k,))


def _write(tmp_path, data, name="target.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _packaged(name):
    return yaml.safe_load(packaged_target_path(name).read_text())


def test_px4_sih_has_the_sih_defaults_of_the_shipped_build():
    t = load_target("px4_sih")
    v = t.vehicle
    assert (t.config.autopilot, v.mass_kg, v.inertia_kg_m2.x, v.inertia_kg_m2.y, v.inertia_kg_m2.z) == \
        ("px4", 1.0, 0.025, 0.025, 0.03)
    assert (v.max_thrust_n, v.max_torque_nm.roll, v.max_torque_nm.yaw) == (20.0, 2.0, 0.2)
    assert t.config.setpoint.thrust_curve.firmware_expo == 0.0       # THR_MDL_FAC


def test_ardupilot_json_flies_the_plants_vehicle_with_arducopters_motor_defaults():
    t = load_target("ardupilot_json")
    c = t.config.setpoint.thrust_curve
    assert t.config.autopilot == "ardupilot" and t.vehicle.name == "paper-quadrotor" and t.vehicle.rotors
    assert (c.firmware_expo, c.spin_min_01, c.spin_max_01, c.angle_boost) == (0.65, 0.15, 0.95, True)


def test_the_shipped_horizons_are_the_matched_rule_of_their_firmware():
    # T = J / (K_P tau_unit) (docs/real_autopilot.md). PX4 SIH: MC_ROLLRATE_P 0.15, MC_YAWRATE_P 0.2, a unit roll
    # torque 4 / sqrt(2) SIH_L_ROLL SIH_T_MAX, a unit yaw torque 4 SIH_Q_MAX
    px4 = load_target("px4_sih")
    j = px4.vehicle.inertia_kg_m2
    assert px4.config.setpoint.horizon_s == pytest.approx(
        (matched_horizon_s(j.x, 0.15, 4 / math.sqrt(2) * 0.2 * 5.0), matched_horizon_s(j.y, 0.15, 4 / math.sqrt(2) * 0.2 * 5.0),
         matched_horizon_s(j.z, 0.2, 4 * 0.1)), abs=1e-3)
    # ArduCopter: ATC_RAT_RLL_P 0.135, ATC_RAT_YAW_P 0.3 (copter.parm), quad X factors 0.5 of each rotor's thrust
    ap = load_target("ardupilot_json")
    j, r = ap.vehicle.inertia_kg_m2, ap.vehicle.rotors
    roll_unit = 4 * 0.5 * r.max_rotor_thrust_n * r.arm_length_m / math.sqrt(2)
    yaw_unit = 4 * 0.5 * r.max_rotor_thrust_n * r.torque_to_thrust_m
    assert ap.config.setpoint.horizon_s == pytest.approx(
        (matched_horizon_s(j.x, 0.135, roll_unit), matched_horizon_s(j.y, 0.135, roll_unit),
         matched_horizon_s(j.z, 0.3, yaw_unit)), abs=1e-3)


def test_a_target_file_elsewhere_names_its_vehicle_relative_to_itself(tmp_path):
    data = _packaged("px4_sih")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "px4_sih_vehicle.yaml").write_text(
        packaged_target_path("px4_sih").with_name("px4_sih_vehicle.yaml").read_text())
    t = load_target(_write(tmp_path / "sub", data))
    assert t.vehicle.mass_kg == 1.0 and t.config.vehicle == str(tmp_path / "sub" / "px4_sih_vehicle.yaml")


@pytest.mark.parametrize("name", TARGET_NAMES)
def test_every_missing_key_is_an_error_naming_it(tmp_path, name):
    data = _packaged(name)
    for keys in _leaf_paths(data):
        copy = _packaged(name)
        node = copy
        for k in keys[:-1]:
            node = node[k]
        del node[keys[-1]]
        path = _write(tmp_path, copy)
        with pytest.raises(ConfigError) as err:
            load_target(path)
        assert str(err.value) == f"{path}: missing key '{'.'.join(keys)}'"


@pytest.mark.parametrize("name", TARGET_NAMES)
def test_every_unknown_key_is_an_error_naming_it(tmp_path, name):
    data = _packaged(name)
    sections = [()] + [keys for keys in _leaf_paths(data) if isinstance(_get(data, keys), dict)]
    for keys in sections:
        copy = _packaged(name)
        _get(copy, keys)["colour"] = 1
        path = _write(tmp_path, copy)
        with pytest.raises(ConfigError, match=rf"^{path}: unknown key '{'.'.join(keys + ('colour',))}' \(allowed: "):
            load_target(path)


def _get(d, keys):
    for k in keys:
        d = d[k]
    return d


@pytest.mark.parametrize("edit,message", [
    (lambda d: d["setpoint"].update(kind="torque"), "setpoint.kind: 'torque' is not one of rates, attitude"),
    (lambda d: d["setpoint"]["thrust_curve"].update(spin_max_01=0.1),
     "setpoint.thrust_curve.spin_max_01: 0.1 must exceed spin_min_01 (0.15)"),
    (lambda d: d["setpoint"]["thrust_curve"].update(motor_actuator_range_01=[0.9, 0.2]),
     "setpoint.thrust_curve.motor_actuator_range_01: [0.9, 0.2] must increase"),
    (lambda d: d["setpoint"]["thrust_curve"].update(hover_thrust_01=1.2),
     "setpoint.thrust_curve.hover_thrust_01: must be > 0 and < 1, got 1.2"),
    (lambda d: d["envelope"].update(max_tilt_deg=95), "envelope.max_tilt_deg: must be > 0 and < 90, got 95"),
    (lambda d: d.update(vehicle="nowhere.yaml"), "nowhere.yaml: cannot read"),
    (lambda d: d["setpoint"]["thrust_curve"].update(hover_thrust_01=0.05, motor_actuator_range_01=[0.3, 1.0]),
     "setpoint.thrust_curve.hover_thrust_01: 0.05 gives no thrust (below the motor's actuator range"),
])
def test_bad_values_are_one_line_errors(tmp_path, edit, message):
    data = _packaged("ardupilot_json")
    edit(data)
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError) as err:
        load_target(path)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_an_unknown_target_name_lists_the_packaged_ones():
    with pytest.raises(ConfigError, match="unknown target 'px5': choose from px4_sih, ardupilot_json"):
        packaged_target_path("px5")
