"""The one number-formatting, file and flush rule of every log this project writes (plant, controller, in-process).

Kinds of a column, `row_format(kinds)` -> the %-format of one CSV line:
  'f' FLOAT64 '%.17g': round-trips every float64 exactly (numpy scalars included: %g converts through float(),
      where %r would print numpy 2's 'np.float64(x)');
  'g' FLOAT32 '%.9g' of `to_float32(values)`: a value the wire carries as float32, reloads as that float32;
  'p' DIAGNOSTIC '%.6g': a value logged for plots and checks only (relative rounding <= 5e-7), not reloaded
      into any computation;
  'd' INT '%d': counters, flags and microsecond stamps.
Files (`open_log`, LogFile): buffered, flushed by the writer at least every FLUSH_PERIOD_S of simulated time
(`flush_every_frames`), so a kill -9 loses at most that; a write error raises LogWriteError ('cannot write
<path>: <reason>'). A path ending in '.gz' is written as the plain file beside it during the flight and
compressed when the log is closed (GZIP_LEVEL; reproducible bytes: no name, mtime 0; into a temporary file renamed
over the '.gz', the plain file removed after: a killed run leaves the plain file whole). `read_log_lines` reads
either kind, taking the plain file when it is there, and drops a cut last row (a kill or a full disk) or a
truncated gzip tail with a warning. `write_json_atomic`: temporary file + rename; JsonFile: the same, also on a
writer thread. Readers parse every field as float64. Sizes and the choices: docs/protocol.md, Logs.
"""
from __future__ import annotations

import gzip
import json
import math
import os
import struct
import threading
import zlib

FLOAT64 = "%.17g"
INT = "%d"
FLOAT32 = "%.9g"
DIAGNOSTIC = "%.6g"
_BY_KIND = {"f": FLOAT64, "g": FLOAT32, "p": DIAGNOSTIC, "d": INT}
GZIP_LEVEL = 6      # the square's ground truth: 3.29 MB (level 1: 3.55 MB at a quarter of the CPU); docs/protocol.md
FLUSH_PERIOD_S = 0.1    # simulated seconds a kill -9 may lose at most (docs/protocol.md, Logs)
BUFFER_BYTES = 1 << 20  # never fills between flushes (0.1 s of the square's rows: ~20 kB)


def row_format(kinds: str) -> str:
    """'ffd' -> '%.17g,%.17g,%d\\n': one CSV line of those kinds."""
    return ",".join(_BY_KIND[k] for k in kinds) + "\n"


def to_float32(values) -> tuple:
    """The float32 values the wire carries for these floats (as Python floats, exactly)."""
    fmt = f"<{len(values)}f"
    return struct.unpack(fmt, struct.pack(fmt, *values))


def flush_every_frames(frame_rate_hz: float) -> int:
    """Frames between two flushes so that at most FLUSH_PERIOD_S of simulated time is unwritten (50 at 500 Hz)."""
    return max(1, int(math.floor(FLUSH_PERIOD_S * frame_rate_hz + 1e-9)))


class LogWriteError(RuntimeError):
    """A log could not be written: 'cannot write <path>: <reason>' (one line); `errno` as the OSError's."""

    def __init__(self, path, exc: OSError):
        self.path, self.errno = str(path), exc.errno
        super().__init__(f"cannot write {path}: {exc.strerror or exc}")


class LogFile:
    """One log file (text with '\\n' line ends, or binary): write() buffers, flush() writes the buffer out in one
    syscall; an OSError of either becomes LogWriteError naming the file written."""

    def __init__(self, path, binary: bool = False):
        self.path = self.writing_path = str(path)
        try:
            self._f = open(self.path, "wb", buffering=BUFFER_BYTES) if binary else \
                open(self.path, "w", buffering=BUFFER_BYTES, newline="\n")
        except OSError as exc:
            raise LogWriteError(self.path, exc) from None

    @property
    def closed(self) -> bool:
        return self._f.closed

    def write(self, data) -> None:
        try:
            self._f.write(data)
        except OSError as exc:
            raise LogWriteError(self.writing_path, exc) from None

    def flush(self) -> None:
        try:
            self._f.flush()
        except OSError as exc:
            raise LogWriteError(self.writing_path, exc) from None

    def close(self) -> None:
        """Flush and close (closed even when the flush fails, which raises LogWriteError)."""
        if self._f.closed:
            return
        try:
            self.flush()
        finally:
            try:
                self._f.close()
            except OSError:
                pass                             # the flush above reported it

    def inject_error(self, errno_: int) -> None:
        """Fault injection (tests): write out what is buffered, then every write and flush fails with `errno_`
        (errno.ENOSPC: a full disk)."""
        self.flush()
        self._f.close()
        self._f = _FailingFile(errno_)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _FailingFile:
    """A file whose writes fail with one errno (LogFile.inject_error)."""

    def __init__(self, errno_: int):
        self.errno, self.closed = errno_, False

    def write(self, data=None):
        raise OSError(self.errno, os.strerror(self.errno))

    flush = write

    def close(self):
        self.closed = True


def open_log(path, binary: bool = False) -> LogFile:
    """A LogFile for one log. A text path ending in '.gz' is written as plain text beside it (the name without
    '.gz') and compressed into `path` when closed (GZIP_LEVEL): rows cost what plain rows cost during the flight,
    and a killed run leaves the plain file, which the readers take."""
    path = str(path)
    if binary or not path.endswith(".gz"):
        return LogFile(path, binary)
    return _CompressOnClose(path)


