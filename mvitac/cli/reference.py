"""Generate docs/cli.md from the commands' own ``--help`` texts, so the reference cannot drift
from the code (a test compares the file with a fresh rendering).

    python -m mvitac.cli.reference > docs/cli.md
"""

from __future__ import annotations

import click


def _commands():
    from mvitac.cli.convert import main as convert
    from mvitac.cli.main import main as mvitac
    from mvitac.cli.probe import main as probe
    from mvitac.cli.train import command as train

    return [("mvitac", mvitac), ("mvitac-convert", convert), ("mvitac-train", train),
            ("mvitac-probe", probe)]


def _walk(name: str, command: click.Command, parent: click.Context | None = None):
    # the command's own context settings (e.g. -h as well as --help), as when it runs: click
    # caches the help option per command, so a rendering without them depends on test order
    settings = {"terminal_width": 100, "max_content_width": 100, **command.context_settings}
    ctx = click.Context(command, info_name=name, parent=parent, **settings)
    yield ctx.command_path, command.get_help(ctx)
    if isinstance(command, click.Group):
        for sub in command.list_commands(ctx):
            yield from _walk(sub, command.get_command(ctx, sub), ctx)


def render() -> str:
    parts = ["# Command-line reference", "",
             "Generated from the commands' `--help` by `python -m mvitac.cli.reference > "
             "docs/cli.md`; a test keeps it current.", ""]
    for name, command in _commands():
        for path, text in _walk(name, command):
            parts += [f"## `{path}`", "", "```text", text.rstrip(), "```", ""]
    return "\n".join(parts)


if __name__ == "__main__":
    print(render(), end="")
