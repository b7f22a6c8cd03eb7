"""Shared fixtures. Layout: one folder per package (vehicle_interface, sitl_plant, offboard_ctrl, mission), e2e/
for flights through both real processes, cross-package checks at the top; mavpeer.py and vehiclepeer.py are
the scripted MAVLink peers the process tests talk to. Marker `e2e` (pyproject.toml): real processes, whole
flights, Monte Carlo; `pytest -m "not e2e"` is the fast edit-test loop.
"""
from __future__ import annotations

import pytest
import yaml

from mission.experiments import load_configs


@pytest.fixture(scope="session")
def packaged_configs():
    """(plant config, its vehicle, controller config, its vehicle) of the packaged defaults, read once."""
    return load_configs()


@pytest.fixture(scope="module")
def mission_file(request, tmp_path_factory):
    """A mission file written from the test module's MISSION_YAML text (a short flight of its own)."""
    text = getattr(request.module, "MISSION_YAML")
    path = tmp_path_factory.mktemp("mission") / f"{yaml.safe_load(text)['name']}.yaml"
    path.write_text(text)
    return path
