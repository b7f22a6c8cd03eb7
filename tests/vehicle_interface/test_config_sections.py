"""A copied config that leaves out a whole section gets the packaged default for it, with a note naming the file
and the section (vehicle_interface.yamlconfig.load_config); inside a section the loader stays strict."""
import pytest
import yaml

from offboard_ctrl.config import default_path as ctrl_default_path
from offboard_ctrl.config import load_controller_config
from sitl_plant.config import ConfigError, default_path, load_plant_config


def _copy(tmp_path, source, name, edit):
    data = yaml.safe_load(source.read_text())
    edit(data)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_plant_file_without_its_wind_and_clock_sections_gets_the_packaged_ones(tmp_path, capsys):
    def edit(d):
        d["imu"]["accel_noise_std_m_s2"] = 0.5          # "only the IMU noise changed"
        del d["wind"], d["clock"]
    path = _copy(tmp_path, default_path("plant.yaml"), "plant.yaml", edit)
    cfg, packaged = load_plant_config(path), load_plant_config()
    assert cfg.wind == packaged.wind and cfg.clock == packaged.clock and cfg.imu.accel_noise_std_m_s2 == 0.5
    err = capsys.readouterr().err.splitlines()
    assert err == [f"{path}: no 'wind' section: using the packaged default's ({default_path('plant.yaml')})",
                   f"{path}: no 'clock' section: using the packaged default's ({default_path('plant.yaml')})"]


def test_the_packaged_file_and_a_complete_copy_print_nothing(tmp_path, capsys):
    load_plant_config()
    load_plant_config(_copy(tmp_path, default_path("plant.yaml"), "plant.yaml", lambda d: None))
    assert capsys.readouterr().err == ""


def test_an_explicit_turbulence_none_stays_none(tmp_path, capsys):
    def edit(d):
        d["wind"]["turbulence"] = "none"
        d["wind"]["mean_speed_m_s"] = 3.0
    cfg = load_plant_config(_copy(tmp_path, default_path("plant.yaml"), "plant.yaml", edit))
    assert cfg.wind.turbulence == "none" and cfg.wind.mean_speed_m_s == 3.0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("edit,msg", [
    (lambda d: d["wind"].pop("turbulence"), r"missing key 'wind\.turbulence'"),
    (lambda d: d["wind"].update(gusts=1), r"unknown key 'wind\.gusts'"),
    (lambda d: d.update(wind=None), r"wind: expected a mapping"),
    (lambda d: d.pop("seed"), r"missing key 'seed'"),                 # top-level scalars stay required
])
def test_keys_inside_a_given_section_stay_strict(edit, msg, tmp_path):
    path = _copy(tmp_path, default_path("plant.yaml"), "plant.yaml", edit)
    with pytest.raises(ConfigError, match=rf"plant\.yaml: .*{msg}|plant\.yaml: {msg}"):
        load_plant_config(path)


def test_a_controller_file_without_rbf_and_guard_gets_the_packaged_ones(tmp_path, capsys):
    def edit(d):
        d["controller"] = "SF-DOBC"
        del d["rbf"], d["guard"]
    path = _copy(tmp_path, ctrl_default_path("controller.yaml"), "ctrl.yaml", edit)
    cfg, packaged = load_controller_config(path), load_controller_config()
    assert cfg.rbf == packaged.rbf and cfg.guard == packaged.guard and cfg.controller == "SF-DOBC"
    err = capsys.readouterr().err
    assert f"{path}: no 'rbf' section" in err and f"{path}: no 'guard' section" in err
