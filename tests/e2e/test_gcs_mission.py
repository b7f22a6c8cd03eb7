"""The square uploaded over the MAVLink mission protocol (mavutil, as MAVProxy's wp module does), downloaded back
equal, flown in AUTO (ardupilot) / AUTO.MISSION (px4) with MISSION_ITEM_REACHED for each item; then the pymavlink
log tools on the plant's telemetry.tlog. Expectations are the real firmware's (tests/e2e/gcs_clients.py)."""
import re
import subprocess
import sys

import pytest

from gcs_clients import mission_round_trip, same_item

pytestmark = pytest.mark.e2e


def _fly(vehicle, explain, dialect):
    v = vehicle(dialect, "gcs")
    try:
        seen = mission_round_trip(v.mavutil_url, dialect == "ardupilot", hold_s=1.0)
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{explain(v)}") from None
    return v, seen


def _check_round_trip(seen, ardupilot):
    sent, back = seen["sent"], seen["back"]
    assert len(back) == len(sent)
    first = 1 if ardupilot else 0            # ArduPilot answers seq 0 with its home
    if ardupilot:
        lat, lon, _ = seen["home"]
        assert (back[0].command, abs(back[0].x - lat * 1e7) < 20, abs(back[0].y - lon * 1e7) < 20) == (16, True, True)
    bad = [(s, b) for s, b in zip(sent[first:], back[first:]) if not same_item(s, b, ardupilot)]
    assert not bad, f"downloaded items differ: {bad}"


def test_px4_square_mission_round_trip_and_auto_mission(vehicle, explain):
    v, seen = _fly(vehicle, explain, "px4")
    _check_round_trip(seen, ardupilot=False)
    assert seen["auto_mode"] == "MISSION"                     # mavutil's name of AUTO.MISSION
    assert seen["reached"] == list(range(len(seen["sent"])))   # PX4: every item, the takeoff and the land too
    assert abs(seen["landed_alt_m"]) < 0.5
    assert v.alive(), explain(v)


def _tool(name, *args):
    out = subprocess.run([sys.executable, "-m", f"pymavlink.tools.{name}", *map(str, args)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, f"{name}: {out.stderr[-500:]}"
    return out.stdout


def _mm_ss(text, label):
    m = re.search(label + r"\s*:?\s*(\d+):(\d+)", text)
    assert m, f"no '{label}' in:\n{text}"
    return 60 * int(m.group(1)) + int(m.group(2))


def _mm_ss_rounded(text, label):
    """mavsummarize prints round(T / 60) and round(T % 60) ('1:60' for 59.6 s): undo the rounded minutes."""
    m = re.search(label + r"\s*:?\s*(\d+):(\d+)", text)
    assert m, f"no '{label}' in:\n{text}"
    mm, ss = int(m.group(1)), int(m.group(2))
    return 60 * (mm - (ss >= 30)) + ss


def test_ardupilot_square_mission_round_trip_auto_and_the_tlog_tools(vehicle, explain):
    v, seen = _fly(vehicle, explain, "ardupilot")
    _check_round_trip(seen, ardupilot=True)
    assert seen["auto_mode"] == "AUTO"
    n = len(seen["sent"])
    assert seen["reached"] == list(range(1, n - 1))   # ArduCopter: takeoff .. last waypoint; not home, not the land
    assert abs(seen["landed_alt_m"]) < 0.5
    assert v.alive(), explain(v)
    v.stop()
    assert v.tlog.stat().st_size > 0

    modes = _tool("mavflightmodes", v.tlog)
    flown = re.findall(r"MAV\.flightmode=(\S+)", modes)
    assert "GUIDED" in flown and "AUTO" in flown[flown.index("GUIDED"):], f"mavflightmodes:\n{modes}"

    summary = _tool("mavsummarize", v.tlog)
    total = _mm_ss_rounded(summary, r"Total time \(mm:ss\)")
    # the tlog is stamped in simulated time and the plant ran in real time: the log spans the mission at least
    assert seen["wall_s"] - 2 <= total, summary
    assert "Autonomous sections: 1" in summary, summary

    flight = _tool("mavflighttime", "--groundspeed", "0.5", v.tlog)
    in_air = _mm_ss(flight, "Total time in air")
    dist = float(re.search(r"Total distance travelled: ([\d.]+)", flight).group(1))
    # moving faster than 0.5 m/s over ground: the square's legs (13.4 m), not the hover, takeoff and landing
    # (real ArduCopter: 17 s, 17.0 m of a 59 s mission)
    assert 0 < in_air <= seen["wall_s"] + 2, flight
    assert 13.0 <= dist <= 30.0, flight
