"""Error messages of exceptions that may come from a DataLoader worker.

torch re-raises an exception from a worker process as the same type whose message is the
worker's whole traceback: ``Caught X in DataLoader worker process 0.\nOriginal Traceback …\n
package.module.X: <message>``. The user needs the message only (one line, no traceback)."""

from __future__ import annotations

import re

_TYPE_PREFIX = re.compile(r"^[\w.]+(Error|Exception): ")


def one_line_message(exc: BaseException) -> str:
    """The last non-empty line of ``exc``'s message without a leading ``module.SomeError: ``;
    the exception's type name when it has no message."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    return _TYPE_PREFIX.sub("", lines[-1])


def reraise_one_line(iterable, kind: type[Exception] | tuple[type[Exception], ...]):
    """Iterate ``iterable`` (a DataLoader); a ``kind`` error, from a worker or not, is raised
    again as its own type with its one-line message."""
    try:
        yield from iterable
    except kind as exc:
        raise type(exc)(one_line_message(exc)) from None
