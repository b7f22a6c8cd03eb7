"""The thin runner of a flight through a real autopilot: the handshake (offboard_ctrl.handshake) fed from an
autopilot link and a clock, then the controller loop (offboard_ctrl.process), then the hand-back.

`fly_autopilot(link, settings, plan, make_process, ...)` -> exit code:
- the pre-mission steps; a step that fails or times out: EXIT_HANDSHAKE (5) with the step named, nothing flown
  (a vehicle already in the air is handed back: hold, then land);
- at the switch: `link.begin_mission` (mission time 0, the mission's start point where it switched), then the
  controller loop until the mission's end, a stop signal, or the link's own stop (`link.exit`);
- after the mission's end, a stop signal, an envelope breach, a log error or an exception: the hand-back (hold,
  then land, landed, disarmed; a refused or timed-out hold goes straight to the land); none after a mode the
  handshake did not ask for (EXIT_MODE_TAKEN, in any phase: the vehicle is not ours any more), a lost link
  (EXIT_DEAD_PEER, in any phase: a peer that closed, a device error, no HEARTBEAT), a disarm or the vehicle's
  end of run. The hand-back is decided from what the link and the loop saw (`link.exit`), not the exit code.
- `stops`: the stop signals received (cli appends): before the mission one ends the handshake (handing back a
  vehicle in the air); during the hand-back the first is said and ignored, a second aborts it.
Every step's result is a line on stderr, a STATUSTEXT to the autopilot, and a row of "handshake" in
summary.json. Autopilot STATUSTEXTs are echoed ("autopilot: ...").
"""
from __future__ import annotations

import sys
import time

from vehicle_interface.frames import flip_yz

from .autopilot_links import EXIT_DEAD_PEER, EXIT_ENVELOPE, EXIT_MODE_TAKEN, AutopilotLink
from .process import EXIT_DISARMED
from .codec import SEVERITY_INFO, SEVERITY_WARNING
from .handshake import (Handshake, HandshakeSettings, Observation, Say, Send, StatusText, Stream, hand_back_steps,
                        pre_mission_steps)

EXIT_HANDSHAKE = 5
POLL_S = 0.02


def observe(link: AutopilotLink, now: float) -> Observation:
    newest = link.newest
    return Observation(now, link.heartbeat_seen, link.mode, link.vehicle_armed, link.landed_state,
                       newest.pos_ned_m if newest is not None else None,
                       newest.vel_ned_m_s if newest is not None else None, link.telemetry_hz(),
                       link.missing_parts())


class Runner:
    """Feeds a Handshake from the link; `say(text)` prints a line; `stops` the stop signals received so far."""

    def __init__(self, link: AutopilotLink, hover_thrust_n: float, clock=time.monotonic, stderr=sys.stderr,
                 stops=None, settings: HandshakeSettings | None = None):
        self.link, self.hover_thrust_n, self.clock, self.stderr = link, hover_thrust_n, clock, stderr
        self.settings = settings or HandshakeSettings()
        self.stops = stops if stops is not None else []
        self.report = []
        self._next_heartbeat = 0.0

    def say(self, text: str, warning: bool = False, to_autopilot: bool = True) -> None:
        print(f"offboard-ctrl: {text}", file=self.stderr, flush=True)
        if to_autopilot:
            self.link.send_status(text, SEVERITY_WARNING if warning else SEVERITY_INFO)

    def run(self, hs: Handshake, phase: str) -> bool:
        """Until every step ended (True) or the sequence stopped (False: a failed step, a take-over, a lost
        link, a stop signal); each step's row goes to `report`."""
        link = self.link
        stops_before = len(self.stops)
        while not hs.done and hs.failed is None:
            new = link.poll(POLL_S)
            if new and link.streaming:
                link.send_hold_setpoint(self.hover_thrust_n)
            now = self.clock()
            if now >= self._next_heartbeat and link.send_heartbeat():
                self._next_heartbeat = now + 1.0
            events = link.take_events()
            for ev in events:
                if isinstance(ev, StatusText):
                    self.say(f"autopilot: {ev.text}", to_autopilot=False)
            obs = observe(link, now)
            actions = self._interrupted(hs, phase, obs, len(self.stops) - stops_before)
            for action in hs.update(obs, events) if actions is None else actions:
                self._act(action)
        if not hs.done:
            link.streaming = False
        self.report += [dict(phase=phase, **r._asdict()) for r in hs.report]
        return hs.done

    def _interrupted(self, hs: Handshake, phase: str, obs: Observation, new_stops: int) -> list | None:
        """The actions of a lost link or a stop signal (see the module docstring), None if neither."""
        if self.link.lost is not None:
            return hs.abort(self.link.lost, obs, say=False)         # fly_autopilot says it, once
        if phase != "hand-back" and new_stops:
            return hs.abort(f"stopped by {self.stops[-1]}", obs)
        if phase == "hand-back" and new_stops >= 2:
            return hs.abort(f"hand-back aborted by a second {self.stops[-1]}", obs)
        if phase == "hand-back" and new_stops == 1 and not getattr(hs, "_stop_said", False):
            hs._stop_said = True
            return [Say(f"{self.stops[-1]} during the hand-back: it goes on (a second signal aborts it)", True)]
        return None

    def _act(self, action) -> None:
        if isinstance(action, Send):
            self.link.send_action(action.kind, action.args)
        elif isinstance(action, Stream):
            self.link.streaming = action.on
        elif isinstance(action, Say):
            self.say(action.text, action.warning)

    def hand_back(self, why: str, allowed=()) -> Handshake:
        """Hold, then land, landed, disarmed; every step tried (module docstring)."""
        profile = self.link.profile
        self.link.commanding = self.link.streaming = False
        self.say(f"hand-back ({why}): {profile.hold_mode}, then {profile.land_mode}")
        back = Handshake(hand_back_steps(profile, self.settings), self.settings.timeouts_s, allowed=allowed,
                         keep_going=True)
        self.run(back, "hand-back")
        if back.taken or self.link.lost is not None:
            self.say(f"hand-back stopped: {back.taken or self.link.lost}", warning=True)
        return back


