"""SF / SF-DOBC / SF-iDOBC for B vehicles at once (Monte Carlo): controllers.py's equations on arrays. Pure.

`ControllerBatch.step(meas, ref)` is FeedbackLinearizingController.step for every member: `meas` (16, B) holds
the decoded telemetry (pos NED, vel NED, q_wxyz, omega FRD, specific force FRD, as measurement.Measurement),
the reference is shared by all members. Same equations, same order of floating-point operations, per member
the kind (observer on for SF-DOBC and SF-iDOBC, RBF for SF-iDOBC) and its own k-means centres. Differences
against the scalar controller are those of numpy's transcendental functions and of math.dist's extra
accuracy against sqrt(sum of squares): last bits (tests/test_batch.py measures them).

The time step is the frame period: members are stepped by one caller at a constant rate (in-process
Monte Carlo), so the scalar controller's checks for a time stamp that did not advance cannot fire here.
A member whose telemetry is not finite is held at the hover setpoint (and counted) from then on: unlike the
scalar controller, it does not resume on a later finite frame. In-process telemetry is non-finite only when the
simulated vehicle's state is, and that never recovers, so the counts agree with the scalar path's.
"""
from __future__ import annotations

import math

import numpy as np

from vehicle_interface.frames import frd_from_flu
from vehicle_interface.vehicle import VehicleParams

from . import rbf
from .config import ControllerConfig
from .kinds import ControllerKind



