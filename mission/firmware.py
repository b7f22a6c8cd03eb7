"""The real autopilot firmware as a child of `sitl-mission fly --autopilot`: where it is, how it is started.

ArduCopter SITL (`arducopter`, with ArduPilot's SITL parameter files copter.parm and json_quadx.parm beside it)
runs its physics over ArduPilot's JSON interface, served by `sitl-plant --physics-for ardupilot-json`; PX4 SITL
(`px4`, built with SIH, its rootfs `etc/` one folder up from the binary, as `make px4_sitl` and the prebuilt tgz
lay it out) runs its own SIH physics. Facts (ports, instances, environment): ../shared/autopilots/README.md and
docs/real_autopilot.md. No process is started here: this module builds command lines and picks free ports
(ArduPilot takes them on its command line; PX4's are fixed per instance, so a free instance is picked);
mission.autopilot_flight starts and stops them.
"""
from __future__ import annotations

import os
import shutil
import socket
import tarfile
from dataclasses import dataclass
from pathlib import Path

ARDUPILOT, PX4 = "ardupilot", "px4"
AUTOPILOTS = (ARDUPILOT, PX4)
EXECUTABLE = {ARDUPILOT: "arducopter", PX4: "px4"}
ARDUPILOT_DEFAULTS = ("copter.parm", "json_quadx.parm")     # ArduPilot's SITL copter file, then quad X for JSON
MAX_INSTANCES = 10          # PX4 shares its offboard port (14549) above 9 instances


class FirmwareError(ValueError):
    """The firmware cannot be found or used; one line saying what is missing and how to get it."""


HOW_TO_GET = {ARDUPILOT: "build it from source (./waf configure --board sitl && ./waf copter: build/sitl/bin/arducopter; "
                         "copter.parm from Tools/autotest/default_params) or unpack the prebuilt SITL tgz, see "
                         "docs/real_autopilot.md",
              PX4: "build it from source (make px4_sitl: build/px4_sitl_default/bin/px4) or unpack the prebuilt "
                   "SITL tgz, see docs/real_autopilot.md"}


@dataclass(frozen=True)
class Firmware:
    """An autopilot build: `binary` the executable; ArduPilot: `defaults` its parameter files; PX4: `rootfs_etc`
    the `etc/` folder its start-up scripts live in."""
    kind: str
    binary: Path
    defaults: tuple = ()
    rootfs_etc: Path | None = None


TGZ = {ARDUPILOT: "ardupilot-copter-sitl.tgz", PX4: "px4-sitl-sih.tgz"}     # the prebuilt SITLs' archives
TGZ_BINARY = {ARDUPILOT: Path("arducopter"), PX4: Path("bin") / "px4"}       # the executable inside the folder


def autopilots_dir(environ=os.environ, checkout: Path = Path(__file__).resolve().parents[1]) -> Path:
    """Where the prebuilt SITL archives are: $SITL_AUTOPILOTS_DIR if set, else the nearest existing
    <ancestor>/shared/autopilots above the checkout (<checkout>/../shared/autopilots for a checkout beside
    shared/, also for a clone one folder deeper); that first candidate when none exists (for the message)."""
    given = environ.get("SITL_AUTOPILOTS_DIR")
    if given:
        return Path(given)
    candidates = [a / "shared" / "autopilots" for a in checkout.parents]
    return next((c for c in candidates if c.is_dir()), candidates[0])


def unpack(tgz: Path, into: Path) -> Path:
    """Unpack a prebuilt SITL `tgz` into the folder `into` (never into the project); the folder it holds (the
    archive's one top-level entry). Paths outside `into` are refused where tarfile can (Python >= 3.11.4)."""
    with tarfile.open(tgz) as tar:
        top = {Path(m.name).parts[0] for m in tar.getmembers() if m.name not in ("", ".")}
        if hasattr(tarfile, "data_filter"):
            tar.extractall(into, filter="tar")
        else:
            tar.extractall(into)
    if len(top) != 1:
        raise FirmwareError(f"{tgz}: expected one top-level folder, found {sorted(top)}")
    return into / top.pop()


def find_firmware(kind: str, binary: str | os.PathLike | None = None, which=shutil.which) -> Firmware:
    """The `kind` firmware at `binary`, else `arducopter` / `px4` on PATH; FirmwareError (one line) if absent."""
    if kind not in AUTOPILOTS:
        raise FirmwareError(f"--autopilot {kind!r}: expected one of {', '.join(AUTOPILOTS)}")
    if binary is None:
        found = which(EXECUTABLE[kind])
        if found is None:
            raise FirmwareError(f"--autopilot {kind}: no {EXECUTABLE[kind]!r} on PATH and no --autopilot-binary; "
                                f"{HOW_TO_GET[kind]}")
        path = Path(found)
    else:
        path = Path(binary)
        if not path.is_file():
            raise FirmwareError(f"--autopilot-binary {binary}: no such file; {HOW_TO_GET[kind]}")
    if not os.access(path, os.X_OK):
        raise FirmwareError(f"{path}: not executable (chmod +x it)")
    path = path.resolve()              # PX4's etc/ is found from the real binary, not from a symlink on PATH
    if kind == ARDUPILOT:
        defaults = tuple(path.parent / name for name in ARDUPILOT_DEFAULTS)
        missing = [p.name for p in defaults if not p.is_file()]
        if missing:
            raise FirmwareError(f"{path}: {' and '.join(missing)} not beside the binary (ArduPilot's SITL copter "
                                f"parameter file, and one setting FRAME_CLASS 1, FRAME_TYPE 1 for quad X; see "
                                f"docs/real_autopilot.md)")
        return Firmware(kind, path, defaults)
    etc = path.parent.parent / "etc"
    if not (etc / "init.d-posix" / "rcS").is_file():
        raise FirmwareError(f"{path}: no PX4 rootfs at {etc} (expected etc/init.d-posix/rcS one folder above "
                            f"bin/px4, as make px4_sitl builds it)")
    return Firmware(kind, path, rootfs_etc=etc)


