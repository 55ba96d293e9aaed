"""LICENSE and CITATION.cff agree with pyproject.toml."""

from __future__ import annotations

from pathlib import Path

import tomllib
import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_licence_and_citation_match_the_package():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT"
    assert (ROOT / "LICENSE").read_text().startswith("MIT License\n")
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert citation["cff-version"] == "1.2.0" and citation["license"] == "MIT"
    assert citation["version"] == project["version"]
    titles = {ref["title"] for ref in citation["references"]}
    assert any(t.startswith("Touch and Go") for t in titles)
    assert any(t.startswith("The Feeling of Success") for t in titles)
    assert any(t.startswith("Multimodal Visual-Tactile Representation Learning") for t in titles)