class _CompressOnClose(LogFile):
    """Plain text to `path[:-3]` while open; close() compresses it into `path` + '.tmp' (reproducible bytes),
    renames that over `path`, then removes the plain file. A kill or a write error on the way keeps the plain
    file (a failed compression removes its temporary file and raises LogWriteError naming `path`)."""

    CHUNK = 1 << 20

    def __init__(self, path: str):
        super().__init__(path[:-3])
        self.plain_path, self.path = self.writing_path, path

    def close(self) -> None:
        if self._f.closed:
            return
        super().close()                                  # a failed flush raises here: the plain file stays
        tmp = self.path + ".tmp"
        try:
            with open(self.plain_path, "rb") as src, open(tmp, "wb") as raw, \
                    gzip.GzipFile(filename="", mode="wb", compresslevel=GZIP_LEVEL, fileobj=raw, mtime=0) as gz:
                for chunk in iter(lambda: src.read(self.CHUNK), b""):
                    gz.write(chunk)
            os.replace(tmp, self.path)
        except OSError as exc:
            try:
                os.remove(tmp)
            except OSError:
                pass
            raise LogWriteError(self.path, exc) from None
        os.remove(self.plain_path)


def open_log_read(path):
    """A text reader of a log written by open_log (gzip or plain, by the name's '.gz')."""
    path = str(path)
    return gzip.open(path, "rt", newline="") if path.endswith(".gz") else open(path, newline="")


def log_to_read(path) -> str:
    """The file that holds a log named `path`: for a '.gz' name the plain file beside it when that exists (the
    run was killed before or during the compression, or the compression failed: the plain file is whole then),
    else `path`."""
    path = str(path)
    if path.endswith(".gz") and os.path.isfile(path[:-3]):
        return path[:-3]
    return path


def read_log_lines(path) -> tuple[list, str | None]:
    """(lines of the log, each ending in '\\n', warning or None). Read from log_to_read(path). A last line without
    '\\n' is a row cut by a kill or a full disk: dropped, and the warning says so; a gzip stream that ends early
    (truncated file) gives what it holds up to there, its cut row dropped, with a warning. OSError (a missing
    file, not gzip at all) is raised."""
    src = log_to_read(path)
    warning = None
    if src.endswith(".gz"):
        data, complete = _gunzip_prefix(src)
        if not complete:
            warning = f"{src}: compressed stream truncated; read what it holds"
    else:
        with open(src, "rb") as f:
            data = f.read()
    lines = data.decode("utf-8", errors="replace").splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        cut = lines.pop()
        warning = (warning + "; " if warning else f"{src}: ") + \
            f"last row cut ({len(cut)} characters without a line end): dropped"
    return lines, warning


def _gunzip_prefix(path: str) -> tuple[bytes, bool]:
    """The decompressed bytes of a gzip file and whether its stream was complete (False: cut short)."""
    with open(path, "rb") as f:
        raw = f.read()
    if raw[:2] != b"\x1f\x8b":
        raise OSError(f"not a gzipped file ({raw[:2]!r})")
    d = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        data = d.decompress(raw) + d.flush()
    except zlib.error as exc:
        raise OSError(f"corrupt gzip data: {exc}") from None
    return data, d.eof


def write_json_atomic(path, data, **dump_kwargs) -> None:
    """`data` as JSON (+ '\\n') into `path` via a temporary file and a rename: a reader (or a kill) never sees a
    half-written file. OSError on failure (the temporary file removed)."""
    _write_text_atomic(str(path), json.dumps(data, **dump_kwargs) + "\n")


def _write_text_atomic(path: str, text: str) -> None:
    tmp = path + ".tmp"
    try:
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise


class JsonFile:
    """A JSON file rewritten atomically (write_json_atomic). write(data): now, the caller waits; post(data): on a
    writer thread, the caller does not wait for the filesystem (creating and renaming a file costs 0.3-0.8 ms
    on a busy ext4: a flight loop's interim summaries; the JSON text is made by the caller, so `data` may change
    afterwards), a newer post replacing one not yet written. A failed write raises LogWriteError naming the
    file: a post's at the next post, check or write."""

    def __init__(self, path, **dump_kwargs):
        self.path, self._kw = str(path), dump_kwargs
        self._cv = threading.Condition()
        self._pending = None
        self._busy = False
        self._error = None
        self._thread = None

    def check(self) -> None:
        """Wait for a posted write; raise its LogWriteError if it failed."""
        self._wait_idle()
        self._raise_error()

    def write(self, data) -> None:
        self.check()
        try:
            write_json_atomic(self.path, data, **self._kw)
        except OSError as exc:
            raise LogWriteError(self.path, exc) from None

    def post(self, data) -> None:
        self._raise_error()
        text = json.dumps(data, **self._kw) + "\n"
        with self._cv:
            self._pending = text
            self._cv.notify()
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"write {os.path.basename(self.path)}",
                                            daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._pending is None:
                    self._cv.wait()
                text, self._pending, self._busy = self._pending, None, True
            try:
                _write_text_atomic(self.path, text)
            except OSError as exc:
                self._error = LogWriteError(self.path, exc)
            with self._cv:
                self._busy = False
                self._cv.notify_all()

    def _wait_idle(self) -> None:
        with self._cv:
            while self._pending is not None or self._busy:
                self._cv.wait()

    def _raise_error(self) -> None:
        error, self._error = self._error, None
        if error is not None:
            raise error
