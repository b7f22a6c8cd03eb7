"""Issue 10's autopilot benchmark: the 31 s hover (the paper's, packaged `hover`) flown per link, one run:

- native: sitl-plant + offboard-ctrl, thrust/torque over MAVLink, realtime (`sitl-mission fly --clock realtime`);
- ardupilot: ArduCopter SITL in GUIDED_NOGPS on this plant's physics (`fly --autopilot ardupilot`);
- px4: PX4 SIH in OFFBOARD (`fly --autopilot px4`), scored from PX4's LOCAL_POSITION_NED.

Per link: the achieved control rate (setpoints answered per second of mission time), the controller's
telemetry-to-setpoint latency (median, p99: from the link handing the newest telemetry on to the setpoint sent,
offboard_ctrl.process answer_latency_ms; the same definition on every link), for the native link also the
plant's own round trip (frame sent -> setpoint back), and the IAE per axis. Same controller, seed and wind
(native and ardupilot; PX4 SIH has no wind).

    python benchmarks/autopilot.py [--controller SF-DOBC] [--links native,ardupilot,px4] [--json]
        [--ardupilot-binary PATH] [--px4-binary PATH]

Without a binary flag the firmware is taken from PATH, else unpacked from $SITL_AUTOPILOTS_DIR (default
../shared/autopilots) into a temporary folder.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from mission import firmware as fw  # noqa: E402
from mission.autopilot_flight import fly_autopilot  # noqa: E402
from mission.launcher import LaunchError, fly_two_process  # noqa: E402
from vehicle_interface.cli import HelpFormatter  # noqa: E402

LINKS = ("native", "ardupilot", "px4")


def firmware_binary(kind: str, given: str | None, scratch: Path) -> str:
    """The binary: given, on PATH, or unpacked from the prebuilt archive into `scratch`."""
    if given:
        return given
    found = shutil.which(fw.EXECUTABLE[kind])
    if found:
        return found
    tgz = fw.autopilots_dir() / fw.TGZ[kind]
    if not tgz.is_file():
        raise SystemExit(f"autopilot.py: no {fw.EXECUTABLE[kind]} on PATH and no {tgz}: give --{kind}-binary")
    return str(fw.unpack(tgz, scratch) / fw.TGZ_BINARY[kind])


def figures(res: dict, link: str) -> dict:
    """The benchmark's row of one flight."""
    ctrl = res.get("controller_summary") or {}
    duration = ctrl.get("mission_duration_s") or 31.0
    out = {"link": link, "status": res["status"], "status_text": res["status_text"], "iae": res["iae"],
           "control_rate_hz": (ctrl.get("frames_answered") or 0) / duration,
           "answer_latency_ms": ctrl.get("answer_latency_ms"), "wall_time_s": res["wall_time_s"],
           "run": res["logs"]["run"]}
    if link == "native":
        out["plant_round_trip_ms"] = (res.get("plant_summary") or {}).get("latency_ms")
    else:
        out["scored_from"] = res["scored_from"]
    return out


def fly(link: str, args, scratch: Path, out_dir: Path) -> dict:
    run = str(out_dir / link)
    if link == "native":
        res = fly_two_process(args.mission, args.controller, "realtime", args.wind, None, args.seed, run)
    else:
        binary = firmware_binary(link, getattr(args, f"{link}_binary"), scratch / link)
        res = fly_autopilot(args.mission, link, binary, args.controller, args.wind, None, args.seed, run)
    return figures(res, link)


def _ms(d: dict | None, key: str) -> str:
    return f"{d[key]:.3f}" if d and isinstance(d.get(key), (int, float)) else "n/a"


def table(rows: list) -> str:
    lines = ["| link | status | control rate (Hz) | answer latency median / p99 (ms) | plant round trip median / "
             "p99 (ms) | IAE x / y / z / psi |", "|---|---|---|---|---|---|"]
    for r in rows:
        iae = " / ".join(f"{r['iae'].get(k, float('nan')):.3f}" for k in ("x", "y", "z", "psi") if k in r["iae"])
        rt = r.get("plant_round_trip_ms")
        lines.append(f"| {r['link']} | {r['status']} | {r['control_rate_hz']:.1f} | "
                     f"{_ms(r['answer_latency_ms'], 'median')} / {_ms(r['answer_latency_ms'], 'p99')} | "
                     f"{_ms(rt, 'median') + ' / ' + _ms(rt, 'p99') if rt else '-'} | {iae} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--controller", default="SF-DOBC", help="the controller on every link")
    p.add_argument("--links", default=",".join(LINKS), help="comma-separated, of " + ", ".join(LINKS))
    p.add_argument("--mission", default="hover", help="the mission flown on every link")
    p.add_argument("--wind", default="light", help="native and ardupilot (PX4 SIH has no wind)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--ardupilot-binary", default=None, help="arducopter (default: PATH, else the prebuilt archive)")
    p.add_argument("--px4-binary", default=None, help="px4 (default: PATH, else the prebuilt archive)")
    p.add_argument("--out", default=None, help="run folders here (default: a temporary folder, removed)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = p.parse_args(argv)
    links = [s.strip() for s in args.links.split(",") if s.strip()]
    bad = [s for s in links if s not in LINKS]
    if bad:
        p.error(f"--links: unknown {', '.join(bad)} (expected {', '.join(LINKS)})")
    rows = []
    with tempfile.TemporaryDirectory(prefix="autopilot-bench-") as scratch:
        out_dir = Path(args.out) if args.out else Path(scratch) / "runs"
        for link in links:
            print(f"autopilot.py: flying {args.mission} through {link} ...", file=sys.stderr, flush=True)
            try:
                rows.append(fly(link, args, Path(scratch), out_dir))
            except LaunchError as exc:
                rows.append({"link": link, "status": "launch failed", "status_text": str(exc).splitlines()[0],
                             "iae": {}, "control_rate_hz": 0.0, "answer_latency_ms": None})
    if args.json:
        print(json.dumps(rows, indent=2, allow_nan=True))
    else:
        print(f"{args.mission}, {args.controller}, seed {args.seed}, wind {args.wind} (native, ardupilot)")
        print(table(rows))
        for r in rows:
            if r["status"] != "completed":
                print(f"  {r['link']}: {r['status_text']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
