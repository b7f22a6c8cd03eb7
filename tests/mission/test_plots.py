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
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.waypoints import load_mission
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
    assert [p.name for p in paths] == ["wind.png", "trajectory_3d.png", "position.png", "heading.png", "inputs.png",
                                       "weights.png"]           # no observer.png: in-process logs carry no d_hat
    for p in paths:
        _assert_png(p)
    flights = [plots.load_flight(d) for d in dirs]
    assert [f.label for f in flights] == list(ControllerKind)          # labels from the logs' flight.json
    plan = flights[0].plan
    assert plan.name == "hover-short"                                   # the mission stored with the log
    pos = plots.figure_position(flights, plan)
    assert [_labels(ax) for ax in pos.axes] == [("", "x (m)"), ("", "y (m)"), ("time (s)", "z (m)")]
    legend = [t.get_text() for t in pos.legends[0].get_texts()]       # one figure legend, outside the axes
    assert legend == ["reference", "SF", "SF-DOBC", "SF-iDOBC"]
    ref = pos.axes[0].lines[0].get_ydata()
    assert ref[0] == 1.0 and ref[-1] == 1.5                             # the reference steps to the 2nd waypoint
    wind = plots.figure_wind(flights)
    assert [ax.get_ylabel() for ax in wind.axes] == ["F_x (N)", "F_y (N)", "F_z (N)"]
    assert len(wind.axes[0].lines) == 1                  # one realisation: identical for the three controllers
    assert wind.legends[0].get_texts()[0].get_text() == "SF, SF-DOBC, SF-iDOBC"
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
    assert len(capsys.readouterr().out.split()) == 5                    # SF logs carry no weights, no d_hat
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
    (run / "ctrl" / "controller.csv").write_text(",".join(cols) + "\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows))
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
    assert len(links) == 7 and "figures/box_hover_force_paper.png" in links
    for link in links:
        _assert_png(out.parent / link, 10_000)


# -- figure properties on hand-made flights (no flying) ---------------------------------------------------------

def _synthetic_flight(seconds=2.0, rate_hz=500.0, yaw_noise=1e-8, coupling="force", saturated=(0.5, 0.7),
                      force=None, label="SF-DOBC"):
    t = np.arange(int(seconds * rate_hz) + 1) / rate_hz
    rng = np.random.default_rng(0)
    log = {c: np.zeros_like(t) for c in COLUMNS}
    log["time_s"] = t
    log["pos_d_m"] = -2.0 + 0.01 * np.sin(t)
    log["yaw_rad"] = yaw_noise * rng.standard_normal(t.size)
    log["thrust_n"] = 5.886 + 0.1 * np.sin(3 * t)
    log["torque_roll_nm"] = 0.01 * np.cos(3 * t)
    fx = np.sin(2 * t) if force is None else force(t)
    log["wind_force_n_n"], log["wind_force_e_n"], log["wind_force_d_n"] = fx, -0.5 * fx, -0.2 * fx
    if saturated:
        log["saturated"] = ((t >= saturated[0]) & (t < saturated[1])).astype(float)
    ctrl = {"time_s": t, **{f"{a}_d_hat": np.zeros_like(t) for a in "xyz"}}
    return plots.FlightData(label, log, ctrl, None, {"coupling": coupling, "controller": label})


def _legend_is_outside(fig):
    fig.canvas.draw()
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
    box = fig.legends[0].get_window_extent()
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent()), "the legend covers data"


def test_a_still_heading_is_drawn_on_a_sensible_axis():
    fig = plots.figure_heading([_synthetic_flight(yaw_noise=1e-8)], None)
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    assert hi - lo >= plots.HEADING_MIN_SPAN_RAD - 1e-12 and lo < 0.0 < hi    # not a 1e-8 rad axis
    assert ax.yaxis.get_major_formatter().get_useOffset() is False
    _legend_is_outside(fig)


def test_heading_figure_only_for_a_mission_that_turns():
    assert plots.commands_heading_change(resolve_mission("hover"))           # psi0 = 45 deg -> 0
    assert not plots.commands_heading_change(resolve_mission("square"))


