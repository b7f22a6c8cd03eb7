"""End-to-end: the real sitl-plant and offboard-ctrl processes on loopback, started by `sitl-mission fly`."""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from mission.inprocess import fly, train_centres
from mission.launcher import SPIN_WAIT_S, LaunchError, Placement, fly_two_process, placement
from mission.logs import read_groundtruth
from mission.metrics import iae_per_axis
from offboard_ctrl.config import load_controller_config
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.waypoints import load_mission
from sitl_plant.config import default_path, load_plant_config
from vehicle_interface.vehicle import load_vehicle

pytestmark = pytest.mark.e2e    # every test here starts the real processes

PLANT = load_plant_config()
VEH = load_vehicle()
CTRL = load_controller_config()
CVEH = load_vehicle()
CONTROLLERS = ControllerKind.names()

SHORT_HOVER = """name: short-hover
frame: zup
start: {position_m: [1.0, -1.0, 2.0], yaw_deg: 45.0}
waypoints:
  - {position_m: [1.0, -1.0, 2.0], hold_s: 3.0, yaw_deg: 0.0}
"""


@pytest.fixture(scope="module")
def short_hover(tmp_path_factory):
    p = tmp_path_factory.mktemp("missions") / "short-hover.yaml"
    p.write_text(SHORT_HOVER)
    return p


def _inprocess(plan, kind, wind, seed):
    cfg = PLANT.with_wind(wind)
    centres = train_centres(cfg, VEH, CTRL, CVEH, plan, seed) if kind == "SF-iDOBC" else None
    return fly(cfg, VEH, CTRL, CVEH, kind, plan, seed, centres=centres)


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_short_hover_two_processes_equals_in_process(kind, short_hover, tmp_path):
    res = fly_two_process(str(short_hover), kind, "lockstep", "light", None, 3, str(tmp_path / "run"))
    plan = load_mission(short_hover)
    ref = _inprocess(plan, kind, "light", 3)
    log = read_groundtruth(Path(res["logs"]["groundtruth"]))
    assert len(log["time_s"]) == len(ref.log["time_s"]) == 3 * 500 + 1
    for col in ref.log:                       # bit-identical logs: the wire's float32 is mirrored in-process
        np.testing.assert_array_equal(log[col], ref.log[col], err_msg=col)
    want = iae_per_axis(ref.log, plan)
    for axis, value in res["iae"].items():
        assert value == pytest.approx(want[axis], rel=1e-6)
    assert Path(res["logs"]["telemetry"]).stat().st_size > 0


# one controller, the one with the most state (RBF weights, observer): the short hover above proves every
# controller's two-process log bit-identical to in-process; this proves the whole square's score through repro
@pytest.mark.parametrize("kind", ["SF-iDOBC"])
def test_full_square_lockstep_matches_repro(kind, tmp_path):
    res = fly_two_process("square", kind, "lockstep", "light", None, 1, str(tmp_path / "run"))
    plan = resolve_mission("square")
    want = iae_per_axis(_inprocess(plan, kind, "light", 1).log, plan, include_psi=False)
    assert set(res["iae"]) == {"x", "y", "z"}
    for axis in "xyz":
        assert res["iae"][axis] == pytest.approx(want[axis], rel=1e-6)
    assert 13.0 < res["iae"]["x"] < 16.0      # the square's floor is 13.98 (each A-metre step costs 2A)


def test_lockstep_is_deterministic(short_hover, tmp_path):
    """Same seed, same bytes, whichever way the two processes wait for each other (one CPU sleeping, or two
    CPUs polling: auto on a machine with two CPUs)."""
    a = fly_two_process(str(short_hover), "SF-DOBC", "lockstep", "moderate", None, 7, str(tmp_path / "a"),
                        lockstep_wait="block")
    two_cpus = len(os.sched_getaffinity(0)) >= 2      # spin asked for: auto blocks when the CPUs are busy
    b = fly_two_process(str(short_hover), "SF-DOBC", "lockstep", "moderate", None, 7, str(tmp_path / "b"),
                        lockstep_wait="spin" if two_cpus else "auto")
    assert Path(a["logs"]["groundtruth"]).read_bytes() == Path(b["logs"]["groundtruth"]).read_bytes()
    assert a["placement"]["wait"] == "block" and a["placement"]["spin_wait_s"] == 0.0
    assert b["placement"]["wait"] == ("spin" if two_cpus else "block")
    if two_cpus:
        assert b["placement"]["controller_cpu"] != b["placement"]["plant_cpu"]
        assert b["placement"]["spin_wait_s"] > 0
    for res in (a, b):                       # what the children really ran with
        where = res["placement"]
        plant = json.loads((Path(res["logs"]["run"]) / "plant" / "summary.json").read_text())["lockstep_wait"]
        ctrl = json.loads((Path(res["logs"]["run"]) / "controller" / "summary.json").read_text())["lockstep_wait"]
        assert plant["cpus"] == [where["plant_cpu"]] and ctrl["cpus"] == [where["controller_cpu"]]
        assert plant["spin_wait_wall_s"] == ctrl["spin_wait_s"] == where["spin_wait_s"]
        assert (plant["answers_while_polling"] > 0) == (where["wait"] == "spin")


