"""Tests for sitl_plant.wind (Dryden turbulence, MIL-F-8785C, distance-domain).

The statistical tests use one seeded, module-scoped batch simulation per step
size. Each tolerance is 5 standard deviations of the estimator; the standard
deviation is derived in closed form from the sample size and the analytic
correlation, and the comment next to each test gives the formula. With fixed
seeds the tests are deterministic. A correct implementation drifts outside
5 sigma with probability < 1e-6 per check.

Scaled-down lengths: the discrete filter depends only on D = ds / L (ds = V dt).
The statistical tests therefore use short scale lengths (0.25 to 0.5 m) at the
specified V = 5 m/s and dt = 0.001 / 0.01 s. That gives D = 0.01 to 0.2 and
tens of correlation lengths per 4 s record, which is cheap. The realistic
MIL-F-8785C values are checked exactly and deterministically in
test_transition_matches_continuous_filter.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal

from sitl_plant.wind import (
    FOOT_M,
    KNOT_M_S,
    W20_PRESETS_KT,
    DrydenNoiseStream,
    DrydenParams,
    dryden_autocorrelation,
    dryden_gust,
    dryden_initial_state,
    dryden_psd_one_sided,
    dryden_step,
    mil_f_8785c_low_altitude,
)

# Distinct sigma and L for u, v and w, so that swapped components are caught.
P = DrydenParams(
    sigma_u_m_s=1.5, sigma_v_m_s=1.2, sigma_w_m_s=0.8, length_u_m=0.5, length_v_m=0.4, length_w_m=0.25
)
SIGMA = np.array([P.sigma_u_m_s, P.sigma_v_m_s, P.sigma_w_m_s])
LENGTH = np.array([P.length_u_m, P.length_v_m, P.length_w_m])
V = 5.0  # m/s air-relative
DTS = (0.001, 0.01)
N_REAL = 2048  # independent realisations (batch)
T_REC = 4.096  # s per realisation = 20.5 m = 41 L_u = 82 L_w
NSIG = 5.0


def _rho(comp: int, xi):
    """Normalised autocorrelation, written out here independently of the module."""
    x = np.abs(np.asarray(xi, dtype=float)) / LENGTH[comp]
    if comp == 0:
        return np.exp(-x)
    return np.exp(-x) * (1.0 - 0.5 * x)


def _simulate(dt: float, seed: int, ds_as_array: bool) -> list[np.ndarray]:
    """Gust series, one (n_samples, N_REAL) float32 array per component.

    Sample 0 is the stationary initial state. The dt=0.01 run passes distance
    as an array, so it goes through the vectorised coefficient path; the
    dt=0.001 run passes a float, so it goes through the math/cached path.
    """
    n = int(round(T_REC / dt))
    rng = np.random.default_rng(seed)
    state = dryden_initial_state(P, rng, batch=N_REAL)
    noise = DrydenNoiseStream(rng, batch=N_REAL)
    ds = np.full(N_REAL, V * dt) if ds_as_array else V * dt
    out = [np.empty((n, N_REAL), dtype=np.float32) for _ in range(3)]
    g = dryden_gust(state, P)
    for c in range(3):
        out[c][0] = g[c]
    for k in range(1, n):
        state, g = dryden_step(state, P, ds, noise.next())
        out[0][k] = g[0]
        out[1][k] = g[1]
        out[2][k] = g[2]
    return out


@pytest.fixture(scope="module")
def runs() -> dict[float, list[np.ndarray]]:
    return {
        0.001: _simulate(0.001, seed=20240611, ds_as_array=False),
        0.01: _simulate(0.01, seed=8785, ds_as_array=True),
    }


# ---------------------------------------------------------------------------
# MIL-F-8785C parameters
# ---------------------------------------------------------------------------


def test_mil_f_8785c_check_values_at_100_ft():
    w20 = W20_PRESETS_KT["moderate"] * KNOT_M_S
    p = mil_f_8785c_low_altitude(100.0 * FOOT_M, w20)
    assert p.length_u_m / FOOT_M == pytest.approx(505.169, abs=1e-3)
    assert p.length_v_m / FOOT_M == pytest.approx(505.169, abs=1e-3)
    assert p.length_w_m / FOOT_M == pytest.approx(100.0, abs=1e-9)
    assert p.sigma_u_m_s / p.sigma_w_m_s == pytest.approx(1.715849, abs=1e-6)
    assert p.sigma_v_m_s == p.sigma_u_m_s
    # sigma_w = 0.1 W20: moderate 30 kt gives 3 kt = 1.543333 m/s.
    assert p.sigma_w_m_s == pytest.approx(3.0 * 1852.0 / 3600.0, rel=1e-12)


def test_units_and_presets():
    assert KNOT_M_S == pytest.approx(0.514444, abs=1e-6)
    assert FOOT_M == 0.3048
    assert W20_PRESETS_KT == {"light": 15.0, "moderate": 30.0, "severe": 45.0}
    severe = mil_f_8785c_low_altitude(30.0, W20_PRESETS_KT["severe"] * KNOT_M_S)
    assert severe.sigma_w_m_s == pytest.approx(4.5 * KNOT_M_S, rel=1e-12)


def test_altitude_clipping():
    w20 = 10.0
    at10 = mil_f_8785c_low_altitude(10.0 * FOOT_M, w20)
    # h = 10 ft: L_w = 10 ft; L_u = 10/(0.18523)^1.2 = 75.6391 ft; sigma_u/sigma_w = 1/0.18523^0.4 = 1.962978
    assert at10.length_w_m == pytest.approx(10.0 * FOOT_M, rel=1e-12)
    assert at10.length_u_m / FOOT_M == pytest.approx(10.0 / 0.18523**1.2, rel=1e-12)
    assert at10.length_u_m / FOOT_M == pytest.approx(75.6391, abs=1e-3)
    assert at10.sigma_u_m_s / at10.sigma_w_m_s == pytest.approx(1.962978, abs=1e-6)
    for h_m in (2.0, 0.5, 0.0, -3.0):  # all below 10 ft = 3.048 m
        _assert_params_close(mil_f_8785c_low_altitude(h_m, w20), at10)
    assert mil_f_8785c_low_altitude(3.2, w20).length_w_m == pytest.approx(3.2, rel=1e-12)  # 10.5 ft: not clipped
    # Above 1000 ft clip to 1000 ft where 0.177 + 0.823 = 1: L_u = L_w = 1000 ft, sigma_u = sigma_w.
    top = mil_f_8785c_low_altitude(1000.0 * FOOT_M, w20)
    assert top.length_u_m == pytest.approx(1000.0 * FOOT_M, rel=1e-12)
    assert top.length_w_m == pytest.approx(1000.0 * FOOT_M, rel=1e-12)
    assert top.sigma_u_m_s == pytest.approx(top.sigma_w_m_s, rel=1e-12)
    _assert_params_close(mil_f_8785c_low_altitude(2000.0, w20), top)


def _assert_params_close(a: DrydenParams, b: DrydenParams) -> None:
    for name in DrydenParams.__dataclass_fields__:
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-12), name


# ---------------------------------------------------------------------------
# Exact discretisation (deterministic)
# ---------------------------------------------------------------------------

_A = np.array([[0.0, 1.0], [-1.0, -2.0]])
_B = np.array([0.0, 1.0])


def _transition_and_noise_gain(params, ds, batch: bool):
    """Extract the 5x5 matrices F, G of x' = F x + G n by probing dryden_step."""
    eye = np.eye(5)
    zero = [0.0] * 5
    if batch:  # column j of the identity is realisation j
        F = np.array(dryden_step([eye[i] for i in range(5)], params, np.full(5, ds), np.zeros((5, 5)))[0])
        G = np.array(dryden_step([np.zeros(5)] * 5, params, np.full(5, ds), eye)[0])
        return F, G
    F = np.array([dryden_step(list(eye[j]), params, ds, zero)[0] for j in range(5)]).T
    G = np.array([dryden_step(zero, params, ds, list(eye[j]))[0] for j in range(5)]).T
    return F, G


