"""The three controllers, as one enum every module and CLI uses (a leaf module: imports nothing of the package).

ControllerKind is a str: a kind compares equal to and hashes like its name ("SF", "SF-DOBC", "SF-iDOBC"), and
str(), format() and f-strings give the bare name on every Python version (3.11 changed Enum.__format__), so
CSV, JSON and log bytes are those of the plain strings. `ControllerKind.names()` gives the names as plain
strings (argparse choices, Literal types).
"""
from __future__ import annotations

from enum import Enum


class ControllerKind(str, Enum):
    SF = "SF"                   # state feedback, Eq. (16)
    SF_DOBC = "SF-DOBC"         # + disturbance observer, Eqs. (18)-(22)
    SF_IDOBC = "SF-iDOBC"       # + RBF compensator with k-means centres, Eqs. (25)-(36)

    __str__ = str.__str__             # the bare name, also where Enum's differ across versions
    __format__ = str.__format__
    __hash__ = str.__hash__           # dict keys and sets: a kind and its name are one key

    def __repr__(self) -> str:
        return repr(self.value)

    @property
    def has_observer(self) -> bool:
        return self is not ControllerKind.SF

    @property
    def has_rbf(self) -> bool:
        return self is ControllerKind.SF_IDOBC

    @classmethod
    def names(cls) -> tuple:
        return tuple(k.value for k in cls)

    @classmethod
    def parse(cls, name) -> "ControllerKind":
        """The kind named `name`; ValueError naming the choices otherwise."""
        try:
            return cls(name)
        except ValueError:
            raise ValueError(f"unknown controller {name!r}: choose from {', '.join(cls.names())}") from None


__all__ = ["ControllerKind"]
