"""docs/cli.md is the commands' current --help (regenerate: python -m mvitac.cli.reference)."""

from pathlib import Path

from mvitac.cli.reference import render

DOC = Path(__file__).resolve().parents[2] / "docs" / "cli.md"


def test_cli_reference_is_current():
    assert DOC.read_text() == render(), "docs/cli.md is stale: python -m mvitac.cli.reference > docs/cli.md"


def test_every_console_script_is_documented():
    import tomllib

    scripts = tomllib.loads((DOC.parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    text = DOC.read_text()
    for name in scripts:
        assert f"## `{name}`" in text