def _expm_a_b(s):
    """expm(A s) B = e^{-s} (s, 1 - s): the impulse response of the filter.

    Checked against scipy.linalg.expm in test_impulse_response_closed_form.
    It is written out here so that the quadrature is fast.
    """
    e = math.exp(-s)
    return (e * s, e * (1.0 - s))


def test_impulse_response_closed_form():
    for s in (0.0, 1e-8, 0.01, 0.7, 2.0, 9.0, 40.0):
        np.testing.assert_allclose(_expm_a_b(s), scipy.linalg.expm(_A * s) @ _B, rtol=1e-12, atol=1e-16)


@functools.lru_cache(maxsize=None)
def _q_reference(d):
    """Q_d = int_0^d expm(A s) B B^T expm(A s)^T ds by adaptive quadrature, element by element.

    Returns (Q, abserr). Each element is integrated to 1e-12 relative, because
    Q11 ~ D^3/3 is many orders below Q22 ~ D for small D. For D > 1, Q_d is
    computed as P_inf - int_D^inf (...), with P_inf = diag(1/4, 1/4), checked
    against scipy's Lyapunov solver.
    That keeps Q12 ~ 2 D^2 e^{-2D}/4, which is what is left after
    cancellation, accurate to relative precision.
    """
    q = np.empty((2, 2))
    err = np.empty((2, 2))
    if d > 1.0:
        q0 = scipy.linalg.solve_continuous_lyapunov(_A, -np.outer(_B, _B))
        np.testing.assert_allclose(q0, 0.25 * np.eye(2), rtol=0.0, atol=1e-15)
        q0 = 0.25 * np.eye(2)  # exact, so that its 1e-17 rounding does not pollute Q12 ~ 1e-12
        lo, hi, sign = d, np.inf, -1.0
    else:
        q0 = np.zeros((2, 2))
        lo, hi, sign = 0.0, d, 1.0
    for i, j in ((0, 0), (0, 1), (1, 1)):
        val, e = scipy.integrate.quad(
            lambda s: _expm_a_b(s)[i] * _expm_a_b(s)[j], lo, hi, epsabs=0.0, epsrel=1e-12, limit=200
        )
        q[i, j] = q[j, i] = q0[i, j] + sign * val
        err[i, j] = err[j, i] = e
    return q, err


