"""Session-scoped fixtures with the real autopilot firmware (../shared/autopilots/README.md), unpacked once per
test session into a temporary folder (never into the project).

    def test_x(ardupilot_sitl):            # Firmware(root, binary, defaults)
        subprocess.Popen([str(ardupilot_sitl.binary), "--model", "JSON:127.0.0.1", ...,
                          "--defaults", ardupilot_sitl.defaults_arg], cwd=ardupilot_sitl.root)

Where the tgz files are: $SITL_AUTOPILOTS_DIR, else the nearest <ancestor of the repo>/shared/autopilots. A missing tgz fails the
test on CI (CI=true) and skips it elsewhere, with one line saying how to get the firmware.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pytest

from mission.firmware import ArduPilotPorts, ardupilot_command, unpack  # noqa: F401  (unpack: tests)
from mission.firmware import autopilots_dir as firmware_dir

REPO = Path(__file__).resolve().parents[2]

ARDUPILOT_TGZ = "ardupilot-copter-sitl.tgz"
PX4_TGZ = "px4-sitl-sih.tgz"


@dataclass(frozen=True)
class Firmware:
    """An unpacked firmware: `root` its folder, `binary` the executable, `defaults` its parameter files."""
    root: Path
    binary: Path
    defaults: tuple = ()

    @property
    def defaults_arg(self) -> str:
        """ArduPilot's --defaults value: the parameter files, comma-separated."""
        return ",".join(str(p) for p in self.defaults)


def autopilots_dir(environ=os.environ, repo: Path = REPO) -> Path:
    """$SITL_AUTOPILOTS_DIR if set, else the nearest <ancestor>/shared/autopilots (mission.firmware.autopilots_dir)."""
    return firmware_dir(environ, repo)


def missing_message(tgz: Path) -> str:
    """The one line a user sees when a firmware tgz is not there."""
    return (f"firmware {tgz.name} not found at {tgz}: put the prebuilt SITL tgz files there or set "
            f"SITL_AUTOPILOTS_DIR to their folder (see ../shared/autopilots/README.md; built from source with "
            f"ArduPilot's './waf configure --board sitl && ./waf copter' or PX4's 'make px4_sitl')")


def locate(name: str, environ=os.environ, repo: Path = REPO) -> Path:
    """The firmware tgz `name`; when missing: pytest.fail on CI (CI=true), else pytest.skip, one line."""
    tgz = autopilots_dir(environ, repo) / name
    if tgz.is_file():
        return tgz
    if environ.get("CI", "").lower() == "true":
        pytest.fail(missing_message(tgz), pytrace=False)
    pytest.skip(missing_message(tgz))


@pytest.fixture(scope="session")
def ardupilot_sitl(tmp_path_factory) -> Firmware:
    """ArduCopter SITL (V4.7.0-dev): `arducopter` with copter.parm and json_quadx.parm (quad X, for --model JSON)."""
    root = unpack(locate(ARDUPILOT_TGZ), tmp_path_factory.mktemp("ardupilot"))
    return Firmware(root, root / "arducopter", (root / "copter.parm", root / "json_quadx.parm"))


@pytest.fixture(scope="session")
def px4_sitl(tmp_path_factory) -> Firmware:
    """PX4 SITL with its SIH quadrotor: bin/px4, run with `-d <root>/etc` from a fresh run folder."""
    root = unpack(locate(PX4_TGZ), tmp_path_factory.mktemp("px4"))
    return Firmware(root, root / "bin" / "px4")


# one port picker and one command line for ArduCopter SITL, the launcher's (sitl-mission fly --autopilot ardupilot)
ArduCopterPorts = ArduPilotPorts


def arducopter_json_command(fw: Firmware, ports: ArduPilotPorts, home: str = "-35.363261,149.165230,584,0",
                            speedup: float = 1.0) -> list:
    """`arducopter --model JSON:127.0.0.1` (mission.firmware.ardupilot_command) on `ports`; `home` "lat,lon,alt,0"
    (the JSON physics' NED is taken from it, heading 0); run it with cwd a fresh folder."""
    lat, lon, alt, heading = (float(v) for v in home.split(","))
    assert heading == 0.0, "the JSON physics flies from a home with heading 0"
    return ardupilot_command(fw, ports, (lat, lon, alt), speedup)
