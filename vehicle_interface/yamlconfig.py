"""YAML -> frozen dataclasses, read once and validated.

Contract: every key of the dataclass must be present unless it has a default; any key the dataclass does not
declare is an error; every error names the key path and the file. Supported field types: bool, int, float,
str, typing.Literal choices, tuple[float, ...], nested dataclasses and `X | None`, each optionally
`typing.Annotated` with constraints (`Range`, `Length`: the reusable field types `Positive`, `Port`, `MavId`,
... below, which the CLIs reuse for their flags through vehicle_interface.cli.flag_type). Numbers are read in any
float notation (`1e9`, `1.0e9`, `.5`, `-1E-3`: YAML 1.2's float rule; PyYAML's YAML 1.1 rule reads `1e9` as a
string). A file that is not UTF-8 text, or holds a NUL byte, is one error naming the file. A file named inside a
config file (`vehicle: my_vehicle.yaml`) is resolved by `resolve_named_file`: relative to the folder of the
file that names it, whatever the working directory. `load_config(cls, path, packaged)`: a user's file may leave
out a whole section (a top-level key holding a dataclass), which is then taken from the packaged file with a
note naming the file and the section; inside a section, and for the other top-level keys, the rules stay strict.
"""
from __future__ import annotations

import dataclasses
import math
import re
import sys
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import yaml


class ConfigError(ValueError):
    """A configuration file is missing a key, has an unknown key, or a value of the wrong type."""


class Loader(yaml.SafeLoader):
    """yaml.SafeLoader whose implicit float rule is YAML 1.2's: `1e9`, `1.0e9`, `.5`, `-1E-3`, `.inf`, `.nan`
    (the finite-number check of the fields rejects the last two). Everything else is YAML 1.1 as before."""


