"""Flight logs on disk: write an in-process Flight the way the two processes write theirs, and read both.

One flight = one directory holding (gzip-compressed, vehicle_interface.logformat; the readers also take the
uncompressed groundtruth.csv / controller.csv of older or killed runs, and drop a cut last row with a warning)
    groundtruth.csv.gz  header sitl_plant.groundtruth.COLUMNS, one row per frame plus the final state, numbers
                      as '%.17g' (what sitl_plant.logs.GroundTruthLog writes: they reload exactly);
    controller.csv.gz time_s, then what is known per channel: the in-process writer has ||Theta|| of
                      SF-iDOBC only ('<ch>_theta_norm', ch in x, y, z, psi); the controller process
                      (offboard_ctrl.process.RunLog) writes time_s, time_usec, <ch>_d_hat, <ch>_v_nn,
                      <ch>_theta_norm, held, guarded, u_roll .. u_thrust, and on an autopilot link the
                      measurement answered (pos_n_m, pos_e_m, pos_d_m, yaw_rad). Readers go by the header.
                      Optional;
    mission.yaml      the mission flown (z-up frame), so plots can draw the reference; optional;
    flight.json       controller, seed, mission name, plant and controller settings, IAE; optional (the
                      controller process's summary.json, with "controller" and "mission", stands in for it).

The two-process launcher may put the plant's and the controller's logs in sub-directories of one run
directory: `find_log_file` looks in the directory itself, then one level down.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from offboard_ctrl.controllers import CHANNELS
from vehicle_interface.mission_files import packaged_mission_path
from vehicle_interface.waypoints import MissionPlan, load_mission
from offboard_ctrl.process import CONTROLLER_FILE
from sitl_plant.groundtruth import COLUMNS
from sitl_plant.logs import GROUNDTRUTH_FILE
from vehicle_interface.logformat import open_log, read_log_lines, row_format

GROUNDTRUTH = GROUNDTRUTH_FILE                  # groundtruth.csv.gz
CONTROLLER = CONTROLLER_FILE                    # controller.csv.gz
MISSION = "mission.yaml"
META = "flight.json"


class LogError(ValueError):
    """A log directory or file is missing or malformed; the message names it."""


def flight_dir(root, controller: str, seed: int) -> Path:
    """<root>/<controller>/seed-<n>: where `sitl-mission compare --log-dir` puts one flight."""
    return Path(root) / controller / f"seed-{seed}"


def _write_csv(path: Path, names, columns) -> None:
    arr = np.column_stack([np.asarray(c, dtype=float) for c in columns]) if columns else np.empty((0, 0))
    fmt = row_format("f" * len(names))
    with open_log(path) as fh:
        fh.write(",".join(names) + "\n")
        for row in arr:
            fh.write(fmt % tuple(row))


def mission_yaml(plan: MissionPlan) -> str:
    """The plan as a mission YAML in the z-up frame (vehicle_interface.waypoints.parse_yaml_mission reads it)."""
    def vec(p):
        return "[" + ", ".join(repr(float(x)) for x in p) + "]"
    lines = [f"name: {json.dumps(plan.name)}", "frame: zup",
             f"start: {{position_m: {vec(plan.start_pos_m)}, yaw_deg: {math.degrees(plan.start_yaw_rad)!r}}}",
             f"acceptance_radius_m: {plan.acceptance_radius_m!r}", "waypoints:"]
    for w in plan.waypoints:
        lines.append(f"  - {{position_m: {vec(w.pos_m)}, hold_s: {w.hold_s!r}, yaw_deg: {math.degrees(w.yaw_rad)!r}}}")
    return "\n".join(lines) + "\n"


def write_flight(directory, flight, plan: MissionPlan | None = None, meta: dict | None = None) -> Path:
    """Write `flight` (mission.inprocess.Flight) into `directory` (created); returns the directory."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    _write_csv(d / GROUNDTRUTH, COLUMNS, [flight.log[c] for c in COLUMNS])
    t = np.asarray(flight.log["time_s"], float)
    names, cols = ["time_s"], []
    mon = {ch: np.asarray(v, float) for ch, v in (flight.monitor or {}).items() if len(v)}
    n = min([len(v) for v in mon.values()], default=len(t) - 1)
    cols.append(t[:n] if mon else t[:-1])        # controller rows are per control step: frame times
    for ch in CHANNELS:
        if ch in mon:
            names.append(f"{ch}_theta_norm")
            cols.append(mon[ch][:n])
    _write_csv(d / CONTROLLER, names, cols)
    if plan is not None:
        (d / MISSION).write_text(mission_yaml(plan))
    if meta is not None:
        (d / META).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return d


def find_log_file(directory, name: str) -> Path | None:
    """<dir>/<name>, else the only <dir>/*/<name> (a launcher's run directory); None when absent. A compressed
    '<log>.csv.gz' name falls back to the uncompressed '<log>.csv' of an older run."""
    found = _find_one(directory, name)
    if found is None and name.endswith(".csv.gz"):
        found = _find_one(directory, name[:-3])
    return found


