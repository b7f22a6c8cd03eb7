"""sitl-mission compare: statistics, pairing (identical wind), the JSON shape, executors, progress, log round trip."""
from __future__ import annotations

import gzip
import io
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from scipy import stats

from mission import compare as cmp
from mission import executors
from mission import statistics as st
from mission.cli import main
from mission.inprocess import fly, train_centres
from mission.logs import flight_dir, read_controller, read_groundtruth, write_flight
from mission.metrics import iae_per_axis
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.waypoints import load_mission
from sitl_plant.groundtruth import COLUMNS

MISSION_YAML = """name: hover-short
frame: zup
start: {position_m: [1.0, -1.0, 2.0], yaw_deg: 45.0}
waypoints:
  - {position_m: [1.0, -1.0, 2.0], hold_s: 2.0, yaw_deg: 0.0}
"""
WIND = ("gust_u_m_s", "gust_v_m_s", "gust_w_m_s", "wind_force_n_n", "wind_force_e_n", "wind_force_d_n")


@pytest.fixture(scope="module")
def configs(packaged_configs):
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = packaged_configs
    return plant_cfg.with_wind("light"), vehicle, ctrl_cfg, ctrl_vehicle


@pytest.fixture(scope="module")
def logged_run(mission_file, configs, tmp_path_factory):
    """Seeds 1 and 2, all three controllers, logs written (serial: this process)."""
    root = tmp_path_factory.mktemp("logs")
    plan = load_mission(mission_file)
    jobs = cmp.build_jobs(plan, [1, 2], tuple(ControllerKind), *configs, log_dir=root)
    results = cmp.run_jobs(jobs, None)
    return plan, root, results


# -- statistics ----------------------------------------------------------------------------------------------

def test_confidence_interval_is_students_t_as_scipy_computes_it():
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    s = st.mean_ci(x)
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    assert s["mean"] == 3.0
    assert s["std"] == pytest.approx(math.sqrt(2.5), rel=1e-15)
    assert s["ci95"] == pytest.approx([lo, hi], rel=1e-12)
    assert s["ci95"] == pytest.approx([3.0 - 1.963243, 3.0 + 1.963243], abs=1e-6)   # t(0.975, 4) = 2.776445


def test_confidence_interval_of_one_value_is_undefined_and_nans_are_ignored():
    s = st.mean_ci([2.0])
    assert s["mean"] == 2.0 and math.isnan(s["std"]) and all(math.isnan(v) for v in s["ci95"])
    assert st.mean_ci([1.0, np.nan, 3.0])["mean"] == 2.0


def test_sample_std_and_reduction_of_known_numbers():
    s = st.mean_ci([2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0])      # population std 2, sample std sqrt(32/7)
    assert s["mean"] == 5.0 and s["std"] == pytest.approx(math.sqrt(32.0 / 7.0), rel=1e-15) and s["n"] == 8
    half = 2.364624251592784 * math.sqrt(32.0 / 7.0) / math.sqrt(8.0)        # t(0.975, 7)
    assert s["ci95"] == pytest.approx([5.0 - half, 5.0 + half], rel=1e-12)
    assert st.reduction_pct(0.374, 0.038) == pytest.approx(89.8395721925, rel=1e-10)   # the paper's hover x
    assert math.isnan(st.reduction_pct(0.0, 1.0))


def test_plots_and_compare_do_not_import_each_other_at_module_level():
    import ast
    import pathlib
    tree = ast.parse(pathlib.Path(cmp.__file__).with_name("plots.py").read_text())
    imported = {getattr(n, "module", None) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) for a in n.names}
    assert "compare" not in imported and "mission.compare" not in imported


def test_paired_reduction_per_seed():
    r = st.paired_reduction_pct([2.0, 4.0, 0.0], [1.0, 5.0, 1.0])
    assert r[:2].tolist() == [50.0, -25.0]
    assert math.isnan(r[2])


def test_win_shares_split_exact_ties():
    shares = st.win_shares({"A": [1.0, 2.0, 3.0, 1.0], "B": [2.0, 1.0, 3.0, 1.0], "C": [3.0, 3.0, 3.0, 5.0]})
    assert shares == pytest.approx({"A": (1 + 0 + 1 / 3 + 0.5) / 4, "B": (0 + 1 + 1 / 3 + 0.5) / 4, "C": (1 / 3) / 4})
    assert sum(shares.values()) == pytest.approx(1.0)


