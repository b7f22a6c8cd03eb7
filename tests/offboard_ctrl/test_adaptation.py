"""Robust RBF weight adaptation (rbf.adapt), the run-time monitor and the discrete-time stability of Eq. (36).

docs/adaptation.md derives the laws, the bounds asserted here and the critical step gain g_crit.
"""
import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from mission.experiments import extended, weight_growth
from mission.inprocess import fly, train_centres
from offboard_ctrl import rbf
from offboard_ctrl.config import ConfigError, default_path, load_controller_config
from offboard_ctrl.controllers import CHANNELS, FeedbackLinearizingController, RbfCentres
from vehicle_interface.mission_files import resolve_mission
from sitl_plant.config import load_plant_config
from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.vehicle import load_vehicle

PLANT = load_plant_config()
VEH = load_vehicle()
CTRL = load_controller_config()
CVEH = load_vehicle()
H = 0.002
K_X, Q_X = CTRL.gains.k_xyz, CTRL.rbf.q_diag_xyz
K_PSI, Q_PSI = CTRL.gains.k_psi, CTRL.rbf.q_diag_psi


def law_cfg(law, **params):
    return replace(CTRL, rbf=replace(CTRL.rbf, adaptation=law, **params))


# -- the laws on a synthetic error signal (open loop: e does not see Theta) ----------------------------------
def synthetic_run(law, param, c, steps=20000, seed=3, bias=0.15, deadzone_scale=1.0):
    """Drive rbf.adapt with a broadband e (AR(1) noise + a bias no weight vector can cancel, since e is not fed
    back): Theta's norm per step, sup ||S eP||, sup ||S|| and sup ||e||_P over the run."""
    rng = np.random.default_rng(seed)
    p = rbf.lyapunov_p(K_X, Q_X)
    pb = p[:, -1]
    centres = rng.normal(scale=0.3, size=(5, 4)).tolist()
    widths = [0.5] * 5
    noise = np.zeros(4)
    theta = [0.0] * 5
    norms, sup_sep, sup_s, sup_ep = [], 0.0, 0.0, 0.0
    for _ in range(steps):
        noise = 0.99 * noise + 0.1 * rng.normal(size=4)
        e = (bias + noise) * deadzone_scale
        s = rbf.activation(e.tolist(), centres, widths, "paper")
        ep = float(e @ pb)
        enorm = math.sqrt(float(e @ p @ e))
        theta = rbf.adapt(theta, s, ep, H, 1000.0, law, param, c, enorm)
        ns = math.sqrt(sum(x * x for x in s))
        sup_sep, sup_s, sup_ep = max(sup_sep, ns * abs(ep)), max(sup_s, ns), max(sup_ep, enorm)
        norms.append(math.sqrt(sum(t * t for t in theta)))
    return np.array(norms), sup_sep, sup_s, sup_ep


C_X = 2.0 / rbf.critical_step_gain(K_X, Q_X)   # the packaged step_normalization 2 on the x channel


