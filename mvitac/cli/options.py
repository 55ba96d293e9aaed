"""Click options generated from configuration dataclasses (``mvitac.config_fields``):
``click_options`` adds the click options of one or more dataclasses to a command, in field
order; ``build`` makes the dataclass from what click parsed."""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from dataclasses import MISSING
from pathlib import Path
from typing import Any, Callable

import click

from ..config_fields import UNSET, Cli, cli_fields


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


class _FiniteFloat(click.FloatRange):
    """A float in range that is also finite: nan passes every comparison of a range check."""

    def convert(self, value, param, ctx):
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return number


def _click_type(spec: Cli, hint):
    if spec.choices:
        return click.Choice(list(spec.choices))
    if spec.folder:
        return click.Path(file_okay=False)
    value_type = spec.value_type or _value_type(hint)
    bounds = dict(min_open=spec.min_open, max_open=spec.max_open)
    if value_type is float:
        return _FiniteFloat(spec.minimum, spec.maximum, **bounds)
    if spec.minimum is not None or spec.maximum is not None:
        return click.IntRange(spec.minimum, spec.maximum, **bounds)
    return value_type


def _callback(parse: Callable | None) -> Callable | None:
    if parse is None:
        return None

    def callback(ctx, param, value):
        try:
            return parse(value)
        except ValueError as e:
            raise click.BadParameter(str(e)) from None

    return callback


def _click_param(f: dataclasses.Field, spec: Cli, hint) -> Callable:
    if spec.argument:
        return click.argument(f.name, nargs=-1, callback=_callback(spec.parse))
    default = spec.cli_default if spec.cli_default is not UNSET else _field_default(f)
    kwargs: dict[str, Any] = {"help": spec.help, "callback": _callback(spec.parse),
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
    if spec.flag_value is not UNSET:
        kwargs.update(is_flag=True, flag_value=spec.flag_value)
    elif _value_type(hint) is bool and spec.value_type is None:
        if "/" not in decl:
            kwargs["is_flag"] = True
    else:
        kwargs["type"] = _click_type(spec, hint)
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


def progress_option(fn: Callable) -> Callable:
    """``--progress/--no-progress`` as every command spells it, for commands whose progress is
    not a config field (validate, the converters)."""
    return click.option("--progress/--no-progress", default=True, show_default=True,
                        help="Show progress bars (on stderr).")(fn)


def quiet_alias(fn: Callable) -> Callable:
    """The old ``--quiet`` of probe and validate, hidden: still turns progress bars off, and says
    to use ``--no-progress``."""

    @functools.wraps(fn)
    def wrapper(*args, quiet: bool = False, **kwargs):
        if quiet:
            click.echo("warning: --quiet is deprecated: use --no-progress", err=True)
            kwargs["progress"] = False
        return fn(*args, **kwargs)

    return click.option("--quiet", is_flag=True, hidden=True)(wrapper)


class DatasetFolder(click.ParamType):
    """A dataset folder: a local path (a ``Path``), or a URL kept as text (``https://…``,
    ``s3://…``, ``gs://…``, ``hf://datasets/…``) that a ``Path`` would mangle."""

    name = "FOLDER|URL"

    def __init__(self, exists: bool = False):
        self.local = click.Path(exists=exists, file_okay=False, path_type=Path)

    def convert(self, value, param, ctx):
        from ..shards.remote import is_dataset_url

        if is_dataset_url(value):
            return str(value)
        return self.local.convert(value, param, ctx)
