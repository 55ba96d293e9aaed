"""One writer per folder: a second writer is refused in one line naming the holder; a lock left by
a killed process is taken over; job-array parts share a folder but exclude everything else."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from engine_helpers import convert
from lock_helpers import holding_process
from mvitac.cli.main import main as mvitac_main
from mvitac.converters.merge import merge_parts
from mvitac.converters.options import ConvertOptions
from mvitac.errors import FolderBusyError
from mvitac.runtime.lock import hold, holder

CONVERSION = "a conversion by mvitac-convert tag"
CONVERT = Path(sys.executable).parent / "mvitac-convert"


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    with holding_process(tmp_path / "tag", CONVERSION) as proc:
        with pytest.raises(FolderBusyError) as error:
            with hold(tmp_path / "tag", "a conversion by mvitac-convert calandra"):
                pass
        message = str(error.value)
        assert "\n" not in message and str(tmp_path / "tag") in message
        assert f"{CONVERSION} (pid {proc.pid} on {socket.gethostname()}, started 20" in message
        assert holder(tmp_path / "tag").pid == proc.pid  # what validate and readers are told


def test_a_lock_left_by_a_killed_writer_is_taken_over(tmp_path):
    with holding_process(tmp_path / "tag", CONVERSION, kill=True) as proc:
        pid = proc.pid
    heard = []
    with hold(tmp_path / "tag", "an index by mvitac index", echo=heard.append):
        assert holder(tmp_path / "tag").pid == os.getpid()
        # and while it is held, nobody else gets in (the kernel's lock, not a guess)
        with pytest.raises(FolderBusyError, match="an index by mvitac index"):
            with hold(tmp_path / "tag", CONVERSION):
                pass
    assert len(heard) == 1 and f"taking over from {CONVERSION} (pid {pid}" in heard[0]
    assert holder(tmp_path / "tag") is None
    with hold(tmp_path / "tag", CONVERSION, echo=heard.append):  # a clean release leaves no record
        pass
    assert len(heard) == 1


def test_parts_share_the_folder_and_exclude_everything_else(tmp_path):
    folder = tmp_path / "tag"
    part1 = f"{CONVERSION} (part 1 of 2)"
    with holding_process(folder, part1, part=1) as proc:
        with hold(folder, f"{CONVERSION} (part 0 of 2)", part=0):  # another part: fine
            pass
        with pytest.raises(FolderBusyError, match=r"part 1 of 2\) \(pid %d" % proc.pid):
            with hold(folder, f"{CONVERSION} (part 1 of 2)", part=1):  # the same part twice
                pass
        for what in (CONVERSION, "a merge by mvitac-convert merge"):  # a whole writer
            with pytest.raises(FolderBusyError, match=r"part 1 of 2\) \(pid %d" % proc.pid):
                with hold(folder, what):
                    pass
    with holding_process(folder, CONVERSION):
        with pytest.raises(FolderBusyError, match=f"{CONVERSION} .pid"):
            with hold(folder, f"{CONVERSION} (part 0 of 2)", part=0):
                pass


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    from mvitac.synthetic.tag import generate_tag

    return generate_tag(tmp_path_factory.mktemp("raw"), seed=1, videos=2, frames=60, width=64,
                        height=48)


def test_convert_merge_and_index_refuse_a_held_folder_in_one_line(tmp_path, raw):
    from mvitac.converters.tag.convert import convert_tag

    convert(tmp_path, ConvertOptions(max_count=3))
    with holding_process(tmp_path / "tag", CONVERSION) as proc:
        with pytest.raises(FolderBusyError, match=f"pid {proc.pid}"):
            convert_tag(raw[0], tmp_path, raw[1], opts=ConvertOptions(max_count=3, seed=1))
        with pytest.raises(FolderBusyError, match=f"pid {proc.pid}"):
            merge_parts(tmp_path / "tag")
        result = CliRunner().invoke(mvitac_main, ["index", str(tmp_path / "tag")])
        assert result.exit_code == 1 and "Traceback" not in result.output
        assert result.output.count("\n") == 1
        assert f"{CONVERSION} (pid {proc.pid}" in result.output
        assert "is in progress" in result.output
        result = CliRunner().invoke(mvitac_main, ["validate", "--no-progress",
                                                  str(tmp_path / "tag")])
        assert result.exit_code == 1 and f"{CONVERSION} (pid {proc.pid}" in result.output
    assert CliRunner().invoke(mvitac_main, ["index", str(tmp_path / "tag")]).exit_code == 0


def test_the_cli_refuses_a_second_conversion_at_once(tmp_path, raw):
    """A real ``mvitac-convert`` process against a held OUT/tag: exit 1, one line, no output."""
    raw, splits = raw
    with holding_process(tmp_path / "out" / "tag", CONVERSION) as proc:
        result = subprocess.run([str(CONVERT), "tag", str(raw),
                                 str(tmp_path / "out"), "--splits", str(splits), "--no-progress"],
                                capture_output=True, text=True, timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert f"is busy: {CONVERSION} (pid {proc.pid}" in result.stderr
    assert not (tmp_path / "out" / "tag" / "manifest.json").exists()
