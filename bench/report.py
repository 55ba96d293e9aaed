"""The report model: a benchmark's section, its targets with their verdicts, and the markdown
tables that ``run_all`` prints and writes to ``bench/RESULTS.md``."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Target:
    """A measured figure against its goal, e.g. "conversion vs baseline ≥ 3×"."""

    name: str
    measured: float | None  # None: not measured (e.g. no GPU)
    goal: float | None  # None: reported, no goal set
    unit: str = "×"
    higher_is_better: bool = True

    @property
    def met(self) -> bool | None:
        if self.measured is None or self.goal is None:
            return None
        return self.measured >= self.goal if self.higher_is_better else self.measured <= self.goal

    def verdict(self) -> str:
        if self.goal is None:
            return "reported (no goal)"
        if self.met is None:
            return "not measured"
        if self.met:
            return "met"
        if self.higher_is_better:
            return f"MISSED by {100 * (1 - self.measured / self.goal):.0f} %"
        unit = "points" if self.unit == "%" else self.unit  # 18 % vs ≤ 15 %: 3 points over
        return f"MISSED by {fmt(self.measured - self.goal)} {unit}".rstrip()

    def row(self) -> list[str]:
        sign = "≥" if self.higher_is_better else "≤"
        measured = "—" if self.measured is None else f"{fmt(self.measured)} {self.unit}".strip()
        goal = "—" if self.goal is None else f"{sign} {fmt(self.goal)} {self.unit}".strip()
        return [self.name, measured, goal, self.verdict()]


@dataclass
class Section:
    """One benchmark's results: a table, its targets and what the reader must know."""

    key: str
    title: str
    setup: str  # sizes and what was compared, one paragraph
    headers: list[str]
    rows: list[list[str]]
    targets: list[Target] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0  # wall time of the whole benchmark


def fmt(x: float, digits: int = 3) -> str:
    """A number with about ``digits`` significant digits, no exponent for everyday sizes."""
    if x is None:
        return "—"
    if x == 0:
        return "0"
    magnitude = abs(x)
    if magnitude >= 10 ** digits:
        return f"{x:,.0f}"
    decimals = max(digits - 1 - int(f"{magnitude:e}".split("e")[1]), 0)
    return f"{x:,.{decimals}f}"


def table(headers: list[str], rows: list[list[str]]) -> str:
    """A markdown pipe table, padded so it also reads well on a terminal."""
    cells = [headers] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(cells[0]), rule] + [line(r) for r in cells[1:]])


def render_section(section: Section, level: str = "##") -> str:
    took = f" (This benchmark took {section.seconds:.0f} s.)" if section.seconds else ""
    parts = [f"{level} {section.title}", "", section.setup + took, "",
             table(section.headers, section.rows)]
    if section.targets:
        parts += ["", table(["target", "measured", "goal", "verdict"],
                            [t.row() for t in section.targets])]
    if section.notes:
        parts += [""] + [f"- {n}" for n in section.notes]
    return "\n".join(parts)


def print_section(section: Section) -> None:
    print(render_section(section), flush=True)
    print(flush=True)