# D values hit every branch: tiny asymptotic, Taylor series (2D < 0.01), expm1 (2D < 1), direct, huge.
@pytest.mark.parametrize("d", [1e-17, 1e-9, 1e-6, 1e-3, 0.0049, 0.0051, 0.3, 0.49, 0.51, 3.0, 30.0])
@pytest.mark.parametrize("batch", [False, True])
def test_transition_matches_continuous_filter(d, batch):
    """Phi_d = expm(A D) and chol(Q_d) chol^T = integral of the continuous filter, to 1e-9 relative.

    The reference for Q_d uses only the definition (quadrature of expm), not
    the closed form in the module. Uses the realistic moderate preset at
    30 m, where L_u = L_v != L_w.
    """
    params = mil_f_8785c_low_altitude(30.0, W20_PRESETS_KT["moderate"] * KNOT_M_S)
    ds = d * params.length_v_m
    F, G = _transition_and_noise_gain(params, ds, batch)
    assert np.all(np.isfinite(F)) and np.all(np.isfinite(G))
    # block structure: u, (v1, v2), (w1, w2) are independent
    mask = np.zeros((5, 5), bool)
    mask[0, 0] = True
    mask[1:3, 1:3] = True
    mask[3:5, 3:5] = True
    assert np.all(F[~mask] == 0.0) and np.all(G[~mask] == 0.0)
    for sl, length in ((slice(1, 3), params.length_v_m), (slice(3, 5), params.length_w_m)):
        dd = ds / length
        np.testing.assert_allclose(F[sl, sl], scipy.linalg.expm(_A * dd), rtol=1e-12, atol=1e-15)
        g = G[sl, sl]
        assert g[0, 1] == 0.0  # lower-triangular Cholesky factor
        q_ref, q_err = _q_reference(dd)
        # 1e-9 relative per element, plus quad's own error estimate (negligible except where an element is ~0)
        assert np.all(np.abs(g @ g.T - q_ref) <= 1e-9 * np.abs(q_ref) + 10.0 * q_err), (g @ g.T, q_ref)
    du = ds / params.length_u_m
    assert F[0, 0] == pytest.approx(math.exp(-du), rel=1e-13, abs=1e-300)
    # u: b^2 = sigma_u^2 int_0^D 2 e^{-2s} ds
    b2_ref = params.sigma_u_m_s**2 * scipy.integrate.quad(
        lambda s: 2.0 * math.exp(-2.0 * s), 0.0, du, epsabs=0.0, epsrel=1e-13
    )[0]
    assert G[0, 0] ** 2 == pytest.approx(b2_ref, rel=1e-9)