def to_paper_frame(meas):
    """measurement.to_paper_frame on (16, B): pos, vel (3, B), eta (3, B), eta_dot (3, B), accel_nongrav (3, B)."""
    w, x, y, z = meas[6], meas[7], meas[8], meas[9]
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.minimum(np.maximum(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    phi, theta, psi = roll, -pitch, -yaw
    p, q, r = meas[10], -meas[11], -meas[12]
    sphi, cphi = np.sin(phi), np.cos(phi)
    cth, tth = np.cos(theta), np.tan(theta)
    dphi = p + tth * (sphi * q + cphi * r)
    dtheta = cphi * q - sphi * r
    dpsi = (sphi * q + cphi * r) / cth
    fx, fy, fz = meas[13], -meas[14], -meas[15]
    sth = np.sin(theta)
    cpsi, spsi = np.cos(psi), np.sin(psi)
    ax = cth * cpsi * fx + (sphi * sth * cpsi - cphi * spsi) * fy + (cphi * sth * cpsi + sphi * spsi) * fz
    ay = cth * spsi * fx + (sphi * sth * spsi + cphi * cpsi) * fy + (cphi * sth * spsi - sphi * cpsi) * fz
    az = -sth * fx + sphi * cth * fy + cphi * cth * fz
    pos = np.array([meas[0], -meas[1], -meas[2]])
    vel = np.array([meas[3], -meas[4], -meas[5]])
    return pos, vel, (phi, theta, psi), (dphi, dtheta, dpsi), (ax, ay, az)


def thrust_axis_terms(phi, theta, psi, dphi, dtheta, dpsi):
    """linearization.thrust_axis_terms on arrays (B,): r3, J_phi, J_theta, J_psi, r3', H, each (3, B)."""
    cphi, sphi = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cpsi, spsi = np.cos(psi), np.sin(psi)
    alpha = cphi * sth * cpsi + sphi * spsi
    beta = cphi * sth * spsi - sphi * cpsi
    gamma = cphi * cth
    gam_big = cphi * spsi - sphi * sth * cpsi
    lam_big = cphi * cpsi + sphi * sth * spsi
    zero = np.zeros_like(alpha)
    r3 = np.array([alpha, beta, gamma])
    j_phi = np.array([gam_big, -lam_big, -sphi * cth])
    j_theta = np.array([cphi * cth * cpsi, cphi * cth * spsi, -cphi * sth])
    j_psi = np.array([-beta, alpha, zero])
    r3_dot = j_phi * dphi + j_theta * dtheta + j_psi * dpsi
    a_tt = -cphi * sth * cpsi
    b_tt = -cphi * sth * spsi
    h_pp = -r3
    h_tt = np.array([a_tt, b_tt, -gamma])
    h_ss = np.array([-alpha, -beta, zero])
    h_pt = np.array([-sphi * cth * cpsi, -sphi * cth * spsi, sphi * sth])
    h_ps = np.array([lam_big, gam_big, zero])
    h_ts = np.array([-cphi * cth * spsi, cphi * cth * cpsi, zero])
    pp, tt, ss = dphi * dphi, dtheta * dtheta, dpsi * dpsi
    pt, ps, ts = 2.0 * dphi * dtheta, 2.0 * dphi * dpsi, 2.0 * dtheta * dpsi
    hess = h_pp * pp + h_tt * tt + h_ss * ss + h_pt * pt + h_ps * ps + h_ts * ts
    return r3, j_phi, j_theta, j_psi, r3_dot, hess


def _det3(c1, c2, c3):
    return (c1[0] * (c2[1] * c3[2] - c2[2] * c3[1]) - c2[0] * (c1[1] * c3[2] - c1[2] * c3[1])
            + c3[0] * (c1[1] * c2[2] - c1[2] * c2[1]))


class ControllerBatch:
    """FeedbackLinearizingController for B members: `kinds[b]` a ControllerKind (or its name), `centres[b]` an RbfCentres (SF-iDOBC)."""

    def __init__(self, cfg: ControllerConfig, vehicle: VehicleParams, kinds, centres=None,
                 nominal_rate_hz: float = 500.0, frame_dt_s: float | None = None, track_error=False):
        kinds = [ControllerKind.parse(k) for k in kinds]
        b = len(kinds)
        self.cfg, self.n = cfg, b
        self.mass, self.ix, self.iy, self.iz = (vehicle.mass_kg, vehicle.inertia_kg_m2.x, vehicle.inertia_kg_m2.y,
                                                vehicle.inertia_kg_m2.z)
        self.g = vehicle.gravity_m_s2
        self.nominal_dt_s = 1.0 / nominal_rate_hz
        self.dt_s = frame_dt_s if frame_dt_s is not None else self.nominal_dt_s
        self.min_cos_tilt = math.cos(math.radians(cfg.guard.max_tilt_deg))
        self.observer = np.array([k.has_observer for k in kinds], float)
        self.rbf_mask = np.array([k.has_rbf for k in kinds])
        self.has_rbf = bool(self.rbf_mask.any())
        self.law = cfg.rbf.adaptation
        self.law_param = cfg.rbf.law_parameter() if self.law != "paper" else None
        g = cfg.gains
        self.k_xyz, self.g_xyz, self.k_psi, self.g_psi = tuple(g.k_xyz), g.g_xyz, tuple(g.k_psi), g.g_psi
        self.p_xyz = rbf.lyapunov_p(g.k_xyz, cfg.rbf.q_diag_xyz)
        self.p_psi = rbf.lyapunov_p(g.k_psi, cfg.rbf.q_diag_psi)
        self.pb_xyz = [float(x) for x in self.p_xyz[:, -1]]
        self.pb_psi = [float(x) for x in self.p_psi[:, -1]]
        if self.law != "paper":
            self.norm_c_xyz = cfg.rbf.step_normalization / rbf.critical_step_gain(g.k_xyz, cfg.rbf.q_diag_xyz)
            self.norm_c_psi = cfg.rbf.step_normalization / rbf.critical_step_gain(g.k_psi, cfg.rbf.q_diag_psi)
        if self.has_rbf:
            if centres is None or any(c is None for k, c in zip(kinds, centres) if k.has_rbf):
                raise ValueError("SF-iDOBC needs RBF centres (train them with k-means, see README)")
            self._load_centres(kinds, centres)
        self.track_error = bool(track_error) or self.has_rbf
        self.held_steps = np.zeros(b, int)
        self.lost = np.zeros(b, bool)           # members held for good after a non-finite frame
        self.guarded_steps = np.zeros(b, int)
        self.started = False

    def _load_centres(self, kinds, centres):
        """Centres (L, 4, 3, B) / (L, 2, B) and widths (L, 3, B) / (L, B); members without an RBF get a dummy
        unit set (their weights stay 0: the update is masked)."""
        sizes = {len(c.centres[ch]) for k, c in zip(kinds, centres) if k.has_rbf for ch in c.centres}
        if len(sizes) != 1:
            raise ValueError("ControllerBatch: every channel of every member needs the same number of neurons")
        n_l = sizes.pop()
        b = self.n
        self.c_xyz = np.zeros((n_l, 4, 3, b))
        self.w_xyz = np.ones((n_l, 3, b))
        self.c_psi = np.zeros((n_l, 2, b))
        self.w_psi = np.ones((n_l, b))
        for j, (k, c) in enumerate(zip(kinds, centres)):
            if not k.has_rbf:
                continue
            for i, ch in enumerate("xyz"):
                self.c_xyz[:, :, i, j] = np.asarray(c.centres[ch], float)
                self.w_xyz[:, i, j] = np.asarray(c.widths[ch], float)
            self.c_psi[:, :, j] = np.asarray(c.centres["psi"], float)
            self.w_psi[:, j] = np.asarray(c.widths["psi"], float)
        self.theta_xyz = np.zeros((n_l, 3, b))
        self.theta_psi = np.zeros((n_l, b))
        self.n_neurons = n_l

    # -- one step ------------------------------------------------------------------------------------------
    def step(self, meas, ref):
        """(thrust N (B,), torques N m about body forward-left-up (3, B)) for telemetry (16, B) and reference
        ref = (x, y, z, psi) in the paper's frame; held / guarded steps are counted per member."""
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return self._step(meas, ref)

    def _step(self, meas, ref):
        finite = np.isfinite(meas).all(axis=0)
        pos, vel, eta, eta_dot, acc_ng = to_paper_frame(meas)
        m, g = self.mass, self.g
        first = not self.started
        if first:
            b = self.n
            self.started = True
            self.zeta = np.full(b, m * g)
            self.xi = np.zeros(b)
            self.u1bar = np.zeros(b)
            self.u1_sent = self.zeta.copy()
            self.psi_cont = eta[2].copy()
            dt = 0.0
        else:
            dt = self.dt_s
            self.zeta = self.zeta + (self.xi * dt + 0.5 * self.u1bar * dt * dt)
            self.xi = self.xi + self.u1bar * dt
        psi = eta[2]
        pc = self.psi_cont
        self.psi_cont = pc = pc + np.arctan2(np.sin(psi - pc), np.cos(psi - pc))
        phi, theta = eta[0], eta[1]
        terms = thrust_axis_terms(phi, theta, pc, *eta_dot)
        r3, r3_dot = terms[0], terms[4]
        zeta, xi = self.zeta, self.xi
        jerk_model = (r3_dot * zeta + r3 * xi) / m
        acc = np.array(acc_ng)
        acc_meas = acc.copy()
        acc_meas[2] = acc[2] - g
        resid = acc - r3 * (self.u1_sent / m)
        if first:
            self.resid_filt = resid
        h = dt if dt > 0 else self.nominal_dt_s
        a_f = 1.0 - math.exp(-h / self.cfg.observer.jerk_filter_time_constant_s)
        resid_rate = a_f * (resid - self.resid_filt) / h
        self.resid_filt = self.resid_filt + a_f * (resid - self.resid_filt)
        w = np.array([pos, vel, acc_meas, jerk_model + resid_rate])            # (4, 3, B)
        w_psi = np.array([pc, eta_dot[2]])                                     # (2, B)
        r_xyz = np.array(ref[:3], float).reshape(3, 1)
        r_psi = float(ref[3])
        if first:
            self._start_channels(w, w_psi, r_xyz, r_psi)
        v_xyz = self._channels_xyz(w, r_xyz, dt)
        v_psi = self._channel_psi(w_psi, r_psi, dt)
        u, guarded = self._solve(eta_dot, v_xyz, v_psi, terms, phi, theta, pc)
        self.u1bar = u[0]
        h = self.nominal_dt_s if first else dt
        thrust = self.zeta + self.xi * h / 2.0 + self.u1bar * h * h / 6.0
        self.u1_sent = thrust
        torque = np.array([u[1], u[2], u[3]])
        if not finite.all() or self.lost.any():
            self.lost |= ~finite
            held = self.lost
            thrust = np.where(held, m * g, thrust)
            torque = np.where(held, 0.0, torque)
            guarded = guarded & ~held
            self.held_steps += held
        self.guarded_steps += guarded
        return thrust, torque

    def _start_channels(self, w, w_psi, r_xyz, r_psi):
        b = self.n
        self.d_hat = np.zeros((3, b))
        self.last_w_n = w[3].copy()
        self.last_v = np.zeros((3, b))
        self.w_m = w.copy()
        self.last_ref = np.repeat(r_xyz, b, axis=1)
        self.e = np.zeros_like(w)
        self.v_nn = np.zeros((3, b))
        self.d_hat_psi = np.zeros(b)
        self.last_w_n_psi = w_psi[1].copy()
        self.last_v_psi = np.zeros(b)
        self.w_m_psi = w_psi.copy()
        self.last_ref_psi = np.full(b, r_psi)
        self.e_psi = np.zeros_like(w_psi)
        self.v_nn_psi = np.zeros(b)

    def _powers(self, dt):
        return dt, dt * dt / 2.0, dt ** 3 / 6.0, dt ** 4 / 24.0

    def _channels_xyz(self, w, r, dt):
        """_channel_step for x, y, z at once: observer, reference model (27), e, RBF and its update, v (25)."""
        if dt > 0.0:
            gain = (1.0 - math.exp(-self.cfg.observer.l_d_xyz * dt)) * self.observer
            self.d_hat = self.d_hat + gain * ((w[3] - self.last_w_n) / dt - self.last_v - self.d_hat)
            if self.track_error:
                a0, a1, a2, a3 = self.w_m
                k0, k1, k2, k3 = self.k_xyz
                c1, c2, c3, c4 = self._powers(dt)
                vo = self.g_xyz * self.last_ref - (k0 * a0 + k1 * a1 + k2 * a2 + k3 * a3)
                self.w_m = np.array([a0 + c1 * a1 + c2 * a2 + c3 * a3 + c4 * vo, a1 + c1 * a2 + c2 * a3 + c3 * vo,
                                     a2 + c1 * a3 + c2 * vo, a3 + c1 * vo])
                self.e = w - self.w_m
            if self.has_rbf:
                e = self.e
                s = self._activation(e, self.c_xyz, self.w_xyz)                # (L, 3, B)
                self.v_nn = (self.theta_xyz * s).sum(axis=0)
                p0, p1, p2, p3 = self.pb_xyz
                ep = e[0] * p0 + e[1] * p1 + e[2] * p2 + e[3] * p3
                self.theta_xyz = self._adapt(self.theta_xyz, s, ep, dt, self.cfg.rbf.lambda_xyz, e, self.p_xyz,
                                             self.norm_c_xyz if self.law != "paper" else 0.0)
        k0, k1, k2, k3 = self.k_xyz
        v = self.g_xyz * r - (k0 * w[0] + k1 * w[1] + k2 * w[2] + k3 * w[3]) - self.d_hat - self.v_nn
        self.last_w_n, self.last_v, self.last_ref = w[3], v, np.broadcast_to(r, v.shape)
        return v

    def _channel_psi(self, w, r, dt):
        if dt > 0.0:
            gain = (1.0 - math.exp(-self.cfg.observer.l_d_psi * dt)) * self.observer
            self.d_hat_psi = self.d_hat_psi + gain * ((w[1] - self.last_w_n_psi) / dt - self.last_v_psi
                                                      - self.d_hat_psi)
            if self.track_error:
                a0, a1 = self.w_m_psi
                c1, c2, _, _ = self._powers(dt)
                vo = self.g_psi * self.last_ref_psi - (self.k_psi[0] * a0 + self.k_psi[1] * a1)
                self.w_m_psi = np.array([a0 + c1 * a1 + c2 * vo, a1 + c1 * vo])
                self.e_psi = w - self.w_m_psi
            if self.has_rbf:
                e = self.e_psi
                s = self._activation(e, self.c_psi, self.w_psi)                # (L, B)
                self.v_nn_psi = (self.theta_psi * s).sum(axis=0)
                p0, p1 = self.pb_psi
                ep = e[0] * p0 + e[1] * p1
                self.theta_psi = self._adapt(self.theta_psi, s, ep, dt, self.cfg.rbf.lambda_psi, e, self.p_psi,
                                             self.norm_c_psi if self.law != "paper" else 0.0)
        k0, k1 = self.k_psi
        v = self.g_psi * r - (k0 * w[0] + k1 * w[1]) - self.d_hat_psi - self.v_nn_psi
        self.last_w_n_psi, self.last_v_psi, self.last_ref_psi = w[1], v, r
        return v

    def _activation(self, e, centres, widths):
        """rbf.activation per member: exp(-||e - mu|| / eta) (paper) or exp(-||e - mu||^2 / (2 eta^2))."""
        d2 = ((e[None] - centres) ** 2).sum(axis=1)
        if self.cfg.rbf.activation == "paper":
            return np.exp(-np.sqrt(d2) / widths)
        return np.exp(-d2 / (2.0 * widths * widths))

    def _adapt(self, theta, s, ep, h, lam, e, p, c):
        """rbf.adapt on arrays (the paper's law, Eq. 36, or a robust one); only SF-iDOBC members move."""
        step = h * lam * ep
        law, param = self.law, self.law_param
        if law == "paper":
            return theta + (step * self.rbf_mask) * s
        if c:
            step = step / (1.0 + c * h * lam * (s * s).sum(axis=0))
        step = step * self.rbf_mask
        if law in ("sigma", "emod"):
            x = h * lam * param if law == "sigma" else h * lam * param * np.abs(ep)
            x = np.broadcast_to(np.asarray(x, float), step.shape)
            nz = x != 0.0
            xs = np.where(nz, x, 1.0)
            a = np.where(nz, np.exp(-xs), 1.0)
            step = np.where(nz, step * (-np.expm1(-xs) / xs), step)
            a = np.where(self.rbf_mask, a, 1.0)
            return a * theta + step * s
        if law == "deadzone":
            n = e.shape[0]
            epe = sum(e[i] * sum(p[i, j] * e[j] for j in range(n)) for i in range(n))
            e_p_norm = np.sqrt(np.maximum(epe, 0.0))
            return np.where(e_p_norm > param, theta + step * s, theta)
        if law == "projection":
            new = theta + step * s
            norm = np.sqrt((new * new).sum(axis=0))
            return np.where(norm > param, new * (param / np.where(norm > 0, norm, 1.0)), new)
        raise ValueError(f"unknown adaptation law {law!r}")

    def _solve(self, eta_dot, v_xyz, v_psi, terms, phi, theta, psi):
        """linearization.solve per member: u = Delta^-1 (v - b) with the singularity guards."""
        m, ix, iy, iz = self.mass, self.ix, self.iy, self.iz
        guard = self.cfg.guard
        zeta = self.zeta
        low = zeta < guard.min_thrust_n
        guarded = low.copy()
        if low.any():
            zeta = np.where(low, guard.min_thrust_n, zeta)
        mc = self.min_cos_tilt
        tilt = (np.abs(np.cos(phi)) < mc) | (np.abs(np.cos(theta)) < mc)
        if tilt.any():
            lim = math.acos(mc)
            phi = np.where(tilt, np.clip(phi, -lim, lim), phi)
            theta = np.where(tilt, np.clip(theta, -lim, lim), theta)
            terms = thrust_axis_terms(phi, theta, psi, *eta_dot)
            guarded |= tilt
        r3, j_phi, j_theta, j_psi, r3_dot, hess = terms
        dphi, dtheta, dpsi = eta_dot
        f0 = dtheta * dpsi * (iy - iz) / ix
        f1 = dphi * dpsi * (iz - ix) / iy
        f2 = dphi * dtheta * (ix - iy) / iz
        kx, ky, kz = zeta / (m * ix), zeta / (m * iy), zeta / (m * iz)
        b = (zeta * (j_phi * f0 + j_theta * f1 + j_psi * f2 + hess) + 2.0 * r3_dot * self.xi) / m   # (3, B)
        u4 = (v_psi - f2) * iz
        rhs = v_xyz - b - (kz * j_psi) * u4
        c1, c2, c3 = r3 / m, kx * j_phi, ky * j_theta
        a = np.array([c1, rhs, c1, c1])          # (4, 3, B): the column sets of det(Delta) and Cramer's three
        bb = np.array([c2, c2, rhs, c2])
        cc = np.array([c3, c3, c3, rhs])
        d = _det3(a.transpose(1, 0, 2), bb.transpose(1, 0, 2), cc.transpose(1, 0, 2))   # (4, B)
        det = d[0]
        return (d[1] / det, d[2] / det, d[3] / det, u4), guarded

    # -- monitoring ----------------------------------------------------------------------------------------
    def theta_norms(self) -> np.ndarray:
        """(4, B): ||Theta|| per channel x, y, z, psi (0 without an RBF)."""
        if not self.has_rbf:
            return np.zeros((4, self.n))
        out = np.empty((4, self.n))
        out[:3] = np.sqrt((self.theta_xyz * self.theta_xyz).sum(axis=0))
        out[3] = np.sqrt((self.theta_psi * self.theta_psi).sum(axis=0))
        return out


def normalized_controls(thrust_n, torque_flu_nm, vehicle: VehicleParams) -> np.ndarray:
    """actuators.normalized_controls per member: (4, B) = roll, pitch, yaw torque (FRD), thrust, normalised and
    unclipped (the plant clips). A non-finite setpoint raises ValueError naming the members (a NaN must never
    reach the plant)."""
    lim = vehicle.max_torque_nm
    t = frd_from_flu(torque_flu_nm)
    vals = np.array([t[0] / lim.roll, t[1] / lim.pitch, t[2] / lim.yaw, thrust_n / vehicle.max_thrust_n])
    bad = ~np.isfinite(vals).all(axis=0)
    if bad.any():
        raise ValueError(f"non-finite setpoint for members {np.flatnonzero(bad).tolist()}")
    return vals
