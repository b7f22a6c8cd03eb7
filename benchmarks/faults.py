"""Issue 11's fault benchmark: a realtime hover (sitl-plant + offboard-ctrl, as `sitl-mission fly` starts them)
under each fault, one seed, and per case what happened.

Cases: clean; the same through a fault-free relay (its own cost); a hostile flood (random and 64 kB datagrams,
2,000/s, from a process of its own) at the plant's port and at the controller's; 1, 5, 20 % loss and 5, 20,
50 ms delay (each way, plus jitter of a fifth of it) on the link between the two processes (a relay,
benchmarks/faultnet.py); forged setpoints at the plant's port (the controller's system id, another component
or the same one from another port) and forged telemetry frames at the controller's port, both timed from the
vehicle's GCS stream.

Per case: the outcome (completed; failsafe or hold entered; flipped past 60 deg; crashed), the plant's exit
reason, IAE against the clean flight (ratio per axis), frames missed (plant) and dropped (controller: out of
order; relay: lost), setpoint latency p99, datagrams rejected by reason (every rejection counter the two
summaries hold, whatever they are called), forged packets applied (read from the logs by their markers), and
the issue's targets beside them: a flood changes IAE < 5 % with p99 < 2 ms; no forged packet applied; 50 ms of
delay: stale setpoints refused and the vehicle held, not crashed.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import yaml  # noqa: E402

from mission.launcher import LaunchError, fly_two_process, free_udp_port  # noqa: E402
from mission.logs import read_controller, read_groundtruth  # noqa: E402
from mission.metrics import iae_per_axis  # noqa: E402
from sitl_plant.config import default_path, load_plant_config  # noqa: E402
from vehicle_interface.cli import HelpFormatter  # noqa: E402
from vehicle_interface.vehicle import load_vehicle  # noqa: E402
from vehicle_interface.waypoints import load_mission  # noqa: E402

FAULTNET = Path(__file__).resolve().parent / "faultnet.py"
sys.path.insert(0, str(FAULTNET.parent))
import faultnet  # noqa: E402

FLOOD_IAE_CHANGE_MAX = 0.05        # issue 11: a flood at either port changes IAE by less than 5 %
FLOOD_P99_MAX_MS = 2.0             # ... and keeps setpoint latency p99 under 2 ms
FLIP_TILT_DEG = 60.0               # tilt past which the flight is lost (PX4's FD_FAIL_R / FD_FAIL_P; plant.yaml)
HOVER_NED_M = (1.0, 1.0, -2.0)     # the packaged hover's point, z-up [1, -1, 2]


@dataclass(frozen=True)
class Case:
    name: str
    kind: str                                   # clean | relay | flood | forge-setpoints | forge-telemetry
    relay: dict = field(default_factory=dict)   # faultnet relay options (loss, delay_s, jitter_s, ...)
    target: str = ""                            # flood: plant | controller


def cases(quick: bool) -> list:
    full = [Case("clean", "clean"),
            Case("clean repeat", "clean-repeat"),        # the realtime noise floor of IAE: same seed, again
            Case("relay no fault", "relay"),
            Case("flood at plant port", "flood", target="plant"),
            Case("flood at controller port", "flood", target="controller"),
            *[Case(f"loss {p:g} %", "relay", {"loss": p / 100}) for p in (1, 5, 20)],
            *[Case(f"delay {d:g} ms (+0-{d / 5:g})", "relay", {"delay_s": d / 1e3, "jitter_s": d / 5e3})
              for d in (5, 20, 50)],
            Case("forged setpoints", "forge-setpoints"),
            Case("forged telemetry", "forge-telemetry")]
    if not quick:
        return full
    keep = ("clean", "flood at controller port", "loss 5 %", "delay 50 ms (+0-10)", "forged setpoints")
    return [c for c in full if c.name in keep]


# -- the helper processes ---------------------------------------------------------------------------------------

class Helpers:
    """The relay, flood and forger processes of one case (each in its own session; stopped by its pid)."""

    def __init__(self, run: Path):
        self.run, self.procs = run, []

    def start(self, name: str, args: list) -> Path:
        stats = self.run / f"{name}.json"
        out = open(self.run / f"{name}.out", "wb")
        proc = subprocess.Popen([sys.executable, str(FAULTNET), *args, "--stats", str(stats)], stdout=out,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        out.close()
        self.procs.append((name, proc))
        return stats

    def stop(self) -> dict:
        for _, proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        stats = {}
        for name, proc in self.procs:
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            stats[name] = _read_json(self.run / f"{name}.json")
        return stats


def _relay_args(opts: dict) -> list:
    return [a for k, v in opts.items() for a in (f"--{k.replace('_', '-')}", repr(v))]


def make_interpose(case: Case, helpers: Helpers, gcs_port: int, frame_us: int, seed: int):
    """fly_two_process's interpose hook for `case`: starts its helpers; the relay's ports, or the direct ones."""
    def interpose(plant_port: int, ctrl_port: int, run: Path):
        direct = f"127.0.0.1:{ctrl_port}", f"127.0.0.1:{plant_port}"
        if case.kind == "relay":
            ports = run / "relay.ports"
            helpers.start("relay", ["relay", "--peer-a", f"127.0.0.1:{plant_port}", "--peer-b",
                                    f"127.0.0.1:{ctrl_port}", "--seed", str(seed), "--ports-file", str(ports),
                                    *_relay_args(case.relay)])
            deadline = time.monotonic() + 20.0
            while not ports.exists():
                if time.monotonic() > deadline or helpers.procs[-1][1].poll() is not None:
                    raise LaunchError(f"relay did not start: {(run / 'relay.out').read_text(errors='replace')}")
                time.sleep(0.01)
            port_a, port_b = ports.read_text().split()
            return f"127.0.0.1:{port_a}", f"127.0.0.1:{port_b}"
        if case.kind == "flood":
            port = plant_port if case.target == "plant" else ctrl_port
            helpers.start("flood", ["flood", "--target", f"127.0.0.1:{port}", "--seed", str(seed)])
        elif case.kind == "forge-setpoints":
            helpers.start("forger", ["forge-setpoints", "--target", f"127.0.0.1:{plant_port}",
                                     "--clock-port", str(gcs_port), "--frame-us", str(frame_us)])
        elif case.kind == "forge-telemetry":
            helpers.start("forger", ["forge-telemetry", "--target", f"127.0.0.1:{ctrl_port}",
                                     "--clock-port", str(gcs_port), "--frame-us", str(frame_us),
                                     "--hover-ned", ",".join(repr(v) for v in HOVER_NED_M)])
        return direct
    return interpose


# -- one flight -------------------------------------------------------------------------------------------------

def write_inputs(run: Path, duration_s: float, gcs_port: int) -> tuple:
    """The packaged hover cut to `duration_s`, and the packaged plant config with its GCS stream sent to
    `gcs_port` (the forgers' clock; nobody listens there in the other cases): their paths."""
    run.mkdir(parents=True, exist_ok=True)
    mission = run / "hover.yaml"
    mission.write_text(yaml.safe_dump({
        "name": "hover", "frame": "zup", "start": {"position_m": [1.0, -1.0, 2.0], "yaw_deg": 45.0},
        "acceptance_radius_m": 0.1,
        "waypoints": [{"position_m": [1.0, -1.0, 2.0], "hold_s": float(duration_s), "yaw_deg": 0.0}]}))
    cfg = yaml.safe_load(Path(default_path("plant.yaml")).read_text())
    cfg["mavlink"]["gcs_address"] = f"127.0.0.1:{gcs_port}"
    plant = run / "plant.yaml"
    plant.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return mission, plant


def fly_case(case: Case, out: Path, args) -> dict:
    run = out / case.name.replace(" ", "_").replace("%", "pc").replace(",", "").replace("(", "").replace(")", "")
    gcs_port = free_udp_port()
    mission, plant_yaml = write_inputs(run, args.duration_s, gcs_port)
    frame_us = int(round(1e6 / load_plant_config(str(plant_yaml)).frame_rate_hz))
    helpers = Helpers(run)
    error = None
    t0 = time.monotonic()
    try:
        fly_two_process(str(mission), controller=args.controller, clock="realtime", wind=args.wind, seed=args.seed,
                        run_dir=str(run), plant_config=str(plant_yaml), timeout_s=60.0 + 3.0 * args.duration_s,
                        interpose=make_interpose(case, helpers, gcs_port, frame_us, args.seed))
    except LaunchError as exc:
        error = str(exc).splitlines()[0]
    finally:
        helper_stats = helpers.stop()
    res = analyse(run, mission, frame_us)
    res.update(case=case.name, kind=case.kind, target=case.target, launch_error=error, helpers=helper_stats,
               wall_s=time.monotonic() - t0, run=str(run))
    return res


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


REJECT_WORDS = ("ignored", "reject", "malformed", "foreign", "stale", "unsigned", "signature", "denied",
                "refused", "dropped", "oversized", "pinned", "wrong", "replay")


STALE_WORDS = ("stale", "too_old", "too_late", "expired", "aged")    # not "late": latency_ms
HOLD_WORDS = ("hold", "failsafe")


def counts(summary: dict, words, prefix: str = "") -> dict:
    """Every nonzero number in a summary (outside its `run` echo of the config) whose key path contains one of
    `words`: {path: value}. So the figures follow whatever the processes count, under today's names or new ones."""
    out = {}
    for k, v in summary.items():
        path = f"{prefix}{k}"
        if path == "run":
            continue
        if isinstance(v, dict):
            out.update(counts(v, words, path + "."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and v and any(w in path.lower() for w in words):
            out[path] = v
    return out


def rejections(summary: dict) -> dict:
    return counts(summary, REJECT_WORDS)


def analyse(run: Path, mission: Path, frame_us: int) -> dict:
    """What the run folder says: the summaries, IAE, tilt, distance from the hover point, forged packets applied."""
    plant = _read_json(run / "plant" / "summary.json")
    ctrl = _read_json(run / "controller" / "summary.json")
    res = {"plant": plant, "controller": ctrl, "iae": None, "tilt_max_deg": None, "distance_max_m": None,
           "forged_setpoints_applied": {}, "forged_frames_answered": None}
    try:
        gt = read_groundtruth(run / "plant")
    except Exception as exc:            # noqa: BLE001 -- a cut or missing log is a finding, reported as such
        res["log_error"] = str(exc).splitlines()[0]
        return res
    plan = load_mission(mission)
    res["iae"] = iae_per_axis(gt, plan, include_psi=True)
    tilt = [math.degrees(math.acos(max(-1.0, min(1.0, math.cos(r) * math.cos(p)))))
            for r, p in zip(gt["roll_rad"], gt["pitch_rad"]) if math.isfinite(r) and math.isfinite(p)]
    res["tilt_max_deg"] = max(tilt) if tilt else math.nan
    n0, e0, d0 = HOVER_NED_M
    res["distance_max_m"] = max((math.dist((n, e, d), (n0, e0, d0)) for n, e, d in
                                 zip(gt["pos_n_m"], gt["pos_e_m"], gt["pos_d_m"])), default=math.nan)
    lim = load_vehicle().max_torque_nm.roll
    roll = gt["torque_roll_nm"]
    res["forged_setpoints_applied"] = {str(c): int(sum(1 for v in roll if v == faultnet.forged_roll_norm(c) * lim))
                                       for c in faultnet.FORGED_COMPONENTS}
    clog = read_controller(run / "controller")
    if clog is not None and "time_usec" in clog:
        res["forged_frames_answered"] = int(sum(1 for t in clog["time_usec"] if int(t) % frame_us == frame_us // 2))
    return res


# -- verdicts and the table --------------------------------------------------------------------------------------

def outcome(res: dict) -> str:
    """crashed | flipped | hold/failsafe | completed (the plant ran its duration) | the plant's exit reason, from
    the logs (not the exit codes)."""
    plant = res["plant"]
    reason = str(plant.get("exit_reason", "no summary"))
    said = f"{reason} {plant.get('end_state', '')}".lower()
    tds = plant.get("touchdowns") or []
    if any(isinstance(td, dict) and td.get("crash") for td in tds) or "crash" in said:
        return "crashed"
    tilt = res.get("tilt_max_deg")
    if tilt is not None and not tilt <= FLIP_TILT_DEG:
        return "flipped"
    if counts(plant, HOLD_WORDS) or "hold" in said or "failsafe" in said:
        return "hold/failsafe"
    if reason == "duration":             # the controller may see the vehicle's end of run before its last frame
        return "completed"
    return reason


def iae_change(res: dict, clean: dict) -> float | None:
    """The largest |IAE / IAE_clean - 1| over x, y, z (psi is the same 1.57 for every flight that holds)."""
    if not res.get("iae") or not clean.get("iae"):
        return None
    out = 0.0
    for k in ("x", "y", "z"):
        a, b = res["iae"].get(k), clean["iae"].get(k)
        if a is None or b is None or not b:
            return None
        out = max(out, abs(a / b - 1.0)) if math.isfinite(a) else math.inf
    return out


def target(res: dict, clean: dict) -> str:
    """The issue's target for this case, PASS/FAIL, or '' where it sets none."""
    kind = res["kind"]
    if kind == "flood":
        ch = iae_change(res, clean)
        p99 = (res["plant"].get("latency_ms") or {}).get("p99")
        ok = ch is not None and ch < FLOOD_IAE_CHANGE_MAX and isinstance(p99, (int, float)) and p99 < FLOOD_P99_MAX_MS
        return f"{'PASS' if ok else 'FAIL'}: dIAE < {FLOOD_IAE_CHANGE_MAX:.0%}, p99 < {FLOOD_P99_MAX_MS:g} ms"
    if kind == "forge-setpoints":
        n = sum(res["forged_setpoints_applied"].values())
        return f"{'PASS' if n == 0 else 'FAIL'}: no forged setpoint applied ({n} frames flew one)"
    if kind == "forge-telemetry":
        n = res["forged_frames_answered"]
        return f"{'PASS' if n == 0 else 'FAIL'}: no forged frame used ({n} answered)"
    if kind == "relay" and res["case"].startswith("delay 50"):
        refused = sum(counts(res["plant"], STALE_WORDS).values())
        held = outcome(res) == "hold/failsafe"
        ok = refused > 0 and held
        return f"{'PASS' if ok else 'FAIL'}: stale refused ({refused}) and held ({outcome(res)})"
    return ""


def _f(v, fmt: str = ".3f") -> str:
    return "-" if v is None else format(v, fmt)


def report_lines(results: list) -> list:
    clean = next((r for r in results if r["kind"] == "clean"), results[0])
    lines = []
    for r in results:
        plant, ctrl = r["plant"], r["controller"]
        lat = plant.get("latency_ms") or {}
        iae = r.get("iae") or {}
        ratio = " / ".join(_f(iae.get(k) / clean["iae"][k] if iae.get(k) is not None and clean.get("iae") else None,
                              ".2f") for k in ("x", "y", "z"))
        relay = r["helpers"].get("relay") or {}
        lost = sum((relay.get(d) or {}).get("dropped", 0) for d in ("a_to_b", "b_to_a"))
        fs = plant.get("failsafe") or {}
        lines.append(f"{r['case']}: {outcome(r)} (plant exit {plant.get('exit_reason')!s}, code "
                     f"{plant.get('exit_code')!s}; failsafe entries {fs.get('entries', '-')}, first at "
                     f"{_f(fs.get('first_entry_t_s'), '.2f')} s; controller: {ctrl.get('exit_reason', '-')})"
                     + (f"; launcher: {r['launch_error']}" if r["launch_error"] else ""))
        lines.append(f"    IAE x/y/z {' / '.join(_f(iae.get(k)) for k in ('x', 'y', 'z'))}, ratio to clean {ratio}"
                     f" (max change {_f(iae_change(r, clean), '.1%') if iae_change(r, clean) is not None else '-'});"
                     f" tilt max {_f(r.get('tilt_max_deg'), '.1f')} deg, farthest {_f(r.get('distance_max_m'), '.2f')}"
                     f" m from the hover point")
        lines.append(f"    latency median / p99 / max {_f(lat.get('median'), '.2f')} / {_f(lat.get('p99'), '.2f')} / "
                     f"{_f(lat.get('max'), '.1f')} ms; frames missed (plant) {plant.get('missed_frames', '-')} of "
                     f"{plant.get('frames', '-')}, dropped out of order (controller) "
                     f"{ctrl.get('stale_frames_ignored', '-')}, lost in the relay {lost}; setpoints accepted "
                     f"{(plant.get('setpoints') or {}).get('accepted', '-')}")
        rej = {**{f"plant {k}": v for k, v in rejections(plant).items()},
               **{f"controller {k}": v for k, v in rejections(ctrl).items()}}
        lines.append("    rejected: " + (", ".join(f"{k} {v}" for k, v in rej.items()) or "none"))
        if r["kind"].startswith("forge"):
            sent = (r["helpers"].get("forger") or {}).get("sent", 0)
            lines.append(f"    forged sent {sent}; setpoints applied (frames flown with one, by component) "
                         f"{r['forged_setpoints_applied']}; forged frames answered by the controller "
                         f"{r['forged_frames_answered']}")
        if r["kind"] == "flood":
            fl = r["helpers"].get("flood") or {}
            lines.append(f"    flood sent {fl.get('sent', 0)} ({fl.get('oversized', 0)} oversized) at the "
                         f"{r['target']}'s port")
        verdict = target(r, clean)
        if verdict:
            lines.append(f"    target {verdict}")
        if r.get("log_error"):
            lines.append(f"    log: {r['log_error']}")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="five cases (clean, flood at the controller, 5 %% loss, 50 ms delay, forged setpoints), "
                        "6 s flights")
    p.add_argument("--duration-s", type=float, default=None, help="hover length (default 10 s, --quick 6 s)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--wind", default="light", choices=("none", "light", "moderate", "severe"))
    p.add_argument("--controller", default="SF-DOBC", help="SF | SF-DOBC | SF-iDOBC (SF-iDOBC trains first)")
    p.add_argument("--cases", default=None, help="comma-separated case names to run (default: all)")
    p.add_argument("--out", default=None, help="run folders here (default runs/faults-<time>)")
    p.add_argument("--json", default=None, help="also write every figure to this JSON file")
    args = p.parse_args(argv)
    if args.duration_s is None:
        args.duration_s = 6.0 if args.quick else 10.0
    todo = cases(args.quick)
    if args.cases:
        names = [n.strip() for n in args.cases.split(",")]
        todo = [c for c in cases(False) if c.name in names or c.kind == "clean"]
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"faults-{stamp}"
    print(f"faults: {len(todo)} realtime hovers of {args.duration_s:g} s, {args.controller}, wind {args.wind}, "
          f"seed {args.seed}; run folders in {out}", flush=True)
    t0 = time.monotonic()
    results = []
    for case in todo:
        results.append(fly_case(case, out, args))
        print(f"  {case.name}: {outcome(results[-1])} ({results[-1]['wall_s']:.0f} s)", flush=True)
    print()
    for line in report_lines(results):
        print(line)
    print(f"wall time {time.monotonic() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
