"""`fly` takes the wind of a given --plant-config (README: Default wind) and says so: a copied plant.yaml that
keeps the packaged `turbulence: none` does not fly without wind silently."""

import yaml

from mission import launcher
from mission.cli import main
from sitl_plant.config import default_path


def test_fly_names_the_wind_it_took_from_a_plant_config(tmp_path, monkeypatch, capsys):
    data = yaml.safe_load(default_path("plant.yaml").read_text())
    data["imu"]["accel_noise_std_m_s2"] = 0.05
    path = tmp_path / "plant.yaml"
    path.write_text(yaml.safe_dump(data))
    winds = []

    def fake_fly(mission, controller, clock, wind, *args, **kwargs):
        winds.append(wind)
        raise launcher.LaunchError("stop here")
    monkeypatch.setattr(launcher, "fly_two_process", fake_fly)
    monkeypatch.setattr(launcher.signal, "signal", lambda *a: None)    # cmd_fly's SIGTERM handler: not in pytest
    main(["fly", "hover", "--plant-config", str(path)])
    assert winds == [None]                                   # the file's wind, as documented
    assert f"fly: wind from {path}: turbulence none (no --wind given" in capsys.readouterr().err
    main(["fly", "hover"])
    main(["fly", "hover", "--plant-config", str(path), "--wind", "light"])
    assert winds[1:] == ["light", "light"] and "wind from" not in capsys.readouterr().err
