"""sitl-mission plot, compare --boxplot and report: files written, readable labels, logs of both kinds."""
from __future__ import annotations

import gzip
import sys

import numpy as np
import pytest

from mission import compare as cmp
from mission import plots
from mission.experiments import load_configs
from mission.cli import main
from mission.logs import LogError, flight_dir, read_controller, read_groundtruth, theta_norms
from offboard_ctrl.kinds import ControllerKind
from offboard_ctrl.waypoints import load_mission
from sitl_plant.groundtruth import COLUMNS

MISSION_YAML = """name: hover-short
frame: zup
start: {position_m: [1.0, -1.0, 2.0], yaw_deg: 45.0}
waypoints:
  - {position_m: [1.0, -1.0, 2.0], hold_s: 1.0, yaw_deg: 0.0}
  - {position_m: [1.5, -1.0, 2.0], hold_s: 1.0, yaw_deg: 0.0}
"""
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def compared(mission_file, tmp_path_factory):
    """A 2-seed comparison with every flight logged."""
    root = tmp_path_factory.mktemp("logs")
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = load_configs()
    a = cmp.run_comparison(load_mission(mission_file), [1, 2], tuple(ControllerKind), plant_cfg.with_wind("light"), vehicle,
                           ctrl_cfg, ctrl_vehicle, executor=None, log_dir=root)
    return a, root


def _labels(ax):
    return ax.get_xlabel(), ax.get_ylabel()


def _assert_png(path, min_bytes=15_000):
    data = path.read_bytes()
    assert data[:8] == PNG and len(data) > min_bytes, (path, len(data))


@pytest.mark.e2e
def test_flight_figures_are_written_with_units(compared, tmp_path):
    a, root = compared
    dirs = [flight_dir(root, c, 1) for c in tuple(ControllerKind)]
    paths = plots.plot_flights(dirs, tmp_path / "figs")
    assert [p.name for p in paths] == ["wind.png", "trajectory_3d.png", "position.png", "heading.png", "weights.png"]
    for p in paths:
        _assert_png(p)
    flights = [plots.load_flight(d) for d in dirs]
    assert [f.label for f in flights] == list(ControllerKind)          # labels from the logs' flight.json
    plan = flights[0].plan
    assert plan.name == "hover-short"                                   # the mission stored with the log
    pos = plots.figure_position(flights, plan)
    assert [_labels(ax) for ax in pos.axes] == [("", "x (m)"), ("", "y (m)"), ("time (s)", "z (m)")]
    legend = [t.get_text() for t in pos.axes[0].get_legend().get_texts()]
    assert legend == ["reference", "SF", "SF-DOBC", "SF-iDOBC"]
    ref = pos.axes[0].lines[0].get_ydata()
    assert ref[0] == 1.0 and ref[-1] == 1.5                             # the reference steps to the 2nd waypoint
    wind = plots.figure_wind(flights)
    assert [ax.get_ylabel() for ax in wind.axes] == ["F_x (N)", "F_y (N)", "F_z (N)"]
    assert len(wind.axes[0].lines) == 1                  # one realisation: identical for the three controllers
    assert wind.axes[0].get_legend().get_texts()[0].get_text() == "SF, SF-DOBC, SF-iDOBC"
    head = plots.figure_heading(flights, plan)
    assert _labels(head.axes[0]) == ("time (s)", "psi (rad)")
    assert head.axes[0].lines[1].get_ydata()[0] == pytest.approx(np.pi / 4)
    t3 = plots.figure_trajectory_3d(flights, plan).axes[0]
    assert (t3.get_xlabel(), t3.get_ylabel(), t3.get_zlabel()) == ("x north (m)", "y west (m)", "z up (m)")
    w = plots.figure_weights(flights)
    assert [ax.get_ylabel() for ax in w.axes] == ["||Theta_x|| (m/s^4)", "||Theta_y|| (m/s^4)",
                                                  "||Theta_z|| (m/s^4)", "||Theta_psi|| (rad/s^2)"]
    assert plots.figure_weights(flights[:2]) is None                    # SF and SF-DOBC have no weights


@pytest.mark.e2e
def test_boxplot_from_compare(compared, tmp_path):
    a, _ = compared
    fig = plots.figure_boxplot(a)
    assert [ax.get_ylabel() for ax in fig.axes] == ["IAE x (m s)", "IAE y (m s)", "IAE z (m s)", "IAE psi (rad s)"]
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == list(ControllerKind)
    _assert_png(plots.boxplot(a, tmp_path / "box.png"))


@pytest.mark.e2e
def test_plot_command_and_its_errors(compared, tmp_path, capsys):
    _, root = compared
    dirs = [str(flight_dir(root, c, s)) for c, s in (("SF", 1), ("SF", 2))]
    assert main(["plot", *dirs, "--out", str(tmp_path / "o"), "--labels", "seed one,seed two"]) == 0
    assert len(capsys.readouterr().out.split()) == 4                    # SF logs carry no weights
    wind = plots.figure_wind([plots.load_flight(d) for d in dirs])
    assert len(wind.axes[0].lines) == 2                                 # two seeds: two realisations
    assert plots.default_labels(dirs) == ["SF seed 1", "SF seed 2"]
    assert main(["plot", *dirs, "--labels", "only-one", "--out", str(tmp_path / "o")]) == 2
    assert "1 labels for 2 log directories" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "nothing-here"), "--out", str(tmp_path / "o")]) == 2
    assert "no groundtruth.csv" in capsys.readouterr().err


