"""The plant's clock: when a frame is stepped and with which setpoint (rules: docs/protocol.md, Clocks).

Lockstep: `await_answer(time_usec, frame)` waits for the setpoint stamped time_usec (before the first answer
the link streams the initial state to the GCS in wall time, `boot_streams`), re-sends the frame after
resend_after_wall_s, gives up after give_up_after_wall_s (None; inf: never), and returns its controls or HELD (non-finite:
keep the previous setpoint). Realtime: `serve_until(deadline)` serves the link until a wall-clock deadline,
recording latencies and the latest valid setpoint (one stamped more than max_setpoint_age_sim_s before the
simulated time is stale: counted, not applied); `realtime_inputs(timeout_us)` applies it, or after
hold_after_sim_s without a fresh one flies the position hold, after timeout_us of simulated silence the
hold-position-and-descend failsafe (both sitl_plant.failsafe, on the true state), and returns to the controller's setpoints when fresh ones arrive.
Counters feed summary.json.
"""
from __future__ import annotations

import math
import time

from vehicle_interface.actuators import ActuatorSetpoint

from . import codec as mc
from .failsafe import PositionHold
from .telemetry import fields_from_sensors

HELD = object()           # lockstep: the frame's answer was rejected, keep the previous setpoint
RING = 256                # realtime: frames remembered for latency matching
HOLD_NOTICES = 5          # realtime: the first holds are said on stderr, all are counted in summary.json


def _ignore_target(_record):
    """The default consumer of offboard setpoint records (the link has counted them): none acts on them."""


