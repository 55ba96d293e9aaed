"""Converter engine: workers, strict mode, skips, resume, job-array parts and their merge."""

from __future__ import annotations

import pytest

from engine_helpers import JOBS, convert, hashes
from mvitac.converters.engine import already_complete, select_part, stage
from mvitac.converters.merge import merge_parts
from mvitac.converters.options import ConvertOptions
from mvitac.errors import BadInputError, ConversionError, OptionError
from mvitac.shards import read_manifest
from mvitac.shards.validate import validate_dataset
from shard_helpers import convert_video, shard_file


def test_workers_give_identical_shards(tmp_path):
    one = convert(tmp_path / "one", ConvertOptions(workers=1, max_count=3))
    two = convert(tmp_path / "two", ConvertOptions(workers=2, max_count=3))
    assert hashes(one) == hashes(two) and len(hashes(one)) > 2
    assert one.skipped == {"frame past end of video": 1}
    counts = {s: i.count for s, i in one.split_sets["by_video"].splits.items()}
    assert counts == {"train": 15, "test": 9}  # 25 frames, one skipped
    assert validate_dataset(tmp_path / "one" / "tag", progress=False) == []
    assert not (tmp_path / "one" / "tag" / ".staging").exists()
    assert (tmp_path / "one" / "tag" / "README.md").is_file()


@pytest.mark.parametrize("workers", [1, 2])
def test_strict_fails_naming_the_input(tmp_path, workers):
    with pytest.raises(BadInputError, match="20220101_000000/0000000002.jpg"):
        convert(tmp_path, ConvertOptions(workers=workers, strict=True))


def test_strict_holds_when_resuming_and_when_already_complete(tmp_path):
    """Fragments staged without --strict, and a finished output, both carry a skip."""
    convert(tmp_path / "resumed", ConvertOptions(keep_staging=True))
    with pytest.raises(BadInputError, match=r"frame past end of video: 20220101_000000/0000000002"
                                            r"\.jpg \(--strict; 1 skipped inputs staged"):
        convert(tmp_path / "resumed", ConvertOptions(strict=True))
    opts = ConvertOptions()
    convert(tmp_path / "done", opts)
    assert already_complete(tmp_path / "done" / "tag", opts.output_options(), opts) is not None
    strict = ConvertOptions(strict=True)  # strict is not an output option: same options otherwise
    with pytest.raises(BadInputError, match="0000000002.jpg .--strict; 1 skipped inputs in the "
                                            "finished conversion"):
        already_complete(tmp_path / "done" / "tag", strict.output_options(), strict)


def test_resume_skips_staged_units(tmp_path, capsys):
    opts = ConvertOptions(keep_staging=True)
    first = convert(tmp_path, opts)
    staged = tmp_path / "tag" / ".staging" / "20220100_000000.tar"
    mtime = staged.stat().st_mtime_ns
    second = convert(tmp_path, opts)
    assert "5 of 5 units already staged" in capsys.readouterr().out
    assert staged.stat().st_mtime_ns == mtime
    assert hashes(first) == hashes(second)
    assert second.skipped == first.skipped  # skips survive the resume
    assert already_complete(tmp_path / "tag", opts.output_options(), opts) is not None
    shard_file(tmp_path / "tag" / "by_video", "train-000000").write_bytes(b"broken")
    assert already_complete(tmp_path / "tag", opts.output_options(), opts) is None


def test_parts_cover_all_units_and_merge(tmp_path):
    names = [n for n, _ in JOBS]
    parts = [select_part(names, 3, p) for p in range(3)]
    assert sorted(sum(parts, [])) == sorted(names) and len(set(sum(parts, []))) == len(names)
    whole = convert(tmp_path / "whole", ConvertOptions(max_count=3))
    for p in range(3):
        convert(tmp_path / "parts", ConvertOptions(num_parts=3, part=p, max_count=3))
    assert not (tmp_path / "parts" / "tag" / "manifest.json").exists()
    merged = merge_parts(tmp_path / "parts" / "tag")
    assert merged == read_manifest(tmp_path / "parts" / "tag")
    for split in ("train", "test"):
        w, m = whole.split("by_video", split), merged.split("by_video", split)
        assert (m.count, m.episode_ids) == (w.count, w.episode_ids)
    assert merged.skipped == whole.skipped
    assert validate_dataset(tmp_path / "parts" / "tag", progress=False) == []