def test_control_inputs_mark_saturation_and_limits():
    from vehicle_interface.vehicle import load_vehicle
    fig = plots.figure_inputs([_synthetic_flight(saturated=(0.5, 0.7))])
    axs = fig.axes
    assert [ax.get_ylabel() for ax in axs] == ["thrust (N)", "roll torque (N m)", "pitch torque (N m)",
                                               "yaw torque (N m)"]
    spans = [p for p in axs[0].patches]
    assert len(spans) == 1
    fig.canvas.draw()
    box = spans[0].get_window_extent().transformed(axs[0].transData.inverted())
    assert box.x0 == pytest.approx(0.5) and box.x1 == pytest.approx(0.7)    # the saturated steps, shaded
    assert load_vehicle().max_thrust_n in [ln.get_ydata()[0] for ln in axs[0].lines]
    assert "saturated (clipped)" in [t.get_text() for t in fig.legends[0].get_texts()]
    _legend_is_outside(fig)
    assert not plots.figure_inputs([_synthetic_flight(saturated=None)]).axes[0].patches


def test_the_true_disturbance_is_what_the_observer_sees():
    from offboard_ctrl.config import load_controller_config
    obs, m = load_controller_config().observer, 0.6
    # matched: d = F/m; a constant force is seen as F/m once the observer's lag has settled
    f = _synthetic_flight(seconds=4.0, coupling="matched", force=lambda t: np.where(t >= 1.0, 1.2, 0.0))
    d, what = plots.observed_disturbance(f, obs, m, 0.5)
    assert d[0][-1] == pytest.approx(1.2 / m, rel=1e-6) and "F/m" in what
    assert d[1][-1] == pytest.approx(-0.5 * -1.2 / m, rel=1e-6)  # y west = -east: the z-up frame
    # z: the thrust leak washes a step out: the step response of L_d/(s + L_d) s^2/(s + 0.5)^2, by scipy
    from scipy import signal
    ld = obs.l_d_xyz
    sys_z = signal.lti([ld, 0.0, 0.0], np.polymul([1.0, ld], np.polymul([1.0, 0.5], [1.0, 0.5])))
    t_after = f.t[500:] - 1.0
    _, want = signal.step(sys_z, T=t_after)
    assert np.max(np.abs(d[2][500:] - 0.24 / m * want)) < 0.03 * 0.24 / m    # 2 %: one 2 ms sample of lead
    # force: F/m enters the acceleration, the observer sees its second derivative: F = A t^2 -> d = 2 A / m
    f = _synthetic_flight(seconds=3.0, coupling="force", force=lambda t: 0.3 * t ** 2)
    d, what = plots.observed_disturbance(f, obs, m, 0.5)
    assert d[0][-100] == pytest.approx(2 * 0.3 / m, rel=1e-3) and "d2(F/m)/dt2" in what


def test_observer_figure_labels_what_is_plotted():
    fig = plots.figure_observer([_synthetic_flight(coupling="matched")])
    assert [ax.get_ylabel() for ax in fig.axes] == ["d_x (m/s^4)", "d_y (m/s^4)", "d_z (m/s^4)"]
    assert "true d = F/m (z: the thrust leak's high-pass) through L_d/(s+L_d)" in fig.axes[-1].get_xlabel()
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["SF-DOBC: true d (matched)", "SF-DOBC: d_hat"]
    _legend_is_outside(fig)
    no_d_hat = _synthetic_flight()
    no_d_hat.controller = {"time_s": no_d_hat.t, "x_theta_norm": no_d_hat.t}
    assert plots.figure_observer([no_d_hat]) is None


def test_boxplot_floor_sits_at_its_value_and_the_legend_outside():
    per_seed = {"SF": [14.0, 14.1, 13.9], "SF-DOBC": [13.93, 13.95, 13.92]}
    a = {"axes": ["x"], "controllers": list(per_seed), "seeds": [1, 2, 3], "no_wind_floor": {"x": 13.979},
         "iae": {c: {"x": {"per_seed": v}} for c, v in per_seed.items()}}
    fig = plots.figure_boxplot(a)
    ax = fig.axes[0]
    floor = [ln for ln in ax.lines if ln.get_label().startswith("no-wind floor")]
    assert len(floor) == 1 and list(floor[0].get_ydata()) == [13.979, 13.979]
    assert ax.yaxis.get_major_formatter().get_useOffset() is False          # ticks read as the values
    assert "13.98" in [t.get_text() for t in ax.texts]
    _legend_is_outside(fig)