def test_paper_law_drifts_on_a_biased_broadband_error():
    norms, *_ = synthetic_run("sigma", 0.0, 0.0)        # sigma = 0, c = 0: the paper's update, bit for bit
    assert norms[-1] > 100.0                             # grows without bound: linear in time
    assert norms[-1] > 1.5 * norms[len(norms) // 2]


def test_sigma_modification_bounded_by_sup_s_ep_over_sigma_and_unbounded_without_sigma():
    sigma = CTRL.rbf.sigma
    norms, sup_sep, _, _ = synthetic_run("sigma", sigma, C_X)
    bound = sup_sep / sigma                              # ||Theta_k|| <= max(||Theta_0||, sup ||S eP|| / sigma)
    assert norms.max() <= bound
    assert norms[-1] < 1.2 * norms[len(norms) // 2]      # settled, not growing
    grown, *_ = synthetic_run("sigma", 0.0, C_X)         # remove the leakage: it drifts again
    assert grown[-1] > 10 * bound and grown[-1] > 1.5 * grown[len(grown) // 2]


def test_e_modification_bounded_by_sup_s_over_gain_and_unbounded_without_it():
    nu = CTRL.rbf.emod_gain
    norms, _, sup_s, _ = synthetic_run("emod", nu, C_X)
    assert norms.max() <= sup_s / nu                     # ||Theta_k|| <= max(||Theta_0||, sup ||S|| / emod_gain)
    assert norms[-1] < 1.2 * norms[len(norms) // 2]
    grown, *_ = synthetic_run("emod", 0.0, C_X)
    assert grown[-1] > 10 * sup_s / nu and grown[-1] > 1.5 * grown[len(grown) // 2]


def test_projection_keeps_the_norm_at_most_theta_max_and_unbounded_at_infinity():
    tmax = CTRL.rbf.theta_max
    norms, *_ = synthetic_run("projection", tmax, C_X)
    assert norms.max() <= tmax * (1 + 1e-12) and norms.max() == pytest.approx(tmax)   # it reaches the boundary
    grown, *_ = synthetic_run("projection", math.inf, C_X)
    assert grown[-1] > 10 * tmax and grown[-1] > 1.5 * grown[len(grown) // 2]


def test_dead_zone_freezes_the_weights_while_the_error_is_inside_it():
    d0 = CTRL.rbf.deadzone_e
    # scale the same signal so that sup ||e||_P is just inside the dead zone
    _, _, _, sup_ep = synthetic_run("deadzone", math.inf, C_X, steps=20000)
    scale = 0.95 * d0 / sup_ep
    norms, _, _, sup_in = synthetic_run("deadzone", d0, C_X, deadzone_scale=scale)
    assert sup_in < d0 and norms.max() == 0.0
    grown, *_ = synthetic_run("deadzone", 0.0, C_X, deadzone_scale=scale)   # no dead zone: drift
    assert grown[-1] > 1.0 and grown[-1] > 1.5 * grown[len(grown) // 2]
    # outside the zone it adapts like the (normalised) gradient law
    out, *_ = synthetic_run("deadzone", 0.5 * d0, C_X, deadzone_scale=scale)
    assert out[-1] > 0.0


def test_unknown_law_in_adapt_is_an_error():
    with pytest.raises(ValueError, match="unknown adaptation law 'leaky'"):
        rbf.adapt([0.0], [1.0], 1.0, H, 1.0, "leaky", 0.0, 0.0)


# -- discrete-time stability of the explicit-Euler paper law ------------------------------------------------
@pytest.mark.e2e
def test_critical_step_gain_closed_form_matches_the_discrete_eigenvalues():
    for k, q, expect in ((K_PSI, Q_PSI, 2.0), (K_X, Q_X, 70.48)):
        closed = rbf.critical_step_gain(k, q)
        exact = rbf.discrete_critical_gain(k, q, H)
        assert closed == pytest.approx(expect, rel=1e-3)
        assert exact == pytest.approx(closed, rel=3e-3)
        assert rbf.spectral_radius(rbf.adaptive_loop_matrix(k, q, H, 0.999 * exact)) < 1.0
        assert rbf.spectral_radius(rbf.adaptive_loop_matrix(k, q, H, 1.001 * exact)) > 1.0
        # the stable set is the whole interval (0, g_crit): no re-stabilisation above it
        assert all(rbf.spectral_radius(rbf.adaptive_loop_matrix(k, q, H, g)) > 1.0
                   for g in np.linspace(1.01 * exact, 10 * exact, 50))
    # in units of ||S||^2 at the paper's lambda = 1000, dt = 2 ms: yaw goes unstable at ||S||^2 = 1.0 (of at
    # most 5 with 5 neurons), x/y/z only at ||S||^2 = 35 (impossible: ||S||^2 <= 5)
    assert rbf.discrete_critical_gain(K_PSI, Q_PSI, H) / (H * 1000.0) == pytest.approx(1.0, abs=0.005)
    assert rbf.discrete_critical_gain(K_X, Q_X, H) / (H * 1000.0) > 5.0


def _chain_zoh(n, h):
    from scipy.linalg import expm
    a, b = rbf.chain_matrices(n)
    big = np.zeros((n + 1, n + 1))
    big[:n, :n], big[:n, n:] = a, b
    ex = expm(big * h)
    return ex[:n, :n], ex[:n, n]


def simulate_linearised_loop(ch, g, steps, law="paper", c_scale=None):
    """Fly the controller's own _channel_step against the ideal ZOH chain q^(n) = v (no disturbance), S frozen
    at ||S||^2 = 5 (five neurons at e's origin with huge widths), lambda chosen so h lambda ||S||^2 = g.
    Returns the norm of [e; Theta] at every step."""
    n = 2 if ch == "psi" else 4
    lam = g / (H * 5.0)
    cen = RbfCentres({c: [[0.0] * (2 if c == "psi" else 4)] * 5 for c in CHANNELS},
                     {c: [1e9] * 5 for c in CHANNELS})
    cfg = replace(CTRL, rbf=replace(CTRL.rbf, adaptation=law, lambda_psi=lam, lambda_xyz=lam, sigma=0.0))
    if c_scale is not None:
        cfg = replace(cfg, rbf=replace(cfg.rbf, step_normalization=c_scale))
    ctrl = FeedbackLinearizingController(cfg, CVEH, "SF-iDOBC", cen)
    w = [1e-3] + [0.0] * (n - 1)
    ctrl.channels = {ch: ctrl._new_channel(ch, w, 0.0)}
    ctrl.channels[ch].w_m = [0.0] * n          # e(0) = w(0): a perturbation of the reference model
    phi, gam = _chain_zoh(n, H)
    out = np.empty(steps)
    for i in range(steps):
        v = ctrl._channel_step(ch, w, 0.0, H)
        w = list(phi @ w + gam * v)
        c = ctrl.channels[ch]
        out[i] = math.sqrt(sum(x * x for x in c.e) + sum(t * t for t in c.theta))
    return out


@pytest.mark.e2e
@pytest.mark.parametrize("ch, k, q, steps", [("psi", K_PSI, Q_PSI, 100_000), ("x", K_X, Q_X, 20_000)])
def test_direct_simulation_grows_just_above_and_decays_just_below_the_critical_gain(ch, k, q, steps):
    g_crit = rbf.discrete_critical_gain(k, q, H)
    win = steps // 20
    above = simulate_linearised_loop(ch, 1.05 * g_crit, steps)
    below = simulate_linearised_loop(ch, 0.95 * g_crit, steps)
    # rho - 1 = +-5e-5 (psi) and +-3e-4 (x) per step at +-5 %: e^(+-5) and e^(+-6) over the run
    assert above[-win:].max() > 20.0 * above[win:2 * win].max()
    assert below[-win:].max() < below[win:2 * win].max() / 20.0


def test_normalised_step_of_the_robust_laws_is_stable_where_the_paper_step_is_not():
    # yaw at the paper's lambda = 1000 with ||S||^2 = 5: g = 10 = 5 g_crit
    g = H * 1000.0 * 5.0
    paper = simulate_linearised_loop("psi", g, 5000)
    robust = simulate_linearised_loop("psi", g, 20000, law="sigma", c_scale=CTRL.rbf.step_normalization)
    assert paper[-1] > 1e3 * paper[0]          # rho = 1.004 per step
    assert robust[-1] < 0.1 * robust[0]
    # the normalised gain g / (1 + kappa g / g_crit) never reaches g_crit / kappa
    gc = rbf.critical_step_gain(K_PSI, Q_PSI)
    g_eff = g / (1.0 + CTRL.rbf.step_normalization * g / gc)
    assert g_eff < gc / CTRL.rbf.step_normalization
    assert rbf.spectral_radius(rbf.adaptive_loop_matrix(K_PSI, Q_PSI, H, g_eff)) < 1.0


# -- closed loop: each law's limit is the paper law; bounded weights under broadband wind -------------------
@pytest.fixture(scope="module")
def light():
    cfg = PLANT.with_wind("light")
    plan = resolve_mission("hover")
    return cfg, plan, train_centres(cfg, VEH, CTRL, CVEH, plan, 1)


def _same_flight(a, b):
    return all(np.array_equal(a.log[k], b.log[k]) for k in a.log) and \
        all(np.array_equal(a.monitor[ch], b.monitor[ch]) for ch in CHANNELS)


@pytest.mark.e2e
@pytest.mark.parametrize("law, limit", [("sigma", 0.0), ("emod", 0.0), ("projection", math.inf), ("deadzone", 0.0)])
def test_each_law_in_its_limit_is_the_paper_law_bit_for_bit(light, law, limit):
    cfg, plan, cen = light
    paper = fly(cfg, VEH, CTRL, CVEH, "SF-iDOBC", plan, 1, centres=cen, duration_s=4.0)
    param = CTRL.rbf.LAW_PARAMETER[law]
    lim = fly(cfg, VEH, law_cfg(law, **{param: limit, "step_normalization": 0.0}), CVEH, "SF-iDOBC", plan, 1,
              centres=cen, duration_s=4.0)
    assert _same_flight(paper, lim)
    # ... and the robust path is really taken: its packaged parameters change the flight
    robust = fly(cfg, VEH, law_cfg(law), CVEH, "SF-iDOBC", plan, 1, centres=cen, duration_s=4.0)
    assert not _same_flight(paper, robust)


@pytest.fixture(scope="module")
def moderate():
    cfg = PLANT.with_wind("moderate")          # force coupling (the packaged default), Dryden moderate
    plan = extended(resolve_mission("hover"), 60.0)
    cen = train_centres(cfg, VEH, CTRL, CVEH, plan, 1)
    flights = {law: fly(cfg, VEH, law_cfg(law), CVEH, "SF-iDOBC", plan, 1, centres=cen, record_errors=True)
               for law in ("paper", "sigma", "emod", "projection")}
    return cen, flights


def _sups(cen, flight, ch):
    """sup ||S eP|| and sup ||S|| over a flight's recorded e (the quantities the bounds are stated in)."""
    pb = rbf.lyapunov_p(K_X, Q_X)[:, -1]
    e = flight.errors[ch]
    s = np.array([rbf.activation(list(x), cen.centres[ch], cen.widths[ch], "paper") for x in e[::5]])
    ns = np.linalg.norm(s, axis=1)
    return float((ns * np.abs(e[::5] @ pb)).max()), float(ns.max())


def _settled(norm):
    """Mean ||Theta|| over the last sixth of the flight within 25 % of the mean over the second sixth. (The
    end-vs-mid-sample test of weight_growth flags a bounded but fluctuating norm about half the time.)"""
    n = len(norm) // 6
    return norm[-n:].mean() < 1.25 * norm[n:2 * n].mean()


@pytest.mark.e2e
def test_broadband_wind_paper_weights_grow_robust_weights_stay_below_their_bounds(moderate):
    cen, f = moderate
    for ch in ("x", "y", "z"):
        w = weight_growth(f["paper"].monitor[ch])
        assert w["final"] > 100.0, (ch, w)
        sup_sep, sup_s = _sups(cen, f["sigma"], ch)
        sig = f["sigma"].monitor[ch]
        # the sample of e every 5th step underestimates the sup a little: 10 % margin on the bound
        assert sig.max() <= 1.1 * sup_sep / CTRL.rbf.sigma, ch
        assert _settled(sig) and sig.max() < 0.1 * w["final"], ch
        assert not _settled(f["paper"].monitor[ch]), ch
        em = f["emod"].monitor[ch]
        assert em.max() <= 1.1 * _sups(cen, f["emod"], ch)[1] / CTRL.rbf.emod_gain, ch
        assert _settled(em) and em.max() < 0.1 * w["final"], ch
        assert f["projection"].monitor[ch].max() <= CTRL.rbf.theta_max * (1 + 1e-12), ch


# -- run-time monitor ---------------------------------------------------------------------------------------
def test_monitor_reports_lyapunov_function_with_theta_star_zero(light):
    cfg, plan, cen = light
    f = fly(cfg, VEH, CTRL, CVEH, "SF-iDOBC", plan, 1, centres=cen, duration_s=3.0, record_lyapunov=True)
    ctrl = FeedbackLinearizingController(CTRL, CVEH, "SF-iDOBC", cen)
    from mission.inprocess import start_state, wire_measurement
    from offboard_ctrl.actuators import normalized_controls
    from offboard_ctrl.controllers import Reference
    from sitl_plant.plant import PlantSim
    from sitl_plant.telemetry import fields_from_sensors
    plant = PlantSim(cfg, VEH, start_state(plan), 1)
    for _ in range(int(3.0 * cfg.frame_rate_hz)):
        sp = ctrl.step(wire_measurement(fields_from_sensors(plant.sensors())), Reference(*plan.reference_at(0)))
        c = normalized_controls(sp.thrust_n, sp.torque_nm, CVEH)
        plant.apply_setpoint(ActuatorSetpoint.from_controls(c))
        plant.step_frame()
    mon = ctrl.monitor()
    for ch in CHANNELS:
        c = ctrl.channels[ch]
        k, q = (K_PSI, Q_PSI) if ch == "psi" else (K_X, Q_X)
        e = np.array(c.e)
        v_e = 0.5 * e @ rbf.lyapunov_p(k, q) @ e
        th = np.array(c.theta)
        assert mon[ch]["v_e"] == pytest.approx(v_e, rel=1e-12, abs=1e-300)
        assert mon[ch]["theta_norm"] == pytest.approx(np.linalg.norm(th), rel=1e-12)
        assert mon[ch]["v"] == pytest.approx(v_e + th @ th / 2000.0, rel=1e-12)
        assert mon[ch]["d_hat"] == c.d_hat and mon[ch]["v_nn"] == c.v_nn
        assert f.lyapunov[ch].shape == (int(3.0 * cfg.frame_rate_hz),)
    # Flight.lyapunov is recorded from the same monitor; the weights dominate V once they drift
    assert f.lyapunov["x"][-1] >= f.monitor["x"][-1] ** 2 / 2000.0
    assert f.lyapunov["x"][-1] > 2 * f.lyapunov["x"][500]


# -- configuration ------------------------------------------------------------------------------------------
def _ctrl_yaml(tmp_path, mutate):
    data = yaml.safe_load(default_path("controller.yaml").read_text())
    mutate(data["rbf"])
    p = tmp_path / "ctrl.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_default_stays_the_paper_law_with_robust_parameters_shipped():
    assert CTRL.rbf.adaptation == "paper"
    assert (CTRL.rbf.sigma, CTRL.rbf.emod_gain, CTRL.rbf.theta_max, CTRL.rbf.deadzone_e,
            CTRL.rbf.step_normalization) == (0.01, 0.2, 10.0, 0.5, 2.0)


def test_unknown_law_is_a_config_error_naming_key_and_file(tmp_path):
    p = _ctrl_yaml(tmp_path, lambda r: r.update(adaptation="leaky"))
    with pytest.raises(ConfigError, match=r"ctrl\.yaml: rbf\.adaptation: 'leaky' is not one of paper, sigma, emod, "
                                          r"projection, deadzone"):
        load_controller_config(p)


@pytest.mark.parametrize("law, key", [("sigma", "sigma"), ("emod", "emod_gain"), ("projection", "theta_max"),
                                      ("deadzone", "deadzone_e"), ("sigma", "step_normalization")])
def test_missing_parameter_of_the_chosen_law_is_a_clear_error(tmp_path, law, key):
    def mutate(r):
        r["adaptation"] = law
        del r[key]
    with pytest.raises(ConfigError, match=rf"ctrl\.yaml: rbf\.adaptation '{law}' needs the parameter 'rbf\.{key}'"):
        load_controller_config(_ctrl_yaml(tmp_path, mutate))


def test_parameters_of_other_laws_may_be_absent_and_bad_values_are_errors(tmp_path):
    def only_sigma(r):
        r["adaptation"] = "sigma"
        for key in ("emod_gain", "theta_max", "deadzone_e"):
            del r[key]
    assert load_controller_config(_ctrl_yaml(tmp_path, only_sigma)).rbf.law_parameter() == 0.01
    with pytest.raises(ConfigError, match=r"ctrl\.yaml: rbf\.sigma: must be >= 0"):
        load_controller_config(_ctrl_yaml(tmp_path, lambda r: r.update(sigma=-0.1)))
    with pytest.raises(ConfigError, match=r"ctrl\.yaml: rbf\.theta_max: must be > 0"):
        load_controller_config(_ctrl_yaml(tmp_path, lambda r: r.update(theta_max=0.0)))
