"""SF, SF-DOBC and SF-iDOBC in-process on the paper's plant: the numbers theory predicts."""
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import trapezoid
from scipy.linalg import expm

from mission.inprocess import fly, train_centres
from mission.metrics import iae_per_axis
from offboard_ctrl import rbf
from offboard_ctrl.config import load_controller_config
from offboard_ctrl.controllers import CHANNELS, FeedbackLinearizingController, RbfCentres
from vehicle_interface.mission_files import resolve_mission
from sitl_plant.config import load_plant_config
from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.vehicle import load_vehicle

PLANT = load_plant_config()
VEH = load_vehicle()
CTRL = load_controller_config()
CVEH = load_vehicle()
K = np.array(CTRL.gains.k_xyz)


def _flight(kind, mission="square", cfg=PLANT, seed=1, centres=None, duration_s=None):
    plan = resolve_mission(mission)
    return fly(cfg, VEH, CTRL, CVEH, kind, plan, seed, centres=centres, duration_s=duration_s), plan


def chain_iae(start, steps, k, g, dt, duration):
    """IAE of one axis for the ideal linearized chain q^(n) = -K w + G R under ZOH at dt (exact discretisation)."""
    n = len(k)
    a = np.diag(np.ones(n - 1), 1)
    big = np.zeros((n + 1, n + 1))
    big[:n, :n], big[n - 1, n] = a, 1.0
    e = expm(big * dt)
    ad, bd = e[:n, :n], e[:n, n]
    w = np.zeros(n)
    w[0] = start
    total = 0.0
    for i in range(int(round(duration / dt))):
        t = i * dt
        r = [v for (ts, v) in steps if ts <= t + 1e-9][-1]
        wn = ad @ w + bd * (g * r - np.dot(k, w))
        total += dt * 0.5 * (abs(r - w[0]) + abs(r - wn[0]))
        w = wn
    return total


def continuous_chain_iae(start, steps, duration):
    """IAE of (s + 2)^4 step responses, superposed, integrated finely: the continuous-time value."""
    t = np.linspace(0.0, duration, 3_100_001)
    err = np.zeros_like(t)
    prev = start
    for ts, v in steps:
        tau = np.clip(t - ts, 0.0, None)
        unit_err = np.exp(-2 * tau) * (1 + 2 * tau + 2 * tau ** 2 + 4 * tau ** 3 / 3)
        err += np.where(t >= ts, (v - prev) * unit_err, 0.0)
        prev = v
    return float(trapezoid(np.abs(err), t))


X_STEPS = [(0.0, 0.0), (5.0, -3.0), (21.0, 0.0)]
Y_STEPS = [(0.0, 0.0), (13.0, -3.0), (29.0, 0.0)]


@pytest.fixture(scope="module")
def no_wind_square():
    cen = train_centres(PLANT, VEH, CTRL, CVEH, resolve_mission("square"), 1)
    return {k: iae_per_axis(_flight(k, centres=cen if k == "SF-iDOBC" else None)[0].log,
                            resolve_mission("square"), include_psi=False) for k in ("SF", "SF-DOBC", "SF-iDOBC")}


@pytest.mark.e2e
def test_no_wind_all_controllers_identical_and_equal_to_the_linear_chain(no_wind_square):
    dt = 1.0 / PLANT.frame_rate_hz
    x_pred = chain_iae(-1.0, X_STEPS, K, 16.0, dt, 31.0)
    y_pred = chain_iae(-1.0, Y_STEPS, K, 16.0, dt, 31.0)
    for kind, iae in no_wind_square.items():
        assert iae["x"] == pytest.approx(x_pred, abs=1e-4), kind
        assert iae["y"] == pytest.approx(y_pred, abs=1e-4), kind
        # z ~ 0: SF, SF-DOBC ~2e-4 (float32 telemetry); SF-iDOBC ~1e-3, its weights adapting on that noise
        assert iae["z"] < 0.005, kind
    a, b, c = (no_wind_square[k]["x"] for k in ("SF", "SF-DOBC", "SF-iDOBC"))
    assert abs(a - b) < 1e-4 and abs(a - c) < 1e-4


