"""The plant's ground-truth log: one row per frame, MAVLink-native frames (NED, FRD). Pure row building.

Row k holds the true state at time t_k and the inputs applied over [t_k, t_k+1); the wind force is the
disturbance force acting at t_k (world NED, N) and, for the matched coupling, the force whose d = F/m is
injected. `saturated` is 1 when the setpoint was clipped (PlantSim.apply_setpoint) or a rotor was.
"""
from __future__ import annotations

from vehicle_interface.frames import flip_euler, frd_from_flu, ned_from_zup

from .plant import PlantSim

COLUMNS = ("time_s",
           "pos_n_m", "pos_e_m", "pos_d_m", "vel_n_m_s", "vel_e_m_s", "vel_d_m_s",
           "roll_rad", "pitch_rad", "yaw_rad", "dphi_rad_s", "dtheta_rad_s", "dpsi_rad_s",
           "thrust_n", "torque_roll_nm", "torque_pitch_nm", "torque_yaw_nm",
           "wind_force_n_n", "wind_force_e_n", "wind_force_d_n", "gust_u_m_s", "gust_v_m_s", "gust_w_m_s",
           "saturated")


def groundtruth_row(plant: PlantSim) -> tuple:
    s = plant.state
    u = plant.u_applied
    return (plant.time_s, *ned_from_zup(s[0:3]), *ned_from_zup(s[3:6]), *flip_euler(s[6], s[7], s[8]),
            *flip_euler(s[9], s[10], s[11]), u[0], *frd_from_flu(u[1:4]),
            *ned_from_zup(plant.wind.state.force_zup_n), *plant.wind.state.gust_uvw_m_s,
            1.0 if plant.saturated else 0.0)
