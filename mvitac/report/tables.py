"""``mvitac report RUN...``: merge probe results.json files into the shape of the paper's tables.

Table I (Touch-and-Go): rows method × modality, columns category / hard-soft / rough-smooth.
Table II (Calandra): rows method × modality, one column, grasp success. Each has a chance row (the
majority-class rate of our test set) and, in separate columns marked "paper", the numbers the
MViTac paper publishes, for reference only: they come from other code, other splits and other
training budgets, so they are never mixed into our cells.

Accuracies in results.json are fractions; the tables show percent.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import ReportError
from ..shards.tario import write_bytes_atomic
from . import claims as report_claims
from . import ordering, provenance
from .seeds import format_seed_cell, seed_cell

REPORT_FORMAT = 1
MODALITY_ORDER = ("tactile", "tactile+vision")
METHOD_ORDER = ("random init", "ImageNet", "supervised", "inter-modal only (SSVTP-style)",
                "intra-modal only", "MViTac")
TABLES = {
    "table1": {"title": "Table I: material properties (Touch-and-Go), top-1 accuracy %",
               "tasks": {"material": "Category", "hard_soft": "Hard/Soft",
                         "rough_smooth": "Rough/Smooth"}},
    "table2": {"title": "Table II: grasp success (Calandra, 'during' phase), top-1 accuracy %",
               "tasks": {"grasp": "Grasping pred."}},
}

# The paper's published numbers (mvitac-paper.tex, Tables I and II), percent, verbatim.
PAPER = {
    "table1": [
        ("Chance", "tactile", {"material": 18.6, "hard_soft": 66.1, "rough_smooth": 56.3}),
        ("ResNet18 supervised", "tactile", {"material": 57.4, "hard_soft": 89.1, "rough_smooth": 79.3}),
        ("ResNet18 supervised", "tactile+vision",
         {"material": 48.0, "hard_soft": 85.9, "rough_smooth": 80.0}),
        ("TAG (CMC)", "tactile", {"material": 54.7, "hard_soft": 77.3, "rough_smooth": 79.4}),
        ("TAG (CMC)", "tactile+vision", {"material": 68.6, "hard_soft": 87.1, "rough_smooth": 82.4}),
        ("SSVTP (InfoNCE)", "tactile", {"material": 46.1, "hard_soft": 79.7, "rough_smooth": 75.8}),
        ("SSVTP (InfoNCE)", "tactile+vision", {"material": 70.7, "hard_soft": 88.6, "rough_smooth": 83.6}),
        ("MViTac", "tactile", {"material": 57.6, "hard_soft": 86.2, "rough_smooth": 82.1}),
        ("MViTac", "tactile+vision", {"material": 74.9, "hard_soft": 91.8, "rough_smooth": 84.1}),
    ],
    "table2": [  # the paper probes grasping on tactile + vision ('during' samples)
        ("TAG (CMC)", "tactile+vision", {"grasp": 56.3}),
        ("MViTac", "tactile+vision", {"grasp": 60.3}),
        ("Calandra et al. supervised", "tactile+vision", {"grasp": 73.1}),
    ],
}
# Our method name → the paper's row that runs the same protocol.
PAPER_EQUIVALENT = {
    "table1": {"MViTac": "MViTac", "supervised": "ResNet18 supervised",
               "inter-modal only (SSVTP-style)": "SSVTP (InfoNCE)", "chance": "Chance"},
    "table2": {"MViTac": "MViTac"},
}


RESULTS_FORMAT = 1  # of a probe's results.json (written by mvitac.probe.run)


def collect_results(paths: list[Path]) -> list[tuple[Path, dict]]:
    """results.json files given directly or found under the given folders (recursively)."""
    found = []
    for path in map(Path, paths):
        if path.is_dir():  # the tables of an earlier report (or the demo's) share the name
            files = [f for f in sorted(path.rglob("results.json")) if not _is_tables(f)]
            if not files:
                raise ReportError(f"no results.json under {path}")
            found += files
        elif path.is_file():
            found.append(path)
        else:
            raise ReportError(f"no such run folder or results file: {path}")
    out = []
    for file in dict.fromkeys(found):
        try:
            result = json.loads(file.read_text())
        except json.JSONDecodeError as exc:
            raise ReportError(f"{file}: not json ({exc})") from None
        problem = _results_problem(result)
        if problem:
            raise ReportError(f"{file}: not a probe results.json mvitac can report ({problem})")
        out.append((file, result))
    return out


def _is_tables(path: Path) -> bool:
    """A results.json written by ``write_tables`` (a report), not by a probe."""
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(report, dict) and report.get("format") == REPORT_FORMAT and "tables" in report


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _results_problem(result: object) -> str | None:
    """What a results.json lacks for the tables (it may come from another version or a hand)."""
    if not isinstance(result, dict):
        return "not a json object"
    missing = [k for k in ("task", "modality", "method", "accuracy", "chance", "test")
               if k not in result]
    if missing:
        return f"lacks {', '.join(missing)}"
    if result.get("format") != RESULTS_FORMAT:
        return f"format {result.get('format')!r}, this mvitac reads {RESULTS_FORMAT}"
    accuracy, chance = result["accuracy"], result["chance"]
    if not (isinstance(accuracy, dict) and all(_number(accuracy.get(k)) for k in ("mean", "std", "n"))
            and isinstance(chance, dict) and _number(chance.get("rate"))):
        return "accuracy mean/std/n or chance rate is not a number"
    return None


def _order(method: str, modality: str):
    rank = METHOD_ORDER.index(method) if method in METHOD_ORDER else len(METHOD_ORDER)
    return rank, method, MODALITY_ORDER.index(modality) if modality in MODALITY_ORDER else 9, modality


def _test_set(result: dict) -> list:
    return [s.get("sha256") or s.get("url") for s in result["test"]["shards"]]


def _spread(r: dict) -> str:
    n = r["accuracy"]["n"]
    return (f"std over {n} linear-probe (classifier) seeds on one set of frozen encoders"
            if n > 1 else "one classifier seed: no spread")


def _cells_and_chance(runs, tasks):
    """Our cells keyed (method, modality, provenance key, task), the chance rate per task. A cell
    holds one result per pre-training seed (seeds.seed_cell)."""
    entries, chance, test_sets, provenances = {}, {}, {}, {}
    for path, r in runs:
        prov = provenance.of_result(r)
        pkey = provenance.key(prov)
        slot = (r["method"], r["modality"], pkey, r["task"])
        seed = prov["pretrain_seed"]
        twin = next((e for e in entries.get(slot, []) if e["seed"] == seed), None)
        if twin is not None:
            raise ReportError(f"two results for {r['method']} / {r['modality']} / {r['task']} "
                              f"with the same provenance: {twin['source']} and {path} "
                              "(give them distinct --method names)")
        first = test_sets.setdefault(r["task"], (path, _test_set(r)))
        if first[1] != _test_set(r):
            raise ReportError(f"{r['task']}: {first[0]} and {path} were tested on different test "
                              "shards; a table compares methods on one test set")
        acc = r["accuracy"]
        entries.setdefault(slot, []).append(
            {"seed": seed, "mean": 100 * acc["mean"], "std": 100 * acc["std"], "n": acc["n"],
             "spread": _spread(r), "source": str(path),
             "constant": r.get("constant_classifier_seeds", 0)})
        provenances.setdefault(pkey, (prov, set()))[1].add(seed)
        chance[r["task"]] = {"mean": 100 * r["chance"]["rate"], "std": 0.0, "n": 1,
                             "test_count": r["test"]["count"]}
    cells = {slot: seed_cell(found) for slot, found in entries.items()}
    merged = {}
    for pkey, (prov, seeds) in provenances.items():
        ordered = sorted(seeds, key=lambda s: (s is None, str(s)))
        merged[pkey] = {**prov, "pretrain_seed": ordered[0] if len(ordered) == 1 else ordered}
    return cells, chance, merged


def _row_labels(keys) -> dict:
    """Row label per (method, modality, provenance key): the method, plus the provenance fields
    that tell it apart from another row of the same method (never two rows under one label)."""
    labels = {}
    for method, modality, pkey in keys:
        siblings = [k for m, mod, k in keys if (m, mod) == (method, modality)]
        differing = [f for i, f in enumerate(provenance.ROW_FIELDS)
                     if len({k[i] for k in siblings}) > 1]
        suffix = ", ".join(f"{f} {pkey[provenance.ROW_FIELDS.index(f)]}" for f in differing)
        labels[(method, modality, pkey)] = f"{method} ({suffix})" if suffix else method
    return labels


def build_table(name: str, runs: list[tuple[Path, dict]], paper: bool = True) -> dict | None:
    """One table as json: rows with our cells (mean, std, n, what the std is over, source), the
    row's provenance and the paper's numbers. Results of different provenance (objective, init,
    backbone, steps, image size, split set, pre-training seed) are different rows."""
    spec = TABLES[name]
    tasks = list(spec["tasks"])
    runs = [(p, r) for p, r in runs if r["task"] in tasks]
    if not runs:
        return None
    cells, chance, provenances = _cells_and_chance(runs, tasks)
    published = {(m, mod): values for m, mod, values in PAPER[name]} if paper else {}
    equivalent = PAPER_EQUIVALENT[name]
    rows = [{"kind": "chance", "method": "chance (majority class of the test set)", "modality": "-",
             "cells": {t: chance.get(t) for t in tasks},
             "paper": published.get(("Chance", "tactile"), {})}]
    used = {("Chance", "tactile")}
    keys = sorted({(m, mod, k) for m, mod, k, _ in cells}, key=lambda mk: (*_order(*mk[:2]), mk[2]))
    labels = _row_labels(keys)
    for method, modality, pkey in keys:
        paper_row = (equivalent.get(method), modality)
        used.add(paper_row)
        prov = provenances[pkey]
        rows.append({"kind": "ours", "method": labels[(method, modality, pkey)],
                     "objective_method": method, "modality": modality,
                     "provenance": prov, "provenance_text": provenance.compact(prov),
                     "cells": {t: cells.get((method, modality, pkey, t)) for t in tasks},
                     "paper": published.get(paper_row, {})})
    rows += [{"kind": "paper only", "method": method, "modality": modality,
              "cells": {t: None for t in tasks}, "paper": values}
             for (method, modality), values in published.items() if (method, modality) not in used]
    for row in rows:
        if row["kind"] == "ours":
            row["paper_ordering"] = ordering.note(row, rows, tasks, name)
    return {"title": spec["title"], "tasks": tasks, "columns": spec["tasks"], "rows": rows,
            "claims": report_claims.claims(rows, tasks)}


def build_report(runs: list[tuple[Path, dict]], paper: bool = True) -> dict:
    if not runs:
        raise ReportError("no results to report")
    known = {t for spec in TABLES.values() for t in spec["tasks"]}
    unknown = sorted({r["task"] for _, r in runs} - known)
    if unknown:
        raise ReportError(f"unknown tasks {unknown} in the results")
    tables = {name: build_table(name, runs, paper) for name in TABLES}
    return {"format": REPORT_FORMAT, "paper_column": paper,
            "tables": {k: v for k, v in tables.items() if v is not None},
            "runs": [str(p) for p, _ in runs]}


def format_cell(cell: dict | None) -> str:
    if cell is None:
        return "–"
    if cell.get("ci95"):
        return format_seed_cell(cell)
    if cell["n"] > 1:
        return f"{cell['mean']:.1f} ± {cell['std']:.1f} (n={cell['n']})"
    return f"{cell['mean']:.1f}"


def render_markdown(report: dict) -> str:
    lines = []
    for table in report["tables"].values():
        columns = [table["columns"][t] for t in table["tasks"]]
        header = ["Method", "Modality"] + columns
        if report["paper_column"]:
            header += [f"paper: {c}" for c in columns]
        lines += [f"## {table['title']}", "", "| " + " | ".join(header) + " |",
                  "|" + "---|" * 2 + "---:|" * (len(header) - 2)]
        sources = list(dict.fromkeys(r["provenance_text"] for r in table["rows"]
                                     if r["kind"] == "ours"))
        for row in table["rows"]:
            method = row["method"] + (" (paper only)" if row["kind"] == "paper only" else "")
            if row["kind"] == "ours":
                method += f" [{sources.index(row['provenance_text']) + 1}]"
            values = [format_cell(row["cells"][t]) for t in table["tasks"]]
            if report["paper_column"]:
                values += [f"{row['paper'][t]:.1f}" if t in row["paper"] else "–"
                           for t in table["tasks"]]
            lines.append("| " + " | ".join([method, row["modality"]] + values) + " |")
        lines += ["", "Provenance of our rows:", ""]
        lines += [f"[{i}] {text}" + "  " for i, text in enumerate(sources, 1)]
        notes = [(r["method"], r["modality"], r["paper_ordering"]) for r in table["rows"]
                 if r["kind"] == "ours" and r.get("paper_ordering")]
        if notes:
            lines += ["", "Ordering against the paper:", ""]
            lines += [f"- {m} ({mod}): {n}" for m, mod, n in notes]
        lines += report_claims.markdown(table)
        lines += [""]
    lines += ["Our cells: a row with several pre-training seeds (for random init: weight seeds) "
              "shows the mean over them, [its 95 % t interval] and the number of seeds; a row "
              "with one shows that run's mean ± standard deviation over linear-probe (classifier) "
              "seeds, n = classifier seeds (the spread over pre-training seeds is not in it). ‡: "
              "a probe ended on a constant classifier (one class for every sample). The test set "
              "is evaluated once, with the settings chosen without it."]
    if report["paper_column"]:
        lines += ["", "Columns marked \"paper\" are the numbers published in the MViTac paper "
                  "(its Tables I and II), for reference: they come from the authors' code, splits "
                  "and training budget, not from these runs."]
    return "\n".join(lines) + "\n"


def build_tables(runs: list) -> dict:
    """The report of ``runs`` (results.json files or folders holding them), for code callers
    such as the demo."""
    return build_report(collect_results(runs))


def write_tables(report: dict, out: Path, name: str = "results") -> tuple[Path, Path]:
    """``out/<name>.md`` and ``out/<name>.json``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / f"{name}.md", out / f"{name}.json"
    write_bytes_atomic(md, render_markdown(report).encode())
    write_bytes_atomic(js, (json.dumps(report, indent=2) + "\n").encode())
    return md, js