@pytest.mark.e2e
def test_no_wind_square_approaches_the_continuous_time_value_as_the_step_shrinks():
    # 13.986 / 12.827 are the continuous-time values; a 500 Hz ZOH loop is 0.0066 below them (README).
    x_ct = continuous_chain_iae(-1.0, X_STEPS, 31.0)
    y_ct = continuous_chain_iae(-1.0, Y_STEPS, 31.0)
    assert x_ct == pytest.approx(13.986, abs=0.001) and y_ct == pytest.approx(12.827, abs=0.001)
    fast = replace(PLANT, physics_rate_hz=2000.0, frame_rate_hz=2000.0)
    iae = iae_per_axis(_flight("SF", cfg=fast)[0].log, resolve_mission("square"))
    assert iae["x"] == pytest.approx(13.986, abs=0.005)
    assert iae["y"] == pytest.approx(12.827, abs=0.005)


def test_no_wind_hover_psi_is_pi_over_2():
    f, plan = _flight("SF-DOBC", "hover")
    iae = iae_per_axis(f.log, plan)
    assert iae["psi"] == pytest.approx(math.pi / 2, abs=0.001)
    pred = chain_iae(math.pi / 4, [(0.0, 0.0)], np.array(CTRL.gains.k_psi), 1.0, 1.0 / PLANT.frame_rate_hz, 31.0)
    assert iae["psi"] == pytest.approx(pred, abs=1e-6)
    assert iae["x"] < 1e-6 and iae["y"] < 1e-6 and iae["z"] < 1e-4


def _const(coupling, force_ned=(0.3, 0.0, 0.0)):
    return replace(PLANT, coupling=coupling, wind=replace(PLANT.wind, constant_force_ned_n=force_ned))


@pytest.mark.e2e
def test_matched_constant_force_sf_keeps_d_over_16_and_dobc_removes_it():
    cfg = _const("matched")
    d = 0.3 / VEH.mass_kg
    sf, _ = _flight("SF", "hover", cfg)
    dobc, _ = _flight("SF-DOBC", "hover", cfg)
    assert sf.log["pos_n_m"][-1] - 1.0 == pytest.approx(d / 16.0, rel=0.01)
    assert abs(dobc.log["pos_n_m"][-1] - 1.0) < 1e-5


def test_force_coupling_constant_force_no_steady_error_with_dobc():
    dobc, _ = _flight("SF-DOBC", "hover", _const("force", (0.3, -0.2, 0.1)))
    assert abs(dobc.log["pos_n_m"][-1] - 1.0) < 1e-5
    assert abs(dobc.log["pos_e_m"][-1] - 1.0) < 1e-5
    assert abs(dobc.log["pos_d_m"][-1] + 2.0) < 1e-5


def test_observer_converges_to_a_constant_matched_disturbance():
    cfg = _const("matched", (0.3, 0.0, 0.0))
    plan = resolve_mission("hover")
    from mission.inprocess import start_state, wire_measurement
    from offboard_ctrl.actuators import normalized_controls
    from offboard_ctrl.controllers import Reference
    from sitl_plant.plant import PlantSim
    from sitl_plant.telemetry import fields_from_sensors
    plant = PlantSim(cfg, VEH, start_state(plan), 1)
    ctrl = FeedbackLinearizingController(CTRL, CVEH, "SF-DOBC", None, cfg.frame_rate_hz)
    for _ in range(int(5 * cfg.frame_rate_hz)):
        sp = ctrl.step(wire_measurement(fields_from_sensors(plant.sensors())), Reference(*plan.reference_at(0)))
        c = normalized_controls(sp.thrust_n, sp.torque_nm, CVEH)
        plant.apply_setpoint(ActuatorSetpoint.from_controls(c))
        plant.step_frame()
    assert ctrl.channels["x"].d_hat == pytest.approx(0.3 / VEH.mass_kg, rel=0.01)
    assert abs(ctrl.channels["y"].d_hat) < 1e-3


@pytest.mark.e2e
@pytest.mark.parametrize("coupling, factor", [("matched", 4.0), ("force", 3.0)])
def test_sinusoidal_disturbance_dobc_cuts_sf_iae_several_fold(coupling, factor):
    # at 0.2 Hz the observer's error transfer |jw/(jw + L_d)| is 0.12: an 8x cut in steady state. The onset
    # at t = 0 is a jerk step the observer cannot anticipate, so the IAE is taken after 10 s.
    cfg = replace(PLANT, coupling=coupling, wind=replace(PLANT.wind, sine_force_amplitude_ned_n=(0.3, 0.3, 0.0),
                                                         sine_force_frequency_hz=0.2))
    sf, plan = _flight("SF", "hover", cfg)
    dobc, _ = _flight("SF-DOBC", "hover", cfg)
    a, b = iae_per_axis(sf.log, plan, from_s=10.0), iae_per_axis(dobc.log, plan, from_s=10.0)
    assert a["x"] > factor * b["x"] and a["y"] > factor * b["y"]


