"""Access to the published split files in ``splits/`` (installed as the package ``mvitac.splits``)."""

from __future__ import annotations

import json
from importlib import resources


def split_text(relative: str) -> str:
    """Text of ``splits/<relative>``, e.g. ``split_text("tag/by_video.json")``."""
    path = resources.files("mvitac.splits").joinpath(*relative.split("/"))
    if not path.is_file():
        raise FileNotFoundError(f"published split file splits/{relative} is not installed")
    return path.read_text()


def load_split(relative: str) -> dict:
    return json.loads(split_text(relative))