def test_tiny_and_zero_steps():
    rng = np.random.default_rng(5)
    state = dryden_initial_state(P, rng)
    noise = rng.standard_normal(5).tolist()
    # ds = 0: nothing moves, whatever the noise (scalar and batch, float and array distance)
    assert dryden_step(state, P, 0.0, noise)[0] == state
    assert dryden_step(state, P, 0, noise)[0] == state
    bstate = dryden_initial_state(P, rng, batch=4)
    bnoise = rng.standard_normal((5, 4))
    for ds in (0.0, np.zeros(4)):
        new, gust = dryden_step(bstate, P, ds, bnoise)
        for a, b in zip(new, bstate):
            np.testing.assert_array_equal(a, b)
        for a, b in zip(gust, dryden_gust(bstate, P)):
            np.testing.assert_array_equal(a, b)
    # tiny steps: finite, and the state moves by no more than ~sqrt(ds/L) * |noise|
    for ds in (1e-12, 1e-200, 5e-324, 1e-16):
        new, gust = dryden_step(state, P, ds, noise)
        assert all(math.isfinite(x) for x in new + list(gust))
        bound = 4.0 * math.sqrt(ds / P.length_w_m) * max(abs(x) for x in noise) + 1e-15
        assert max(abs(a - b) for a, b in zip(new, state)) <= bound
        bnew, bgust = dryden_step(bstate, P, np.full(4, ds), bnoise)
        assert all(np.all(np.isfinite(x)) for x in list(bnew) + list(bgust))
        scalar_ds = dryden_step(bstate, P, ds, bnoise)[0]
        np.testing.assert_allclose(np.array(bnew), np.array(scalar_ds), rtol=1e-12, atol=1e-15)


def test_huge_step_forgets_state_and_negative_rejected():
    noise = [0.3, -1.2, 0.7, 2.0, -0.4]
    a = dryden_step([5.0, 1.0, -2.0, 3.0, 0.5], P, 1e9, noise)
    b = dryden_step([-1.0, 0.0, 4.0, -3.0, 1.0], P, 1e9, noise)
    assert a == b
    # a fresh stationary draw: u = sigma_u n0, normalised states = chol(diag(1/4, 1/4)) n
    assert a[0] == pytest.approx([P.sigma_u_m_s * 0.3, -0.6, 0.35, 1.0, -0.2], rel=1e-12)
    ab = dryden_step([np.full(2, 5.0)] * 5, P, np.array([1e9, np.inf]), np.array(noise)[:, None].repeat(2, 1))
    np.testing.assert_allclose(np.array(ab[0]), np.array(a[0])[:, None].repeat(2, 1), rtol=1e-12)
    with pytest.raises(ValueError):
        dryden_step(a[0], P, -1e-3, noise)
    with pytest.raises(ValueError):
        dryden_step(a[0], P, float("nan"), noise)
    with pytest.raises(ValueError):
        dryden_step([np.zeros(2)] * 5, P, np.array([0.1, -0.1]), np.zeros((5, 2)))


# ---------------------------------------------------------------------------
# Scalar / batch equivalence, determinism, noise stream
# ---------------------------------------------------------------------------


def test_scalar_and_batch_modes_agree():
    """Same noise gives the same numbers in scalar (math) and batch (numpy) mode, to 1e-12.

    The distances are log-uniform on [1e-7, 3] m, so D = ds/L covers every
    coefficient branch, and they change every step. Includes exact zeros.
    """
    rng = np.random.default_rng(42)
    n_steps, batch = 300, 4
    ds = np.exp(rng.uniform(math.log(1e-7), math.log(3.0), (n_steps, batch)))
    ds[::37] = 0.0
    noise = rng.standard_normal((n_steps, 5, batch))
    init = dryden_initial_state(P, rng, batch=batch)

    bstate = list(init)
    bhist = []
    for k in range(n_steps):
        bstate, g = dryden_step(bstate, P, ds[k], noise[k])
        bhist.append(np.array(bstate + list(g)))
    bhist = np.array(bhist)  # (steps, 8, batch)

    for j in range(batch):
        state = [float(x[j]) for x in init]
        for k in range(n_steps):
            state, g = dryden_step(state, P, float(ds[k, j]), noise[k, :, j].tolist())
            assert type(state[0]) is float and type(g[1]) is float
            np.testing.assert_allclose(state + list(g), bhist[k, :, j], rtol=1e-12, atol=1e-13)
            np.testing.assert_allclose(g, dryden_gust(state, P), rtol=1e-15, atol=0.0)

    # A float distance with a batch state (common-ds batch) matches the array distance.
    s_f, s_a = list(init), list(init)
    for k in range(50):
        s_f, g_f = dryden_step(s_f, P, float(ds[k, 0]), noise[k])
        s_a, g_a = dryden_step(s_a, P, np.full(batch, ds[k, 0]), noise[k])
    np.testing.assert_allclose(np.array(s_f + list(g_f)), np.array(s_a + list(g_a)), rtol=1e-12, atol=1e-13)