_FLOAT_TAG = "tag:yaml.org,2002:float"
Loader.yaml_implicit_resolvers = {first: [r for r in resolvers if r[0] != _FLOAT_TAG]
                                  for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
Loader.add_implicit_resolver(_FLOAT_TAG, re.compile(r"""^(?:
    [-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
   |[-+]?(?:[0-9][0-9_]*)[eE][-+]?[0-9]+
   |[-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
   |[-+]?\.(?:inf|Inf|INF)
   |\.(?:nan|NaN|NAN))$""", re.X), list("-+0123456789."))


def read_text(path: str | Path, error=ConfigError) -> str:
    """The UTF-8 text of the file at `path`; `error` naming the file if it cannot be read or is not text."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not a UTF-8 text file (byte {exc.start}: {raw[exc.start]:#04x})") from None
    if "\0" in text:
        raise error(f"{path}: not a text file (it holds a NUL byte at {text.index(chr(0))})")
    return text


def load_yaml(path: str | Path) -> dict:
    """Read a YAML mapping from `path`; ConfigError if it is not a mapping or cannot be parsed."""
    return parse_mapping(read_text(path), path)


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """One line for a PyYAML error: its problem and where (PyYAML's own text spans several lines)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    return f"{problem} (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else problem


def parse_yaml(text: str, source, error=ConfigError):
    """The YAML document in `text`, read by `Loader`; `error` (naming `source`, one line) if it cannot be parsed."""
    try:
        return yaml.load(text, Loader=Loader)
    except yaml.YAMLError as exc:
        raise error(f"{source}: not valid YAML: {_yaml_problem(exc)}") from None
    except (ValueError, OverflowError) as exc:   # e.g. a timestamp-like scalar that is no date
        raise error(f"{source}: not valid YAML: {exc}") from None


def parse_mapping(text: str, source, error=ConfigError) -> dict:
    """The YAML mapping in `text`; `error` (naming `source`) if it cannot be parsed or is not a mapping."""
    data = parse_yaml(text, source, error)
    if not isinstance(data, dict):
        raise error(f"{source}: expected a mapping at top level, got {type(data).__name__}")
    return data


# ---------------------------------------------------------------------------------------------------------------
# Constraints: reusable field types. A field typed `Positive` is a float > 0, checked on load with an error naming
# the file and the key; the CLIs check their flags with the same types (vehicle_interface.cli.flag_type).
# ---------------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Range:
    """A number in [ge, le] / (gt, lt) (None: unbounded on that side); `why` is added to the error."""
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    why: str = ""

    def problem(self, value) -> str | None:
        """None if `value` fits, else what it must be (e.g. 'must be > 0')."""
        ok = ((self.ge is None or value >= self.ge) and (self.gt is None or value > self.gt)
              and (self.le is None or value <= self.le) and (self.lt is None or value < self.lt))
        if ok:
            return None
        if self.ge is not None and self.le is not None:
            text = f"between {self.ge:g} and {self.le:g}"
        else:
            text = " and ".join(f"{op} {bound:g}" for op, bound in ((">=", self.ge), (">", self.gt), ("<=", self.le),
                                                                     ("<", self.lt)) if bound is not None)
        return f"must be {text}" + (f" ({self.why})" if self.why else "")


@dataclass(frozen=True)
class Length:
    """A list of exactly `n` items."""
    n: int

    def problem(self, value) -> str | None:
        return None if len(value) == self.n else f"needs {self.n} numbers"


Finite = float                                               # every float field is finite (checked on load)
Positive = Annotated[float, Range(gt=0)]
NonNegative = Annotated[float, Range(ge=0)]
RateHz = Annotated[float, Range(gt=0)]
RateOrOffHz = Annotated[float, Range(ge=0, why="0 disables it")]
Count = Annotated[int, Range(ge=1)]
NonNegativeInt = Annotated[int, Range(ge=0)]
Seed = Annotated[int, Range(ge=0, why="numpy seeds are non-negative")]
Port = Annotated[int, Range(ge=1, le=65535)]                       # a peer's UDP port
ListenPort = Annotated[int, Range(ge=0, le=65535, why="0: a free port the OS picks")]   # a port to bind
MavId = Annotated[int, Range(ge=1, le=255, why="a MAVLink system or component id")]
LatitudeDeg = Annotated[float, Range(ge=-90, le=90)]
LongitudeDeg = Annotated[float, Range(ge=-180, le=180)]
Vec3 = Annotated[tuple[float, ...], Length(3)]
NonNegativeVec3 = Annotated[tuple[NonNegative, ...], Length(3)]
PositiveVec3 = Annotated[tuple[Positive, ...], Length(3)]


def check_value(tp, value, where: str, error=ConfigError):
    """`value` (a YAML value, or a flag's text already parsed) converted to field type `tp` and checked against its
    constraints; `error` '<where>: <problem>, got <value>' otherwise. The one rule for files and flags."""
    return _convert(tp, value, where, "", error)


def _note_stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def load_config(cls, path: str | Path | None, packaged: Path, note=_note_stderr):
    """Dataclass `cls` from the YAML at `path` (None: `packaged`). Each top-level section (a field whose type is
    a dataclass) missing from a user's file is the packaged file's, and `note` gets one line naming the file and
    the section. An explicit section is used as written (strict, like everything else)."""
    if path is None:
        return build(cls, load_yaml(packaged), str(packaged))
    data = load_yaml(path)
    hints = typing.get_type_hints(cls)
    sections = [f.name for f in dataclasses.fields(cls) if dataclasses.is_dataclass(hints[f.name])]
    missing = [name for name in sections if name not in data]
    if missing:
        defaults = load_yaml(packaged)
        for name in missing:
            if name in defaults:
                data[name] = defaults[name]
                note(f"{path}: no '{name}' section: using the packaged default's ({packaged})")
    return build(cls, data, str(path))


def resolve_named_file(name: str, naming_file: str | Path | None, packaged: Path) -> Path:
    """The one path rule for a file named inside a config: 'default' -> `packaged`; an absolute path (after ~
    expansion) as it is; a relative one against the folder of `naming_file` (the working directory when the
    naming config is itself a packaged default, i.e. `naming_file` is None)."""
    if name == "default":
        return packaged
    path = Path(name).expanduser()
    if path.is_absolute() or naming_file is None:
        return path
    return Path(naming_file).parent / path


def build(cls, data, source: str, key_path: str = ""):
    """Build dataclass `cls` from mapping `data`, reporting errors as '<source>: <key path>: problem'."""
    where = f"{source}: {key_path or '<top level>'}"
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls, include_extras=True)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{source}: unknown key '{_join(key_path, unknown[0])}' (allowed: {', '.join(fields)})")
    values = {}
    for name, field in fields.items():
        sub = _join(key_path, name)
        if name not in data:
            if field.default is not dataclasses.MISSING or field.default_factory is not dataclasses.MISSING:
                continue
            raise ConfigError(f"{source}: missing key '{sub}'")
        values[name] = _convert(hints[name], data[name], source, sub)
    obj = cls(**values)
    check = getattr(obj, "validate", None)
    if check is not None:
        try:
            check()
        except ValueError as exc:
            raise ConfigError(_validate_error(source, key_path, str(exc), fields)) from None
    return obj


def _validate_error(source: str, key_path: str, text: str, fields) -> str:
    """'<source>: <key path>.<field> ...' when a `validate` message starts with a field's name, else
    '<source>: <key path>: <message>' (a rule between fields)."""
    first = re.match(r"\w+", text)
    if first is not None and first.group() in fields:
        return f"{source}: {_join(key_path, text)}"
    return f"{source}: {key_path}: {text}" if key_path else f"{source}: {text}"


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _convert(tp, value, source: str, key_path: str, error=ConfigError):
    """`value` as field type `tp`; `error` naming the source and the key path if it does not fit."""
    origin = typing.get_origin(tp)
    where = source + (": " if key_path and not key_path.startswith("[") else "") + key_path
    if origin is Annotated:
        base, *constraints = typing.get_args(tp)
        out = _convert(base, value, source, key_path, error)
        for c in constraints:
            problem = c.problem(out)
            if problem is not None:
                raise error(f"{where}: {problem}, got {value!r}")
        return out
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else _convert(args[0], value, source, key_path, error)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, source, key_path)
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise error(f"{where}: {value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise error(f"{where}: expected a list, got {value!r}")
        item = typing.get_args(tp)[0]
        return tuple(_convert(item, v, source, f"{key_path}[{i}]", error) for i, v in enumerate(value))
    if tp not in _SCALARS:
        raise TypeError(f"unsupported config field type {tp!r} at {where}")
    accepts, expected = _SCALARS[tp]
    if not accepts(value):
        raise error(f"{where}: expected {expected}, got {value!r}")
    return float(value) if tp is float else value


def _is_number(value) -> bool:
    try:
        return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    except OverflowError:       # an int too large for a float
        return False


# scalar field type -> (does a YAML value fit it, what the error says was expected)
_SCALARS = {
    bool: (lambda v: isinstance(v, bool), "true or false"),
    int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    float: (_is_number, "a finite number"),
    str: (lambda v: isinstance(v, str), "a string"),
}
