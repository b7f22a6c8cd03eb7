"""Where a mission comes from: a packaged name or a file path, resolved by one rule for every command.

`resolve_mission_path(text)`: an existing file wins; otherwise a packaged mission (vehicle_interface/data/missions)
named with its extension ("square.waypoints") or without it for YAML ("hover", "square"); anything else is one
MissionError naming the text and the packaged names. `resolve_mission(text)` loads it (waypoints.load_mission).
Shared by both processes (`offboard-ctrl --mission hover` flies it, `sitl-plant --mission hover` starts where it
starts), so it lives in vehicle_interface with the packaged missions.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

from .waypoints import MissionError, MissionPlan, load_mission


def packaged_dir() -> Path:
    return Path(str(resources.files("vehicle_interface") / "data" / "missions"))


def packaged_missions() -> tuple:
    """The names `resolve_mission_path` accepts besides paths: 'hover', 'square', 'square.waypoints', ..."""
    names = []
    for p in sorted(packaged_dir().iterdir()):
        if p.is_file():
            names.append(p.stem if p.suffix == ".yaml" else p.name)
    return tuple(sorted(names))


def packaged_mission_path(name: str) -> Path | None:
    """The packaged file called `name` (or `name`.yaml), or None."""
    if not name or Path(name).name != name:
        return None
    for candidate in (name, f"{name}.yaml"):
        p = packaged_dir() / candidate
        if p.is_file():
            return p
    return None


def resolve_mission_path(text) -> Path:
    """A mission file path, or a packaged mission's path by name; MissionError otherwise."""
    path = Path(text)
    if path.is_file():
        return path
    packaged = packaged_mission_path(str(text))
    if packaged is not None:
        return packaged
    raise MissionError(f"{text}: no such mission file, and not a packaged mission "
                       f"({', '.join(packaged_missions())})")


def resolve_mission(text) -> MissionPlan:
    """The MissionPlan of a packaged name or a file (YAML or QGC WPL 110)."""
    return load_mission(resolve_mission_path(text))


__all__ = ["packaged_missions", "packaged_mission_path", "resolve_mission", "resolve_mission_path"]
