"""What the converter commands share on the command line: the common flags (built from
``ConvertOptions``' fields and ``--progress``) and the console reporter."""

from __future__ import annotations

import functools
from dataclasses import fields

import click

from ..converters.options import ConvertOptions
from ..converters.reporter import Reporter
from .errors import one_line_errors
from .options import build, click_options, progress_option


def common_options(fn):
    """Add the shared converter flags (``ConvertOptions``' fields and ``--progress``) to a click
    command; it receives them as ``opts`` and a console ``reporter``, and its errors as one line
    (``one_line_errors``)."""
    names = [f.name for f in fields(ConvertOptions)]

    @functools.wraps(fn)
    @one_line_errors
    def wrapper(*args, progress: bool, **kwargs):
        values = {name: kwargs.pop(name) for name in names}
        reporter = Reporter(echo=click.echo, progress=progress)
        return fn(*args, opts=build(ConvertOptions, values), reporter=reporter, **kwargs)

    return progress_option(click_options(ConvertOptions)(wrapper))
