"""Where a conversion's messages and progress bars go. The library never prints on its own: the
CLI passes a console reporter; a Python caller chooses (the default says nothing)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from tqdm import tqdm


def _discard(message: str) -> None:
    """The default reporter says nothing: a library call prints only when asked to."""


@dataclass(frozen=True)
class Reporter:
    echo: Callable[[str], None] = _discard  # one line of a message or summary
    progress: bool = False  # show progress bars (on stderr)

    @classmethod
    def console(cls, echo: Callable[[str], None] = print) -> "Reporter":
        return cls(echo=echo, progress=True)

    def bar(self, *, total: int | None, desc: str, unit: str) -> tqdm:
        return tqdm(total=total, desc=desc, unit=unit, unit_scale=True, dynamic_ncols=True,
                    disable=not self.progress)


SILENT = Reporter()