@dataclass(frozen=True)
class ArduPilotPorts:
    """Loopback ports of one ArduCopter SITL, given on its command line (so any free ones work): MAVLink on TCP
    `mavlink` (SERIAL0; SITL runs once it is connected) and +2, +3 (SERIAL1, SERIAL2), the JSON physics' UDP port
    `physics` (SITL sends its servo packets there; the plant binds it), SITL's own UDP ports (sim in, RC in,
    IRLock)."""
    mavlink: int
    physics: int
    sim_in: int
    rc_in: int
    irlock: int

    @classmethod
    def free(cls, tries: int = 20) -> "ArduPilotPorts":
        """Ports the OS says are free now (a TCP base whose +2 and +3 are free too)."""
        for _ in range(tries):
            base = _os_port(socket.SOCK_STREAM)
            if base + 3 < 65536 and port_free(base + 2, socket.SOCK_STREAM) and \
                    port_free(base + 3, socket.SOCK_STREAM):
                return cls(base, *(_os_port(socket.SOCK_DGRAM) for _ in range(4)))
        raise FirmwareError("no free TCP port triple for ArduCopter SITL's SERIAL0-2")

    @property
    def mavlink_url(self) -> str:
        """offboard-ctrl --link ardupilot --connect for SERIAL0."""
        return f"tcp:127.0.0.1:{self.mavlink}"


def _os_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def px4_ports(instance: int) -> list[int]:
    """PX4 SITL's UDP ports for `-i instance` (fixed in etc/init.d-posix/px4-rc.mavlink): the offboard link sends
    from 14580 to 14540 (the controller binds it), the GCS link binds 18570, the payload, gimbal and SIH display
    links 14280, 13030, 19450; each + instance."""
    return [p + instance for p in (14540, 14580, 18570, 14280, 13030, 19450)]


def port_free(port: int, kind: int) -> bool:
    """True if `port` can be bound on every interface now (kind socket.SOCK_STREAM or SOCK_DGRAM)."""
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def free_px4_instance(is_free=port_free, limit: int = MAX_INSTANCES) -> int:
    """The lowest PX4 instance from 1 whose ports (fixed by its start-up scripts, px4_ports) are all free: other
    SITLs may run on this machine; FirmwareError if none below `limit` is. Never 0: instance 0's offboard link
    sends to UDP 14540, the port every offboard tool listens on by default (offboard-ctrl, MAVSDK, MAVROS), so a
    user's default PX4 SITL or controller on this machine is never met by the launcher's PX4."""
    for instance in range(1, limit):
        if all(is_free(n, socket.SOCK_DGRAM) for n in px4_ports(instance)):
            return instance
    raise FirmwareError(f"no free PX4 SITL instance below {limit}: their UDP ports are in use "
                        f"(other PX4 SITLs on this machine?)")


def ardupilot_command(fw: Firmware, ports: ArduPilotPorts, home: tuple, speedup: float = 1.0) -> list[str]:
    """ArduCopter SITL with external physics over JSON on `ports` (the physics process must bind
    ports.physics first), parameters wiped (-w) so each flight starts from the files' defaults; `home`
    (lat_deg, lon_deg, alt_m): the origin the physics' NED positions are taken from, heading 0. Run it in a
    fresh folder (it writes eeprom.bin and logs/ there)."""
    lat, lon, alt = home
    return [str(fw.binary), "--model", "JSON:127.0.0.1", "--speedup", f"{speedup:g}",
            "--base-port", str(ports.mavlink), "--sim-port-out", str(ports.physics), "--sim-port-in",
            str(ports.sim_in), "--rc-in-port", str(ports.rc_in), "--irlock-port", str(ports.irlock), "-I0", "-w",
            "--home", f"{lat!r},{lon!r},{alt!r},0", "--defaults", ",".join(str(p) for p in fw.defaults)]


def px4_command(fw: Firmware, instance: int) -> list[str]:
    """PX4 SITL as a daemon (no shell) from the current folder, which must be a fresh run folder (PX4 writes
    its parameters, dataman and logs there and reads the parameters back on the next start)."""
    return [str(fw.binary), "-d", "-i", str(instance), str(fw.rootfs_etc)]


PX4_ENV = {"PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim"}


def px4_connect(instance: int) -> str:
    """offboard-ctrl --link px4 --connect for this instance: PX4's offboard link sends to 14540 + instance."""
    return f"udpin:127.0.0.1:{px4_ports(instance)[0]}"
