"""The README and docs/: every relative link and every repository path they name exists, the
README stays short, and docs/performance.md states only figures of the run report it cites."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")), ROOT / "splits" / "README.md"]
# a path of this repository written out in backticks or as a link, e.g. `docs/shards.md`
# (a glob such as docs/synthetic-*.md must match something)
REPO_PATH = re.compile(r"(?<![\w./-])((?:docs|bench|splits|converters|mvitac|tests)/[\w./*-]*\w)")


def links(text: str) -> list[str]:
    """Targets of markdown links ``[text](target)``, without #anchors; web links left out."""
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    return [t.split("#", 1)[0] for t in targets if not re.match(r"[a-z]+:", t) and t.split("#", 1)[0]]


def test_every_relative_link_resolves():
    broken = [f"{page.relative_to(ROOT)}: {target}" for page in PAGES
              for target in links(page.read_text()) if not (page.parent / target).exists()]
    assert broken == []


def test_every_repository_path_named_exists():
    """Paths such as docs/probe.md or converters/tag/seek_reader.py in the text name real files or
    folders."""
    named = [(page, path) for page in PAGES for path in REPO_PATH.findall(page.read_text())]
    assert len(named) > 30
    missing = [f"{page.relative_to(ROOT)}: {path}" for page, path in named
               if not any(ROOT.glob(path))]
    assert missing == []


def test_readme_is_short_and_leaves_the_demo_results_to_their_block():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 150
    assert lines.count("<!-- demo-results -->") == 1 and lines.count("<!-- /demo-results -->") == 1


def test_performance_summary_states_only_figures_of_the_run_report():
    """Every number in docs/performance.md outside its code block is one that bench/RESULTS.md
    (the report it summarises) prints."""
    report = (ROOT / "bench" / "RESULTS.md").read_text()
    summary = re.sub(r"```.*?```", "", (ROOT / "docs" / "performance.md").read_text(), flags=re.S)
    numbers = re.findall(r"(?<![\w.])\d[\d,.:-]*\d|(?<![\w.])\d(?![\w])", summary)
    assert len(numbers) > 20
    assert [n for n in numbers if n not in report] == []


def test_readme_demo_durations_are_those_of_the_demo_guide():
    """The demo's durations the README gives ("318 s") are measurements docs/demo.md records."""
    readme = (ROOT / "README.md").read_text()
    demo_item = readme[readme.index("- `make demo` writes"):readme.index("- `make test` prints")]
    durations = re.findall(r"(\d+) s\b", demo_item)
    assert len(durations) >= 3
    guide = (ROOT / "docs" / "demo.md").read_text()
    table = guide[guide.index("| machine |"):guide.index("`--ablation` (18")]
    assert [d for d in durations if f"| {d} s |" not in table] == []
