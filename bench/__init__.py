"""Benchmarks of mvitac against baselines built the way the published pipelines work, plus the
floor (the unavoidable work). ``python -m bench.run_all`` runs them all, prints one table and
writes ``bench/RESULTS.md``; each ``bench/<name>.py`` also runs on its own
(``python -m bench.loader --help``)."""

from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