def _fake(seed, sf, dobc, idobc, growing=False):
    w = {"final": 9.0 if growing else 0.5, "max": 9.0, "growing": growing}
    return {"role": "seed", "tag": "", "seed": seed, "wind_mismatch_m_s": 0.0,
            "iae": {"SF": {"x": sf}, "SF-DOBC": {"x": dobc}, "SF-iDOBC": {"x": idobc}},
            "weights": {"x": w}, "held": dict.fromkeys(tuple(ControllerKind), 0), "guarded": dict.fromkeys(tuple(ControllerKind), 0)}


def test_analysis_of_a_constructed_result_set():
    results = [_fake(1, 4.0, 2.0, 1.0), _fake(2, 4.0, 4.0, 2.0, growing=True), _fake(3, 1.0, 5.0, 5.0),
               {"role": "floor", "tag": "", "seed": 1, "iae": {"SF": {"x": 0.25}}, "weights": {},
                "held": {"SF": 0}, "guarded": {"SF": 0}, "wind_mismatch_m_s": 0.0}]
    a = cmp.analyze(results)
    assert a["baseline"] == "SF-DOBC" and a["seeds"] == [1, 2, 3] and a["axes"] == ["x"]
    red = a["reduction_pct"]["SF-iDOBC"]["x"]
    assert red["per_seed"] == [50.0, 50.0, 0.0]
    lo, hi = stats.t.interval(0.95, 2, loc=100 / 3, scale=stats.sem([50.0, 50.0, 0.0]))
    assert red["mean"] == pytest.approx(100 / 3) and red["ci95"] == pytest.approx([lo, hi])
    assert red["of_means"] == pytest.approx(100 * (11 / 3 - 8 / 3) / (11 / 3))
    assert a["reduction_pct"]["SF"]["x"]["per_seed"] == [-100.0, 0.0, 80.0]
    assert "SF-DOBC" not in a["reduction_pct"]
    assert a["win_share"] == {"SF": {"x": pytest.approx(1 / 3)}, "SF-DOBC": {"x": 0.0},
                              "SF-iDOBC": {"x": pytest.approx(2 / 3)}}
    assert a["no_wind_floor"] == {"x": 0.25}
    assert a["weights"]["x"]["growing_seeds"] == [2]
    assert any("still growing" in w and "1 of 3 seeds: 2" in w for w in a["warnings"])
    assert "WARNING: SF-iDOBC weights of channel x still growing" in cmp.format_text(a)
    assert cmp.analyze(results, ["SF-iDOBC", "SF"])["baseline"] == "SF-iDOBC"     # no SF-DOBC: the first one


def test_default_axes_include_psi_only_for_a_heading_change(mission_file):
    assert cmp.default_axes(load_mission(mission_file)) == ("x", "y", "z", "psi")
    assert cmp.default_axes(resolve_mission("square")) == ("x", "y", "z")


# -- pairing --------------------------------------------------------------------------------------------------

def test_paired_flights_share_the_wind_exactly_and_seeds_differ(logged_run):
    plan, root, results = logged_run
    wind = {(c, s): np.column_stack([read_groundtruth(flight_dir(root, c, s))[k] for k in WIND])
            for c in tuple(ControllerKind) for s in (1, 2)}
    for s in (1, 2):
        assert np.abs(wind[("SF", s)]).max() > 0.01                        # there is wind
        for c in tuple(ControllerKind)[1:]:
            assert np.array_equal(wind[(c, s)], wind[("SF", s)])           # bit for bit
    assert not np.allclose(wind[("SF", 1)], wind[("SF", 2)])
    assert [r["wind_mismatch_m_s"] for r in results if r["role"] == "seed"] == [0.0, 0.0]
    # the controllers did fly differently, and the logs reproduce the job's IAE exactly
    gt = {c: read_groundtruth(flight_dir(root, c, 1)) for c in tuple(ControllerKind)}
    assert not np.array_equal(gt["SF"]["pos_n_m"], gt["SF-DOBC"]["pos_n_m"])
    seed1 = results[0]
    for c in tuple(ControllerKind):
        assert iae_per_axis(gt[c], plan) == seed1["iae"][c]


# -- the command ----------------------------------------------------------------------------------------------

