"""The thin runner of a flight through a real autopilot: the handshake (offboard_ctrl.handshake) fed from an
autopilot link and a clock, then the controller loop (offboard_ctrl.process), then the hand-back.

`fly_autopilot(link, settings, plan, make_process, ...)` -> exit code:
- the pre-mission steps; a step that fails or times out: EXIT_HANDSHAKE (5) with the step named, nothing flown
  (a vehicle already in the air is handed back: hold, then land);
- at the switch: `link.begin_mission` (mission time 0, the mission's start point where it switched), then the
  controller loop until the mission's end, a stop signal, or the link's own stop (`link.exit`);
- after the mission's end, a stop signal or an envelope breach: the hand-back (hold, then land, landed,
  disarmed); after a mode change by the pilot / GCS or a lost link: none (the vehicle is not ours any more).
Every step's result is a line on stderr, a STATUSTEXT to the autopilot, and a row of "handshake" in
summary.json. Autopilot STATUSTEXTs are echoed ("autopilot: ...").
"""
from __future__ import annotations

import sys
import time

from vehicle_interface.frames import flip_yz

from .autopilot_links import EXIT_DEAD_PEER, EXIT_ENVELOPE, EXIT_MODE_TAKEN, AutopilotLink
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
    """Feeds a Handshake from the link; `say(text)` prints a line."""

    def __init__(self, link: AutopilotLink, hover_thrust_n: float, clock=time.monotonic, stderr=sys.stderr):
        self.link, self.hover_thrust_n, self.clock, self.stderr = link, hover_thrust_n, clock, stderr
        self.report = []
        self._next_heartbeat = 0.0

    def say(self, text: str, warning: bool = False, to_autopilot: bool = True) -> None:
        print(f"offboard-ctrl: {text}", file=self.stderr, flush=True)
        if to_autopilot:
            self.link.send_status(text, SEVERITY_WARNING if warning else SEVERITY_INFO)

    def run(self, hs: Handshake, phase: str) -> bool:
        """Until every step ended ok (True) or one failed (False); each step's row goes to `report`."""
        link = self.link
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
            for action in hs.update(observe(link, now), events):
                self._act(action)
        self.report += [dict(phase=phase, **r._asdict()) for r in hs.report]
        return hs.done

    def _act(self, action) -> None:
        if isinstance(action, Send):
            self.link.send_action(action.kind, action.args)
        elif isinstance(action, Stream):
            self.link.streaming = action.on
        elif isinstance(action, Say):
            self.say(action.text, action.warning)


def fly_autopilot(link: AutopilotLink, settings: HandshakeSettings, plan, make_process, hover_thrust_n: float,
                  clock=time.monotonic, stderr=sys.stderr) -> tuple:
    """(exit code, reason, the ControllerProcess or None): the whole flight (module docstring)."""
    runner = Runner(link, hover_thrust_n, clock, stderr)
    profile = link.profile
    pre = Handshake(pre_mission_steps(profile, settings), settings.timeouts_s)
    if not runner.run(pre, "pre-mission"):
        code, reason = EXIT_HANDSHAKE, f"handshake failed: {pre.failed}"
        if link.vehicle_armed and link.landed_state != 1:
            runner.say("handing the vehicle back after the failed step")
            runner.run(Handshake(hand_back_steps(profile, settings), settings.timeouts_s), "hand-back")
        return code, reason, None
    takeoff_ned = _takeoff_point(pre)
    link.begin_mission(flip_yz(plan.start_pos_m), takeoff_ned)
    runner.say(f"in {link.mode}: the controller flies {plan.name} from here (mission time 0, this point is the "
               f"mission's start)")
    proc = make_process(link)
    code = proc.run()
    reason = proc.exit_reason
    if code in (EXIT_MODE_TAKEN, EXIT_DEAD_PEER):
        runner.say(f"{reason}; not handing back: the vehicle is not ours", warning=True)
    else:
        link.commanding = False
        why = "envelope breach" if code == EXIT_ENVELOPE else reason
        runner.say(f"hand-back ({why}): {profile.hold_mode}, then {profile.land_mode}")
        back = Handshake(hand_back_steps(profile, settings), settings.timeouts_s)
        if not runner.run(back, "hand-back") and code == 0:
            code, reason = EXIT_HANDSHAKE, f"hand-back failed: {back.failed}"
    proc.exit_code, proc.exit_reason = code, reason
    proc.log.write_summary(dict(proc.summary(), handshake=runner.report, mission_frame=link.mission_frame()),
                           complete=True)
    return code, reason, proc


def _takeoff_point(pre: Handshake):
    """Where the vehicle took off (the Takeoff step's start), autopilot local NED."""
    ground = [s.ground_ned_m for s in pre.steps if getattr(s, "ground_ned_m", None) is not None]
    return ground[0] if ground else (0.0, 0.0, 0.0)