def not_ours(link: AutopilotLink, proc_code: int | None) -> str | None:
    """Why the vehicle must not be handed back after the controller loop (None: hand it back)."""
    if link.lost is not None:
        return link.lost
    if link.exit is not None and link.exit[0] in (EXIT_MODE_TAKEN, EXIT_DEAD_PEER):
        return link.exit[1]
    if proc_code == EXIT_DEAD_PEER:
        return "the vehicle's telemetry stopped (a lost link)"
    if proc_code == EXIT_DISARMED or link.vehicle_armed is False:
        return "the vehicle is disarmed"
    if link.vehicle_ended is not None:
        return f"the vehicle ended the run ({link.vehicle_ended})"
    return None


def _exit_of(hs: Handshake, link: AutopilotLink, failed_code: int, what: str) -> tuple:
    """(exit code, reason) of a sequence that stopped: a take-over, a lost link, a signal, a failed step."""
    if hs.taken:
        return EXIT_MODE_TAKEN, f"{what} stopped: {hs.taken}; not handing back: the vehicle is not ours"
    if link.lost is not None:
        return EXIT_DEAD_PEER, f"{what} stopped: {link.lost}; not handing back"
    if hs.failed is not None and hs.failed.startswith("stopped by"):
        return 0, f"{hs.failed} {'before the mission' if what == 'handshake' else 'during the ' + what}"
    return failed_code, f"{what} failed: {hs.failed}"


def fly_autopilot(link: AutopilotLink, settings: HandshakeSettings, plan, make_process, hover_thrust_n: float,
                  clock=time.monotonic, stderr=sys.stderr, stops=None) -> tuple:
    """(exit code, reason, the ControllerProcess or None): the whole flight (module docstring)."""
    runner = Runner(link, hover_thrust_n, clock, stderr, stops, settings)
    profile = link.profile
    pre = Handshake(pre_mission_steps(profile, settings), settings.timeouts_s)
    if not runner.run(pre, "pre-mission"):
        code, reason = _exit_of(pre, link, EXIT_HANDSHAKE, "handshake")
        if pre.taken or link.lost is not None:
            runner.say(reason, warning=True)
        elif link.vehicle_armed and link.landed_state != 1:
            runner.hand_back("after the failed step" if code else reason, allowed=pre.allowed)
        return code, reason, None
    takeoff_ned = _takeoff_point(pre)
    link.begin_mission(flip_yz(plan.start_pos_m), takeoff_ned)
    if runner.stops:                        # a signal since the handshake's last turn: no mission, hand back
        link.exit = (0, f"stopped by {runner.stops[-1]}")
    runner.say(f"in {link.mode}: the controller flies {plan.name} from here (mission time 0, this point is the "
               f"mission's start)")
    proc = make_process(link)
    code = None
    try:
        code = proc.run()
    finally:
        code, reason = _after_mission(runner, link, proc, code)
    proc.exit_code, proc.exit_reason = code, reason
    proc.log.write_summary(dict(proc.summary(), handshake=runner.report, mission_frame=link.mission_frame()),
                           complete=True)
    return code, reason, proc


def _after_mission(runner: Runner, link: AutopilotLink, proc, code) -> tuple:
    """The hand-back after the controller loop (or its exception: `code` None) unless the vehicle is not ours."""
    reason = proc.exit_reason
    link.commanding = link.streaming = False
    refusal = not_ours(link, code)
    if refusal is not None:
        runner.say(f"{reason}; not handing back: {refusal}", warning=True)
        return code, reason
    why = "envelope breach" if code == EXIT_ENVELOPE else reason
    back = runner.hand_back(why, allowed=(link.profile.offboard_mode,))
    if back.done and not back.failures or code is None:
        return code, reason
    stop_code, stop_reason = _exit_of(back, link, EXIT_HANDSHAKE, "hand-back")
    if back.done:
        stop_reason = f"hand-back failed: {'; '.join(back.failures)}"
    if code == 0 or stop_code in (EXIT_MODE_TAKEN, EXIT_DEAD_PEER):
        return stop_code, stop_reason
    return code, f"{reason}; {stop_reason}"


def _takeoff_point(pre: Handshake):
    """Where the vehicle took off (the Takeoff step's start), autopilot local NED."""
    ground = [s.ground_ned_m for s in pre.steps if getattr(s, "ground_ned_m", None) is not None]
    return ground[0] if ground else (0.0, 0.0, 0.0)
