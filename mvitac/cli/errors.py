"""The one place where an error meant for a user becomes one line: every command is wrapped in
``one_line_errors``, which turns an ``MvitacError`` (also one raised in a DataLoader worker, whose
message torch makes a traceback) or an operating-system error into a click error line."""

from __future__ import annotations

import functools

import click

from ..errors import InputLayoutError, MvitacError, OptionError, describe_os_error, one_line_message


def one_line_errors(fn):
    """``fn``'s user errors end in one line (exit status 1; 2 for a usage mistake), never a
    traceback: an option out of range names its flag, a raw folder of the wrong layout is a
    usage error, any other ``MvitacError`` its message, an OSError its path and cause."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except OptionError as exc:
            raise click.BadParameter(one_line_message(exc)) from None
        except InputLayoutError as exc:
            raise click.UsageError(one_line_message(exc)) from None
        except MvitacError as exc:
            raise click.ClickException(one_line_message(exc)) from None
        except OSError as exc:
            if exc.filename is None:  # a message of mvitac's own, or one from a DataLoader worker
                raise click.ClickException(one_line_message(exc)) from None
            raise click.ClickException(describe_os_error(exc)) from None

    return wrapper
