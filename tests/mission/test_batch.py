"""The batched Monte-Carlo engine (sitl_plant.batch, offboard_ctrl.batch, mission.batch) against the scalar cores.

Tolerance: the batch does the scalar path's arithmetic in the same order, so the only differences are numpy's
sin/cos/exp/arctan2 against the math module's and math.dist's extra accuracy (last bits). The telemetry is
rounded to float32 on the way (as on the wire), so a last-bit difference can flip one float32 rounding
(6e-8 relative); the bound used is the issue's own bound for such quantisation effects, 1e-6 relative, with an
absolute floor of 1e-9 for an IAE that is zero in exact arithmetic (psi on the square).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mission import compare as cmp
from mission.batch import Member, fly_batch, run_batch_task, train_centres_batch
from mission.experiments import load_configs, weight_growth
from mission.inprocess import fly, start_state, train_centres, with_turbulence
from mission.metrics import iae_per_axis
from offboard_ctrl.batch import ControllerBatch
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.mission_files import resolve_mission
from sitl_plant.batch import PlantBatch, WindBatch, telemetry_fields, unsupported_reason
from sitl_plant.plant import PlantSim
from sitl_plant.telemetry import fields_from_sensors
from vehicle_interface.actuators import ActuatorSetpoint

REL, ABS = 1e-6, 1e-9
KINDS = tuple(ControllerKind)


@pytest.fixture(scope="module")
def configs():
    return load_configs()


def close(a, b):
    return abs(a - b) <= max(REL * abs(b), ABS)


def short(name: str, seconds: float):
    """The packaged mission cut at `seconds` (the waypoint windows up to then; CI time)."""
    plan = resolve_mission(name)
    wps, t = [], 0.0
    for w in plan.waypoints:
        wps.append(replace(w, hold_s=min(w.hold_s, seconds - t)))
        t += wps[-1].hold_s
        if t >= seconds:
            break
    return replace(plan, waypoints=tuple(wps))


def test_wind_batch_is_the_scalar_wind_model_bit_for_bit(configs):
    plant_cfg = configs[0]
    light = replace(plant_cfg.wind, turbulence="light", mean_speed_m_s=2.0, mean_from_deg=30.0,
                    constant_force_ned_n=(0.1, -0.2, 0.05))
    sine = replace(plant_cfg.wind, turbulence="none", sine_force_amplitude_ned_n=(0.3, 0.0, 0.1),
                   sine_force_frequency_hz=0.5)
    cfgs, seeds = [light, light, sine], [3, 4, 5]
    wb = WindBatch(cfgs, seeds, 5.0, 1e-3, 1000, block=64)     # small blocks: the refill path runs
    sims = [PlantSim(replace(plant_cfg, wind=c), configs[1], start_state(resolve_mission("square")), s)
            for c, s in zip(cfgs, seeds)]
    for _ in range(300):
        want = np.array([s.wind.state.force_zup_n for s in sims]).T
        assert np.array_equal(wb.force_zup_n, want)
        wb.advance()
        for s in sims:
            s.wind.advance(s.state[3:6], s.dt_s, (s.time_us + s._dt_us) * 1e-6)
            s.time_us += s._dt_us
    assert np.abs(wb.force_zup_n).max() > 0.1             # the gusts are really there


def test_plant_batch_matches_plantsim_with_imu_noise(configs):
    plant_cfg, vehicle = configs[0], configs[1]
    cfg = replace(with_turbulence(plant_cfg, "moderate", "force"),
                  imu=replace(plant_cfg.imu, accel_noise_std_m_s2=0.05, gyro_noise_std_rad_s=0.01,
                              accel_bias_frd_m_s2=(0.02, 0.0, -0.01)))
    start = start_state(resolve_mission("hover"))
    seeds = [7, 8]
    wb = WindBatch([cfg.wind] * 2, seeds, start[2], 1e-3, 1000)
    pb = PlantBatch(cfg, vehicle, start, wb, [0, 1], imu_seeds=seeds)
    sims = [PlantSim(cfg, vehicle, start, s) for s in seeds]
    rng = np.random.default_rng(0)
    for _ in range(200):
        sb = pb.sensors()
        for j, s in enumerate(sims):
            fr = s.sensors()
            for got, want in zip(sb[1:], (fr.pos_zup_m, fr.vel_zup_m_s, fr.euler_rad, fr.omega_flu_rad_s,
                                          fr.specific_force_flu_m_s2)):
                np.testing.assert_allclose(got[:, j], want, rtol=1e-12, atol=1e-12)
        thrust = 0.4 + 0.05 * rng.standard_normal(2)
        torque = 0.02 * rng.standard_normal((3, 2))
        pb.apply_setpoint(ActuatorSetpoint(thrust, torque))
        for j, s in enumerate(sims):
            s.apply_setpoint(ActuatorSetpoint(float(thrust[j]), tuple(float(x) for x in torque[:, j])))
        pb.step_frame()
        for s in sims:
            s.step_frame()
    assert abs(pb.state[0, 0] - sims[0].state[0]) <= 1e-9 and abs(pb.state[0, 0] - start[0]) > 1e-4


def test_telemetry_fields_match_the_scalar_encoder(configs):
    plant_cfg, vehicle = with_turbulence(configs[0], "light", "force"), configs[1]
    start = start_state(resolve_mission("hover"))
    sim = PlantSim(plant_cfg, vehicle, start, 1)
    wb = WindBatch([plant_cfg.wind], [1], start[2], 1e-3, 1000)
    pb = PlantBatch(plant_cfg, vehicle, start, wb, [0])
    sim.apply_setpoint(ActuatorSetpoint(0.45, (0.1, -0.05, 0.02)))
    pb.apply_setpoint(ActuatorSetpoint(np.array([0.45]), np.array([[0.1], [-0.05], [0.02]])))
    for _ in range(50):
        sim.step_frame()
        pb.step_frame()
    f = fields_from_sensors(sim.sensors())
    want = [*f.pos_ned_m, *f.vel_ned_m_s, *f.q_wxyz, *f.omega_frd_rad_s, *f.specific_force_frd_m_s2]
    np.testing.assert_allclose(telemetry_fields(pb.sensors())[:, 0], want, rtol=1e-12, atol=1e-14)


@pytest.mark.e2e
@pytest.mark.parametrize("coupling", ["force", "matched"])
def test_batched_flights_equal_scalar_flights(configs, coupling):
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = configs
    plant_cfg = with_turbulence(plant_cfg, "light", coupling)
    plan = short("square", 7.0)
    seeds = [1, 2]
    centres = [train_centres(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, plan, s) for s in seeds]
    members = [Member(k, s, c if k == "SF-iDOBC" else None) for s, c in zip(seeds, centres) for k in KINDS]
    res = fly_batch(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, members, plan)
    for j, m in enumerate(members):
        f = fly(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, m.kind, plan, m.seed, centres=m.centres)
        want = iae_per_axis(f.log, plan)
        for axis in ("x", "y", "z", "psi"):
            assert close(res.iae[j][axis], want[axis]), (m, axis, res.iae[j][axis], want[axis])
        assert res.held[j] == f.held_steps and res.guarded[j] == f.guarded_steps
        if m.kind == "SF-iDOBC":
            for ch, v in f.monitor.items():
                wg = weight_growth(v)
                assert res.weights[j][ch]["growing"] == wg["growing"]
                for key in ("final", "max"):
                    assert res.weights[j][ch][key] == pytest.approx(wg[key], rel=REL, abs=ABS), (ch, key)
        else:
            assert res.weights[j] == {}
    # the controllers differ from each other, so the comparison above compares something
    zs = [res.iae[j]["z"] for j in range(3)]
    assert len(set(zs)) == 3 and res.weights[2]["z"]["final"] > 0.0


@pytest.mark.e2e
def test_batched_robust_laws_and_gaussian_activation_equal_scalar(configs):
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = configs
    plant_cfg = with_turbulence(plant_cfg, "moderate", "force")
    plan = short("hover", 3.0)
    finals = {}
    # parameters chosen so that each law acts within 3 s (leakage, a bound that is reached, a dead zone that
    # switches), not the defaults
    for law, activation, extra in (("sigma", "paper", {"sigma": 0.5}), ("emod", "paper", {"emod_gain": 1.0}),
                                   ("projection", "paper", {"theta_max": 0.05}),
                                   ("deadzone", "paper", {"deadzone_e": 0.002}), ("paper", "gaussian", {})):
        cfg = replace(ctrl_cfg, rbf=replace(ctrl_cfg.rbf, adaptation=law, activation=activation, **extra))
        c = train_centres(plant_cfg, vehicle, cfg, ctrl_vehicle, plan, 3)
        res = fly_batch(plant_cfg, vehicle, cfg, ctrl_vehicle, [Member("SF-iDOBC", 3, c)], plan)
        f = fly(plant_cfg, vehicle, cfg, ctrl_vehicle, "SF-iDOBC", plan, 3, centres=c)
        want = iae_per_axis(f.log, plan)
        for axis in want:
            assert close(res.iae[0][axis], want[axis]), (law, axis)
        assert res.weights[0]["z"]["final"] == pytest.approx(float(f.monitor["z"][-1]), rel=1e-6)
        finals[law] = res.weights[0]["z"]["final"]
    assert finals["projection"] <= 0.05 * (1 + 1e-12) and len(set(finals.values())) == len(finals)


@pytest.mark.e2e
def test_batched_training_gives_the_scalar_centres(configs):
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = configs
    plant_cfg = with_turbulence(plant_cfg, "light", "force")
    plan = short("hover", 8.0)
    got = train_centres_batch(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, plan, [5, 6])
    for seed, c in zip([5, 6], got):
        want = train_centres(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, plan, seed)
        for ch in want.centres:
            np.testing.assert_allclose(c.centres[ch], want.centres[ch], rtol=1e-6, atol=1e-12)
            np.testing.assert_allclose(c.widths[ch], want.widths[ch], rtol=1e-6, atol=1e-12)


def test_non_finite_telemetry_holds_that_member_for_good(configs):
    """A member with a non-finite frame gets the hover setpoint from then on (in-process, a non-finite state never
    recovers); the other members are untouched: they equal a batch without the bad member."""
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = configs
    start = start_state(resolve_mission("hover"))
    pb = PlantBatch(plant_cfg, vehicle, start, WindBatch([plant_cfg.wind], [1], start[2], 1e-3, 1000), [0])
    meas = np.repeat(telemetry_fields(pb.sensors()).astype(np.float32).astype(float), 2, axis=1)
    two = ControllerBatch(ctrl_cfg, ctrl_vehicle, ["SF-DOBC", "SF-DOBC"], frame_dt_s=0.002)
    one = ControllerBatch(ctrl_cfg, ctrl_vehicle, ["SF-DOBC"], frame_dt_s=0.002)
    hover = ctrl_vehicle.mass_kg * ctrl_vehicle.gravity_m_s2
    for k in range(4):
        m = meas.copy()
        m[0] += 0.01 * k
        if k == 1:
            m[0, 1] = math.nan                      # one bad frame for member 1, finite ones after it
        thrust, torque = two.step(m, (1.0, -1.0, 2.0, 0.0))
        t1, q1 = one.step(m[:, :1], (1.0, -1.0, 2.0, 0.0))
        assert thrust[0] == t1[0] and np.array_equal(torque[:, 0], q1[:, 0])
        if k >= 1:
            assert thrust[1] == hover and np.all(torque[:, 1] == 0.0)
        else:
            assert thrust[1] == thrust[0]
    assert two.held_steps.tolist() == [0, 3]
    with pytest.raises(ValueError, match="SF-iDOBC needs RBF centres"):
        ControllerBatch(ctrl_cfg, ctrl_vehicle, ["SF-iDOBC"], [None])


def test_engine_choice_and_its_errors(configs, tmp_path):
    plant_cfg, _, ctrl_cfg, _ = configs
    assert cmp.choose_engine("auto", plant_cfg, ctrl_cfg) == "batch"
    assert cmp.choose_engine("auto", plant_cfg, ctrl_cfg, log_dir=tmp_path) == "scalar"
    rigid = replace(plant_cfg, fidelity="rigid_body")
    assert unsupported_reason(rigid) and cmp.choose_engine("auto", rigid, ctrl_cfg) == "scalar"
    air = replace(plant_cfg, wind=replace(plant_cfg.wind, turbulence="light", advection="air_relative"))
    assert cmp.choose_engine("auto", air, ctrl_cfg) == "scalar"
    with pytest.raises(ValueError, match="engine batch cannot run this comparison: fidelity rigid_body"):
        cmp.choose_engine("batch", rigid, ctrl_cfg)
    with pytest.raises(ValueError, match="unknown engine"):
        cmp.choose_engine("fast", plant_cfg, ctrl_cfg)
    # auto: a batched pass costs about 10 scalar flights, so few seeds per worker go scalar
    assert cmp.choose_engine("auto", plant_cfg, ctrl_cfg, seeds_per_worker=4) == "scalar"
    assert cmp.choose_engine("batch", plant_cfg, ctrl_cfg, seeds_per_worker=4) == "batch"
    assert cmp.choose_engine("auto", plant_cfg, ctrl_cfg, seeds_per_worker=50) == "batch"
    assert cmp.batch_groups(100, 2) == 2 and cmp.batch_groups(10, 2) == 1 and cmp.batch_groups(3, 4) == 1


def test_batch_tasks_are_chunks_of_their_own(configs):
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = configs
    plan = short("hover", 1.0)
    jobs = cmp.build_jobs(plan, [1, 2, 3], KINDS, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, floor=False)
    task = cmp.build_batch_tasks(plan, [4, 5], KINDS, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle)[0]
    chunks = cmp.chunk_jobs(jobs[:2] + [task] + jobs[2:], 3)
    assert [len(c) for c in chunks] == [2, 1, 1] and chunks[1] == [task]


@pytest.mark.e2e
def test_batched_comparison_equals_scalar_comparison(configs):
    """The compare command's result with --engine batch equals --engine scalar (per seed, both analyses)."""
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = configs
    plant_cfg = with_turbulence(plant_cfg, "light", "force")
    plan = short("hover", 3.0)
    seeds = [1, 2, 3]
    out = {}
    for engine in ("batch", "scalar"):
        out[engine] = cmp.run_comparison(plan, seeds, KINDS, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle,
                                         executor="serial", jobs=2, engine=engine)
        assert out[engine]["engine"] == engine
    b, s = out["batch"], out["scalar"]
    assert b["seeds"] == s["seeds"] == seeds
    for c in KINDS:
        for axis in b["axes"]:
            for x, y in zip(b["iae"][c][axis]["per_seed"], s["iae"][c][axis]["per_seed"]):
                assert close(x, y), (c, axis, x, y)
    for axis in b["axes"]:
        assert close(b["no_wind_floor"][axis], s["no_wind_floor"][axis])
    assert b["held_steps"] == s["held_steps"] and b["guarded_steps"] == s["guarded_steps"]
    for c in b["reduction_pct"]:
        for axis in b["axes"]:
            for x, y in zip(b["reduction_pct"][c][axis]["per_seed"], s["reduction_pct"][c][axis]["per_seed"]):
                # r = 100 (b - c) / b of two IAEs each within REL: |dr| <= 100 * 2 REL * c / b, about 2e-4 here
                assert x == pytest.approx(y, abs=1e-3), (c, axis)
    for ch, w in s["weights"].items():
        assert b["weights"][ch]["growing_seeds"] == w["growing_seeds"]
        assert b["weights"][ch]["max"] == pytest.approx(w["max"], rel=REL, abs=ABS)
        assert b["weights"][ch]["final_mean"] == pytest.approx(w["final_mean"], rel=REL, abs=ABS)
    assert len(b["warnings"]) == len(s["warnings"])
    tasks = cmp.build_batch_tasks(plan, seeds, KINDS, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, groups=2)
    assert [t.seeds for t in tasks] == [(1, 3), (2,)] and [t.floor_seed for t in tasks] == [1, None]
    assert [r["seed"] for r in run_batch_task(tasks[1])] == [2]