def test_merge_refuses_missing_part(tmp_path):
    convert(tmp_path, ConvertOptions(num_parts=2, part=0))
    with pytest.raises(ConversionError, match=r"missing parts \[1\]"):
        merge_parts(tmp_path / "tag")


def test_options_are_checked():
    with pytest.raises(OptionError, match="--part must be in 0..1"):
        ConvertOptions(num_parts=2, part=2)
    with pytest.raises(OptionError, match="--workers"):
        ConvertOptions(workers=0)
    with pytest.raises(OptionError, match="shard-max"):
        ConvertOptions(max_count=0)


def test_resume_removes_the_fragment_a_killed_unit_was_writing(tmp_path):
    opts = ConvertOptions(keep_staging=True)
    first = convert(tmp_path, opts)
    half_written = tmp_path / "tag" / ".staging" / ".tmp-20220103_000000.tar.4242"
    half_written.write_bytes(b"partial")  # what a worker killed while staging leaves
    assert hashes(convert(tmp_path, opts)) == hashes(first)
    assert not half_written.exists()


def test_parts_sharing_out_keep_each_others_staging(tmp_path):
    # part 1 is interrupted after staging (its fragments stay); part 0 then finishes in the same
    # OUT and must not remove part 1's staged work
    opts1 = ConvertOptions(num_parts=2, part=1)
    units1 = select_part([n for n, _ in JOBS], 2, 1)
    stage(tmp_path / "tag", [j for j in JOBS if j[0] in units1], convert_video, opts=opts1,
          desc="part 1", unit="frames")
    convert(tmp_path, ConvertOptions(num_parts=2, part=0))
    from mvitac.converters.engine import staging_store

    store1 = staging_store(tmp_path / "tag", opts1)
    assert all(store1.done(u) for u in units1)
    assert not staging_store(tmp_path / "tag", ConvertOptions(num_parts=2, part=0)).root.exists()


def test_parts_leave_shard_temporaries_alone_and_the_merge_removes_them(tmp_path):
    folder = tmp_path / "tag" / "by_video"
    folder.mkdir(parents=True)
    other = folder / ".tmp-train-001-000000.tar.4242"  # part 1 may be writing this right now
    mine = folder / ".tmp-train-000-000000.tar.4243"  # or left by an interrupted part 0
    other.write_bytes(b"partial")
    mine.write_bytes(b"partial")
    convert(tmp_path, ConvertOptions(num_parts=2, part=0))
    assert other.exists() and mine.exists()
    convert(tmp_path, ConvertOptions(num_parts=2, part=1))
    merge_parts(tmp_path / "tag")  # holds the folder: nobody is writing any of them
    assert not other.exists() and not mine.exists()
    assert validate_dataset(tmp_path / "tag", progress=False) == []


def test_resume_restages_a_fragment_that_no_longer_hashes_right(tmp_path, capsys):
    opts = ConvertOptions(keep_staging=True)
    first = convert(tmp_path / "first", opts)
    convert(tmp_path / "again", opts)
    staged = tmp_path / "again" / "tag" / ".staging" / "20220102_000000.tar"
    data = bytearray(staged.read_bytes())
    data[600] ^= 0xFF  # inside the first member's data: what a lost page after a power cut leaves
    staged.write_bytes(bytes(data))
    (tmp_path / "again" / "tag" / "manifest.json").unlink()  # force the rerun past already-complete
    capsys.readouterr()
    again = convert(tmp_path / "again", opts)
    assert "4 of 5 units already staged" in capsys.readouterr().out
    assert hashes(again) == hashes(first)


def test_resize_has_an_upper_bound():
    """--resize 100000 filled the machine's memory (the OOM killer ended the run)."""
    from mvitac.converters.options import MAX_RESIZE, ConvertOptions
    from mvitac.errors import OptionError

    assert ConvertOptions(resize=MAX_RESIZE).resize == MAX_RESIZE
    with pytest.raises(OptionError, match=r"--resize: 8193 is not in the range 8<=x<=8192"):
        ConvertOptions(resize=MAX_RESIZE + 1)


def test_num_parts_below_one_says_so():
    from mvitac.converters.options import ConvertOptions
    from mvitac.errors import OptionError

    with pytest.raises(OptionError, match=r"--num-parts: 0 is not in the range x>=1"):
        ConvertOptions(num_parts=0)
