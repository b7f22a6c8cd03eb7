"""Configuration: read once into typed objects; unknown or missing keys name the key and the file."""
import pytest
import yaml

from offboard_ctrl.config import default_path as ctrl_default
from offboard_ctrl.config import load_controller_config
from sitl_plant.config import ConfigError, default_path, load_plant_config
from vehicle_interface.vehicle import packaged_vehicle_path
from vehicle_interface.vehicle import load_vehicle


def _write(tmp_path, data, name="plant.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def test_defaults_load_and_carry_the_papers_numbers():
    cfg = load_plant_config()
    veh = load_vehicle(cfg.vehicle)
    assert (veh.mass_kg, veh.inertia_kg_m2.x, veh.inertia_kg_m2.y, veh.inertia_kg_m2.z) == (0.6, 0.005796, 0.005796,
                                                                                           0.010296)
    c = load_controller_config()
    assert c.gains.k_xyz == (16.0, 32.0, 24.0, 8.0) and c.gains.k_psi == (1.0, 2.0)
    assert (c.gains.g_xyz, c.gains.g_psi, c.observer.l_d_xyz, c.rbf.lambda_xyz, c.rbf.neurons) == (16, 1, 10, 1000, 5)


def test_one_packaged_vehicle_file_read_by_both_sides():
    assert not (default_path("vehicle.yaml")).exists() and not ctrl_default("vehicle.yaml").exists()
    assert load_plant_config().vehicle == load_controller_config().vehicle == "default"
    assert load_vehicle("default") == load_vehicle("default") == load_vehicle(packaged_vehicle_path())


@pytest.mark.parametrize("loader, template", [(load_plant_config, "plant.yaml"),
                                              (load_controller_config, "controller.yaml")])
def test_a_relative_vehicle_path_is_read_beside_the_file_that_names_it(tmp_path, monkeypatch, loader, template):
    """The one path rule: a plant.yaml or controller.yaml naming `vehicle: my_vehicle.yaml` loads the file beside
    it whatever the working directory (the bug it fixes: `fly --plant-config` trained k-means on another file)."""
    folder = tmp_path / "configs"
    folder.mkdir()
    vehicle = yaml.safe_load(packaged_vehicle_path().read_text())
    vehicle["mass_kg"] = 0.7
    (folder / "my_vehicle.yaml").write_text(yaml.safe_dump(vehicle))
    src = default_path(template) if template == "plant.yaml" else ctrl_default(template)
    data = yaml.safe_load(src.read_text())
    data["vehicle"] = "my_vehicle.yaml"
    cfg_path = _write(folder, data, template)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    cfg = loader(str(cfg_path))
    assert load_vehicle(cfg.vehicle).mass_kg == 0.7
    monkeypatch.chdir(tmp_path)
    cfg = loader("configs/" + template)                      # a relative config path too
    assert load_vehicle(cfg.vehicle).mass_kg == 0.7
    data["vehicle"] = "missing.yaml"
    _write(folder, data, template)
    with pytest.raises(ConfigError, match="missing.yaml: cannot read"):
        load_vehicle(loader(str(cfg_path)).vehicle)


def test_missing_key_names_key_and_file(tmp_path):
    data = yaml.safe_load(default_path("plant.yaml").read_text())
    del data["wind"]["turbulence"]
    p = _write(tmp_path, data)
    with pytest.raises(ConfigError, match=r"plant\.yaml: missing key 'wind\.turbulence'"):
        load_plant_config(p)


def test_unknown_key_names_key_and_file(tmp_path):
    data = yaml.safe_load(default_path("plant.yaml").read_text())
    data["wind"]["gustiness"] = 3
    with pytest.raises(ConfigError, match=r"plant\.yaml: unknown key 'wind\.gustiness'"):
        load_plant_config(_write(tmp_path, data))


def test_wrong_type_and_bad_choice(tmp_path):
    data = yaml.safe_load(default_path("plant.yaml").read_text())
    data["physics_rate_hz"] = "fast"
    with pytest.raises(ConfigError, match="physics_rate_hz: expected a finite number"):
        load_plant_config(_write(tmp_path, data))
    data["physics_rate_hz"] = 1000.0
    data["coupling"] = "magnetic"
    with pytest.raises(ConfigError, match="coupling: 'magnetic' is not one of force, matched"):
        load_plant_config(_write(tmp_path, data))


def test_physics_rate_must_be_a_multiple_of_the_frame_rate(tmp_path):
    data = yaml.safe_load(default_path("plant.yaml").read_text())
    data["frame_rate_hz"] = 300.0
    with pytest.raises(ConfigError, match="whole multiple"):
        load_plant_config(_write(tmp_path, data))


def test_controller_config_errors_name_the_file(tmp_path):
    from offboard_ctrl.config import ConfigError as CtrlError
    data = yaml.safe_load(ctrl_default("controller.yaml").read_text())
    del data["gains"]["k_psi"]
    p = _write(tmp_path, data, "ctrl.yaml")
    with pytest.raises(CtrlError, match=r"ctrl\.yaml: missing key 'gains\.k_psi'"):
        load_controller_config(p)


def test_unreadable_and_non_mapping_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_plant_config(tmp_path / "nope.yaml")
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_plant_config(p)
