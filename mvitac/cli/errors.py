"""What every command does with an operating-system error: one click error line naming the
path (``mvitac.errors.describe_os_error``), never a traceback."""

from __future__ import annotations

import functools

import click

from ..errors import describe_os_error


def os_errors_in_one_line(fn):
    """A command whose OS errors (a folder that is not writable, a disk that is full, a path
    below a file) end in one click error line naming the path, not a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except OSError as exc:
            if exc.filename is None and "\n" in str(exc):  # from a DataLoader worker
                message = [line for line in str(exc).splitlines() if line.strip()][-1]
                raise click.ClickException(message.strip()) from None
            raise click.ClickException(describe_os_error(exc)) from None

    return wrapper
