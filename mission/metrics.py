"""IAE per axis, Eq. (42), from a ground-truth log and a mission plan. Pure.

IAE = integral |R(t) - q(t)| dt, by the trapezoid rule on each frame interval [t_k, t_k+1) with the
reference of that interval (so a reference step at t_k costs nothing spurious). Positions in the paper's
frame (|E| is the same in NED); yaw in the z-up sense, unwrapped.
"""
from __future__ import annotations

import numpy as np


def _iae(err: np.ndarray, t: np.ndarray) -> float:
    """err[k, 0] = |R_k - q_k|, err[k, 1] = |R_k - q_k+1| for intervals k."""
    dt = np.diff(t)
    return float(np.sum(dt * 0.5 * (err[:, 0] + err[:, 1])))


def iae_per_axis(log: dict, plan, include_psi: bool = True, from_s: float = 0.0) -> dict:
    """{'x': .., 'y': .., 'z': .., 'psi': ..} over the log (rows at frame times) from time `from_s` on."""
    keep = np.asarray(log["time_s"], float) >= from_s - 1e-9
    log = {k: np.asarray(v)[keep] for k, v in log.items()}
    t = np.asarray(log["time_s"], float)
    pos = np.column_stack([log["pos_n_m"], -np.asarray(log["pos_e_m"]), -np.asarray(log["pos_d_m"])])
    psi = np.unwrap(-np.asarray(log["yaw_rad"], float))
    refs = [plan.reference_at(tk) for tk in t[:-1]]
    rpos = np.array([r[0] for r in refs])
    rpsi = np.array([r[1] for r in refs])
    out = {}
    for i, axis in enumerate("xyz"):
        err = np.column_stack([np.abs(rpos[:, i] - pos[:-1, i]), np.abs(rpos[:, i] - pos[1:, i])])
        out[axis] = _iae(err, t)
    if include_psi:
        err = np.column_stack([np.abs(rpsi - psi[:-1]), np.abs(rpsi - psi[1:])])
        out["psi"] = _iae(err, t)
    return out


def mission_frame_log(log: dict, start_time_s: float, shift_ned_m, duration_s: float) -> dict:
    """The rows of `log` (time_s, pos_n_m, pos_e_m, pos_d_m, ...) in the mission's own time and place, for a
    mission flown relative to where it began: mission time t - start_time_s (the autopilot's clock at the mode
    switch), mission position pos + shift_ned_m (the mission's start minus the switch point). Rows with
    0 <= mission time <= duration_s; the other columns as they are, so iae_per_axis scores it against the plan."""
    t = np.asarray(log["time_s"], float) - start_time_s
    keep = (t >= -1e-9) & (t <= duration_s + 1e-9)
    out = {k: np.asarray(v)[keep] for k, v in log.items()}
    out["time_s"] = t[keep]
    for key, shift in zip(("pos_n_m", "pos_e_m", "pos_d_m"), shift_ned_m):
        out[key] = np.asarray(log[key], float)[keep] + shift
    return out
