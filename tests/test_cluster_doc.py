"""docs/cluster.md: every script parses as bash, and every mvitac, mvitac-convert, mvitac-train and
mvitac-probe invocation in it (``torchrun … -m mvitac.train`` included) names a real subcommand and
only options that command has; the shell blocks of the README and the other docs likewise."""

from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import click
import pytest

from mvitac.cli.reference import _commands

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "cluster.md"
SEPARATORS = {";", "&&", "||", "|", "&"}


def blocks(text: str) -> list[str]:
    return re.findall(r"```(?:bash|sh)\n(.*?)```", text, flags=re.S)


def commands(block: str) -> list[list[str]]:
    """The simple commands of a script: words split the shell's way (continuations joined,
    comments dropped), cut at separators; ``$(…)`` substitutions are left out."""
    script = re.sub(r"\$\([^()]*\)", "SUBST", block.replace("\\\n", " "))
    found = []
    for line in script.splitlines():
        lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
        lexer.whitespace_split, lexer.commenters = True, "#"
        words: list[str] = []
        for word in lexer:
            if word in SEPARATORS:
                found.append(words)
                words = []
            else:
                words.append(word)
        found.append(words)
    return [c for c in found if c and c[0] != "for"]  # a loop header lists words, runs nothing


def invocations(words: list[str]) -> list[tuple[str, list[str]]]:
    """(program, arguments) of each mvitac command in one simple command: one run directly or
    after a launcher (srun, torchrun, ...), and ``-m mvitac.train`` (= mvitac-train)."""
    programs = {name for name, _ in _commands()}
    out = []
    for i, word in enumerate(words):
        name = Path(word).name
        if name in programs:
            out.append((name, words[i + 1:]))
        elif word == "-m" and i + 1 < len(words) and words[i + 1] == "mvitac.train":
            out.append(("mvitac-train", words[i + 2:]))
    return out


def check(program: str, args: list[str]) -> list[str]:
    """Problems of one invocation against the click command: unknown subcommand, unknown option."""
    command: click.Command = dict(_commands())[program]
    path = program
    while isinstance(command, click.Group):
        if not args or args[0] not in command.list_commands(click.Context(command)):
            return [f"{path}: no subcommand {args[:1]}"]
        path += f" {args[0]}"
        command, args = command.get_command(click.Context(command), args[0]), args[1:]
    known = {opt for param in command.params if isinstance(param, click.Option)
             for opt in param.opts + param.secondary_opts}
    known |= set(command.context_settings.get("help_option_names", ["--help"]))
    used = [a.split("=", 1)[0] for a in args if re.match(r"--?[A-Za-z]", a)]
    return [f"{path}: no option {flag}" for flag in used if flag not in known]


def doc_invocations(doc: Path = DOC) -> list[tuple[str, list[str]]]:
    return [inv for block in blocks(doc.read_text()) for words in commands(block)
            for inv in invocations(words)]


def test_every_script_parses():
    scripts = blocks(DOC.read_text())
    assert len(scripts) >= 6
    for script in scripts:
        result = subprocess.run(["bash", "-n"], input=script, text=True, capture_output=True)
        assert result.returncode == 0, result.stderr + script


def test_every_mvitac_invocation_exists_with_its_options():
    found = doc_invocations()
    programs = {(p, a[0]) if p in ("mvitac", "mvitac-convert") else (p,) for p, a in found}
    # the page's three jobs are all there: array conversion and merge, torchrun, remote shards
    assert {("mvitac-convert", "tag"), ("mvitac-convert", "calandra"), ("mvitac-convert", "merge"),
            ("mvitac", "validate"), ("mvitac-train",), ("mvitac-probe",)} <= programs
    assert sum(p == "mvitac-train" for p, _ in found) >= 3  # torchrun twice, the s3 example
    problems = [problem for program, args in found for problem in check(program, args)]
    assert problems == []


def test_the_readme_and_every_guide_use_only_real_commands_and_options():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    found = {str(page.relative_to(ROOT)): doc_invocations(page) for page in pages}
    assert sum(map(len, found.values())) >= 40
    problems = [f"{name}: {problem}" for name, invs in found.items()
                for program, args in invs for problem in check(program, args)]
    assert problems == []


@pytest.mark.parametrize("script, problem", [
    ("mvitac-convert tag RAW OUT --num-part 4", "mvitac-convert tag: no option --num-part"),
    ("srun torchrun --nnodes 2 -m mvitac.train x --out r --epoch 1",
     "mvitac-train: no option --epoch"),
    ("mvitac-convert merg OUT/tag", "mvitac-convert: no subcommand ['merg']"),
    ("x=$(hostname) && mvitac validate OUT --strict", "mvitac validate: no option --strict"),
])
def test_the_check_finds_a_made_up_flag_or_subcommand(script, problem):
    found = [inv for words in commands(script) for inv in invocations(words)]
    assert [p for program, args in found for p in check(program, args)] == [problem]
