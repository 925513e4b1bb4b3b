"""Experiment configs: one dataclass per experiment is the only source of its options.

Each field is declared with :func:`option` — its default, a line of help, and what it
allows (choices, a range, a list's item type). From the dataclass come:

- the subcommand's command-line options (:func:`add_options`), each with its help and
  default shown;
- the TOML schema (:func:`load_toml`): unknown keys and wrong types name the key, the
  expected type and the file;
- the values recorded in a run's metadata (:func:`to_dict`) and read back for
  ``--verify`` (:func:`from_dict`).

Precedence is defaults < config file < command line: an option typed on the command line
wins even when its value equals the default.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tomllib
from dataclasses import MISSING, field
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A bad option or config value; names the option, the value and what is allowed."""


def option(default: Any, help: str, *, kind: type | None = None, item: type | None = None,
           choices: tuple | None = None, low: float | None = None, high: float | None = None,
           low_open: bool = False, high_open: bool = False, optional: bool = False, cli: bool = True,
           flag: str | None = None):
    """A config field. ``kind`` defaults to the default's type; lists give ``item``;
    ``low``/``high`` bound numbers (``low_open``/``high_open``: the bound itself excluded); ``optional``
    allows ``None`` (on the command line: ``none``); ``flag`` renames the CLI option."""
    if kind is None:
        kind = list if isinstance(default, list) else type(default)
    meta = {"help": help, "kind": kind, "item": item, "choices": choices, "low": low, "high": high,
            "low_open": low_open, "high_open": high_open, "optional": optional, "cli": cli, "flag": flag}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda d=default: type(d)(d), metadata=meta)
    return field(default=default, metadata=meta)


def _fields(cls):
    return [f for f in dataclasses.fields(cls) if "kind" in f.metadata]


def _default(f) -> Any:
    return f.default_factory() if f.default is MISSING else f.default


def _type_name(m: dict) -> str:
    k = m["kind"]
    if k is list:
        name = "a list of " + {int: "integers", float: "numbers", str: "strings"}[m["item"]]
    else:
        name = {int: "an integer", float: "a number", str: "a string", bool: "true or false", dict: "a table"}[k]
    return name + (" or none" if m["optional"] else "")


def _allowed(m: dict) -> str:
    parts = []
    if m["choices"]:
        parts.append("one of " + ", ".join(map(str, m["choices"])))
    lo, hi = m["low"], m["high"]
    if lo is not None and hi is not None:
        parts.append(f"in {'(' if m['low_open'] else '['}{lo}, {hi}{')' if m['high_open'] else ']'}")
    elif lo is not None:
        parts.append(f"{'>' if m['low_open'] else '>='} {lo}")
    elif hi is not None:
        parts.append(f"{'<' if m['high_open'] else '<='} {hi}")
    return ", ".join(parts)


def _check_scalar(value, kind, m: dict, name: str) -> Any:
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if kind is bool and not isinstance(value, bool) or kind is not bool and isinstance(value, bool) \
            or not isinstance(value, kind):
        raise ConfigError(f"{name} = {value!r}: expected {_type_name(m)}")
    if kind in (int, float):
        if not math.isfinite(value):
            raise ConfigError(f"{name} = {value!r}: must be finite")
        lo, hi = m["low"], m["high"]
        if (lo is not None and (value <= lo if m["low_open"] else value < lo)) or \
                (hi is not None and (value >= hi if m["high_open"] else value > hi)):
            raise ConfigError(f"{name} = {value!r}: must be {_allowed(m)}")
    if m["choices"] and value not in m["choices"]:
        raise ConfigError(f"{name} = {value!r}: must be {_allowed(m)}")
    return value


