"""RBF compensator pieces, Eqs. (30)-(36), and k-means centres, Section 3.3.2. Pure (no IO).

- P solves (A - BK)^T P + P (A - BK) = -Q (Eq. 30), by scipy.linalg.solve_continuous_lyapunov.
- Activation, Eq. (31) as printed: s_i = exp(-||e - mu_i|| / eta_i) ("paper"); or the usual Gaussian
  s_i = exp(-||e - mu_i||^2 / (2 eta_i^2)) ("gaussian").
- Output v_nn = Theta^T S (Eq. 32); adaptation Theta' = lambda S e^T P B (Eq. 36), integrated with the
  control step (explicit Euler, as a discrete controller runs it).
- Robust variants of Eq. (36) (`adapt`, config rbf.adaptation; docs/adaptation.md derives and measures them).
  Source: P. A. Ioannou and J. Sun, Robust Adaptive Control, Prentice Hall 1996, Ch. 8 (robust adaptive laws:
  leakage, projection, dead zone) and Ch. 9 (robust MRAC). With eP = e^T P B (a scalar), g = h lambda ||S||^2 (h the
  control step):
    paper      Theta' = lambda S eP                                              (Eq. 36, unchanged)
    sigma      Theta' = lambda (S eP - sigma Theta)              sigma-modification, Ioannou & Kokotovic 1983
    emod       Theta' = lambda (S eP - emod_gain |eP| Theta)     e-modification, Narendra & Annaswamy 1987
    projection Theta' = lambda S eP, projected onto ||Theta|| <= theta_max (simple radial projection: the
               discrete update is mapped to the nearest point of the ball, Theta <- theta_max Theta/||Theta||)
    deadzone   Theta' = lambda S eP if ||e||_P = sqrt(e^T P e) > deadzone_e, else 0   Peterson & Narendra 1982
  The robust laws use a discrete form whose frozen-S linearised loop is stable at any ||S||: the gradient step is
  normalised,
  h lambda S eP / (1 + c g) with c = step_normalization / g_crit (so the effective step gain stays below
  g_crit / step_normalization), and the leakage (sigma, emod) is integrated exactly over the step
  (ZOH on S eP): Theta+ = a Theta + (1 - a)/x * step S, a = exp(-x), x = h lambda sigma (or h lambda emod_gain |eP|).
  Explicit Euler of Eq. (36) loses stability at g = g_crit (see `critical_step_gain`): about 2.0 for the yaw
  channel (K = [1, 2], Q = I), i.e. ||S||^2 > 1 at lambda = 1000, h = 2 ms, and about 70 for x, y, z.
- k-means, Steps 1-6: centres start at k points drawn from the data (seeded Generator), assignment by
  scipy.cluster.vq.vq (Step 3), means (Step 4), repeat until no assignment changes (Step 5: scipy's kmeans2
  stops after a fixed iteration count instead, hence the explicit loop), width = mean member distance (Step 6).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.cluster.vq import vq
from scipy.linalg import expm, solve_continuous_lyapunov

ADAPTATION_LAWS = ("paper", "sigma", "emod", "projection", "deadzone")


def chain_matrices(n: int):
    """A, B of one linearized channel (Eq. 15): an n-integrator chain."""
    a = np.diag(np.ones(n - 1), 1)
    b = np.zeros((n, 1))
    b[-1, 0] = 1.0
    return a, b


def closed_loop_poles(k_gains):
    """Eigenvalues of A - B K for one channel (K = [k0 .. k_{n-1}]): the roots of s^n + k_{n-1} s^(n-1) + .. + k0.
    Eq. (30) has a positive definite P, and the loop is stable, only if all have a negative real part."""
    n = len(k_gains)
    a, b = chain_matrices(n)
    return np.linalg.eigvals(a - b @ np.asarray(k_gains, float).reshape(1, n))


def lyapunov_p(k_gains, q_diag):
    """P of Eq. (30) for the closed loop A - B K."""
    n = len(k_gains)
    a, b = chain_matrices(n)
    a_cl = a - b @ np.asarray(k_gains, float).reshape(1, n)
    p = solve_continuous_lyapunov(a_cl.T, -np.diag(q_diag))
    return 0.5 * (p + p.T)


def activation(e, centres, widths, kind: str):
    """S = [s_1..s_l] of Eq. (31) for input e (sequence of len n), centres (l sequences of len n), widths (l floats)."""
    return activation_function(centres, widths, kind)(e)


def activation_function(centres, widths, kind: str):
    """The map e -> S of `activation` with the centres and widths bound once (the controller's per-step form)."""
    centres = tuple(map(tuple, centres))     # math.dist copies any other sequence into a tuple on every call
    widths = tuple(widths)
    dist, exp = math.dist, math.exp
    if kind == "paper":
        def s(e):
            return [exp(-dist(e, mu) / eta) for mu, eta in zip(centres, widths)]
    else:
        def s(e):
            return [exp(-dist(e, mu) ** 2 / (2.0 * eta * eta)) for mu, eta in zip(centres, widths)]
    return s


def kmeans_centres(data: np.ndarray, k: int, rng: np.random.Generator, width_floor: float, max_iter: int = 1000):
    """(centres k x n, widths k) of `data` (N x n), Steps 2-6 of Section 3.3.2.

    Step 3 assigns by scipy.cluster.vq.vq, Step 4 takes each cluster's mean with np.bincount (one pass over
    the data per coordinate instead of one boolean selection per cluster: the same means to rounding).
    """
    data = np.asarray(data, float)
    if data.ndim != 2 or data.shape[0] < k:
        raise ValueError(f"k-means needs at least {k} samples, got {data.shape}")
    if not np.isfinite(data).all():
        raise ValueError("k-means data must be finite")
    n_dim = data.shape[1]
    centres = data[rng.choice(data.shape[0], size=k, replace=False)].copy()
    columns = [np.ascontiguousarray(data[:, d]) for d in range(n_dim)]
    labels = None
    for _ in range(max_iter):
        new_labels, _ = vq(data, centres, check_finite=False)
        if labels is not None and np.array_equal(new_labels, labels):
            break
        labels = new_labels
        counts = np.bincount(labels, minlength=k)
        filled = counts > 0           # an empty cluster keeps its centre
        for d, col in enumerate(columns):
            centres[filled, d] = np.bincount(labels, weights=col, minlength=k)[filled] / counts[filled]
    counts = np.bincount(labels, minlength=k)
    dist = np.sqrt(((data - centres[labels]) ** 2).sum(axis=1))
    widths = np.bincount(labels, weights=dist, minlength=k) / np.maximum(counts, 1)
    return centres, np.maximum(widths, width_floor)


# -- robust adaptation laws ---------------------------------------------------------------------------------
def adapt(theta, s, ep, h, lam, law, param, c, e_p_norm=0.0):
    """Theta after one control step h of a robust law (see the module docstring); lists of floats in and out.

    `ep` = e^T P B, `param` the law's parameter (sigma, emod_gain, theta_max or deadzone_e), `c` the step
    normalisation (0: the plain explicit-Euler step of Eq. 36), `e_p_norm` = sqrt(e^T P e) (deadzone only).
    In each law's limit (param 0, or inf for projection) with c = 0 this is the paper's update bit for bit.
    """
    step = h * lam * ep
    if c:
        step = step / (1.0 + c * h * lam * sum(si * si for si in s))
    if law == "sigma" or law == "emod":
        x = h * lam * param if law == "sigma" else h * lam * param * abs(ep)
        if x:
            a = math.exp(-x)
            step *= -math.expm1(-x) / x
            return [a * t + step * si for t, si in zip(theta, s)]
        return [t + step * si for t, si in zip(theta, s)]
    if law == "deadzone":
        if e_p_norm > param:
            return [t + step * si for t, si in zip(theta, s)]
        return list(theta)
    if law == "projection":
        new = [t + step * si for t, si in zip(theta, s)]
        norm = math.sqrt(sum(t * t for t in new))
        if norm > param:
            k = param / norm
            return [t * k for t in new]
        return new
    raise ValueError(f"unknown adaptation law {law!r} (one of {', '.join(ADAPTATION_LAWS)})")


# -- discrete-time stability of the adaptive loop (docs/adaptation.md) ----------------------------------------
def critical_step_gain(k_gains, q_diag) -> float:
    """Closed-form g_crit = q_n / (2 (B^T P B)^2) where explicit Euler of Eq. (36) loses stability (g = h lambda ||S||^2).

    With S frozen, phi = S^T Theta obeys phi' = lambda ||S||^2 B^T P e and e' = A_cl e - B phi. For large gain two
    roots leave along the asymptotes Re s = sigma_c = (-k_n + p_{n-1}/p_n)/2 with |Im s|^2 ~ lambda ||S||^2 p_n
    (p = P B); an Euler-type step keeps |1 + h s| < 1 iff h lambda ||S||^2 p_n < 2 |sigma_c|, and the (n, n) entry
    of Eq. (30) gives k_n p_n - p_{n-1} = q_n / 2. `discrete_critical_gain` checks it against the exact loop.
    """
    p_n = lyapunov_p(k_gains, q_diag)[-1, -1]
    return float(q_diag[-1]) / (2.0 * p_n * p_n)


def adaptive_loop_matrix(k_gains, q_diag, h: float, g: float) -> np.ndarray:
    """One control step of the linearised adaptive loop with S frozen, state [e; phi = S^T Theta] (n + 1).

    The plant chain under ZOH (Phi, Gamma = exact discretisation at h) with v = v_o - v_nn, minus the ZOH
    reference model: e+ = (Phi - Gamma K) e - Gamma phi; the controller's explicit Euler of Eq. (36) (v_nn uses
    Theta before the update, as `_channel_step` does): phi+ = phi + g (P B)^T e, g = h lambda ||S||^2.
    The other l - 1 directions of Theta are neither driven nor seen: eigenvalue exactly 1 (where drift lives).
    """
    n = len(k_gains)
    a, b = chain_matrices(n)
    big = np.zeros((n + 1, n + 1))
    big[:n, :n], big[:n, n:] = a, b
    ex = expm(big * h)
    phi, gam = ex[:n, :n], ex[:n, n:]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = phi - gam @ np.asarray(k_gains, float).reshape(1, n)
    m[:n, n:] = -gam
    m[n, :n] = g * lyapunov_p(k_gains, q_diag)[:, -1]
    m[n, n] = 1.0
    return m


def spectral_radius(m) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(m))))


def discrete_critical_gain(k_gains, q_diag, h: float, g_max: float = 1e3, tol: float = 1e-9) -> float:
    """Smallest g = h lambda ||S||^2 at which `adaptive_loop_matrix` has spectral radius 1 (bisection)."""
    grid = np.geomspace(1e-3, g_max, 400)
    unstable = [g for g in grid if spectral_radius(adaptive_loop_matrix(k_gains, q_diag, h, g)) > 1.0]
    if not unstable:
        return math.inf
    hi = unstable[0]
    i = int(np.searchsorted(grid, hi))
    lo = grid[i - 1] if i > 0 else 0.0
    while hi - lo > tol * hi:
        mid = 0.5 * (lo + hi)
        if spectral_radius(adaptive_loop_matrix(k_gains, q_diag, h, mid)) > 1.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)
