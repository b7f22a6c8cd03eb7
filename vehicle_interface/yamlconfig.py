"""YAML -> frozen dataclasses, read once and validated.

Contract: every key of the dataclass must be present unless it has a default; any key the dataclass does not
declare is an error; every error names the key path and the file. Supported field types: bool, int, float,
str, typing.Literal choices, tuple[float, ...], nested dataclasses and `X | None`. A file named inside a
config file (`vehicle: my_vehicle.yaml`) is resolved by `resolve_named_file`: relative to the folder of the
file that names it, whatever the working directory. `load_config(cls, path, packaged)`: a user's file may leave
out a whole section (a top-level key holding a dataclass), which is then taken from the packaged file with a
note naming the file and the section; inside a section, and for the other top-level keys, the rules stay strict.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from pathlib import Path

import yaml


class ConfigError(ValueError):
    """A configuration file is missing a key, has an unknown key, or a value of the wrong type."""


def load_yaml(path: str | Path) -> dict:
    """Read a YAML mapping from `path`; ConfigError if it is not a mapping or cannot be parsed."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    return parse_mapping(text, path)


def parse_mapping(text: str, source, error=ConfigError) -> dict:
    """The YAML mapping in `text`; `error` (naming `source`) if it cannot be parsed or is not a mapping."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{source}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise error(f"{source}: expected a mapping at top level")
    return data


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
    hints = typing.get_type_hints(cls)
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
            raise ConfigError(f"{where}: {exc}") from None
    return obj


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _convert(tp, value, source, key_path):
    origin = typing.get_origin(tp)
    where = f"{source}: {key_path}"
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else _convert(args[0], value, source, key_path)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, source, key_path)
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        item = typing.get_args(tp)[0]
        return tuple(_convert(item, v, source, f"{key_path}[{i}]") for i, v in enumerate(value))
    if tp not in _SCALARS:
        raise TypeError(f"unsupported config field type {tp!r} at {key_path}")
    accepts, expected = _SCALARS[tp]
    if not accepts(value):
        raise ConfigError(f"{where}: expected {expected}, got {value!r}")
    return float(value) if tp is float else value


def _is_number(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


# scalar field type -> (does a YAML value fit it, what the error says was expected)
_SCALARS = {
    bool: (lambda v: isinstance(v, bool), "true or false"),
    int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    float: (_is_number, "a finite number"),
    str: (lambda v: isinstance(v, str), "a string"),
}