def test_cache_keyed_on_params_and_distance():
    rng = np.random.default_rng(3)
    state = dryden_initial_state(P, rng)
    noise = rng.standard_normal(5).tolist()
    other = DrydenParams(3.0, 2.0, 1.0, 10.0, 5.0, 2.0)
    first = dryden_step(state, P, 0.01, noise)
    dryden_step(state, other, 0.01, noise)  # same distance, other params
    dryden_step(state, P, 0.02, noise)  # same params, other distance
    assert dryden_step(state, P, 0.01, noise) == first
    uncached = dryden_step(state, P, np.array([0.01]), np.array(noise)[:, None])
    np.testing.assert_allclose(np.array(uncached[0])[:, 0], first[0], rtol=1e-12)


def _seeded_sequence(seed, batch, steps=500):
    rng = np.random.default_rng(seed)
    state = dryden_initial_state(P, rng, batch=batch)
    stream = DrydenNoiseStream(rng, batch=batch, block=64)
    out = []
    for _ in range(steps):
        state, g = dryden_step(state, P, 0.007, stream.next())
        out.append(np.array(g, dtype=float))
    return np.array(out)


@pytest.mark.parametrize("batch", [None, 3])
def test_seeded_generator_is_deterministic(batch):
    a = _seeded_sequence(123, batch)
    b = _seeded_sequence(123, batch)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, _seeded_sequence(124, batch))


@pytest.mark.parametrize("batch", [None, 3])
def test_noise_stream_is_block_independent(batch):
    """The stream equals rng.standard_normal(5) (or (5, batch)) drawn once per step, for any block size."""
    shape = 5 if batch is None else (5, batch)
    ref_rng = np.random.default_rng(9)
    ref = np.array([ref_rng.standard_normal(shape) for _ in range(1000)])
    for block in (1, 7, 4096):
        stream = DrydenNoiseStream(np.random.default_rng(9), batch=batch, block=block)
        got = np.array([np.asarray(stream.next()) for _ in range(1000)])
        np.testing.assert_array_equal(got, ref)
    if batch is None:
        x = DrydenNoiseStream(np.random.default_rng(1)).next()
        assert len(x) == 5 and all(type(v) is float for v in x)


def test_initial_state_is_stationary():
    """Initial-state variance: u ~ sigma_u^2, normalised states 1/4 (so var(gust) = sigma^2), uncorrelated.

    With 200000 independent draws, a sample variance has relative sd sqrt(2/n) = 0.32%,
    so the tolerance is 5 sd = 1.6%. A sample correlation has sd 1/sqrt(n) = 0.0022,
    so its tolerance is 0.011.
    """
    n = 200_000
    s = np.array(dryden_initial_state(P, np.random.default_rng(77), batch=n))
    tol = NSIG * math.sqrt(2.0 / n)
    np.testing.assert_allclose(np.mean(s**2, axis=1), [P.sigma_u_m_s**2, 0.25, 0.25, 0.25, 0.25], rtol=tol)
    g = np.array(dryden_gust(list(s), P))
    np.testing.assert_allclose(np.mean(g**2, axis=1), SIGMA**2, rtol=NSIG * math.sqrt(2.0 / n))
    corr = np.corrcoef(s)
    assert np.max(np.abs(corr - np.eye(5))) < NSIG / math.sqrt(n)
    scalar = dryden_initial_state(P, np.random.default_rng(77))
    assert len(scalar) == 5 and all(type(x) is float for x in scalar)


# ---------------------------------------------------------------------------
# Analytic spectra / autocorrelation are consistent with each other
# ---------------------------------------------------------------------------


