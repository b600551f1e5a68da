"""Frozen-dataclass configs, shared by the Python API and the CLI.

Every stage has one config dataclass whose fields are declared with :func:`opt`, which carries the
field's one-line help. :func:`add_arguments` turns such a dataclass into argparse options (same
defaults as the API), :func:`from_namespace` builds the config back, and :func:`to_jsonable` /
:func:`from_jsonable` store the resolved config inside every artifact.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import json
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from mucaslam.core.errors import ConfigError

T = TypeVar("T")


def opt(
    default: Any = dataclasses.MISSING, help: str = "", *, cli: bool = True, flag: str | tuple[str, ...] | None = None,
    aliases: tuple[str, ...] = (), was: tuple[str, ...] = (),
) -> Any:
    """A config field with its help text. ``cli=False`` keeps it out of the command line; ``flag`` replaces the
    ``--field-name`` spelling (one flag or several, e.g. ``("-o", "--out")``); ``aliases`` are older spellings
    still accepted but not shown in ``--help``; ``was`` are the field's former names, accepted when a stored
    config is read back (:func:`build`)."""
    meta = {"help": help, "cli": cli, "flag": flag, "aliases": aliases, "was": was}
    if isinstance(default, list | dict | set):
        raise TypeError("use tuples, not mutable defaults, in frozen configs")
    return dataclasses.field(default=default, metadata=meta)


def _resolve_type(cls: type, f: dataclasses.Field[Any]) -> Any:
    hints = typing.get_type_hints(cls)
    return hints[f.name]


def _unwrap_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
    return tp, False


def add_arguments(parser: argparse.ArgumentParser, cls: type, *, skip: tuple[str, ...] = ()) -> None:
    """Add one ``--field-name`` option per CLI field of the dataclass ``cls``."""
    group = parser.add_argument_group(f"{cls.__name__} options")
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.metadata.get("cli", True):
            continue
        tp, optional = _unwrap_optional(_resolve_type(cls, f))
        flag = f.metadata.get("flag") or "--" + f.name.replace("_", "-")
        flags = (flag,) if isinstance(flag, str) else tuple(flag)
        aliases = tuple(f.metadata.get("aliases", ()))
        default = f.default if f.default is not dataclasses.MISSING else None
        shown = default.value if isinstance(default, enum.Enum) else default
        # argparse %-formats help text: a literal '%' (e.g. "top 10% of frames") must be doubled
        help_text = f"{f.metadata.get('help', '')} (default: {shown})".replace("%", "%%")
        kwargs: dict[str, Any] = {"dest": f.name, "default": argparse.SUPPRESS, "help": help_text}
        if tp is bool:
            group.add_argument(*flags, action=argparse.BooleanOptionalAction, **kwargs)
            if aliases:
                group.add_argument(*aliases, action=argparse.BooleanOptionalAction,
                                   **{**kwargs, "help": argparse.SUPPRESS})
            continue
        origin = typing.get_origin(tp)
        if origin is tuple:
            item = typing.get_args(tp)[0] if typing.get_args(tp) else str
            kwargs["nargs"] = "*"
            kwargs["action"] = "extend"  # --opt a --opt b and --opt a b both give (a, b)
            kwargs["type"] = item if item in (int, float, str) else str
        elif isinstance(tp, type) and issubclass(tp, enum.Enum):
            kwargs["choices"] = [m.value for m in tp]
            kwargs["type"] = str
        elif tp in (int, float, str):
            kwargs["type"] = tp
        elif tp is Path:
            kwargs["type"] = Path
        else:
            kwargs["type"] = str
        if optional and kwargs.get("type") in (int, float):
            base = kwargs["type"]
            kwargs["type"] = lambda s, base=base: None if s.lower() in ("none", "") else base(s)
        group.add_argument(*flags, **kwargs)
        if aliases:
            group.add_argument(*aliases, **{**kwargs, "help": argparse.SUPPRESS})


def add_out_argument(
    parser: argparse.ArgumentParser, default: Path | None, help: str, *, required: bool = False,
    aliases: tuple[str, ...] = (), positional: bool = False,
) -> None:
    """``-o/--out``, the one output option of every verb (``aliases``: its older spellings, hidden).
    ``positional``: the verb also takes the output as its last argument (``convert SRC OUT``); read it back
    with :func:`out_from_args`."""
    shown = " (required)" if required or positional else "" if default is None else f" (default: {default})"
    parser.add_argument("-o", "--out", type=Path, default=default, required=required and not positional, dest="out",
                        help=f"{help}{shown}".replace("%", "%%"))
    if aliases:
        parser.add_argument(*aliases, type=Path, dest="out", help=argparse.SUPPRESS)
    if positional:
        parser.add_argument("out_positional", type=Path, nargs="?", default=None, metavar="OUT",
                            help="the same as -o OUT")


def out_from_args(args: argparse.Namespace) -> Path:
    """The output of a verb that takes it as ``OUT`` or ``-o OUT`` (one of them, once)."""
    given = [p for p in (getattr(args, "out_positional", None), getattr(args, "out", None)) if p is not None]
    if not given:
        raise ConfigError("no output given: pass it as the last argument or with -o OUT")
    if len(given) == 2 and given[0] != given[1]:
        raise ConfigError(f"two outputs given ({given[0]} and -o {given[1]}); give one")
    return Path(given[0])


def from_namespace(cls: type[T], ns: argparse.Namespace, **overrides: Any) -> T:
    """Build ``cls`` from the options argparse saw (unset ones keep the dataclass default)."""
    values = {f.name: getattr(ns, f.name) for f in dataclasses.fields(cls) if hasattr(ns, f.name)}  # type: ignore[arg-type]
    values.update(overrides)
    return build(cls, values)


def _coerce(tp: Any, value: Any, where: str) -> Any:
    tp, optional = _unwrap_optional(tp)
    if value is None:
        if optional:
            return None
        raise ConfigError(f"{where} must not be empty")
    origin = typing.get_origin(tp)
    try:
        if isinstance(tp, type) and issubclass(tp, enum.Enum):
            return value if isinstance(value, tp) else tp(value)
        if origin is tuple:
            args = typing.get_args(tp)
            item = args[0] if args else Any
            return tuple(_coerce(item, v, where) for v in value) if item is not Any else tuple(value)
        if tp is Path:
            return Path(value)
        if tp is bool:
            if isinstance(value, str):
                return value.lower() in ("1", "true", "yes", "on")
            return bool(value)
        if tp in (int, float, str):
            return tp(value)
        if dataclasses.is_dataclass(tp) and isinstance(value, Mapping):
            return build(tp, value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as err:
        is_enum = isinstance(tp, type) and issubclass(tp, enum.Enum)
        choices = f"; choose one of {[m.value for m in tp]}" if is_enum else ""
        raise ConfigError(f"{where}: invalid value {value!r}{choices}") from err
    return value


def build(cls: type[T], values: Mapping[str, Any]) -> T:
    """Build a config from plain values (JSON, CLI), checking names and coercing types."""
    names = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    former = {old: f.name for f in names.values() for old in f.metadata.get("was", ())}
    renamed = dict(values)
    for old_name, name in former.items():  # a config stored before a field was renamed reads back the same
        if old_name in renamed:
            value = renamed.pop(old_name)
            renamed.setdefault(name, value)
    values = renamed
    unknown = set(values) - set(names)
    if unknown:
        raise ConfigError(f"unknown {cls.__name__} option(s) {sorted(unknown)}; known: {sorted(names)}")
    hints = typing.get_type_hints(cls)
    kwargs = {k: _coerce(hints[k], v, f"{cls.__name__}.{k}") for k, v in values.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"invalid {cls.__name__}: {err}") from err


def to_jsonable(obj: Any) -> Any:
    """Configs (and what they hold) as plain JSON values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, tuple | list):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    return obj


def to_json(obj: Any) -> str:
    return json.dumps(to_jsonable(obj), sort_keys=True)


def from_jsonable(cls: type[T], data: Mapping[str, Any]) -> T:
    return build(cls, data)
