"""The built wheel installs everything under the one name ``mvitac`` and works on its own."""

from __future__ import annotations

import ast
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    # Built from a copy: a build/ folder left in the checkout by an older layout would leak into it.
    source = tmp_path_factory.mktemp("source") / "mvitac"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "dist", "*.egg-info", "demo-out", "out", "__pycache__"))
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(out), str(source)], check=True, capture_output=True)
    (path,) = out.glob("mvitac-*.whl")
    return path


def test_wheel_installs_only_the_mvitac_name_with_every_split_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    top_level = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top_level == {"mvitac"}
    split_files = [p.relative_to(ROOT / "splits") for p in (ROOT / "splits").rglob("*")
                   if (p.suffix in (".json", ".md", ".txt") or p.name in ("LICENSE", "SHA256SUMS"))
                   and "__pycache__" not in p.parts]
    assert len(split_files) >= 13
    for rel in split_files:
        assert f"mvitac/splits/{rel.as_posix()}" in names
    official = ROOT / "splits" / "tag" / "official"  # the authors' lists, byte for byte
    for name in ("train.txt", "test.txt", "train_rough.txt", "test_rough.txt", "LICENSE", "SHA256SUMS"):
        member = f"mvitac/splits/tag/official/{name}"
        assert zipfile.ZipFile(wheel).read(member) == (official / name).read_bytes()
    for module in ("mvitac/shards/schema.py", "mvitac/cli/main.py", "mvitac/converters/engine.py",
                   "mvitac/converters/tag/seek_reader.py", "mvitac/converters/calandra/h5read.py"):
        assert module in names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "mvitac = mvitac.cli.main:main" in text
    assert "mvitac-convert = mvitac.cli.convert:main" in text


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_converts_outside_the_repository(wheel, tmp_path):
    """Install the wheel (no editable finder, no repository on the path) and run a conversion.
    The dependencies come from this environment's site-packages through a .pth line (no network);
    a .pth line only adds a path, so this environment's editable-install hook stays inactive."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
                   check=True, capture_output=True)
    fresh_site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                                check=True, capture_output=True, text=True).stdout.strip()
    Path(fresh_site, "dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    work = tmp_path / "work"
    work.mkdir()

    def run(*argv):
        result = subprocess.run([str(venv / "bin" / argv[0]), *argv[1:]], cwd=work, env=env,
                                capture_output=True, text=True)
        assert result.returncode == 0, result.stdout + result.stderr
        return result.stdout

    where = run("python", "-c", "import mvitac, mvitac.converters.engine, mvitac.splits; "
                "print(mvitac.__file__); print(mvitac.converters.engine.__file__)")
    assert all(line.startswith(fresh_site) for line in where.split()), where
    run("mvitac", "synth", "tag", "raw", "--videos", "4", "--frames", "60", "--size", "32x24")
    run("mvitac-convert", "tag", "raw/touch_and_go", "out", "--splits", "raw/tag_splits")
    run("mvitac", "validate", "out/tag")
    # the published by_video split came from the installed package data
    assert (work / "out" / "tag" / "manifest.json").is_file()
    # so do the official lists that a conversion without --splits reads
    shipped = run("python", "-c", "from mvitac.converters.tag.labels import shipped_split_dir, "
                  "shipped_sha256; print(shipped_split_dir()); print(sorted(shipped_sha256()))")
    assert shipped.startswith(fresh_site) and "'train.txt'" in shipped, shipped


def test_splits_readme_repeats_the_generated_readmes():
    index = (ROOT / "splits" / "README.md").read_text()
    for folder in ("tag", "calandra"):
        generated = (ROOT / "splits" / folder / "README.md").read_text().rstrip()
        shifted = "\n".join(("#" + line) if line.startswith("#") else line
                            for line in generated.splitlines())
        assert shifted in index, f"splits/README.md is out of date with splits/{folder}/README.md"


def _imports(tree: ast.AST) -> list[tuple[str, bool]]:
    """(top-level module, imported inside a function) for every absolute import of a module."""
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                found.extend((alias.name.split(".")[0], inner) for alias in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                found.append((child.module.split(".")[0], inner))
            visit(child, inner)

    visit(tree, False)
    return found


def _requirement_name(spec: str) -> str:
    return re.split(r"[\[<>=!~; ]", spec, maxsplit=1)[0].lower().replace("_", "-")


def test_every_import_of_the_package_is_a_declared_dependency():
    """`pip install mvitac` alone must run every command: a module-level import of the package
    is a runtime dependency; a lazy one (inside a function) may be an optional extra, never a
    test tool from [dev]."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    runtime = {_requirement_name(spec) for spec in project["dependencies"]}
    extras = {_requirement_name(spec) for name, specs in project["optional-dependencies"].items()
              if name != "dev" for spec in specs}
    distributions = importlib.metadata.packages_distributions()
    undeclared = []
    for path in [*(ROOT / "mvitac").rglob("*.py"), *(ROOT / "converters").rglob("*.py")]:
        for module, lazy in _imports(ast.parse(path.read_text(), str(path))):
            if module in sys.stdlib_module_names or module in ("mvitac", "converters", "bench"):
                continue
            names = {d.lower().replace("_", "-") for d in distributions.get(module, [module])}
            allowed = runtime | extras if lazy else runtime
            if not names & allowed:
                undeclared.append(f"{path.relative_to(ROOT)}: {module} ({', '.join(sorted(names))})")
    assert not undeclared, "imports not declared in pyproject.toml:\n" + "\n".join(undeclared)
