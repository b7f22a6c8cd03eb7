"""vehicle_interface.logformat's file rules: flush cadence, one-line write errors (a full disk: /dev/full and
injected ENOSPC), compression at close that never leaves a broken .gz in the plain file's place, readers that
drop a cut last row or a truncated gzip tail and say so, atomic JSON (also from a writer thread)."""
from __future__ import annotations

import errno
import gzip
import json
import os
from pathlib import Path

import pytest

from vehicle_interface import logformat
from vehicle_interface.logformat import (FLUSH_PERIOD_S, JsonFile, LogWriteError, flush_every_frames, log_to_read,
                                         open_log, read_log_lines, write_json_atomic)

DEV_FULL = Path("/dev/full")
needs_dev_full = pytest.mark.skipif(not DEV_FULL.exists(), reason="needs Linux /dev/full")


def test_flush_every_frames_keeps_at_most_the_flush_period_unwritten():
    assert FLUSH_PERIOD_S == 0.1
    assert flush_every_frames(500.0) == 50 and flush_every_frames(250.0) == 25 and flush_every_frames(1000.0) == 100
    assert flush_every_frames(5.0) == 1 and flush_every_frames(1.0) == 1      # never 0 frames
    for rate in (30.0, 333.0, 500.0, 1000.0):
        assert (flush_every_frames(rate) - 1) / rate < FLUSH_PERIOD_S


def test_rows_reach_the_disk_at_flush_not_at_each_write(tmp_path):
    path = tmp_path / "x.csv"
    log = open_log(path)
    log.write("a,b\n")
    log.write("1,2\n")
    assert path.read_text() == ""                                # buffered
    log.flush()
    assert path.read_text() == "a,b\n1,2\n"                      # one flush: everything written so far
    log.close()


@needs_dev_full
@pytest.mark.parametrize("name", ["g.csv", "g.csv.gz"])
def test_full_disk_is_one_line_naming_the_file_written(tmp_path, name):
    plain = tmp_path / name.removesuffix(".gz")
    plain.symlink_to(DEV_FULL)                                   # writes to /dev/full fail with ENOSPC
    log = open_log(tmp_path / name)
    log.write("time_s\n0\n")                                     # buffered: no error yet
    with pytest.raises(LogWriteError) as err:
        log.flush()
    assert str(err.value) == f"cannot write {plain}: No space left on device" and "\n" not in str(err.value)
    assert err.value.errno == errno.ENOSPC
    with pytest.raises(LogWriteError):
        log.close()                                              # what is left still cannot be written
    assert log.closed and not (tmp_path / "g.csv.gz").exists()


def test_injected_error_writes_out_what_was_buffered_then_fails(tmp_path):
    path = tmp_path / "c.csv.gz"
    log = open_log(path)
    log.write("h\n1\n")
    log.inject_error(errno.ENOSPC)
    assert (tmp_path / "c.csv").read_text() == "h\n1\n"
    with pytest.raises(LogWriteError, match=rf"^cannot write {tmp_path / 'c.csv'}: No space left on device$"):
        log.write("2\n")
    with pytest.raises(LogWriteError):
        log.close()
    assert (tmp_path / "c.csv").read_text() == "h\n1\n" and not path.exists()


def test_close_compresses_through_a_temporary_file_and_removes_the_plain_one(tmp_path):
    path = tmp_path / "g.csv.gz"
    with open_log(path) as log:
        log.write("t\n1\n2\n")
    assert gzip.decompress(path.read_bytes()) == b"t\n1\n2\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.csv.gz"]


