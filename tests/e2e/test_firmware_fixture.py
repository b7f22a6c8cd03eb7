"""The firmware fixtures' lookup (tests/e2e/firmware.py): where the tgz is, fail on CI, skip elsewhere."""
from __future__ import annotations

import tarfile

import pytest

from firmware import ARDUPILOT_TGZ, autopilots_dir, locate, unpack


def test_dir_from_environment_else_beside_the_repo(tmp_path):
    assert autopilots_dir({"SITL_AUTOPILOTS_DIR": str(tmp_path)}, tmp_path / "repo") == tmp_path
    assert autopilots_dir({}, tmp_path / "repo") == tmp_path / "shared" / "autopilots"


def test_a_clone_deeper_than_beside_shared_finds_the_nearest_shared_autopilots(tmp_path):
    (tmp_path / "shared" / "autopilots").mkdir(parents=True)
    assert autopilots_dir({}, tmp_path / "ci" / "clone") == tmp_path / "shared" / "autopilots"
    assert autopilots_dir({}, tmp_path / "clone") == tmp_path / "shared" / "autopilots"


def test_missing_firmware_skips_with_one_line_off_ci(tmp_path):
    with pytest.raises(pytest.skip.Exception) as info:
        locate(ARDUPILOT_TGZ, {"SITL_AUTOPILOTS_DIR": str(tmp_path)})
    text = str(info.value)
    assert "\n" not in text and ARDUPILOT_TGZ in text and "SITL_AUTOPILOTS_DIR" in text


def test_missing_firmware_fails_on_ci(tmp_path):
    with pytest.raises(pytest.fail.Exception) as info:
        locate(ARDUPILOT_TGZ, {"SITL_AUTOPILOTS_DIR": str(tmp_path), "CI": "true"})
    assert ARDUPILOT_TGZ in str(info.value)


def test_found_tgz_unpacks_its_one_folder(tmp_path):
    src = tmp_path / "src" / "fw"
    src.mkdir(parents=True)
    (src / "tool").write_text("#!/bin/sh\n")
    (src / "tool").chmod(0o755)
    with tarfile.open(tmp_path / ARDUPILOT_TGZ, "w:gz") as tar:
        tar.add(src, arcname="fw")
    tgz = locate(ARDUPILOT_TGZ, {"SITL_AUTOPILOTS_DIR": str(tmp_path), "CI": "true"})
    root = unpack(tgz, tmp_path / "out")
    assert root == tmp_path / "out" / "fw" and (root / "tool").stat().st_mode & 0o111