def _find_one(directory, name: str) -> Path | None:
    d = Path(directory)
    if (d / name).is_file():
        return d / name
    found = sorted(p for p in d.glob(f"*/{name}") if p.is_file())
    if len(found) > 1:
        raise LogError(f"{d}: several {name} files below it ({', '.join(str(p.parent.name) for p in found)}): "
                       f"pass one of those directories")
    return found[0] if found else None


def read_csv(path, warn=None) -> dict:
    """A numeric CSV with a header line (plain, or gzip when the name ends in .gz; the plain file beside a '.gz'
    when a killed run left it) -> {column: float64 array}. A cut last row (kill, full disk) or a truncated gzip
    stream is dropped, said once through `warn` (default: a line on stderr)."""
    path = Path(path)
    try:
        lines, warning = read_log_lines(path)
    except (OSError, EOFError) as exc:
        raise LogError(f"{path}: cannot read: {exc}") from None
    if warning:
        (warn or _say)(warning)
    header = lines[0].strip() if lines else ""
    if not header:
        raise LogError(f"{path}: empty file")
    names = header.split(",")
    try:
        arr = np.loadtxt(lines[1:], delimiter=",", dtype=float, ndmin=2) if len(lines) > 1 else np.empty((0, 0))
    except ValueError as exc:
        raise LogError(f"{path}: not a numeric CSV: {exc}") from None
    if arr.size == 0:
        arr = np.empty((0, len(names)))
    if arr.shape[1] != len(names):
        raise LogError(f"{path}: {arr.shape[1]} columns in the rows, {len(names)} in the header")
    return {name: arr[:, i].copy() for i, name in enumerate(names)}


def _say(text: str) -> None:
    print(f"warning: {text}", file=sys.stderr)


def read_groundtruth(directory) -> dict:
    """Ground-truth columns of a flight directory (or a groundtruth.csv path) as float64 arrays."""
    p = Path(directory)
    path = p if p.is_file() else find_log_file(p, GROUNDTRUTH)
    if path is None:
        raise LogError(f"{p}: no {GROUNDTRUTH} (in it or one level below)")
    log = read_csv(path)
    missing = [c for c in COLUMNS if c not in log]
    if missing:
        raise LogError(f"{path}: missing columns {', '.join(missing)}")
    return log


def read_controller(directory) -> dict | None:
    """controller.csv columns (in-process or controller-process format), or None when there is none."""
    p = Path(directory)
    path = p if p.is_file() else find_log_file(p, CONTROLLER)
    if path is None:
        return None
    log = read_csv(path)
    if "time_s" not in log:
        raise LogError(f"{path}: no time_s column")
    return log


def theta_norms(controller_log: dict | None) -> dict:
    """{channel: (time_s, ||Theta||)} for the channels that carry finite weight norms."""
    out = {}
    if not controller_log:
        return out
    for ch in CHANNELS:
        v = controller_log.get(f"{ch}_theta_norm")
        if v is not None and v.size and np.isfinite(v).any():
            out[ch] = (controller_log["time_s"], v)
    return out


def read_meta(directory) -> dict:
    """flight.json; without one, 'controller' and 'mission' from a controller process's summary.json and
    'coupling' from a plant process's (its 'run' section)."""
    path = find_log_file(directory, META)
    if path is not None:
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise LogError(f"{path}: not JSON: {exc}") from None
    d, meta = Path(directory), {}
    for p in [d / "summary.json"] + sorted(d.glob("*/summary.json")):
        try:
            data = json.loads(p.read_text()) if p.is_file() else {}
        except (json.JSONDecodeError, OSError):
            continue
        if isinstance(data, dict) and "controller" in data and "controller" not in meta:
            meta.update({k: data[k] for k in ("controller", "mission") if k in data})
        run = data.get("run") if isinstance(data, dict) else None
        if isinstance(run, dict) and "coupling" in run and "coupling" not in meta:
            meta["coupling"] = run["coupling"]
    return meta


def read_mission(directory) -> MissionPlan | None:
    """The mission stored with a flight: mission.yaml (or mission.waypoints), flight.json's 'mission_file', or
    a packaged mission named by the log's 'mission' (flight.json or the controller's summary.json)."""
    for name in (MISSION, "mission.waypoints"):
        path = find_log_file(directory, name)
        if path is not None:
            return load_mission(path)
    meta = read_meta(directory)
    if meta.get("mission_file") and Path(meta["mission_file"]).is_file():
        return load_mission(meta["mission_file"])
    name = meta.get("mission")
    packaged = packaged_mission_path(name) if isinstance(name, str) else None
    if packaged is not None:
        return load_mission(packaged)            # a packaged mission, named in the log
    return None