@pytest.mark.e2e
def test_batch_task_progress_is_reported_as_it_flies(configs):
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = configs
    plan = short("hover", 2.5)
    tasks = cmp.build_batch_tasks(plan, [1, 2], KINDS, plant_cfg.with_wind("light"), vehicle, ctrl_cfg, ctrl_vehicle)
    seen = []
    results = cmp.run_chunk(tasks, reporter=seen.append)
    assert [r["seed"] for r in results] == [1, 2, 1] and [r["role"] for r in results] == ["seed", "seed", "floor"]
    # two passes of 1250 frames, a report every 500 frames and at each pass's end
    assert seen == pytest.approx([0.2, 0.4, 0.5, 0.7, 0.9, 1.0])
    import queue
    q = queue.Queue()
    cmp.QueueReporter(q, 3)(0.25)
    assert q.get_nowait() == (3, 0.25)
    calls = []
    cmp.run_jobs(tasks, None, progress=lambda d, t: calls.append((d, t)))
    assert calls[0] == (0, 3) and calls[-1] == (3, 3) and any(0 < d < 3 for d, _ in calls)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


def test_a_crashed_member_is_reported_as_the_scalar_flight_reports_it(configs):
    """Members pushed into the ground (30 N down) and over (12 N sideways) crash in the batch at the scalar
    flight's time with its reason; the IAE of the others is bit-identical to the batch without the pushes."""
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = configs
    plan = resolve_mission("hover")
    down = replace(plant_cfg.wind, constant_force_ned_n=(0.0, 0.0, 30.0))
    side = replace(plant_cfg.wind, constant_force_ned_n=(12.0, 0.0, 0.0))
    pushed = [Member("SF", 1), Member("SF", 2, wind=down), Member("SF-DOBC", 3), Member("SF-DOBC", 4, wind=side)]
    calm = [replace(m, wind=None) for m in pushed]
    res = fly_batch(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, pushed, plan, duration_s=1.0)
    ref = fly_batch(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, calm, plan, duration_s=1.0)
    assert ref.crash == [None] * 4 and res.crash[0] is None and res.crash[2] is None
    assert res.iae[0] == ref.iae[0] and res.iae[2] == ref.iae[2]
    for j, wind, what in ((1, down, "ground impact: crashed at t="), (3, side, "tilt ")):
        flight = fly(replace(plant_cfg, wind=wind), vehicle, ctrl_cfg, ctrl_vehicle, pushed[j].kind, plan,
                     pushed[j].seed, duration_s=1.0)
        assert flight.crash is not None and flight.crash[1].startswith(what)
        assert res.crash[j] == flight.crash
        assert res.frames[j] == len(flight.log["time_s"]) - 1 < 500
        assert res.held[j] == flight.held_steps and res.guarded[j] == flight.guarded_steps
        assert all(close(res.iae[j][a], v) for a, v in iae_per_axis(flight.log, plan).items())
    assert res.frames[0] == res.frames[2] == 500


def test_batch_and_scalar_comparisons_print_the_same_crash_warnings(configs):
    """compare --engine batch and --engine scalar on a crashing setup: the same crashed seeds, NaN IAE, the
    same CRASHED warnings (the training flights crash too: k-means on what they flew)."""
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = configs
    plant_cfg = replace(plant_cfg, wind=replace(plant_cfg.wind, constant_force_ned_n=(12.0, 0.0, 0.0)))
    plan = short("hover", 1.0)
    out = {engine: cmp.run_comparison(plan, [1, 2], KINDS, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle,
                                      executor="serial", jobs=1, engine=engine) for engine in ("batch", "scalar")}
    b, s = out["batch"], out["scalar"]
    crashes = [w for w in s["warnings"] if "CRASHED" in w]
    assert len(crashes) == 3 and all("CRASHED on 2 of 2 seeds (IAE NaN)" in w for w in crashes)
    assert b["warnings"] == s["warnings"] and b["status"] == s["status"] == "crashed"
    assert b["crashed"] == s["crashed"]
    assert all(math.isnan(v) for c in KINDS for v in b["iae"][c]["x"]["per_seed"])
    assert "WARNING: " + crashes[0] in cmp.format_text(b)