def test_psd_and_autocorrelation_are_a_fourier_pair():
    """int_0^inf Phi(omega) domega = sigma^2 and int_0^inf Phi(omega) cos(omega xi/V) domega = R(xi).

    This is Wiener-Khinchin for one-sided spectra, checked by quadrature to 1e-7.
    Mixing MIL-HDBK-1797 2L-style lengths into either formula breaks it.
    """
    p = mil_f_8785c_low_altitude(30.0, 12.0)
    vel = 7.0
    for c in range(3):
        phi = lambda w, c=c: float(dryden_psd_one_sided(p, w, vel)[c])  # noqa: E731
        sigma2 = (p.sigma_u_m_s, p.sigma_v_m_s, p.sigma_w_m_s)[c] ** 2
        total = scipy.integrate.quad(phi, 0.0, np.inf, epsabs=0.0, epsrel=1e-10, limit=200)[0]
        assert total == pytest.approx(sigma2, rel=1e-7)
        for xi in (3.0, 30.0, 150.0):
            r = scipy.integrate.quad(phi, 0.0, np.inf, weight="cos", wvar=xi / vel, epsabs=1e-12 * sigma2)[0]
            assert r == pytest.approx(float(dryden_autocorrelation(p, xi)[c]), rel=1e-7, abs=1e-9 * sigma2)
    # spot values: Phi(0) = sigma^2 2L/(pi V) for u, sigma^2 L/(pi V) for v and w
    phi0 = dryden_psd_one_sided(p, np.array([0.0]), vel)
    assert phi0[0][0] == pytest.approx(p.sigma_u_m_s**2 * 2 * p.length_u_m / (math.pi * vel), rel=1e-14)
    assert phi0[1][0] == pytest.approx(p.sigma_v_m_s**2 * p.length_v_m / (math.pi * vel), rel=1e-14)
    assert phi0[2][0] == pytest.approx(p.sigma_w_m_s**2 * p.length_w_m / (math.pi * vel), rel=1e-14)
    r0 = dryden_autocorrelation(p, [0.0, p.length_w_m * 2])
    assert r0[2][1] == pytest.approx(0.0, abs=1e-15)  # (1 - xi/2L) crosses zero at xi = 2L


# ---------------------------------------------------------------------------
# Statistics of the simulated series at two step sizes
# ---------------------------------------------------------------------------


def _variance_rel_sd(comp, n, ds):
    """Relative sd of mean(y^2) over N_REAL independent records of n correlated samples.

    Var(mean y^2) = 2 sigma^4 / (N_REAL n^2) * sum_{i,j} rho(|i-j| ds)^2.
    """
    m = np.arange(1, n)
    s = n + 2.0 * np.sum((n - m) * _rho(comp, m * ds) ** 2)
    return math.sqrt(2.0 * s / (N_REAL * n * n))


@pytest.mark.e2e
def test_variance_matches_sigma_at_two_step_sizes(runs):
    """var(u, v, w) = sigma^2 at dt = 1 ms and 10 ms (V = 5 m/s), and the two agree.

    Tolerance: 5 sd, with the sd from _variance_rel_sd (exact for a stationary
    Gaussian record, known zero mean). That is 0.27 to 0.49% per sd: 41-82
    correlation lengths per record times 2048 records. The dt=1 ms and
    dt=10 ms records cover the same distance, so they have nearly the same sd.
    """
    est, sd = {}, {}
    for dt in DTS:
        for c in range(3):
            x = runs[dt][c]
            est[dt, c] = float(np.mean(np.square(x, dtype=np.float64))) / SIGMA[c] ** 2
            sd[dt, c] = _variance_rel_sd(c, x.shape[0], V * dt)
            assert abs(est[dt, c] - 1.0) < NSIG * sd[dt, c], (dt, c, est[dt, c], sd[dt, c])
    for c in range(3):
        diff = est[DTS[0], c] - est[DTS[1], c]
        assert abs(diff) < NSIG * math.hypot(sd[DTS[0], c], sd[DTS[1], c]), (c, diff)


LAGS_M = (0.1, 0.25, 0.5, 1.0)  # multiples of ds at both step sizes (5 mm and 50 mm)


