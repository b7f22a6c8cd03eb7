"""The one number-formatting and file rule of every CSV log this project writes (plant, controller, in-process).

Kinds of a column, `row_format(kinds)` -> the %-format of one CSV line:
  'f' FLOAT64 '%.17g': round-trips every float64 exactly (numpy scalars included: %g converts through float(),
      where %r would print numpy 2's 'np.float64(x)');
  'g' FLOAT32 '%.9g' of `to_float32(values)`: a value the wire carries as float32, reloads as that float32;
  'p' DIAGNOSTIC '%.6g': a value logged for plots and checks only (relative rounding <= 5e-7), not reloaded
      into any computation;
  'd' INT '%d': counters, flags and microsecond stamps.
Logs are gzip-compressed (GZIP_LEVEL; reproducible bytes: no name, mtime 0) when the path ends in '.gz':
`open_log` writes plain rows during the flight and compresses the file when it is closed (off the lockstep
path; a killed run leaves the plain file), `open_log_read` reads either kind. Readers parse every field as float64. Sizes and the choice: docs/protocol.md, Logs.
"""
from __future__ import annotations

import gzip
import os
import struct

FLOAT64 = "%.17g"
INT = "%d"
FLOAT32 = "%.9g"
DIAGNOSTIC = "%.6g"
_BY_KIND = {"f": FLOAT64, "g": FLOAT32, "p": DIAGNOSTIC, "d": INT}
GZIP_LEVEL = 6      # the square's ground truth: 3.29 MB (level 1: 3.55 MB at a quarter of the CPU); docs/protocol.md


def row_format(kinds: str) -> str:
    """'ffd' -> '%.17g,%.17g,%d\\n': one CSV line of those kinds."""
    return ",".join(_BY_KIND[k] for k in kinds) + "\n"


def to_float32(values) -> tuple:
    """The float32 values the wire carries for these floats (as Python floats, exactly)."""
    fmt = f"<{len(values)}f"
    return struct.unpack(fmt, struct.pack(fmt, *values))


def open_log(path):
    """A text file for one CSV log ('\\n' line ends). A path ending in '.gz' is written as plain text beside it
    (the name without '.gz') and compressed into `path` when closed (GZIP_LEVEL): rows cost what plain rows cost
    during the flight, and a killed run leaves the plain file, which the readers take."""
    path = str(path)
    if not path.endswith(".gz"):
        return open(path, "w", buffering=1 << 20, newline="\n")
    return _CompressOnClose(path)


class _CompressOnClose:
    """Plain text to `path[:-3]` while open; close() compresses it into `path` (reproducible bytes) and
    removes the plain file."""

    CHUNK = 1 << 20

    def __init__(self, path: str):
        self.path, self.plain_path = path, path[:-3]
        self._f = open(self.plain_path, "w", buffering=1 << 20, newline="\n")
        self.write = self._f.write

    @property
    def closed(self) -> bool:
        return self._f.closed

    def flush(self):
        self._f.flush()

    def close(self):
        if self._f.closed:
            return
        self._f.close()
        with open(self.plain_path, "rb") as src, open(self.path, "wb") as raw, \
                gzip.GzipFile(filename="", mode="wb", compresslevel=GZIP_LEVEL, fileobj=raw, mtime=0) as gz:
            for chunk in iter(lambda: src.read(self.CHUNK), b""):
                gz.write(chunk)
        os.remove(self.plain_path)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def open_log_read(path):
    """A text reader of a log written by open_log (gzip or plain, by the name's '.gz')."""
    path = str(path)
    return gzip.open(path, "rt", newline="") if path.endswith(".gz") else open(path, newline="")