def test_the_launchers_poll_stays_within_a_plant_files_resend(short_hover, tmp_path):
    data = yaml.safe_load(default_path("plant.yaml").read_text())
    data["clock"]["resend_after_wall_s"] = 0.001
    cfg = tmp_path / "fast-resend.yaml"
    cfg.write_text(yaml.safe_dump(data))
    res = fly_two_process(str(short_hover), "SF", "lockstep", "light", None, 1, str(tmp_path / "run"),
                          plant_config=str(cfg))
    plant = json.loads((Path(res["logs"]["run"]) / "plant" / "summary.json").read_text())
    assert plant["exit_reason"] == "duration"
    assert plant["lockstep_wait"]["spin_wait_wall_s"] == min(res["placement"]["spin_wait_s"], 0.001)


def test_placement_never_polls_on_a_shared_cpu():
    assert placement("lockstep", "auto", {4, 2}, load=0.0) == Placement("spin", 2, 4, SPIN_WAIT_S)
    assert placement("lockstep", "auto", {3}) == Placement("block", 3, 3, 0.0)
    assert placement("lockstep", "block", {0, 1}) == Placement("block", 0, 0, 0.0)
    assert placement("realtime", "auto", {0, 1}) == Placement("free", None, None, 0.0)
    with pytest.raises(LaunchError, match="two CPUs"):
        placement("lockstep", "spin", {0})
    with pytest.raises(ValueError, match="auto, spin or block"):
        placement("lockstep", "sometimes", {0, 1})


def test_realtime_hover_holds_position_like_lockstep(short_hover, tmp_path):
    rt = fly_two_process(str(short_hover), "SF-DOBC", "realtime", "light", None, 3, str(tmp_path / "rt"))
    ls = fly_two_process(str(short_hover), "SF-DOBC", "lockstep", "light", None, 3, str(tmp_path / "ls"))
    for axis in "xyz":
        # same order of magnitude: real time may miss frames on a loaded machine, the loop still holds
        assert rt["iae"][axis] < 10.0 * ls["iae"][axis] + 0.01
    assert rt["iae"]["psi"] == pytest.approx(ls["iae"]["psi"], rel=0.1)
    summary = json.loads((Path(rt["logs"]["run"]) / "plant" / "summary.json").read_text())
    assert summary["clock"] == "realtime"


def test_cli_fly_prints_repro_json_shape(short_hover, tmp_path):
    out = subprocess.run([sys.executable, "-m", "mission.cli", "fly", str(short_hover), "--controller", "SF",
                          "--json", "--log-dir", str(tmp_path / "run")], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) == {"short-hover"}
    assert set(data["short-hover"]["SF"]) == {"iae_mean", "iae_std", "status", "status_text", "crash"}
    assert data["short-hover"]["SF"]["status"] == "completed" and data["short-hover"]["SF"]["crash"] is None
    assert set(data["short-hover"]["SF"]["iae_mean"]) == {"x", "y", "z", "psi"}
    assert "groundtruth" in out.stderr and "wall time" in out.stderr


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:   # a zombie is dead for our purpose
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_a_child_that_dies_early_is_reported_and_nothing_is_left_behind(short_hover, tmp_path, monkeypatch):
    import socket

    import mission.launcher as launcher
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("0.0.0.0", 0))
    busy = blocker.getsockname()[1]
    started = []
    real_start = launcher._start

    def start_on_busy_port(name, args, run_dir, cpu=None, env=None):
        if name == "plant":      # the plant's own port is taken: it must exit 2 with a one-line error
            args = list(args)
            args[args.index("--listen-port") + 1] = str(busy)
        child = real_start(name, args, run_dir, cpu, env)
        started.append(child.proc.pid)
        return child

    monkeypatch.setattr(launcher, "_start", start_on_busy_port)
    try:
        with pytest.raises(LaunchError, match=r"flight failed: plant exited with code 2"):
            launcher.fly_two_process(str(short_hover), "SF", "lockstep", None, None, 1, str(tmp_path / "run"))
    finally:
        blocker.close()
    time.sleep(0.5)
    assert len(started) == 2 and not any(_alive(p) for p in started)


def test_launcher_sigterm_leaves_no_orphans(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "mission.cli", "fly", "square", "--controller", "SF",
                             "--clock", "realtime", "--log-dir", str(tmp_path / "run")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    out_file = tmp_path / "run" / "plant.out"
    while time.time() < deadline and not out_file.exists():
        time.sleep(0.1)
    time.sleep(1.0)
    children = _children_of(proc.pid)
    assert children, "the launcher started no children"
    proc.terminate()
    proc.wait(timeout=30)
    time.sleep(0.5)
    assert not any(_alive(p) for p in children)


def _children_of(pid):
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                pass
    return out
