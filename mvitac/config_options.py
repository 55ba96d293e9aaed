"""Command-line options generated from configuration dataclasses.

A field that the command line sets says so once, in its metadata: ``option(default, help, …)``
instead of ``field(…)``, with the flag (default ``--field-name``), choices, a click type, whether
it may change when a run is resumed, and so on. ``click_options`` adds the click options of one or
more dataclasses to a command, in field order; ``build`` makes the dataclass from what click
parsed. (converters/options.py is the hand-written form of the same idea for the converters.)
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import MISSING, dataclass
from typing import Any, Callable, Iterator, Sequence

import click

UNSET = object()  # "not given" for Cli attributes whose values may be None or False


@dataclass(frozen=True)
class Cli:
    """How a config field appears on the command line."""

    help: str | None = None
    flag: str | None = None  # "--name" or "--on/--off"; default "--field-name"
    choices: Sequence[str] | None = None
    type: Any = None  # a click type; default: from the field's annotation
    resumable: bool = False  # may be given with --resume
    argument: bool = False  # a positional argument taking any number of values (SHARDS)
    multiple: bool = False  # a repeatable option (a list field)
    required: bool = False  # required on the command line, though code may leave it unset
    cli_default: Any = UNSET  # the command line's default, where it differs from the field's
    flag_value: Any = UNSET  # a flag that sets this value (--quiet sets progress to False)
    callback: Callable | None = None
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


def _value_type(hint):
    """int for ``int | None``, str for ``list[str]``: the type of one command-line value."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (list, tuple):
        return args[0] if args else str
    if args and typing.get_origin(hint) is not None:
        return args[0]
    return hint


def _field_default(f: dataclasses.Field):
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return MISSING


def _click_param(f: dataclasses.Field, spec: Cli, hint) -> Callable:
    if spec.argument:
        return click.argument(f.name, nargs=-1, callback=spec.callback)
    default = spec.cli_default if spec.cli_default is not UNSET else _field_default(f)
    kwargs: dict[str, Any] = {"help": spec.help, "callback": spec.callback,
                              "multiple": spec.multiple}
    if default is MISSING or spec.required:
        kwargs["required"] = True
    else:
        kwargs["default"] = default
    if spec.show_default is not None:
        kwargs["show_default"] = spec.show_default
    if spec.metavar:
        kwargs["metavar"] = spec.metavar
    decl = spec.flag or "--" + f.name.replace("_", "-")
    value_type = _value_type(hint)
    if spec.flag_value is not UNSET:
        kwargs.update(is_flag=True, flag_value=spec.flag_value)
    elif value_type is bool and spec.type is None:
        if "/" not in decl:
            kwargs["is_flag"] = True
    else:
        kwargs["type"] = spec.type or (click.Choice(list(spec.choices)) if spec.choices
                                       else value_type)
    return click.option(decl, f.name, **kwargs)


def click_options(*classes) -> Callable:
    """Decorator: the click options of the command-line fields of ``classes``, in their order."""
    params = [_click_param(f, spec, hint) for cls in classes for f, spec, hint in cli_fields(cls)]

    def decorate(fn):
        for param in reversed(params):  # click lists the last-applied decorator first
            fn = param(fn)
        return fn

    return decorate


def build(cls, values: dict, **overrides):
    """``cls`` from click's parsed ``values`` (its command-line fields; the others keep their
    defaults), then ``overrides``. Repeated options and arguments (tuples) become lists."""
    kwargs = {}
    for f, _, hint in cli_fields(cls):
        value = values[f.name]
        if isinstance(value, tuple) and typing.get_origin(hint) is list:
            value = list(value)
        kwargs[f.name] = value
    return cls(**{**kwargs, **overrides})