def check_value(f, value, name: str) -> Any:
    """``value`` for field ``f``, type-checked and range-checked; ``ConfigError`` naming ``name``."""
    m = f.metadata
    if value is None:
        if m["optional"]:
            return None
        raise ConfigError(f"{name}: a value is required ({_type_name(m)})")
    if m["kind"] is list:
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value]  # one value where a list is expected: a list of one
        if not isinstance(value, list):
            raise ConfigError(f"{name} = {value!r}: expected {_type_name(m)}")
        if not value:
            raise ConfigError(f"{name}: must name at least one value" + (f" ({_allowed(m)})" if m["choices"] else ""))
        out = [_check_scalar(v, m["item"], m, name) for v in value]
        twice = next((v for i, v in enumerate(out) if v in out[:i]), None)
        if twice is not None:  # a list names settings: a repeat would run twice and be pooled as two
            raise ConfigError(f"{name} = {','.join(map(str, out))}: lists {twice} twice")
        return out
    if m["kind"] is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{name} = {value!r}: expected a table")
        return dict(value)
    return _check_scalar(value, m["kind"], m, name)


def to_dict(cfg) -> dict:
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}


def _file_values(cls, data: dict, source) -> dict[str, Any]:
    """A dict's values for ``cls``, each checked; unknown keys are errors naming ``source``."""
    known = {f.name: f for f in _fields(cls)}
    values = {}
    for key, value in data.items():
        f = known.get(key.replace("-", "_"))
        if f is None:
            raise ConfigError(f"{source}: unknown key {key!r} (known: {', '.join(sorted(known))})")
        values[f.name] = check_value(f, value, f"{source}: {key}")
    return values


def _build(cls, values: dict, source: str | None = None):
    cfg = cls(**values)
    check = getattr(cfg, "check", None)
    if check is not None:
        try:
            check()
        except ConfigError as exc:
            if source is None:
                raise
            raise ConfigError(f"{source}: {exc}") from None
    return cfg


def from_dict(cls, data: dict, source: str = "config"):
    """A config from a dict (a TOML file, a recording's metadata); unknown keys are errors."""
    return _build(cls, _file_values(cls, data, source), source)


def load_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {path} not found") from None
    except (UnicodeDecodeError, IsADirectoryError) as exc:
        raise ConfigError(f"config file {path}: not a TOML text file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: {exc}") from None


# -- the command line ----------------------------------------------------------------------------
def _flag(f) -> str:
    return "--" + (f.metadata["flag"] or f.name.replace("_", "-"))


def _cli_type(f):
    m = f.metadata

    def parse(text: str):
        if m["optional"] and text.strip().lower() == "none":
            return None
        if m["kind"] is list:
            items = [t.strip() for t in text.split(",") if t.strip()]
            try:
                return [m["item"](t) for t in items]
            except ValueError:
                raise argparse.ArgumentTypeError(f"expected {_type_name(m)}, comma-separated, got {text!r}") from None
        try:
            return m["kind"](text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {_type_name(m)}, got {text!r}") from None
    parse.__name__ = _type_name(m)
    return parse


def add_options(parser: argparse.ArgumentParser, cls) -> None:
    """One option per CLI field of ``cls``, help and default shown; absent unless typed."""
    for f in _fields(cls):
        m = f.metadata
        if not m["cli"]:
            continue
        default = _default(f)
        shown = ",".join(map(str, default)) if isinstance(default, list) else default
        allowed = _allowed(m)
        help_ = f"{m['help']} ({allowed + '; ' if allowed else ''}default: {shown})".replace("%", "%%")
        if m["kind"] is bool:
            parser.add_argument(_flag(f), dest=f.name, action=argparse.BooleanOptionalAction,
                                default=argparse.SUPPRESS, help=help_)
        else:
            parser.add_argument(_flag(f), dest=f.name, type=_cli_type(f), default=argparse.SUPPRESS,
                                metavar=f.name.upper(), help=help_)


def from_sources(cls, args: argparse.Namespace, file_data: dict | None = None, file_path: Path | None = None):
    """defaults < ``file_data`` (a TOML table, from ``file_path``) < options typed in ``args``."""
    values = _file_values(cls, file_data or {}, file_path)
    for f in _fields(cls):
        if f.metadata["cli"] and hasattr(args, f.name):
            values[f.name] = check_value(f, getattr(args, f.name), _flag(f))
    return _build(cls, values)
