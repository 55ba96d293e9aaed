"""The paper's tables from probe results (``mvitac report``), with each row's provenance and
whether it reproduces the paper's ordering."""

from ..errors import ReportError
from .tables import build_report, build_tables, collect_results, render_markdown, write_tables

__all__ = ["build_tables", "write_tables", "build_report", "collect_results", "render_markdown",
           "ReportError"]
