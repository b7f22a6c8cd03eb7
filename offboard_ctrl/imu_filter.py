"""The accelerometer's measurement path through a real autopilot (docs/real_autopilot.md, "Noisy IMUs on real
autopilots"). Pure: state in, new state out; no IO.

The controllers read the specific force f (FRD, m/s^2) twice: as the acceleration row q'' and, through a dirty
derivative of (f - model acceleration), as the jerk row q''' that the disturbance observer differentiates once
more. A real IMU's white noise (PX4 SIH: 0.97 m/s^2 per axis at 250 Hz) reaches the body-rate setpoint through
that chain amplified about 1/tau_jerk * k3 * T / g; the paper's simulation had none.

`AccelFilter` low-passes the specific force with `order` identical first-order sections (a critically damped
filter: no overshoot on a step), each y <- y + (1 - exp(-dt / tau_s)) (x - y), exact for a sample held over dt,
so any sample interval is right. The sections' tau_s puts the whole filter's -3 dB point at `cutoff_hz`:
|H(j w_c)|^2 = (1 + (w_c tau_s)^2)^(-order) = 1/2 -> tau_s = sqrt(2^(1/order) - 1) / (2 pi cutoff_hz); its
low-frequency delay is order * tau_s. mode:
- "off": f unchanged (the paper's path, the generic sitl link's);
- "lowpass": y = LPF(f);
- "complementary": y = f_model + LPF(f - f_model), f_model = (0, 0, -thrust_n / mass_kg) the specific force the
  commanded collective thrust gives (FRD): the thrust's own step passes unfiltered and undelayed, only the part
  the model does not explain (disturbance, drag, the autopilot's thrust error, the noise) is low-passed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

MODES = ("off", "lowpass", "complementary")


def section_time_constant_s(cutoff_hz: float, order: int) -> float:
    """tau_s of each of `order` identical first-order sections so the cascade is -3 dB at cutoff_hz."""
    return math.sqrt(2.0 ** (1.0 / order) - 1.0) / (2.0 * math.pi * cutoff_hz)


def amplitude_response(freq_hz: float, cutoff_hz: float, order: int) -> float:
    """|H(j 2 pi f)| of the cascade (continuous time)."""
    wt = 2.0 * math.pi * freq_hz * section_time_constant_s(cutoff_hz, order)
    return (1.0 + wt * wt) ** (-order / 2.0)


@dataclass(frozen=True)
class AccelFilterState:
    """The sections' outputs (order tuples of 3, FRD m/s^2) and the last sample's time (us); empty before any."""
    sections: tuple = ()
    time_usec: int | None = None


class AccelFilter:
    """Specific force f (FRD m/s^2) at the IMU's rate -> the filtered f the controller reads (module docstring)."""

    def __init__(self, mode: str, cutoff_hz: float, order: int, mass_kg: float, gravity_m_s2: float):
        if mode not in MODES:
            raise ValueError(f"accelerometer filter mode must be one of {', '.join(MODES)}, got {mode!r}")
        if mode != "off" and not (cutoff_hz > 0 and order >= 1):
            raise ValueError(f"accelerometer filter {mode}: cutoff_hz > 0 and order >= 1 needed")
        self.mode, self.cutoff_hz, self.order, self.mass_kg = mode, cutoff_hz, order, mass_kg
        self.hover_thrust_n = mass_kg * gravity_m_s2
        self.tau_s = section_time_constant_s(cutoff_hz, order) if mode != "off" else 0.0

    def model_specific_force(self, thrust_n: float | None) -> tuple:
        """What the collective thrust alone gives, FRD: (0, 0, -thrust / m) (None: none commanded yet, the hover
        thrust m g); zero unless complementary."""
        if self.mode != "complementary":
            return (0.0, 0.0, 0.0)
        return (0.0, 0.0, -(self.hover_thrust_n if thrust_n is None else thrust_n) / self.mass_kg)

    def step(self, state: AccelFilterState, f_frd: tuple, time_usec: int, thrust_n: float | None):
        """(new state, filtered f) for a sample f at time_usec, the thrust commanded over the interval being
        thrust_n. The first sample starts the sections at it (no start transient); a sample not newer than the
        last leaves the state unchanged."""
        if self.mode == "off":
            return state, tuple(f_frd)
        m = self.model_specific_force(thrust_n)
        x = (f_frd[0] - m[0], f_frd[1] - m[1], f_frd[2] - m[2])
        if state.time_usec is None:
            sections = (x,) * self.order
        elif time_usec <= state.time_usec:
            y = state.sections[-1]
            return state, (y[0] + m[0], y[1] + m[1], y[2] + m[2])
        else:
            a = 1.0 - math.exp(-(time_usec - state.time_usec) * 1e-6 / self.tau_s)
            out, u = [], x
            for s in state.sections:
                s = (s[0] + a * (u[0] - s[0]), s[1] + a * (u[1] - s[1]), s[2] + a * (u[2] - s[2]))
                out.append(s)
                u = s
            sections = tuple(out)
        y = sections[-1]
        return AccelFilterState(sections, time_usec), (y[0] + m[0], y[1] + m[1], y[2] + m[2])
