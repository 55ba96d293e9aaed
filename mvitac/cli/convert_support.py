"""What the converter commands share on the command line: the common flags (built from
``ConvertOptions``' fields), the console reporter and the one-line report of a user's mistake."""

from __future__ import annotations

import functools
from dataclasses import fields

import click

from mvitac.cli.options import build, click_options
from mvitac.errors import describe_os_error

from ..converters.errors import ConverterError, InputLayoutError, OptionError
from ..converters.options import ConvertOptions
from ..converters.reporter import Reporter


def console() -> Reporter:
    return Reporter.console(click.echo)


def user_errors(fn):
    """A converter's errors and OS errors (disk full, not writable) become one line, no traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except OptionError as e:
            raise click.BadParameter(str(e)) from None
        except InputLayoutError as e:
            raise click.UsageError(str(e)) from None
        except ConverterError as e:
            raise click.ClickException(str(e)) from None
        except OSError as e:
            raise click.ClickException(describe_os_error(e)) from None

    return wrapper


def common_options(fn):
    """Add the shared converter flags (``ConvertOptions``' fields) to a click command; it
    receives them as ``opts``, and its errors as one line (``user_errors``)."""
    names = [f.name for f in fields(ConvertOptions)]

    @functools.wraps(fn)
    @user_errors
    def wrapper(*args, **kwargs):
        values = {name: kwargs.pop(name) for name in names}
        return fn(*args, opts=build(ConvertOptions, values), **kwargs)

    return click_options(ConvertOptions)(wrapper)
