"""The code's shape, checked: where click may be imported, the import layers (no cycle), and the
size limits on functions and files. The limits are the project's reading budget
(docs/design/code-layout.md)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"mvitac": ROOT / "mvitac", "mvitac.converters": ROOT / "converters"}
MAX_FUNCTION_LINES = 80
MAX_FILE_LINES = 400
# Layers, lowest first: a module may import its own layer and the ones below, never above.
# core: schema, shards, model, loss, ...; then the three jobs; then the commands and the demo.
JOBS = ("mvitac.converters", "mvitac.train", "mvitac.probe")
APPS = ("mvitac.cli", "mvitac.demo")


def modules() -> dict[str, Path]:
    found = {}
    for package, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            rel = path.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            name = ".".join([package, *parts])
            if not name.startswith("mvitac.converters") or package == "mvitac.converters":
                found[name] = path
    return found


def imported(name: str, path: Path, known: set[str]) -> set[str]:
    """Every mvitac module this one imports (anywhere in it, lazy imports included)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        out |= {t for t in targets if t in known}
    return out - {name}


def layer(name: str) -> int:
    if any(name == a or name.startswith(a + ".") for a in APPS) or name.endswith(".__main__"):
        return 2
    if any(name == j or name.startswith(j + ".") for j in JOBS):
        return 1
    return 0


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {name: imported(name, path, set(mods)) for name, path in mods.items()}


def test_click_only_in_the_cli_package():
    offenders = []
    for name, path in modules().items():
        tree = ast.parse(path.read_text())
        uses = any(isinstance(n, ast.Import) and any(a.name.split(".")[0] == "click" for a in n.names)
                   or isinstance(n, ast.ImportFrom) and (n.module or "").split(".")[0] == "click"
                   for n in ast.walk(tree))
        if uses and not (name == "mvitac.cli" or name.startswith("mvitac.cli.")):
            offenders.append(name)
    assert offenders == []


def test_no_import_goes_up_a_layer():
    upward = [f"{a} -> {b}" for a, deps in graph().items() for b in deps
              if layer(b) > layer(a) and not b.startswith(a + ".")]
    assert upward == []


def test_the_three_jobs_do_not_import_each_other():
    def job(name):
        return next((j for j in JOBS if name == j or name.startswith(j + ".")), None)

    crossing = [f"{a} -> {b}" for a, deps in graph().items() for b in deps
                if layer(a) == layer(b) == 1 and job(a) != job(b)]
    assert crossing == []


def test_no_import_cycle():
    edges = graph()
    # a package's __init__ re-exporting its own modules is not a cycle between concerns
    edges = {a: {b for b in deps if not a.startswith(b + ".")} for a, deps in edges.items()}
    state: dict[str, int] = {}
    cycles = []

    def visit(node, stack):
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
    assert cycles == []


def test_functions_and_files_stay_readable():
    long_functions, long_files = [], []
    for name, path in modules().items():
        text = path.read_text()
        if len(text.splitlines()) > MAX_FILE_LINES:
            long_files.append(f"{name}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long_functions.append(f"{name}.{node.name}: {lines} lines")
    assert long_files == [] and long_functions == []


def test_tests_mirror_the_package():
    """tests/<sub>/ holds the tests of mvitac/<sub>/ (the converters: converters/); tests of the
    project as a whole (docs, packaging, the public data API) stay at tests/."""
    packages = {p.name for p in (ROOT / "mvitac").iterdir() if (p / "__init__.py").is_file()}
    packages.add("converters")
    folders = {p.name for p in (ROOT / "tests").iterdir() if p.is_dir() and list(p.glob("test_*.py"))}
    assert folders and folders <= packages, sorted(folders - packages)
    assert len({p.name for p in (ROOT / "tests").rglob("test_*.py")}) == \
        len(list((ROOT / "tests").rglob("test_*.py")))  # pytest imports them by their names
