"""SF (Eq. 16), SF-DOBC (Eqs. 18-22) and SF-iDOBC (Eqs. 25-36) on the feedback-linearized quadrotor.

One object, one interface for all three, and for a user's own controller (`Controller`, docs/controllers.md):
`step(measurement, reference) -> Setpoint`, the time step taken from the measurement's time stamps. The controller sees only what a vehicle measures (position, velocity,
attitude, body rates, IMU specific force). Per channel j in {x, y, z, psi}, w_j = [q, q', q'', q'''] or
[psi, psi'] is built as:
    q, q'  : measured position and velocity;
    q''    : measured acceleration R f - g e_z (accelerometer);
    q'''   : model jerk (r3' zeta + r3 xi)/m plus a dirty derivative s/(tau s + 1) of the residual
             r = (accelerometer - model acceleration r3 u1/m): so the observer can see a force.
Observer (L = L_d B^+, Z = d_hat - L_d w_n): d_hat' = L_d (w_n' - v - d_hat), discretised exactly for a
ZOH v: d_hat_k = d_hat_{k-1} + (1 - exp(-L_d dt)) ((w_n,k - w_n,k-1)/dt - v_{k-1} - d_hat_{k-1}).
Reference model (27): w_m,k = Ad w_m,k-1 + Bd v_o(w_m,k-1), Ad, Bd the ZOH discretisation of the chain at dt,
started at w_m(0) = w(0). Control v = v_o - d_hat - v_nn (25).
RBF weights: Eq. (36) by explicit Euler at the control step (cfg.rbf.adaptation = "paper", the default), or one of
the robust laws of rbf.adapt (sigma, emod, projection, deadzone; docs/adaptation.md). `monitor()` reports per
channel ||Theta||, V_e = e^T P e / 2 and the Lyapunov function V of Eq. (38) with Theta* taken as 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import mul, sub

import numpy as np
from scipy.linalg import expm
from vehicle_interface.vehicle import VehicleParams

from . import rbf
from .config import ControllerConfig
from .kinds import ControllerKind
from .linearization import Airframe, output_derivatives, solve, thrust_axis_terms
from .measurement import Measurement, to_paper_frame

CHANNELS = ("x", "y", "z", "psi")


@dataclass(frozen=True)
class Reference:
    """Desired output R: position (m, the paper's z-up frame) and yaw (rad, z-up: counter-clockwise)."""
    pos_m: tuple
    yaw_rad: float


@dataclass
class Setpoint:
    thrust_n: float
    torque_nm: tuple          # about body forward, left, up (the paper's frame)
    guarded: bool = False     # the singularity guard acted
    held: bool = False        # a safe hover setpoint was held instead of the control law (bad measurement)
    reason: str = ""


@dataclass
class RbfCentres:
    """Centres (l x n) and widths (l) per channel, from k-means (see rbf.kmeans_centres)."""
    centres: dict
    widths: dict

    def to_dict(self):
        return {ch: {"centres": [list(map(float, c)) for c in self.centres[ch]],
                     "widths": [float(w) for w in self.widths[ch]]} for ch in CHANNELS}

    @classmethod
    def from_dict(cls, data, source="centres"):
        centres, widths = {}, {}
        for ch in CHANNELS:
            if ch not in data:
                raise ValueError(f"{source}: missing key '{ch}'")
            n = 2 if ch == "psi" else 4
            c = [list(map(float, row)) for row in data[ch]["centres"]]
            w = [float(x) for x in data[ch]["widths"]]
            if not c or any(len(row) != n for row in c) or len(w) != len(c) or min(w) <= 0:
                raise ValueError(f"{source}: '{ch}' needs centres of length {n} and as many positive widths")
            centres[ch], widths[ch] = c, w
        return cls(centres, widths)


@dataclass
class ChannelState:
    """Everything one channel remembers between steps, and its RBF constants (SF-iDOBC)."""
    n: int
    k: list
    g: float
    l_d: float
    d_hat: float = 0.0
    last_w_n: float = 0.0
    last_v: float = 0.0
    w_m: list = field(default_factory=list)
    last_ref: float = 0.0
    theta: list = field(default_factory=list)
    e: tuple = ()
    v_nn: float = 0.0
    lam: float = 0.0                                  # adaptation gain lambda of Eq. (36)
    p_b: list = field(default_factory=list)           # P B, the last column of P (Eq. 30)
    activation: object = None                         # e -> S, Eq. (31) with this channel's centres and widths
    gain_dt: float = 0.0                              # the dt of `gain` (observer gain, cached per dt)
    gain: float = 0.0                                 # 1 - exp(-L_d dt)


class Controller:
    """The controller interface every process and in-process flight drives (specified in docs/controllers.md).

    Built as `cls(vehicle=VehicleParams, nominal_rate_hz=float)` by offboard_ctrl.selection for
    `--controller package.module:Class`. `step(meas, ref)`: one control step on a new telemetry frame (NED/FRD as
    on the wire; `to_paper_frame(meas)` gives the paper's z-up view) to the reference (z-up position, yaw) ->
    Setpoint (thrust N along body up, torques N m about body forward, left, up); the time step is the difference
    of the frames' `time_usec`. `reset()`: forget all state (the next step is a first step). `hover_setpoint`:
    what is sent when a step cannot be trusted. `log_values()`: 12 numbers for controller.csv ([] logs nan).
    """
    kind = "custom"          # the name in logs and summaries (the loader sets the --controller text)
    vehicle: VehicleParams

    def step(self, meas: Measurement, ref: Reference) -> Setpoint:
        raise NotImplementedError

    def reset(self) -> None:
        """Forget all state; the next step() is a first step."""

    def hover_setpoint(self, reason: str) -> Setpoint:
        return Setpoint(self.vehicle.mass_kg * self.vehicle.gravity_m_s2, (0.0, 0.0, 0.0), held=True, reason=reason)

    def log_values(self) -> list:
        """d_hat, v_nn, ||Theta|| per channel x, y, z, psi (12 numbers) or [] (logged as nan)."""
        return []


class FeedbackLinearizingController(Controller):
    """SF, SF-DOBC or SF-iDOBC (`kind`), the paper's gains by default."""

    def __init__(self, cfg: ControllerConfig, vehicle: VehicleParams, kind: str | None = None,
                 centres: RbfCentres | None = None, nominal_rate_hz: float = 500.0, track_error: bool = False):
        """`track_error` runs the reference model (27) and keeps e = w - w_m for any kind (k-means Step 1)."""
        self.kind = ControllerKind.parse(kind or cfg.controller)
        if self.kind.has_rbf and centres is None:
            raise ValueError("SF-iDOBC needs RBF centres (train them with k-means, see README)")
        self.cfg, self.vehicle, self.centres = cfg, vehicle, centres
        self.track_error = track_error or self.kind.has_rbf
        self.air = Airframe(vehicle.mass_kg, vehicle.inertia_kg_m2.x, vehicle.inertia_kg_m2.y,
                            vehicle.inertia_kg_m2.z, vehicle.gravity_m_s2)
        self.nominal_dt_s = 1.0 / nominal_rate_hz
        self.min_cos_tilt = math.cos(math.radians(cfg.guard.max_tilt_deg))
        self._p_b, self._p, self._norm_c = {}, {}, {}
        for ch in CHANNELS:
            k, q = (cfg.gains.k_psi, cfg.rbf.q_diag_psi) if ch == "psi" else (cfg.gains.k_xyz, cfg.rbf.q_diag_xyz)
            p = rbf.lyapunov_p(k, q)
            self._p[ch] = p.tolist()
            self._p_b[ch] = [float(x) for x in p[:, -1]]   # P B: the last column of P
            if cfg.rbf.adaptation != "paper":              # robust laws: normalised step, c = kappa / g_crit
                # a python float, so Theta stays python floats (numpy scalars would reach controller.csv as np.float64(..))
                self._norm_c[ch] = float(cfg.rbf.step_normalization / rbf.critical_step_gain(k, q))
        self._observer = self.kind.has_observer       # d_hat: SF-DOBC and SF-iDOBC
        self._adaptive = self.kind.has_rbf            # RBF compensator v_nn
        self._min_thrust_n = cfg.guard.min_thrust_n
        self._jerk_tau_s = cfg.observer.jerk_filter_time_constant_s
        self._law = cfg.rbf.adaptation
        self._law_param = cfg.rbf.law_parameter() if self._law != "paper" else None
        self._zoh_cache = {}
        self._powers_dt, self._powers_c = None, None
        self.started = False

    # -- state ---------------------------------------------------------------------------------------------
    def _new_channel(self, ch, w, ref):
        g = self.cfg.gains
        k, gg = (list(g.k_psi), g.g_psi) if ch == "psi" else (list(g.k_xyz), g.g_xyz)
        l_d = self.cfg.observer.l_d_psi if ch == "psi" else self.cfg.observer.l_d_xyz
        n = len(k)
        lam = self.cfg.rbf.lambda_psi if ch == "psi" else self.cfg.rbf.lambda_xyz
        nn, act = 0, None
        if self.centres is not None:
            cen, wid = self.centres.centres[ch], self.centres.widths[ch]
            nn, act = len(cen), rbf.activation_function(cen, wid, self.cfg.rbf.activation)
        return ChannelState(n, k, gg, l_d, 0.0, w[-1], 0.0, list(w), ref, [0.0] * nn, (0.0,) * n, 0.0,
                            lam, self._p_b[ch], act)

    def _reference_model_step(self, c: ChannelState, dt: float) -> list:
        """w_m,k = Ad w_m,k-1 + Bd v_o(w_m,k-1): the chain's exact ZOH, Ad[i][j] = dt^(j-i)/(j-i)!,
        Bd[i] = dt^(n-i)/(n-i)!, unrolled for n = 4 and 2 (it runs every control step)."""
        wm = c.w_m
        if c.n == 4:
            a0, a1, a2, a3 = wm
            k0, k1, k2, k3 = c.k
            c1, c2, c3, c4 = self._powers_c if dt == self._powers_dt else self._powers(dt)
            vo = c.g * c.last_ref - (k0 * a0 + k1 * a1 + k2 * a2 + k3 * a3)
            return [a0 + c1 * a1 + c2 * a2 + c3 * a3 + c4 * vo, a1 + c1 * a2 + c2 * a3 + c3 * vo,
                    a2 + c1 * a3 + c2 * vo, a3 + c1 * vo]
        if c.n == 2:
            a0, a1 = wm
            c1, c2, _, _ = self._powers_c if dt == self._powers_dt else self._powers(dt)
            vo = c.g * c.last_ref - (c.k[0] * a0 + c.k[1] * a1)
            return [a0 + c1 * a1 + c2 * vo, a1 + c1 * vo]
        ad, bd = self._zoh(c.n, dt)
        vo = c.g * c.last_ref - sum(map(mul, c.k, wm))
        return [sum(map(mul, row, wm)) + b * vo for row, b in zip(ad, bd)]

    def _powers(self, dt: float):
        """(dt, dt^2/2, dt^3/6, dt^4/24), cached for the last dt."""
        if dt != self._powers_dt:
            self._powers_dt = dt
            self._powers_c = (dt, dt * dt / 2.0, dt ** 3 / 6.0, dt ** 4 / 24.0)
        return self._powers_c

    def _zoh(self, n, dt):
        key = (n, dt)
        if key not in self._zoh_cache:
            a, b = rbf.chain_matrices(n)
            big = np.zeros((n + 1, n + 1))
            big[:n, :n], big[:n, n:] = a, b
            e = expm(big * dt)
            self._zoh_cache[key] = (e[:n, :n].tolist(), e[:n, n].tolist())   # python floats: fast scalar math
        return self._zoh_cache[key]

    def reset(self) -> None:
        """Forget the flight: observer, reference model, weights and the dynamic extension start again."""
        self.started = False
        self.channels = {}

    # -- one step ------------------------------------------------------------------------------------------
    def hover_setpoint(self, reason: str) -> Setpoint:
        return Setpoint(self.air.mass_kg * self.air.gravity_m_s2, (0.0, 0.0, 0.0), held=True, reason=reason)

    def step(self, meas: Measurement, ref: Reference) -> Setpoint:
        if not meas.is_finite():
            return self.hover_setpoint("non-finite telemetry")
        st = to_paper_frame(meas)
        air = self.air
        if not self.started:
            self._start(meas, st)
            dt = 0.0
        else:
            dt = (meas.time_usec - self.time_usec) * 1e-6
            if dt <= 0.0:
                return self.hover_setpoint("telemetry time did not advance")
            # dynamic extension: integrate zeta, xi over the last interval with the u1bar that was held
            self.zeta += self.xi * dt + 0.5 * self.u1bar * dt * dt
            self.xi += self.u1bar * dt
        self.time_usec = meas.time_usec
        psi = st.eta_rad[2]
        self.psi_cont += math.atan2(math.sin(psi - self.psi_cont), math.cos(psi - self.psi_cont))
        eta = (st.eta_rad[0], st.eta_rad[1], self.psi_cont)
        eta_dot = st.eta_dot_rad_s

        # measured acceleration R f - g e_z, residual against the model, its dirty derivative
        terms = thrust_axis_terms(*eta, *eta_dot)
        _, jerk_model = output_derivatives(terms, self.zeta, self.xi, air)
        r3, f = terms[0], st.accel_nongrav_m_s2
        # residual against the model acceleration with the thrust actually sent over the last interval
        k = self.u1_sent / air.mass_kg
        resid = (f[0] - r3[0] * k, f[1] - r3[1] * k, f[2] - r3[2] * k)
        if dt == 0.0:
            self.resid_filt = resid
        # dirty derivative s/(tau s + 1): r_f low-passes r, and the rate is the forward difference of r_f,
        # (r_f,k+1 - r_f,k)/dt = a (r_k - r_f,k)/dt, which has unit gain on ramps for any dt/tau
        h = dt if dt > 0 else self.nominal_dt_s
        a_f = 1.0 - math.exp(-h / self._jerk_tau_s)
        rf = self.resid_filt
        d0, d1, d2 = resid[0] - rf[0], resid[1] - rf[1], resid[2] - rf[2]    # r_k - r_f,k
        self.resid_filt = (rf[0] + a_f * d0, rf[1] + a_f * d1, rf[2] + a_f * d2)

        pos, vel = st.pos_m, st.vel_m_s
        ws = ([pos[0], vel[0], f[0], jerk_model[0] + a_f * d0 / h],
              [pos[1], vel[1], f[1], jerk_model[1] + a_f * d1 / h],
              [pos[2], vel[2], f[2] - air.gravity_m_s2, jerk_model[2] + a_f * d2 / h],
              [self.psi_cont, eta_dot[2]])
        refs = (ref.pos_m[0], ref.pos_m[1], ref.pos_m[2], ref.yaw_rad)

        if dt == 0.0:
            self.channels = {ch: self._new_channel(ch, w, r) for ch, w, r in zip(CHANNELS, ws, refs)}
        v = [self._channel_step(ch, w, r, dt) for ch, w, r in zip(CHANNELS, ws, refs)]

        u, guarded = solve(eta, eta_dot, self.zeta, self.xi, v, air, self._min_thrust_n, self.min_cos_tilt, terms)
        self.u1bar = u[0]
        h = self.last_dt_s if dt == 0.0 else dt
        self.last_dt_s = h
        # thrust held over the next interval: the mean of zeta(t) over it
        thrust = self.zeta + self.xi * h / 2.0 + self.u1bar * h * h / 6.0
        self.u1_sent = thrust
        return Setpoint(thrust, (u[1], u[2], u[3]), guarded=guarded)

    def _start(self, meas, st):
        air = self.air
        self.started = True
        self.zeta = air.mass_kg * air.gravity_m_s2     # hover thrust: Delta is singular at zeta = 0
        self.xi = 0.0
        self.u1bar = 0.0
        self.u1_sent = self.zeta
        self.psi_cont = st.eta_rad[2]
        self.last_dt_s = self.nominal_dt_s

    def _channel_step(self, ch, w, r, dt):
        c: ChannelState = self.channels[ch]
        if dt > 0.0 and self._observer:
            if dt != c.gain_dt:
                c.gain_dt, c.gain = dt, 1.0 - math.exp(-c.l_d * dt)
            c.d_hat += c.gain * ((w[-1] - c.last_w_n) / dt - c.last_v - c.d_hat)
        if self.track_error:
            if dt > 0.0:
                c.w_m = self._reference_model_step(c, dt)
            c.e = tuple(map(sub, w, c.w_m))
        if self._adaptive:
            e, theta = c.e, c.theta
            s = c.activation(e)
            c.v_nn = sum(map(mul, theta, s))
            h = dt if dt > 0.0 else self.nominal_dt_s
            ep = sum(map(mul, e, c.p_b))                     # e^T P B
            if self._law == "paper":
                step = h * c.lam * ep
                c.theta = [t + step * si for t, si in zip(theta, s)]
            else:
                e_p_norm = math.sqrt(max(self._e_p_e(ch, e), 0.0)) if self._law == "deadzone" else 0.0
                c.theta = rbf.adapt(theta, s, ep, h, c.lam, self._law, self._law_param, self._norm_c[ch], e_p_norm)
        v = c.g * r - sum(map(mul, c.k, w)) - c.d_hat - c.v_nn
        c.last_w_n, c.last_v, c.last_ref = w[-1], v, r
        return v

    # -- monitoring ----------------------------------------------------------------------------------------
    def _e_p_e(self, ch, e):
        return sum(ei * sum(map(mul, row, e)) for ei, row in zip(e, self._p[ch]))

    def log_values(self) -> list:
        """monitor()'s d_hat, v_nn, theta_norm of each channel in CHANNELS order, flat (what controller.csv logs,
        without the Lyapunov terms); [] before the first step."""
        channels = getattr(self, "channels", None)
        if not channels:
            return []
        out = []
        for ch in CHANNELS:
            c = channels[ch]
            out += (c.d_hat, c.v_nn, math.sqrt(sum(t * t for t in c.theta)))
        return out

    def monitor(self) -> dict:
        """Per channel: d_hat, v_nn, theta_norm = ||Theta||, v_e = e^T P e / 2 and v = v_e + ||Theta||^2 / (2 lambda).

        v is the Lyapunov function of Eq. (38) with the unknown ideal weights Theta* taken as 0 (so it measures
        ||Theta|| itself, not the weight error); Theorem 1 says it does not increase for the paper's law
        when the disturbance is exactly representable; a steadily growing v flags weight drift.
        Channels without an RBF (SF, SF-DOBC) report theta_norm 0 and v = v_e (e = 0 unless tracked).
        """
        out = {}
        for ch, c in getattr(self, "channels", {}).items():
            lam = self.cfg.rbf.lambda_psi if ch == "psi" else self.cfg.rbf.lambda_xyz
            th2 = sum(t * t for t in c.theta)
            v_e = 0.5 * self._e_p_e(ch, c.e)
            out[ch] = {"d_hat": c.d_hat, "v_nn": c.v_nn, "theta_norm": math.sqrt(th2),
                       "v_e": v_e, "v": v_e + th2 / (2.0 * lam)}
        return out
