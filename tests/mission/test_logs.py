"""mission.logs readers on what a killed or disk-full run leaves: a ground truth whose last row is cut, the plain
CSV beside a missing or broken .gz, a truncated gzip stream: the rows before are read, the cut one dropped, said
once on stderr."""
from __future__ import annotations

import gzip
from types import SimpleNamespace

import numpy as np
import pytest

from mission.logs import CONTROLLER, GROUNDTRUTH, LogError, read_controller, read_csv, read_groundtruth, \
    write_flight
from sitl_plant.groundtruth import COLUMNS


def _flight(n: int) -> SimpleNamespace:
    t = np.arange(n) * 0.002
    log = {c: np.sin(t * (i + 1)) for i, c in enumerate(COLUMNS)}
    log["time_s"] = t
    return SimpleNamespace(log=log, monitor={"x": np.cos(t[:-1])})


@pytest.fixture
def flight(tmp_path):
    d = write_flight(tmp_path / "f", _flight(300))
    return d, read_groundtruth(d), read_controller(d)


def _plain(d, name):
    """Replace <name>.gz by the plain file a killed run leaves."""
    with gzip.open(d / name, "rt", newline="") as f:
        text = f.read()
    (d / name).unlink()
    (d / name.removesuffix(".gz")).write_text(text)
    return text


def test_a_cut_last_row_is_dropped_and_said_once(flight, capsys):
    d, whole, _ = flight
    text = _plain(d, GROUNDTRUTH)
    (d / "groundtruth.csv").write_text(text[: text.rindex("\n", 0, -1) + 41])     # the last row cut at 40 chars
    gt = read_groundtruth(d)
    assert len(gt["time_s"]) == 299 and all(np.array_equal(gt[c], whole[c][:299]) for c in COLUMNS)
    err = capsys.readouterr().err
    assert err == f"warning: {d / 'groundtruth.csv'}: last row cut (40 characters without a line end): dropped\n"
    warnings = []
    read_csv(d / "groundtruth.csv", warn=warnings.append)
    assert len(warnings) == 1 and capsys.readouterr().err == ""


def test_the_plain_file_is_read_when_the_gz_is_broken_or_missing(flight, capsys):
    d, whole, ctrl = flight
    text = _plain(d, GROUNDTRUTH)
    (d / GROUNDTRUTH).write_bytes(gzip.compress(text.encode())[:100])     # killed while compressing
    gt = read_groundtruth(d)
    assert all(np.array_equal(gt[c], whole[c]) for c in COLUMNS) and capsys.readouterr().err == ""
    (d / GROUNDTRUTH).unlink()
    assert np.array_equal(read_groundtruth(d)["pos_n_m"], whole["pos_n_m"])
    _plain(d, CONTROLLER)
    assert np.array_equal(read_controller(d)["x_theta_norm"], ctrl["x_theta_norm"])


def test_a_truncated_gzip_gives_the_rows_before_the_cut(flight, capsys):
    d, whole, _ = flight
    raw = (d / GROUNDTRUTH).read_bytes()
    (d / GROUNDTRUTH).write_bytes(raw[: len(raw) // 2])
    gt = read_groundtruth(d)
    n = len(gt["time_s"])
    assert 0 < n < 300 and all(np.array_equal(gt[c], whole[c][:n]) for c in COLUMNS)
    assert "compressed stream truncated" in capsys.readouterr().err
    (d / GROUNDTRUTH).write_bytes(raw[:5])                                  # not even a header left
    with pytest.raises(LogError, match="empty file"):
        read_groundtruth(d)
