"""Configuration fields that the command line sets, described in plain data (no click).

A field that the command line sets says so once, in its metadata: ``option(default, help, …)``
instead of ``field(…)``, with the flag (default ``--field-name``), choices, bounds, whether it may
change when a run is resumed, and so on. ``mvitac.cli.options`` turns these into click options;
the configuration modules stay free of click.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import MISSING, dataclass
from typing import Any, Callable, Iterator, Sequence

UNSET = object()  # "not given" for Cli attributes whose values may be None or False


@dataclass(frozen=True)
class Cli:
    """How a config field appears on the command line."""

    help: str | None = None
    flag: str | None = None  # "--name" or "--on/--off"; default "--field-name"
    choices: Sequence[str] | None = None
    value_type: type | None = None  # the type of one command-line value; default: the annotation's
    minimum: float | None = None  # bounds of a number (open: the bound itself is refused)
    maximum: float | None = None
    min_open: bool = False
    max_open: bool = False
    folder: bool = False  # a path that must not be a file
    parse: Callable[[Any], Any] | None = None  # value -> value, ValueError for a bad one
    resumable: bool = False  # may be given with --resume
    argument: bool = False  # a positional argument taking any number of values (SHARDS)
    multiple: bool = False  # a repeatable option (a list field)
    required: bool = False  # required on the command line, though code may leave it unset
    cli_default: Any = UNSET  # the command line's default, where it differs from the field's
    flag_value: Any = UNSET  # a flag that sets this value (--quiet sets progress to False)
    show_default: bool | None = None
    metavar: str | None = None


def option(default: Any = MISSING, help: str | None = None, *, factory: Any = MISSING,
           **cli) -> Any:
    """A dataclass field (default ``default``, or ``factory()``) that is also a command-line
    option; ``cli`` are the other ``Cli`` attributes. No default: a required option."""
    metadata = {"cli": Cli(help=help, **cli)}
    if factory is not MISSING:
        return dataclasses.field(default_factory=factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def cli_fields(cls) -> Iterator[tuple[dataclasses.Field, Cli, Any]]:
    """(field, its Cli, its resolved annotation) for every command-line field of ``cls``."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if "cli" in f.metadata:
            yield f, f.metadata["cli"], hints[f.name]


def flag_of(f: dataclasses.Field, spec: Cli) -> str:
    """How messages name the option: ``--batch-size``, ``--sync-bn``, ``SHARDS``."""
    if spec.argument:
        return f.name.upper()
    return (spec.flag or "--" + f.name.replace("_", "-")).split("/")[0]


def _bound_problem(value: float, spec: Cli) -> str | None:
    """Click's wording (``8193 is not in the range 8<=x<=8192``) for a value out of bounds."""
    low, high = spec.minimum, spec.maximum
    if isinstance(value, float) and not math.isfinite(value):
        return f"{value!r} is not a finite number"
    below = low is not None and (value <= low if spec.min_open else value < low)
    above = high is not None and (value >= high if spec.max_open else value > high)
    if not (below or above):
        return None
    low_op, high_op = ("<" if spec.min_open else "<="), ("<" if spec.max_open else "<=")
    if high is None:
        limits = f"x{'>' if spec.min_open else '>='}{low:g}"
    elif low is None:
        limits = f"x{high_op}{high:g}"
    else:
        limits = f"{low:g}{low_op}x{high_op}{high:g}"
    return f"{value!r} is not in the range {limits}"


def check_fields(config, error: type[Exception], key_prefix: str | None = None) -> None:
    """Check every command-line field of ``config`` against its metadata (choices, bounds,
    finiteness), the same rules click applies on the command line, so that code calling the
    library directly meets them too. Raises ``error`` naming the flag, or with ``key_prefix``
    the field as a config file spells it (``key_prefix`` + its name: ``cfg.yaml: data.``)."""
    for f, spec, _ in cli_fields(type(config)):
        value = getattr(config, f.name)
        name = flag_of(f, spec) if key_prefix is None else f"{key_prefix}{f.name}"
        values = value if isinstance(value, (list, tuple)) else [value]
        for one in values:
            if one is None or isinstance(one, bool):
                continue
            if spec.parse is not None and isinstance(value, str):  # parse reads CLI text
                try:
                    spec.parse(one)
                except ValueError as exc:
                    raise error(f"{name}: {exc}") from None
            if spec.choices and one not in spec.choices:
                problem = f"{one!r} is not one of {', '.join(map(str, spec.choices))}"
            elif isinstance(one, (int, float)):
                problem = _bound_problem(one, spec)
            else:
                problem = None
            if problem:
                raise error(f"{name}: {problem}")


def _type_name(hint) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def _matches(value: Any, hint) -> bool:
    """Whether ``value`` (parsed from json or YAML) has the type ``hint`` names: an int is a
    float, a bool is no number, a list stands for a tuple."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, a) for a in args)
    if hint is type(None):
        return value is None
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return False
        if origin is tuple and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(map(_matches, value, args))
        return all(_matches(v, args[0]) for v in value) if args else True
    return isinstance(value, hint) if isinstance(hint, type) else True


def check_types(config, error: type[Exception], where: str = "") -> None:
    """Every field of ``config`` holds a value of its annotated type (``batch_size: "64"`` in a
    config file is refused, not carried into the run); raises ``error`` naming the field as
    ``where`` + its name. ``check_fields`` then checks bounds and choices."""
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if not _matches(value, hints[f.name]):
            raise error(f"{where}{f.name}: {value!r} is not of type {_type_name(hints[f.name])}")
