"""The plant's own safety: stale setpoints refused, the position hold within a few frames of a setpoint loss
and the hold-position-and-descend failsafe (sitl_plant.failsafe), and the crash end state (exit 4, `crashed`
in summary.json, a STATUSTEXT) for a tilt, a ground impact, a box exit and a non-finite state, in lockstep and
realtime (over MemoryTransport)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sitl_plant.crash import crash_reason
from sitl_plant.config import load_plant_config
from sitl_plant.dynamics import hover_state
from sitl_plant.failsafe import FAILSAFE_DIALECT, FailsafeGains, PositionHold
from sitl_plant.ground import Touchdown
from sitl_plant.inner_loops import gains_for
from sitl_plant.groundtruth import COLUMNS
from sitl_plant.logs import GROUNDTRUTH_FILE
from sitl_plant.plant import PlantSim
from sitl_plant.process import EXIT_CRASHED, EXIT_OK
from sitl_plant.telemetry import fields_from_sensors
from vehicle_interface.logformat import open_log_read
from vehicle_interface.waypoints import FlightBox

from test_plant_loop import HOVER, VEHICLE, _cfg, fly

FRAME_S = 0.002
LEVEL = [0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0]


def _gt(log_dir) -> dict:
    with open_log_read(log_dir / GROUNDTRUTH_FILE) as f:
        arr = np.loadtxt(f, delimiter=",", skiprows=1, ndmin=2)
    return {name: arr[:, i] for i, name in enumerate(COLUMNS)}


# -- the one crash rule ------------------------------------------------------------------------------------------

def test_crash_reason_names_each_condition():
    box = FlightBox()
    assert crash_reason(LEVEL, [], box, 60.0) is None
    nan = list(LEVEL)
    nan[4] = math.nan
    assert "non-finite state" in crash_reason(nan, [], box, 60.0)
    td = Touchdown(1.0, 5.0, 3.0, (0.0, 0.0, 0.0), True, "impact speed 5.00 m/s > 3 m/s")
    assert crash_reason(LEVEL, [td], box, 60.0).startswith("ground impact: crashed at t=1.000 s")
    assert crash_reason(LEVEL, [replace(td, crash=False)], box, 60.0) is None
    tilted = list(LEVEL)
    tilted[6], tilted[7] = math.radians(45.0), math.radians(40.0)     # acos(cos 45 cos 40) = 57.2 deg
    assert crash_reason(tilted, [], box, 60.0) is None
    tilted[7] = math.radians(45.0)                                     # acos(0.5) = 60.0 deg + a little
    tilted[6] = math.radians(45.1)
    assert "tilt 60.1 deg > crash.max_tilt_deg 60 deg" == crash_reason(tilted, [], box, 60.0)
    far = list(LEVEL)
    far[0] = 10_001.0
    assert "left the flight box" in crash_reason(far, [], box, 60.0)
    far[0], far[2] = 0.0, 1_000.5
    assert "above home" in crash_reason(far, [], box, 60.0)


def _hold_flight(wind, start_alt_m, duration_s, descend_after_s=math.inf, seed=1):
    """PositionHold (sitl_plant.failsafe) flying PlantSim (paper fidelity) on its true state, as the realtime
    clock does: hold from t = 0, descend from descend_after_s until landed. Rows t, pos_ned (3), |wind force
    xy| (N), and the plant."""
    cfg = replace(load_plant_config(), wind=replace(load_plant_config().wind, **wind))
    sim = PlantSim(cfg, VEHICLE, hover_state((0.0, 0.0, start_alt_m)), seed)
    fs = PositionHold(VEHICLE)
    dt = cfg.physics_steps_per_frame / cfg.physics_rate_hz
    rows = []
    for k in range(int(round(duration_s / dt))):
        est = fields_from_sensors(sim.true_frame())
        f = sim.wind.state.force_zup_n
        rows.append((k * dt, *est.pos_ned_m, math.hypot(f[0], f[1])))
        if sim.landed:
            break
        sim.apply_physical(fs.hold(est, dt) if k * dt < descend_after_s else fs.descend(est, dt))
        sim.step_frame()
    return np.array(rows), sim


def _static_deflection_bound_m(rows) -> float:
    """The position loop is a spring of stiffness m Kp_pos Kp_vel (N/m, docs/autopilot.md): the largest
    horizontal wind force seen over it bounds the horizontal error (tests/sitl_plant/test_inner_loops.py)."""
    g = gains_for(FAILSAFE_DIALECT)
    return rows[:, 4].max() / (VEHICLE.mass_kg * g.pos_p_xy * g.vel_pid_xy[0])


def test_the_hold_at_rest_is_hover_thrust_and_no_torque():
    fs = PositionHold(VEHICLE)
    sim = PlantSim(load_plant_config(), VEHICLE, hover_state((0.0, 0.0, 2.0)), 1)
    thrust, tx, ty, tz = fs.hold(fields_from_sensors(sim.true_frame()), FRAME_S)
    assert thrust == pytest.approx(VEHICLE.mass_kg * VEHICLE.gravity_m_s2, rel=1e-12)
    assert max(abs(tx), abs(ty), abs(tz)) < 1e-12
    assert fs.target.pos_ned_m == pytest.approx((0.0, 0.0, -2.0))


def test_true_frame_draws_no_imu_noise():
    cfg = load_plant_config()
    cfg = replace(cfg, imu=replace(cfg.imu, accel_noise_std_m_s2=0.1, gyro_noise_std_rad_s=0.01))
    a, b = (PlantSim(cfg, VEHICLE, hover_state((0.0, 0.0, 2.0)), 7) for _ in range(2))
    truth = a.true_frame()
    assert truth.omega_flu_rad_s == (0.0, 0.0, 0.0) and truth.pos_zup_m == pytest.approx((0.0, 0.0, 2.0))
    assert a.sensors() == b.sensors()                      # the noise stream is where it was
    assert a.sensors().omega_flu_rad_s != a.true_frame().omega_flu_rad_s


def test_the_hold_keeps_its_position_in_moderate_wind():
    """Moderate turbulence + 6 m/s mean for 5 s: the paper model has no drag on its own motion, so only the
    position loop holds it (the old level hold drifted without limit). Bound: the inner loops' measured hold
    error in that wind, 1.33-1.37 m (docs/autopilot.md), within 1.5 m; the altitude within 0.25 m."""
    rows, sim = _hold_flight({"turbulence": "moderate", "mean_speed_m_s": 6.0}, 10.0, 5.0)
    err = np.hypot(rows[:, 1], rows[:, 2])
    assert err.max() < min(1.5, _static_deflection_bound_m(rows)) and np.abs(rows[:, 3] + 10.0).max() < 0.25, (err.max(), rows[:, 3].min())
    assert err[-1] < 1.5 and not sim.touchdowns


@pytest.mark.parametrize("wind", [{"turbulence": "light", "mean_speed_m_s": 0.0},
                                  {"turbulence": "light", "mean_speed_m_s": 5.0}])
def test_the_failsafe_descent_lands_at_the_hold_point(wind):
    """Hold 1 s at 3 m, then hold position and descend at FailsafeGains.descend_m_s: a landing (not a crash:
    ground.crash_speed_m_s) at about the descent speed, within the position loop's static deflection of the
    hold point all the way down (measured 0.4 m in light turbulence, 0.9-1.2 m with 5 m/s mean)."""
    rows, sim = _hold_flight(wind, 3.0, 12.0, descend_after_s=1.0)
    td = sim.touchdowns[0]
    assert sim.landed and not any(t.crash for t in sim.touchdowns)
    assert td.speed_m_s == pytest.approx(FailsafeGains().descend_m_s, abs=0.15)
    assert td.t_s == pytest.approx(1.0 + 3.0 / FailsafeGains().descend_m_s, abs=0.5)
    drift = np.hypot(rows[:, 1], rows[:, 2])
    assert drift.max() < _static_deflection_bound_m(rows), (drift.max(), _static_deflection_bound_m(rows))
    assert math.hypot(*td.pos_ned_m[:2]) < _static_deflection_bound_m(rows)


# -- the process: crash end states ------------------------------------------------------------------------------

def _ctrl_texts(ctrl) -> str:
    return " ".join(m.text for m in ctrl.received if m.get_type() == "STATUSTEXT")


def _assert_crashed(code, s, err, ctrl, why):
    assert code == EXIT_CRASHED == 4 and s["exit_reason"] == "crashed" and s["exit_code"] == 4, err
    assert why in s["crash"]["reason"] and f"CRASHED at t={s['crash']['t_s']:.3f} s: {why}" in err
    assert "crashed" in _ctrl_texts(ctrl) and s["armed_at_exit"] is False


def test_a_flip_ends_the_run_crashed(tmp_path):
    code, proc, ctrl, err, s = fly(tmp_path, lambda t, r: [1.0, 0.0, 0.0, HOVER], duration_s=3.0)
    _assert_crashed(code, s, err, ctrl, "tilt ")
    gt = _gt(tmp_path)
    tilt = np.degrees(np.arccos(np.cos(gt["roll_rad"]) * np.cos(gt["pitch_rad"])))
    assert tilt[-1] > 60.0 and tilt[-2] <= 60.0            # stopped at the first frame past the limit
    assert s["crash"]["t_s"] < 1.0 and s["frames"] < 500


def test_a_ground_impact_ends_the_run_crashed(tmp_path):
    code, proc, ctrl, err, s = fly(tmp_path, lambda t, r: [0.0, 0.0, 0.0, 0.0], duration_s=3.0)   # 2 m free fall
    _assert_crashed(code, s, err, ctrl, "ground impact")
    assert s["touchdowns"][0]["crash"] and s["touchdowns"][0]["speed_m_s"] > 6.0
    assert 0.6 < s["crash"]["t_s"] < 0.7                   # sqrt(2 * 2 m / g) = 0.64 s


def test_leaving_the_flight_box_ends_the_run_crashed(tmp_path):
    cfg = _cfg()
    cfg = replace(cfg, crash=replace(cfg.crash, box=FlightBox(horizontal_m=100.0, up_m=2.2)))
    code, proc, ctrl, err, s = fly(tmp_path, lambda t, r: [0.0, 0.0, 0.0, 1.0], cfg=cfg, duration_s=3.0)
    _assert_crashed(code, s, err, ctrl, "left the flight box")
    assert -_gt(tmp_path)["pos_d_m"][-1] > 2.2


def test_a_non_finite_state_ends_the_run_crashed(tmp_path, monkeypatch):
    from sitl_plant.plant import PlantSim
    step = PlantSim.step_frame

    def diverging(self):
        step(self)
        if self.time_us >= 20_000:
            self.model.state[5] = math.inf
    monkeypatch.setattr(PlantSim, "step_frame", diverging)
    code, proc, ctrl, err, s = fly(tmp_path, lambda t, r: [0.0, 0.0, 0.0, HOVER], duration_s=1.0)
    _assert_crashed(code, s, err, ctrl, "non-finite state")
    assert s["crash"]["t_s"] == 0.02


def test_a_flip_ends_a_realtime_run_crashed(tmp_path):
    cfg = _cfg(mode="realtime")
    code, proc, ctrl, err, s = fly(tmp_path, lambda t, r: [1.0, 0.0, 0.0, HOVER], cfg=cfg, duration_s=3.0)
    _assert_crashed(code, s, err, ctrl, "tilt ")


def test_a_hover_does_not_crash(tmp_path):
    code, proc, ctrl, err, s = fly(tmp_path, lambda t, r: [0.0, 0.0, 0.0, HOVER], duration_s=0.5)
    assert code == EXIT_OK and s["exit_reason"] == "duration" and s["crash"] is None, err


# -- realtime: stale setpoints and the hold ----------------------------------------------------------------------

def test_stale_setpoints_are_not_applied(tmp_path):
    """Every answer stamped 20 ms (10 frames) before the frame it answers: stale, counted, the plant holds
    level instead of applying its full roll torque."""
    cfg = _cfg(mode="realtime")

    def late(t, r):
        if t == 0:
            return [0.0, 0.0, 0.0, HOVER]
        return [ctrl_box["c"].setpoint(t - 20_000, [1.0, 0.0, 0.0, HOVER])] if t > 20_000 else None
    ctrl_box = {}
    from test_plant_loop import Controller
    orig_init = Controller.__init__

    def init(self, transport, policy):
        orig_init(self, transport, policy)
        ctrl_box["c"] = self
    Controller.__init__ = init
    try:
        code, proc, ctrl, err, s = fly(tmp_path, late, cfg=cfg, duration_s=0.3)
    finally:
        Controller.__init__ = orig_init
    assert code == EXIT_OK and s["exit_reason"] == "duration", err
    stale = s["setpoints"]["ignored_by_reason"]["stale"]
    assert stale >= 100 and s["setpoints"]["accepted"] == 1           # the handshake's answer only
    gt = _gt(tmp_path)
    assert np.max(np.abs(gt["roll_rad"])) < 1e-9                      # the roll torque never acted
    assert s["failsafe"]["hold_entries"] == 1 and s["failsafe"]["first_hold_t_s"] <= 0.01


def test_setpoint_loss_reaches_the_hold_within_a_few_frames(tmp_path):
    """A roll torque until t = 0.1 s, then silence: within a few frames the plant's own hold takes over (restoring
    torque, thrust near hover) and levels the vehicle before the 1 s failsafe (the raw torque held for the
    timeout, the old rule, rolled it to 127 deg)."""
    cfg = _cfg(mode="realtime")
    loss_us = 100_000
    code, proc, ctrl, err, s = fly(tmp_path, lambda t, r: [0.3, 0.0, 0.0, HOVER] if t < loss_us else None,
                                   cfg=cfg, duration_s=1.0)
    assert code == EXIT_OK and s["exit_reason"] == "duration" and s["failsafe"]["entries"] == 0, err
    gt = _gt(tmp_path)
    t, roll, tq = gt["time_s"], gt["roll_rad"], gt["torque_roll_nm"]
    hold = np.nonzero((t > 0.1) & (tq * np.sign(roll) < 0))[0]        # first frame the torque restores level
    # the last answer (frame 0.098 s) is accepted up to max_setpoint_age late, the hold follows hold_after later
    bound = 0.1 + cfg.clock.max_setpoint_age_sim_s + cfg.clock.hold_after_sim_s + 2 * FRAME_S   # 8 frames
    assert hold.size and t[hold[0]] <= bound + 1e-9, (t[hold[0]], err)
    assert "hold at t=" in err and s["failsafe"]["hold_entries"] >= 1
    weight = VEHICLE.mass_kg * VEHICLE.gravity_m_s2
    after = t >= t[hold[0]]
    assert np.all(np.abs(gt["thrust_n"][after] / weight - 1.0) < 0.3)           # near hover thrust
    peak = np.max(np.abs(roll))
    assert peak < math.radians(30) and abs(roll[-1]) < 0.15 * peak             # levelled
    assert abs(gt["pos_d_m"][-1] - gt["pos_d_m"][hold[0]]) < 0.1               # altitude held


def test_with_50_ms_of_delay_each_way_the_plant_holds_instead_of_crashing(tmp_path):
    """Every answer arrives 100 ms after its frame (50 ms each way): all are refused as stale, the plant holds
    level, no crash (the flip torque they carry would have crashed it, as it did before)."""
    import time as _time
    from test_plant_loop import CTRL_ADDR, PLANT_ADDR, Controller
    from sitl_plant.process import PlantProcess, RunOptions
    from vehicle_interface.transport import MemoryTransport
    import io
    import json

    class Delayed(Controller):
        def run(self):
            pending = []
            while not self.stop.is_set():
                now = _time.monotonic()
                while pending and pending[0][0] <= now:
                    self.transport.send(pending.pop(0)[1], PLANT_ADDR)
                for data, _ in self.transport.recv(0.002):
                    for m in self.parser.parse_buffer(data) or []:
                        if m.get_type() == "ODOMETRY":
                            pending.append((_time.monotonic() + 0.1,
                                            self.setpoint(m.time_usec, [0.5, 0.0, 0.0, HOVER])))

    plant_t, ctrl_t = MemoryTransport.pair(PLANT_ADDR, CTRL_ADDR)
    ctrl, err = Delayed(ctrl_t, None), io.StringIO()
    proc = PlantProcess(_cfg(mode="realtime"), VEHICLE, RunOptions(duration_s=0.6, log_dir=tmp_path), plant_t,
                        err=err)
    ctrl.start()
    try:
        code = proc.run()
    finally:
        ctrl.stop.set()
        ctrl.join(5)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert code == EXIT_OK and s["crash"] is None and s["exit_reason"] == "duration", err.getvalue()
    assert s["setpoints"]["ignored_by_reason"]["stale"] >= 200 and s["setpoints"]["accepted"] == 1
    assert s["failsafe"]["hold_entries"] == 1 and "hold at t=" in err.getvalue()
    gt = _gt(tmp_path)
    roll = np.abs(gt["roll_rad"])      # the handshake's answer (frame 0, on time) acts until the hold, 3 frames
    assert s["failsafe"]["first_hold_t_s"] <= 4 * FRAME_S + 1e-9
    assert np.max(roll) < math.radians(2.0)
    # the position hold leans back toward the point where it began (the old level hold only levelled)
    e, v = gt["pos_e_m"] - gt["pos_e_m"][0], np.abs(gt["vel_e_m_s"])
    assert np.max(np.abs(e)) < 0.02 and v[-1] < 0.2 * np.max(v), (np.max(np.abs(e)), v[-1], np.max(v))
    assert np.max(np.abs(gt["pos_d_m"] - gt["pos_d_m"][0])) < 0.05