@pytest.mark.e2e
def test_compare_json_shape_in_a_process_pool(mission_file, capsys):
    assert main(["compare", str(mission_file), "--seeds", "1-2", "--json", "--jobs", "2"]) == 0
    out, err = capsys.readouterr()
    a = json.loads(out)
    assert set(a) == {"mission", "duration_s", "config", "seeds", "controllers", "baseline", "axes", "iae",
                      "no_wind_floor", "reduction_pct", "win_share", "weights", "held_steps", "guarded_steps",
                      "wind_mismatch_m_s", "warnings", "engine", "wall_time_s", "crashed", "status"}
    assert a["engine"] == "scalar"                 # auto: 1 seed per worker is too few for the batched engine
    assert a["seeds"] == [1, 2] and a["controllers"] == list(ControllerKind) and a["baseline"] == "SF-DOBC"
    assert a["axes"] == ["x", "y", "z", "psi"] and a["mission"] == "hover-short" and a["duration_s"] == 2.0
    assert a["config"] == {"coupling": "force", "fidelity": "paper", "wind": "light", "physics_rate_hz": 1000.0,
                           "frame_rate_hz": 500.0, "activation": "paper", "adaptation": "paper"}
    for c in a["controllers"]:
        for ax in a["axes"]:
            s = a["iae"][c][ax]
            assert set(s) == {"mean", "std", "ci95", "per_seed"} and len(s["per_seed"]) == 2
            assert s["ci95"][0] <= s["mean"] <= s["ci95"][1]
            assert 0.0 <= a["win_share"][c][ax] <= 1.0
    assert set(a["reduction_pct"]) == {"SF", "SF-iDOBC"}
    assert set(a["reduction_pct"]["SF-iDOBC"]["psi"]) == {"mean", "std", "ci95", "per_seed", "of_means"}
    assert a["no_wind_floor"]["x"] == pytest.approx(0.0, abs=1e-9)
    assert a["no_wind_floor"]["psi"] > 1.0                 # psi0 = pi/4 to 0: a heading step even without wind
    assert set(a["weights"]) == {"x", "y", "z", "psi"} and a["wind_mismatch_m_s"] == 0.0
    assert "2/3 jobs" in err or "3/3 jobs" in err           # the progress bar
    # the same seeds serially give the same numbers (determinism across processes)
    assert main(["compare", str(mission_file), "--seeds", "1-2", "--json", "--executor", "serial"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert b["iae"] == a["iae"]


def test_compare_text_and_bad_arguments(mission_file, capsys):
    assert main(["compare", str(mission_file), "--seeds", "3", "--controllers", "SF,SF-DOBC", "--executor",
                 "serial", "--axes", "x,z"]) == 0
    out = capsys.readouterr().out
    assert "Paired IAE reduction against SF-DOBC" in out and "Win share" in out and "No-wind floor (SF)" in out
    assert "mission hover-short (2 s), seeds 3 (1)" in out
    assert main(["compare", str(mission_file), "--seeds", "1", "--controllers", "SF,PID"]) == 2
    assert "unknown controller 'PID'" in capsys.readouterr().err
    assert main(["compare", str(mission_file), "--seeds", "1", "--fidelity", "cardboard"]) == 2
    assert "unknown fidelity 'cardboard'" in capsys.readouterr().err
    assert main(["compare", "no-such-mission", "--seeds", "1"]) == 2
    assert "not a packaged mission" in capsys.readouterr().err


# -- executors and progress -----------------------------------------------------------------------------------

def test_executor_factory():
    ex = executors.make_executor("process", 2)
    try:
        assert isinstance(ex, ProcessPoolExecutor)
        assert ex.submit(cmp.run_chunk, []).result() == []
    finally:
        ex.shutdown()
    assert executors.make_executor("serial").submit(sum, [1, 2]).result() == 3
    with pytest.raises(ValueError, match="unknown executor 'slurm': choose one of process, serial, dask, ray"):
        executors.make_executor("slurm", 2)


def test_dask_and_ray_absent_are_one_line_install_hints(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)       # import distributed -> ImportError
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(RuntimeError, match=r"pip install 'dask\[distributed\]'"):
        executors.make_executor("dask", 2)
    with pytest.raises(RuntimeError, match=r"pip install 'ray'"):
        executors.make_executor("ray", 2)


def test_progress_bar_counts_elapsed_and_eta():
    t = [100.0]
    out = io.StringIO()
    bar = cmp.ProgressBar(10, "seeds", stream=out, clock=lambda: t[0], period_s=0.0)
    t[0] = 130.0
    bar.update(3)
    assert out.getvalue() == "[########--------------------] 3/10 seeds  elapsed 00:30  ETA 01:10\n"
    tty = io.StringIO()
    tty.isatty = lambda: True
    bar = cmp.ProgressBar(2, stream=tty, clock=lambda: t[0])
    bar.update(1)
    bar.update(2)
    assert tty.getvalue().startswith("\r[") and tty.getvalue().endswith("2/2 seeds  elapsed 00:00  ETA 00:00\n")


# -- logs -----------------------------------------------------------------------------------------------------

def test_logs_round_trip_exactly(mission_file, configs, tmp_path):
    plan = load_mission(mission_file)
    centres = train_centres(*configs, plan, 5)
    flight = fly(*configs, "SF-iDOBC", plan, 5, centres=centres)
    d = write_flight(tmp_path / "f", flight, plan, {"controller": "SF-iDOBC", "seed": 5})
    assert (d / "groundtruth.csv.gz").read_bytes()[:2] == b"\x1f\x8b"          # gzip
    with gzip.open(d / "groundtruth.csv.gz", "rt") as f:
        header = f.readline().rstrip("\n")
    assert header == ",".join(COLUMNS)
    log = read_groundtruth(d)
    assert list(log) == list(COLUMNS)
    for c in COLUMNS:
        assert log[c].dtype == np.float64 and np.array_equal(log[c], flight.log[c]), c
    ctrl = read_controller(d)
    assert list(ctrl) == ["time_s", "x_theta_norm", "y_theta_norm", "z_theta_norm", "psi_theta_norm"]
    for ch in ("x", "y", "z", "psi"):
        assert np.array_equal(ctrl[f"{ch}_theta_norm"], flight.monitor[ch])
    assert np.array_equal(ctrl["time_s"], flight.log["time_s"][:-1])
    assert load_mission(d / "mission.yaml").waypoints == plan.waypoints


def _fake_result(seed, iae):
    ctrls = list(iae)
    return {"tag": "", "role": "seed", "seed": seed, "iae": iae, "weights": {}, "held": dict.fromkeys(ctrls, 0),
            "guarded": dict.fromkeys(ctrls, 0), "wind_mismatch_m_s": 0.0}


def test_one_seed_prints_no_nan():
    from mission.compare import analyze, format_text
    a = analyze([_fake_result(3, {"SF": {"x": 1.0, "y": 2.0}, "SF-DOBC": {"x": 0.5, "y": 1.0}})])
    text = format_text(a)
    body = text.split("\n", 1)[1]          # the header's config fields are absent in this hand-made analysis
    assert "nan" not in body and "n/a (1 seed)" in body
    assert "seeds 3 (1)" in text and "-100.0" in body        # the one paired reduction is still shown
    two = format_text(analyze([_fake_result(3, {"SF": {"x": 1.0}, "SF-DOBC": {"x": 0.5}}),
                               _fake_result(4, {"SF": {"x": 2.0}, "SF-DOBC": {"x": 0.5}})]))
    assert "n/a" not in two and "[" in two


def test_repro_prints_the_seeds_asked_not_the_floors(monkeypatch, capsys):
    import mission.cli as mcli
    from mission.compare import analyze

    def fake_run_repro(plans, seeds, *args, **kwargs):
        iae = {c: {ax: 1.0 + i for ax in ("x", "y", "z", "psi")} for i, c in enumerate(ControllerKind)}
        floor = {"tag": "", "role": "floor", "seed": 0, "iae": {"SF": dict.fromkeys(("x", "y", "z", "psi"), 0.0)}}
        return {exp: analyze([_fake_result(s, iae) for s in seeds] + [floor]) for exp in plans}

    monkeypatch.setattr(mcli, "run_repro", fake_run_repro)
    assert main(["repro", "--experiment", "hover", "--seeds", "1-2"]) == 0
    out = capsys.readouterr().out
    assert "seeds 1-2 (2)" in out and "seed 0" not in out
    assert main(["repro", "--experiment", "hover", "--seeds", "5"]) == 0
    out = capsys.readouterr().out
    assert "seeds 5 (1)" in out and "nan" not in out.split("\n", 1)[1]


def test_a_crashed_in_process_flight_is_reported_not_scored(mission_file, configs):
    """The in-process flight ends where sitl_plant.crash says (as the plant process does); compare gives it a
    NaN IAE, a CRASHED warning and status 'crashed'."""
    plan = load_mission(mission_file)
    flip = "tests.flip_controller:FlipController"
    jobs = cmp.build_jobs(plan, [1, 2], ("SF", flip), *configs, floor=False)
    results = cmp.run_jobs(jobs, None)
    a = cmp.analyze(results, ["SF", flip], "SF")
    assert a["status"] == "crashed" and a["crashed"]["SF"] == []
    assert [c["seed"] for c in a["crashed"][flip]] == [1, 2]
    assert all("tilt" in c["reason"] and 0.0 < c["t_s"] < 1.0 for c in a["crashed"][flip])
    assert all(math.isnan(v) for v in a["iae"][flip]["x"]["per_seed"])
    assert all(math.isfinite(v) for v in a["iae"]["SF"]["x"]["per_seed"])
    assert any(w.startswith(f"{flip}: CRASHED on 2 of 2 seeds") for w in a["warnings"])
    assert "WARNING: " + next(w for w in a["warnings"] if "CRASHED" in w) in cmp.format_text(a)