@pytest.mark.e2e
def test_dryden_force_coupling_dobc_is_not_sf():
    cfg = PLANT.with_wind("light")
    sf, plan = _flight("SF", "hover", cfg)
    dobc, _ = _flight("SF-DOBC", "hover", cfg)
    np.testing.assert_array_equal(sf.log["wind_force_n_n"], dobc.log["wind_force_n_n"])   # same wind
    a, b = iae_per_axis(sf.log, plan), iae_per_axis(dobc.log, plan)
    assert b["z"] < 0.9 * a["z"]           # the observer sees the wind through the accelerometer jerk row
    assert sum(abs(a[k] - b[k]) for k in "xyz") > 0.05


@pytest.mark.e2e
def test_reference_model_error_stays_zero_without_wind():
    # the ZOH-discretised reference model (27), started at w(0), tracks the flown square exactly
    plan = resolve_mission("square")
    f = fly(PLANT, VEH, CTRL, CVEH, "SF", plan, 1, record_errors=True)
    g = fly(PLANT.with_wind("light"), VEH, CTRL, CVEH, "SF", plan, 1, record_errors=True)
    for ch in ("x", "y", "z"):
        # float32 telemetry leaves ~1e-4..2e-3 of quantisation noise in the jerk row; light wind ~1e-1 or more
        assert np.abs(f.errors[ch][:, 0]).max() < 1e-4, ch
        assert np.all(np.abs(f.errors[ch]).max(axis=0) < 0.01 * np.abs(g.errors[ch]).max(axis=0)), ch


def test_lyapunov_p_solves_eq_30():
    for k, q in ((CTRL.gains.k_xyz, CTRL.rbf.q_diag_xyz), (CTRL.gains.k_psi, CTRL.rbf.q_diag_psi)):
        p = rbf.lyapunov_p(k, q)
        a, b = rbf.chain_matrices(len(k))
        acl = a - b @ np.array(k).reshape(1, -1)
        np.testing.assert_allclose(acl.T @ p + p @ acl, -np.diag(q), atol=1e-10)
        assert np.all(np.linalg.eigvalsh(p) > 0)


def test_rbf_activation_as_printed_and_gaussian():
    s = rbf.activation([1.0, 0.0], [[0.0, 0.0], [1.0, 0.0]], [2.0, 1.0], "paper")
    assert s == pytest.approx([math.exp(-0.5), 1.0])
    s = rbf.activation([1.0, 0.0], [[0.0, 0.0]], [2.0], "gaussian")
    assert s == pytest.approx([math.exp(-1.0 / 8.0)])


def test_kmeans_steps_3_to_6():
    rng = np.random.default_rng(0)
    data = np.vstack([c + rng.normal(scale=0.3, size=(100, 4)) for c in rng.normal(scale=3, size=(6, 4))])
    for seed in range(5):
        c, w = rbf.kmeans_centres(data, 5, np.random.default_rng(seed), 1e-6)
        labels = np.argmin(np.linalg.norm(data[:, None, :] - c[None], axis=2), axis=1)
        for i in range(5):          # Step 5's fixed point: every centre is the mean of its members ...
            members = data[labels == i]
            np.testing.assert_allclose(c[i], members.mean(axis=0), atol=1e-12)
            # ... and Step 6: the width is the mean member distance
            assert w[i] == pytest.approx(np.linalg.norm(members - c[i], axis=1).mean(), rel=1e-12)
        c2, _ = rbf.kmeans_centres(data, 5, np.random.default_rng(seed), 1e-6)
        np.testing.assert_array_equal(c, c2)    # seeded: deterministic


def test_kmeans_width_floor_for_degenerate_data():
    c, w = rbf.kmeans_centres(np.zeros((50, 2)), 5, np.random.default_rng(0), 1e-6)
    assert np.all(w == 1e-6) and np.all(np.isfinite(c))


def test_centres_yaml_round_trip_and_validation():
    cen = RbfCentres({ch: [[0.1] * (2 if ch == "psi" else 4)] * 5 for ch in CHANNELS},
                     {ch: [0.5] * 5 for ch in CHANNELS})
    back = RbfCentres.from_dict(cen.to_dict())
    assert back.centres == cen.centres and back.widths == cen.widths
    bad = cen.to_dict()
    bad["x"]["widths"] = [0.5] * 4
    with pytest.raises(ValueError, match="'x'"):
        RbfCentres.from_dict(bad)


