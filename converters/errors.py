"""What a conversion raises for a reason the user can fix. The CLI turns each into one line
(``cli_support.py``); a Python caller catches ``ConverterError``."""

from __future__ import annotations


class ConverterError(Exception):
    """A conversion that cannot go on; the message says why and names the input."""


class InputLayoutError(ConverterError):
    """The raw folder or the split folder is not what the converter reads (a usage mistake)."""


class OptionError(ConverterError, ValueError):
    """An option value out of range (named by its command-line flag)."""


class BadInputError(ConverterError):
    """A bad input under ``--strict``: the run stops and names it."""


class ConversionError(ConverterError):
    """A conversion that cannot give a usable dataset (e.g. no sample at all); nothing is written."""
