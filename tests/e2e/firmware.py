"""Session-scoped fixtures with the real autopilot firmware (../shared/autopilots/README.md), unpacked once per
test session into a temporary folder (never into the project).

    def test_x(ardupilot_sitl):            # Firmware(root, binary, defaults)
        subprocess.Popen([str(ardupilot_sitl.binary), "--model", "JSON:127.0.0.1", ...,
                          "--defaults", ardupilot_sitl.defaults_arg], cwd=ardupilot_sitl.root)

Where the tgz files are: $SITL_AUTOPILOTS_DIR, else <repo>/../shared/autopilots. A missing tgz fails the
test on CI (CI=true) and skips it elsewhere, with one line saying how to get the firmware.
"""
from __future__ import annotations

import os
import socket
import tarfile
from dataclasses import dataclass
from pathlib import Path

import pytest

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
    """$SITL_AUTOPILOTS_DIR if set, else <repo>/../shared/autopilots."""
    given = environ.get("SITL_AUTOPILOTS_DIR")
    return Path(given) if given else repo.parent / "shared" / "autopilots"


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


def unpack(tgz: Path, into: Path) -> Path:
    """Unpack `tgz` into `into`; the folder it holds (the tgz's one top-level entry)."""
    with tarfile.open(tgz) as tar:
        top = {Path(m.name).parts[0] for m in tar.getmembers() if m.name not in ("", ".")}
        if hasattr(tarfile, "data_filter"):       # Python >= 3.10.12 / 3.11.4: refuse paths outside `into`
            tar.extractall(into, filter="tar")
        else:
            tar.extractall(into)
    if len(top) != 1:
        raise RuntimeError(f"{tgz}: expected one top-level folder, found {sorted(top)}")
    return into / top.pop()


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


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tcp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@dataclass(frozen=True)
class ArduCopterPorts:
    """Loopback ports of one ArduCopter SITL: MAVLink TCP `mavlink` (SERIAL0; SERIAL1/2 on +2, +3), the JSON
    physics' UDP port `physics` (where SITL sends servo packets), and its own UDP ports (sim in, RC in, IRLock)."""
    mavlink: int
    physics: int
    sim_in: int
    rc_in: int
    irlock: int

    @classmethod
    def free(cls, tries: int = 20) -> "ArduCopterPorts":
        """Free ports from the OS (a TCP base whose +2 and +3 are free too), never SITL's fixed 5760 / 9002."""
        for _ in range(tries):
            base = _free_port(socket.SOCK_STREAM)
            if base + 3 < 65536 and _tcp_free(base + 2) and _tcp_free(base + 3):
                return cls(base, *(_free_port(socket.SOCK_DGRAM) for _ in range(4)))
        raise RuntimeError("no free TCP port triple for ArduCopter SITL's SERIAL0-2")

    @property
    def mavlink_url(self) -> str:
        return f"tcp:127.0.0.1:{self.mavlink}"


def arducopter_json_command(fw: Firmware, ports: ArduCopterPorts, home: str = "-35.363261,149.165230,584,0",
                            speedup: float = 1.0) -> list:
    """`arducopter --model JSON:127.0.0.1` (../shared/autopilots/README.md) on `ports`, quad X defaults, eeprom
    wiped; run it with cwd a fresh folder (it writes eeprom.bin and logs/ there)."""
    return [str(fw.binary), "--model", "JSON:127.0.0.1", "--speedup", f"{speedup:g}",
            "--base-port", str(ports.mavlink), "--sim-port-out", str(ports.physics), "--sim-port-in",
            str(ports.sim_in), "--rc-in-port", str(ports.rc_in), "--irlock-port", str(ports.irlock),
            "-I0", "-w", "--home", home, "--defaults", fw.defaults_arg]
