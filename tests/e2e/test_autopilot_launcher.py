"""`sitl-mission fly --autopilot`'s process handling with a stand-in firmware (no real one needed): a firmware
that dies during the flight is reported with its last output, and nothing is left behind (its helpers, the
controller, PX4's temporary run folder)."""
from __future__ import annotations

import os
import time

import pytest

from mission.autopilot_flight import fly_autopilot
from mission.launcher import LaunchError

pytestmark = pytest.mark.e2e

FAKE_PX4 = """#!/bin/sh
# a stand-in px4: leaves a helper in its process group, says a last word, dies
sleep 300 &
echo $! > "{helper}"
echo "fake px4: the simulator failed"
sleep 1
exit 7
"""


def running(pid: int) -> bool:
    """The process exists and is not a zombie (an orphan killed but not yet reaped by init)."""
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_firmware_that_dies_is_reported_and_nothing_is_left(tmp_path):
    root = tmp_path / "px4-build"
    (root / "bin").mkdir(parents=True)
    (root / "etc" / "init.d-posix").mkdir(parents=True)
    (root / "etc" / "init.d-posix" / "rcS").write_text("")
    helper = tmp_path / "helper.pid"
    binary = root / "bin" / "px4"
    binary.write_text(FAKE_PX4.format(helper=helper))
    binary.chmod(0o755)
    before = {p for p in os.listdir("/tmp") if p.startswith("px4-run-")}
    t0 = time.monotonic()
    with pytest.raises(LaunchError) as info:
        fly_autopilot("square", "px4", str(binary), controller="SF", run_dir=str(tmp_path / "run"))
    text = str(info.value)
    assert "px4 exited with code 7" in text and "fake px4: the simulator failed" in text
    assert time.monotonic() - t0 < 30                       # not the handshake's timeouts: the exit is seen
    pid = int(helper.read_text())
    assert not running(pid), "the firmware's helper was left running"
    assert {p for p in os.listdir("/tmp") if p.startswith("px4-run-")} <= before   # temporary run folder gone
    assert (tmp_path / "run" / "px4.out").read_text().strip().endswith("the simulator failed")
    assert (tmp_path / "run" / "controller.out").is_file()