@pytest.mark.e2e
def test_compare_boxplot_option(mission_file, tmp_path, capsys):
    out = tmp_path / "box.png"
    assert main(["compare", str(mission_file), "--seeds", "1-2", "--controllers", "SF,SF-DOBC", "--executor",
                 "serial", "--boxplot", str(out)]) == 0
    _assert_png(out)


def test_two_process_logs_are_read_by_header(compared, tmp_path):
    """The controller process's controller.csv and a run directory with plant/ and ctrl/ sub-directories, as
    the uncompressed groundtruth.csv / controller.csv of an older run (the readers still take them)."""
    _, root = compared
    src = read_groundtruth(flight_dir(root, "SF-iDOBC", 1))
    run = tmp_path / "run"
    (run / "plant").mkdir(parents=True)
    (run / "ctrl").mkdir()
    with gzip.open(flight_dir(root, "SF-iDOBC", 1) / "groundtruth.csv.gz", "rt") as f:
        (run / "plant" / "groundtruth.csv").write_text(f.read())
    cols = ["time_s", "time_usec"] + [f"{ch}_{k}" for ch in ("x", "y", "z", "psi") for k in ("d_hat", "v_nn",
                                                                                           "theta_norm")] \
        + ["held", "guarded", "u_roll", "u_pitch", "u_yaw", "u_thrust"]
    rows = [[0.002 * k, 2000 * k] + [0.1 * k] * 12 + [0, 0, 0.0, 0.0, 0.0, 0.5] for k in range(5)]
    (run / "ctrl" / "controller.csv").write_text(",".join(cols) + "\n" + "\n".join(",".join(map(repr, r)) for r in rows))
    (run / "ctrl" / "summary.json").write_text('{"controller": "SF-iDOBC", "mission": "square", "exit_code": 0}')
    gt = read_groundtruth(run)
    assert list(gt) == list(COLUMNS) and all(np.array_equal(gt[c], src[c]) for c in COLUMNS)
    ctrl = read_controller(run)
    assert ctrl["x_theta_norm"].tolist() == [0.0, 0.1, 0.2, pytest.approx(0.3), 0.4]
    assert set(theta_norms(ctrl)) == {"x", "y", "z", "psi"}
    f = plots.load_flight(run)
    assert f.label == "SF-iDOBC" and f.plan.name == "square"           # from the controller's summary.json
    (run / "other").mkdir()
    (run / "other" / "groundtruth.csv").write_text("time_s\n")
    with pytest.raises(LogError, match="several groundtruth.csv"):
        read_groundtruth(run)


def test_missing_matplotlib_is_a_clear_error(monkeypatch, compared):
    a, _ = compared
    for mod in ("matplotlib", "matplotlib.figure", "matplotlib.backends", "matplotlib.backends.backend_agg"):
        monkeypatch.setitem(sys.modules, mod, None)
    with pytest.raises(plots.PlotError, match=r"pip install 'sfidobc-sitl\[plot\]'"):
        plots.figure_boxplot(a)


@pytest.mark.e2e
def test_report_with_two_seeds_on_a_short_configuration(mission_file, tmp_path, capsys):
    out, figs = tmp_path / "docs" / "results.md", tmp_path / "docs" / "figures"
    argv = ["report", "--seeds", "1-2", "--experiments", "hover", "--mission", f"hover={mission_file}",
            "--couplings", "force", "--fidelities", "paper", "--out", str(out), "--figures", str(figs),
            "--executor", "serial"]
    assert main(argv) == 0
    md = out.read_text()
    command = (f"sitl-mission report --seeds 1-2 --out {out} --figures {figs} --couplings force --fidelities paper "
               f"--experiments hover --wind light --mission hover={mission_file}")
    assert f"    {command}\n" in md
    assert command in capsys.readouterr().err
    for paper in ("0.374", "0.794", "0.177", "1.571", "0.038", "0.058", "0.027", "89.84", "92.70", "84.75"):
        assert paper in md, paper
    for section in ("## Table 1: hovering at [1, -1, 2]", "no-wind floor (SF)", "Win share", "## Why the numbers "
                    "differ from the paper", "**Which measurement builds w.**", "**Coupling force, fidelity paper**",
                    "**Which activation.** rbf.activation = paper", "**Which adaptation law.** rbf.adaptation = paper",
                    "lambda = 1000", "tau = 0.02 s", "-2 (x4)"):
        assert section in md, section
    assert "## Table 2" not in md
    links = [ln.split("](")[1].rstrip(")") for ln in md.splitlines() if ln.startswith("![")]
    assert len(links) == 6 and "figures/box_hover_force_paper.png" in links
    for link in links:
        _assert_png(out.parent / link, 10_000)
