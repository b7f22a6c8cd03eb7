"""sitl-mission plot on the two processes' logs: d_hat against the true disturbance, under both couplings."""
from __future__ import annotations

import numpy as np
import pytest

from mission import plots
from mission.cli import main
from mission.launcher import fly_two_process
from offboard_ctrl.config import load_controller_config
from sitl_plant.config import load_plant_config
from vehicle_interface.vehicle import load_vehicle

MISSION_YAML = """name: step-short
frame: zup
start: {position_m: [0.0, 0.0, 2.0], yaw_deg: 0.0}
waypoints:
  - {position_m: [1.0, 0.0, 2.0], hold_s: 3.0, yaw_deg: 0.0}
"""


@pytest.mark.e2e
@pytest.mark.parametrize("coupling, min_corr", [("matched", 0.95), ("force", 0.85)])
def test_the_observer_tracks_the_disturbance_it_is_plotted_against(mission_file, tmp_path, capsys, coupling,
                                                                   min_corr):
    res = fly_two_process(str(mission_file), "SF-DOBC", "lockstep", "moderate", coupling, 1, str(tmp_path / "run"),
                          lockstep_wait="block")
    assert main(["plot", res["logs"]["run"], "--out", str(tmp_path / "figs")]) == 0
    names = [p.split("/")[-1] for p in capsys.readouterr().out.split()]
    assert "observer.png" in names and "inputs.png" in names
    assert "heading.png" not in names                       # the mission never turns: no heading figure
    f = plots.load_flight(res["logs"]["run"])
    assert f.meta["coupling"] == coupling and f.has_d_hat()
    truth, _ = plots.observed_disturbance(f, load_controller_config().observer, load_vehicle().mass_kg,
                                          load_plant_config().wind.matched_thrust_leak_rad_s)
    n = len(f.t) // 5                                        # past the observer's start-up from d_hat = 0
    for a, d in zip("xyz", truth):
        d_hat = np.interp(f.t, f.controller["time_s"], f.controller[f"{a}_d_hat"])
        corr = np.corrcoef(d[n:], d_hat[n:])[0, 1]
        assert corr > min_corr, (coupling, a, corr)         # measured 0.99-0.999 matched, 0.93 force