def test_autocorrelation_matches_analytic(runs):
    """R_hat(xi) = mean over realisations and start times of y_k y_{k+m}, with m ds = xi.

    Tolerance: 5 sd, with Bartlett's formula
    Var(R_hat(m)) = sigma^4 / (N_REAL (n - m)) * sum_j [rho_j^2 + rho_{j+m} rho_{j-m}].
    That is 0.002 to 0.005 sigma^2 per sd. Lags run from 0.2 L to 4 L,
    which includes the zero crossing of R_v and R_w at 2 L.
    """
    for dt in DTS:
        ds = V * dt
        for c in range(3):
            x = runs[dt][c]
            n = x.shape[0]
            j = np.arange(-(n - 1), n)
            for xi in LAGS_M:
                m = int(round(xi / ds))
                r_hat = float(np.mean(x[:-m] * x[m:], dtype=np.float64)) / SIGMA[c] ** 2
                r_ref = float(_rho(c, xi))
                bart = np.sum(_rho(c, j * ds) ** 2 + _rho(c, (j + m) * ds) * _rho(c, (j - m) * ds))
                sd = math.sqrt(bart / (N_REAL * (n - m)))
                assert abs(r_hat - r_ref) < NSIG * sd, (dt, c, xi, r_hat, r_ref, sd)
                # and the module's own analytic autocorrelation agrees with the spec formula
                assert float(dryden_autocorrelation(P, xi)[c]) == pytest.approx(SIGMA[c] ** 2 * r_ref, rel=1e-14)


PSD_BANDS_HZ = ((0.2, 1.0), (1.0, 4.0), (4.0, 16.0), (16.0, 40.0))
# Hann-window leakage bias of the expected periodogram relative to the
# analytic (aliased) spectrum over 0.2-40 Hz. Computed exactly from the
# analytic autocorrelation when writing this test: at most 0.5%. Allowance 1%.
PSD_BIAS_ALLOWANCE = 0.01


def _aliased_phi(f_hz, fs):
    """One-sided analytic Phi (per rad/s) of the sampled sequence: sum_k Phi(2 pi |f + k fs|).

    The discretisation is exact, so the sampled sequence has exactly the aliased
    continuous spectrum. The tail beyond |k| = 2000 contributes < 1e-6 relative.
    """
    k = np.arange(-2000, 2001)[:, None]
    omega = 2.0 * np.pi * np.abs(f_hz[None, :] + k * fs)
    return [np.sum(x, axis=0) for x in dryden_psd_one_sided(P, omega, V)]


def test_welch_psd_matches_analytic_at_two_step_sizes(runs):
    """Welch PSD (Hann, one segment per realisation, averaged over 2048 realisations) vs analytic Phi(omega).

    welch returns (m/s)^2/Hz, so Phi per rad/s = PSD_Hz / (2 pi). Each band
    tests the mean ratio over its bins. One periodogram bin has relative
    variance 1, and Hann makes neighbouring bins correlate by 4/9 (lag 1) and
    1/36 (lag 2). So the band mean has relative sd
    sqrt(sum_{i,j in band} c(i-j) / (M^2 N_REAL)): 1.4% for the 4-bin band and
    0.3% for the 98-bin band. Tolerance: 5 sd + PSD_BIAS_ALLOWANCE.
    """
    hann_corr = {0: 1.0, 1: 4.0 / 9.0, 2: 1.0 / 36.0}
    for dt in DTS:
        fs = 1.0 / dt
        for c in range(3):
            x = runs[dt][c]
            n = x.shape[0]
            f, pxx = scipy.signal.welch(x, fs=fs, window="hann", nperseg=n, noverlap=0, detrend=False, axis=0)
            phi_est = np.mean(pxx, axis=1, dtype=np.float64) / (2.0 * np.pi)
            for lo, hi in PSD_BANDS_HZ:
                sel = np.nonzero((f >= lo) & (f < hi))[0]
                ratio = phi_est[sel] / _aliased_phi(f[sel], fs)[c]
                lag = np.abs(sel[:, None] - sel[None, :])
                s = sum(np.count_nonzero(lag == k) * v for k, v in hann_corr.items())
                sd = math.sqrt(s / (len(sel) ** 2 * N_REAL))
                tol = NSIG * sd + PSD_BIAS_ALLOWANCE
                assert abs(np.mean(ratio) - 1.0) < tol, (dt, c, lo, hi, np.mean(ratio), tol)
