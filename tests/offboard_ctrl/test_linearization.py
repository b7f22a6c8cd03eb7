"""Feedback linearization: Delta(x), b(x) against an independent symbolic derivation (sympy), the closed
loop's fourth derivative equals v, and the singularity guards."""
import math

import numpy as np
import pytest
import sympy as sp

from offboard_ctrl.linearization import Airframe, decoupling, solve, thrust_axis_terms
from vehicle_interface.vehicle import load_vehicle

VEH = load_vehicle()
AIR = Airframe(VEH.mass_kg, VEH.inertia_kg_m2.x, VEH.inertia_kg_m2.y, VEH.inertia_kg_m2.z, VEH.gravity_m_s2)


@pytest.fixture(scope="module")
def symbolic():
    """q'''' and psi'' of Eqs. (1)-(8) as functions of the extended state and u = (u1bar, u2, u3, u4)."""
    phi, th, psi, dphi, dth, dpsi, zeta, xi = sp.symbols("phi theta psi dphi dtheta dpsi zeta xi")
    u = sp.symbols("u1:5")
    m, ix, iy, iz, g = sp.symbols("m Ix Iy Iz g", positive=True)
    r3 = sp.Matrix([sp.cos(phi) * sp.sin(th) * sp.cos(psi) + sp.sin(phi) * sp.sin(psi),
                    sp.cos(phi) * sp.sin(th) * sp.sin(psi) - sp.sin(phi) * sp.cos(psi),
                    sp.cos(phi) * sp.cos(th)])
    # time derivatives of the state, from the model (standard gyroscopic terms) and the dynamic extension
    ddeta = [dth * dpsi * (iy - iz) / ix + u[1] / ix, dphi * dpsi * (iz - ix) / iy + u[2] / iy,
             dphi * dth * (ix - iy) / iz + u[3] / iz]
    xdot = {phi: dphi, th: dth, psi: dpsi, dphi: ddeta[0], dth: ddeta[1], dpsi: ddeta[2], zeta: xi, xi: u[0]}

    def d_dt(expr):
        return sum(sp.diff(expr, s) * v for s, v in xdot.items())

    acc = r3 * zeta / m - sp.Matrix([0, 0, g])
    jerk = acc.applyfunc(d_dt)
    snap = jerk.applyfunc(d_dt)
    out = list(snap) + [ddeta[2]]
    syms = (phi, th, psi, dphi, dth, dpsi, zeta, xi) + tuple(u) + (m, ix, iy, iz, g)
    return sp.lambdify(syms, out, "math"), sp.lambdify(syms, list(jerk), "math")


def _params():
    return (AIR.mass_kg, AIR.ix, AIR.iy, AIR.iz, AIR.gravity_m_s2)


def _random_states(n, seed=7):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        eta = tuple(rng.uniform(-0.6, 0.6, 3))
        eta_dot = tuple(rng.uniform(-1.5, 1.5, 3))
        yield eta, eta_dot, float(rng.uniform(3.0, 9.0)), float(rng.uniform(-5, 5))


def test_delta_and_b_match_symbolic_derivation(symbolic):
    snap_fn, _ = symbolic
    for eta, eta_dot, zeta, xi in _random_states(20):
        delta, b = decoupling(thrust_axis_terms(*eta, *eta_dot), eta_dot, zeta, xi, AIR)
        base = snap_fn(*eta, *eta_dot, zeta, xi, 0.0, 0.0, 0.0, 0.0, *_params())
        np.testing.assert_allclose(base, b, rtol=1e-10, atol=1e-10)
        for j in range(4):
            unit = [0.0] * 4
            unit[j] = 1.0
            col = np.array(snap_fn(*eta, *eta_dot, zeta, xi, *unit, *_params())) - np.array(base)
            np.testing.assert_allclose(col, [row[j] for row in delta], rtol=1e-10, atol=1e-12)


def test_closed_loop_fourth_derivative_equals_v(symbolic):
    snap_fn, _ = symbolic
    rng = np.random.default_rng(3)
    for eta, eta_dot, zeta, xi in _random_states(20):
        v = tuple(rng.uniform(-50, 50, 4))
        u, guarded = solve(eta, eta_dot, zeta, xi, v, AIR, 0.3, math.cos(math.radians(80)))
        assert not guarded
        q4 = snap_fn(*eta, *eta_dot, zeta, xi, *u, *_params())
        np.testing.assert_allclose(q4, v, rtol=1e-8, atol=1e-8 * max(abs(x) for x in v))


def test_eq11_last_row_is_one_over_iz():
    delta, _ = decoupling(thrust_axis_terms(0.1, 0.2, 0.3, 0, 0, 0), (0, 0, 0), 5.0, 0.0, AIR)
    assert delta[3] == (0.0, 0.0, 0.0, 1.0 / AIR.iz)


@pytest.mark.parametrize("zeta, phi", [(0.0, 0.1), (1e-9, 0.0), (5.0, math.pi / 2), (5.0, -math.pi / 2 + 1e-12)])
def test_singularity_guard_gives_finite_flagged_output(zeta, phi):
    u, guarded = solve((phi, 0.0, 0.0), (0.0, 0.0, 0.0), zeta, 0.0, (1.0, 1.0, 1.0, 1.0), AIR, 0.3,
                       math.cos(math.radians(80)))
    assert guarded
    assert all(math.isfinite(x) for x in u)