def test_idobc_without_centres_is_a_clear_error():
    with pytest.raises(ValueError, match="centres"):
        FeedbackLinearizingController(CTRL, CVEH, "SF-iDOBC", None)


def test_non_finite_measurement_holds_hover():
    from offboard_ctrl.measurement import Measurement
    c = FeedbackLinearizingController(CTRL, CVEH, "SF")
    sp = c.step(Measurement(0, (math.nan, 0, 0), (0, 0, 0), (1, 0, 0, 0), (0, 0, 0), (0, 0, -9.81)),
                None)
    assert sp.held and sp.thrust_n == pytest.approx(CVEH.mass_kg * CVEH.gravity_m_s2)


@pytest.mark.e2e
def test_every_controller_meets_the_same_gusts_unless_advection_is_air_relative():
    plan = resolve_mission("square")
    gust = ("gust_u_m_s", "gust_v_m_s", "gust_w_m_s")
    for advection, same in (("mean_wind", True), ("air_relative", False)):
        cfg = replace(PLANT.with_wind("light"), wind=replace(PLANT.with_wind("light").wind, advection=advection))
        a = fly(cfg, VEH, CTRL, CVEH, "SF", plan, 4).log
        b = fly(cfg, VEH, CTRL, CVEH, "SF-DOBC", plan, 4).log
        assert all(np.array_equal(a[g], b[g]) for g in gust) is same, advection


def test_unrolled_reference_model_equals_the_matrix_exponential():
    cen = RbfCentres({ch: [[0.0] * (2 if ch == "psi" else 4)] for ch in CHANNELS}, {ch: [1.0] for ch in CHANNELS})
    c = FeedbackLinearizingController(CTRL, CVEH, "SF-iDOBC", cen)
    rng = np.random.default_rng(5)
    for n, k in ((4, list(CTRL.gains.k_xyz)), (2, list(CTRL.gains.k_psi))):
        for dt in (0.002, 0.01, 0.0371):
            st = c._new_channel("psi" if n == 2 else "x", list(rng.normal(size=n)), 0.7)
            ad, bd = c._zoh(n, dt)
            vo = st.g * st.last_ref - np.dot(k, st.w_m)
            want = np.array(ad) @ np.array(st.w_m) + np.array(bd) * vo
            np.testing.assert_allclose(c._reference_model_step(st, dt), want, rtol=1e-13, atol=1e-15)


def test_setpoints_are_clipped_once_by_the_plant_which_flags_it():
    """The controller sends the normalised setpoint unclipped (the scalar and the batched path alike) and
    refuses a NaN; the plant clips it and `saturated` sees the controller's excess."""
    from offboard_ctrl.actuators import normalized_controls
    from offboard_ctrl.batch import normalized_controls as batch_controls
    from sitl_plant.dynamics import hover_state
    from sitl_plant.plant import PlantSim
    lim = CVEH.max_torque_nm
    thrust, torque = 1.5 * CVEH.max_thrust_n, (2.0 * lim.roll, 0.5 * lim.pitch, -0.25 * lim.yaw)
    c = normalized_controls(thrust, torque, CVEH)
    assert c == pytest.approx((2.0, -0.5, 0.25, 1.5, 0.0, 0.0, 0.0, 0.0), abs=1e-15)
    np.testing.assert_array_equal(batch_controls(np.array([thrust, 0.5]), np.array([[t, 0.0] for t in torque]),
                                                 CVEH)[:, 0], c[:4])
    with pytest.raises(ValueError):
        normalized_controls(float("nan"), torque, CVEH)
    plant = PlantSim(PLANT, VEH, hover_state((0.0, 0.0, 2.0)), 1)
    plant.apply_setpoint(ActuatorSetpoint.from_controls(c))
    assert plant.saturated
    assert plant.u_applied == pytest.approx((VEH.max_thrust_n, VEH.max_torque_nm.roll, 0.5 * VEH.max_torque_nm.pitch,
                                             -0.25 * VEH.max_torque_nm.yaw), abs=1e-12)
    plant.apply_setpoint(ActuatorSetpoint.from_controls(normalized_controls(0.5 * thrust, (0.0, 0.0, 0.0), CVEH)))
    assert not plant.saturated
