"""The one number-formatting rule of every CSV log this project writes (plant, controller, in-process flights).

FLOAT64 ('%.17g') round-trips every float64 exactly (numpy scalars included: %g converts through float(),
where %r would print numpy 2's 'np.float64(x)'); INT ('%d') for counters, flags and microsecond stamps.
`row_format(kinds)` builds the %-format of one CSV line from a string of kinds, 'f' (float64) or 'd' (int).
Readers parse every field as float64. Spec: docs/protocol.md, Logs.
"""
from __future__ import annotations

FLOAT64 = "%.17g"
INT = "%d"
_BY_KIND = {"f": FLOAT64, "d": INT}


def row_format(kinds: str) -> str:
    """'ffd' -> '%.17g,%.17g,%d\\n': one CSV line of those kinds."""
    return ",".join(_BY_KIND[k] for k in kinds) + "\n"
