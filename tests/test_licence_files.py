"""LICENSE and CITATION.cff agree with pyproject.toml."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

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


def test_the_python_floor_is_the_one_the_code_and_tests_need():
    """tomllib (these tests) is 3.11+: requires-python and ruff's target say 3.11, and this run
    is on a version the floor admits."""
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert pyproject["project"]["requires-python"] == ">=3.11"
    assert pyproject["tool"]["ruff"]["target-version"] == "py311"
    assert sys.version_info >= (3, 11)