class PlantClock:
    def __init__(self, clock_cfg, link, plant, vehicle_params, frame_us: int, say, stopped, set_armed,
                 give_up_note: str = ""):
        self.cfg, self.link, self.plant, self.vehicle_params = clock_cfg, link, plant, vehicle_params
        self.frame_us = frame_us
        self._say, self._stopped, self._set_armed, self._give_up_note = say, stopped, set_armed, give_up_note
        self.accepted = 0
        self.rejected_nonfinite = 0
        self.resends = 0
        self.latencies = []
        self.wait_wall_s = 0.0
        self.gave_up = False
        self.booting = True                    # no answer yet: the link streams the initial state in wall time
        self.on_target = _ignore_target        # SET_ATTITUDE_TARGET / SET_POSITION_TARGET_LOCAL_NED records
        self.missed_frames = 0
        self.clock_slips = 0
        # realtime state
        self.latest = None                     # latest valid controls
        self.latest_dirty = False
        self.last_valid_sim_us = 0
        self.failsafe_active = False
        self._failsafe_since_s = 0.0
        self.failsafe = {"entries": 0, "first_entry_t_s": None, "frames": 0, "touchdown_disarm_t_s": None,
                         "touchdown_crash": None, "hold_entries": 0, "first_hold_t_s": None, "hold_frames": 0}
        self.holding = False
        self.max_age_us = int(round(clock_cfg.max_setpoint_age_sim_s * 1e6))
        self.hold_after_us = int(round(clock_cfg.hold_after_sim_s * 1e6))
        self._pos_hold = PositionHold(vehicle_params)
        self.ring_t = [-1] * RING
        self.ring_sent = [0.0] * RING
        self.ring_ok = [True] * RING

    # -- lockstep: wait for the answer to one frame ----------------------------------------------------------------

    def await_answer(self, time_usec: int, frame):
        """Controls of the setpoint stamped `time_usec` (or HELD), None on stop or give-up."""
        link = self.link
        mono = time.monotonic
        resend, give_up = self.cfg.resend_after_wall_s, self.cfg.give_up_after_wall_s
        t_sent = last_send = mono()
        next_notice = t_sent + min(1.0, 0.5 * give_up)     # first notice early enough to precede a give-up
        # recv looks first without waiting (usually the answer is already there: on one CPU the controller ran
        # while this process was preempted in sendto), then polls for spin_wait_s if the transport does, then sleeps
        batch = ()
        while True:
            if batch:
                t_rx = mono()
                answer = self._answer_in(batch, time_usec)
                if answer is not None:
                    self.booting = False
                    self.wait_wall_s += t_rx - t_sent
                    self.latencies.append(t_rx - t_sent)
                    if mc.controls_finite(answer.controls):
                        self.accepted += 1
                        return answer.controls
                    self.rejected_nonfinite += 1
                    return HELD
                batch = ()
            else:
                wake = min(last_send + resend, t_sent + give_up)
                if self.booting:
                    boot_due = link.boot_streams(mono())
                    wake = boot_due if boot_due < wake else wake
                timeout = wake - mono()
                batch = link.recv(timeout if timeout > 0.0 else 0.0)
                if batch:
                    continue
            if self._stopped():
                self.wait_wall_s += mono() - t_sent
                return None
            now = mono()
            waited = now - t_sent
            if waited >= give_up:
                self.wait_wall_s += waited
                self._give_up(time_usec, waited)
                return None
            if now - last_send >= resend:
                link.send_frame(frame)
                self.resends += 1
                last_send = now
            if now >= next_notice:
                if not self.booting:                   # booting, the HEARTBEAT stream keeps a GCS's link
                    link.send_heartbeat()
                next_notice = now + 1.0
                if give_up != math.inf:
                    self._say(f"waiting for controller at t={time_usec * 1e-6:.3f} s (no setpoint for {waited:.1f} s)")
                elif waited < 1.5 or int(waited) % 10 == 0:    # waiting indefinitely: say so every 10 s
                    self._say(f"waiting for a controller ({waited:.0f} s; start offboard-ctrl, Ctrl-C stops)")

    def _answer_in(self, batch, time_usec: int):
        """The first setpoint stamped time_usec in these datagrams (all of them handled); others are stale."""
        link = self.link
        answer = None
        for data, addr in batch:
            for sp in link.handle_datagram(data, addr):
                if type(sp) is not mc.Setpoint:
                    self.on_target(sp)
                elif answer is None and sp.time_usec == time_usec:
                    answer = sp
                else:
                    link.ignored["stale_time"] += 1
        return answer

    def _give_up(self, time_usec: int, waited: float):
        self.gave_up = True
        link = self.link
        host, port = link.ctrl_addr if isinstance(link.ctrl_addr, tuple) else (link.ctrl_addr, "")
        self._say(f"giving up: no setpoint from the controller (system {link.ctrl_sysid}, frames sent to "
                  f"{host}:{port}) for the frame at t={time_usec * 1e-6:.3f} s after {waited:.1f} s of wall "
                  f"time{self._give_up_note}")

    # -- realtime: serve the link until a deadline, choose the inputs ----------------------------------------------

    def serve_until(self, deadline: float):
        link = self.link
        mono = time.monotonic
        while True:
            now = mono()
            if now >= deadline or self._stopped():
                return
            batch = link.recv(deadline - now)
            t_rx = mono()
            self.wait_wall_s += t_rx - now
            for data, addr in batch:
                for sp in link.handle_datagram(data, addr):
                    self._realtime_setpoint(sp, t_rx)

    def sent(self, k: int, time_usec: int, answered: bool = False):
        """Frame k (stamped time_usec) went out now; `answered`: its setpoint is already in (the handshake)."""
        i = k % RING
        self.ring_t[i], self.ring_ok[i] = time_usec, answered
        self.ring_sent[i] = time.monotonic()

    def count_missed(self, k: int):
        """Frame k is over: count it missed if its setpoint never arrived."""
        if k >= 0 and not self.ring_ok[k % RING]:
            self.missed_frames += 1

    def _realtime_setpoint(self, sp, t_rx: float):
        if type(sp) is not mc.Setpoint:
            self.on_target(sp)
            return
        i = (sp.time_usec // self.frame_us) % RING if self.frame_us else 0
        if self.ring_t[i] == sp.time_usec and not self.ring_ok[i]:
            self.ring_ok[i] = True
            self.latencies.append(t_rx - self.ring_sent[i])
        if not mc.controls_finite(sp.controls):
            self.rejected_nonfinite += 1
            return
        if self.plant.time_us - sp.time_usec > self.max_age_us:
            self.link.ignored["stale"] += 1
            return
        self.accepted += 1
        self.latest = sp.controls
        self.latest_dirty = True
        self.last_valid_sim_us = self.plant.time_us

    def _touchdown_disarm(self):
        """The hold is on the ground (sitl_plant.ground): disarm, saying how it came down (crashed or landed)."""
        plant = self.plant
        self._set_armed(False)
        self.failsafe["touchdown_disarm_t_s"] = plant.time_s
        in_hold = [td for td in plant.touchdowns if td.t_s >= self._failsafe_since_s]
        if in_hold:                     # a crash, even if the held thrust hopped it before this frame, else the last
            td = next((td for td in in_hold if td.crash), in_hold[-1])
            self.failsafe["touchdown_crash"] = td.crash
            self._say(f"failsafe: {td.describe()}: disarmed")
        else:
            self._say(f"failsafe: on the ground at t={plant.time_s:.3f} s: disarmed")

    def _hold(self, silent_us: int):
        """No fresh setpoint for hold_after_sim_s: hold the position and heading of the hold's start."""
        plant, fs = self.plant, self.failsafe
        est = fields_from_sensors(plant.true_frame())
        if not self.holding:
            self.holding = True
            self._pos_hold.begin(est)
            fs["hold_entries"] += 1
            if fs["first_hold_t_s"] is None:
                fs["first_hold_t_s"] = plant.time_s
            if fs["hold_entries"] <= HOLD_NOTICES:
                self._say(f"hold at t={plant.time_s:.3f} s: no fresh setpoint for {silent_us * 1e-6:.3f} s of "
                          f"simulated time: hold position (failsafe descent after "
                          f"{self.cfg.setpoint_timeout_sim_s:g} s)")
        fs["hold_frames"] += 1
        if plant.armed and not plant.landed:
            plant.apply_physical(self._pos_hold.hold(est, self.frame_us * 1e-6))
        self.latest_dirty = True

    def realtime_inputs(self, timeout_us: int):
        plant = self.plant
        silent_us = plant.time_us - self.last_valid_sim_us
        if silent_us > timeout_us:
            if not self.failsafe_active:
                self.failsafe_active, self.holding = True, False
                self._failsafe_since_s = plant.time_s
                self.failsafe["entries"] += 1
                if self.failsafe["first_entry_t_s"] is None:
                    self.failsafe["first_entry_t_s"] = plant.time_s
                self._say(f"failsafe at t={plant.time_s:.3f} s: no setpoint for {silent_us * 1e-6:.2f} s of "
                          f"simulated time: hold position and descend ({self._pos_hold.g.descend_m_s} m/s down), "
                          f"disarm on touchdown")
            self.failsafe["frames"] += 1
            if plant.armed:
                if plant.landed:
                    self._touchdown_disarm()
                else:
                    est = fields_from_sensors(plant.true_frame())
                    plant.apply_physical(self._pos_hold.descend(est, self.frame_us * 1e-6))
            self.latest_dirty = True                   # the controller's setpoint must be re-applied on return
            return
        if silent_us > self.hold_after_us:
            self._hold(silent_us)
            return
        if self.failsafe_active or self.holding:
            self._say(f"setpoints resumed at t={plant.time_s:.3f} s: leaving "
                      f"{'failsafe' if self.failsafe_active else 'hold'}")
            self.failsafe_active = self.holding = False
            self._pos_hold.end()
        if self.latest_dirty and self.latest is not None:
            plant.apply_setpoint(ActuatorSetpoint.from_controls(self.latest))
            self.latest_dirty = False