def test_a_failed_compression_keeps_the_plain_file_whole_and_leaves_no_gz(tmp_path, monkeypatch):
    path = tmp_path / "g.csv.gz"
    log = open_log(path)
    log.write("t\n1\n2\n")

    def full(self, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(gzip.GzipFile, "write", full)
    with pytest.raises(LogWriteError, match=rf"^cannot write {path}: No space left on device$"):
        log.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.csv"]      # no .gz, no .gz.tmp
    assert read_log_lines(path) == (["t\n", "1\n", "2\n"], None)        # the reader takes the plain file


def test_the_reader_prefers_the_plain_file_a_killed_compression_left(tmp_path):
    """Killed between the rename and the removal, or during compression (only a .gz.tmp then): the plain file
    is whole and is what the readers take."""
    (tmp_path / "g.csv").write_text("t\n1\n2\n")
    (tmp_path / "g.csv.gz").write_bytes(gzip.compress(b"t\n1\n")[:-8])        # a broken gz
    assert log_to_read(tmp_path / "g.csv.gz") == str(tmp_path / "g.csv")
    assert read_log_lines(tmp_path / "g.csv.gz") == (["t\n", "1\n", "2\n"], None)
    (tmp_path / "g.csv").unlink()
    assert log_to_read(tmp_path / "g.csv.gz") == str(tmp_path / "g.csv.gz")


def test_a_cut_last_row_is_dropped_with_a_warning(tmp_path):
    path = tmp_path / "g.csv"
    path.write_text("t,x\n0,1.5\n0.002,1.25\n0.004,1.2")               # cut in its last number
    lines, warning = read_log_lines(path)
    assert lines == ["t,x\n", "0,1.5\n", "0.002,1.25\n"]
    assert warning == f"{path}: last row cut (9 characters without a line end): dropped"
    path.write_text("t,x\n0,1.5\n")
    assert read_log_lines(path) == (["t,x\n", "0,1.5\n"], None)


def test_a_truncated_gzip_gives_the_rows_it_holds(tmp_path):
    rows = "".join(f"{k * 0.002!r},{k}\n" for k in range(20000))
    whole = gzip.compress(("t,k\n" + rows).encode())
    path = tmp_path / "g.csv.gz"
    path.write_bytes(whole[: len(whole) // 2])
    lines, warning = read_log_lines(path)
    assert 1000 < len(lines) < 20001 and lines[0] == "t,k\n"
    assert all(line.endswith("\n") for line in lines) and "".join(lines) == ("t,k\n" + rows)[:len("".join(lines))]
    assert warning.startswith(f"{path}: compressed stream truncated") and "last row cut" in warning
    path.write_bytes(b"not gzip at all")
    with pytest.raises(OSError, match="not a gzipped file"):
        read_log_lines(path)


def test_write_json_atomic_never_shows_a_half_written_file(tmp_path, monkeypatch):
    path = tmp_path / "summary.json"
    write_json_atomic(path, {"complete": False, "n": 1}, indent=2)
    assert json.loads(path.read_text()) == {"complete": False, "n": 1}
    seen = []
    real_replace = os.replace

    def replace(src, dst):                   # at the rename, the temporary file already holds the whole JSON
        seen.append((json.loads(Path(src).read_text()), json.loads(Path(dst).read_text())))
        real_replace(src, dst)
    monkeypatch.setattr(logformat.os, "replace", replace)
    write_json_atomic(path, {"complete": True, "n": 2})
    assert seen == [({"complete": True, "n": 2}, {"complete": False, "n": 1})]

    def fail(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(logformat.os, "replace", fail)
    with pytest.raises(OSError):
        write_json_atomic(path, {"complete": True, "n": 3})
    assert json.loads(path.read_text()) == {"complete": True, "n": 2}   # the previous one, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_json_file_posts_on_a_thread_and_reports_a_failure_at_the_next_call(tmp_path):
    f = JsonFile(tmp_path / "s.json", indent=2)
    f.post({"n": 1})
    f.check()
    assert json.loads((tmp_path / "s.json").read_text()) == {"n": 1}
    for n in range(2, 50):
        f.post({"n": n})                                         # a newer one may replace one not yet written
    f.write({"n": 50})
    assert json.loads((tmp_path / "s.json").read_text()) == {"n": 50}
    bad = JsonFile(tmp_path / "missing" / "s.json")
    bad.post({"n": 1})                                           # the caller does not wait: no error yet
    with pytest.raises(LogWriteError, match=rf"^cannot write {tmp_path / 'missing' / 's.json'}: No such file"):
        bad.check()
    bad.check()                                                  # reported once
    with pytest.raises(LogWriteError):
        bad.write({"n": 2})
