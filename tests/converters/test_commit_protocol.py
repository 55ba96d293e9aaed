"""manifest.json is the commit record, and published files never change: at every instant of a
(re)conversion a reader sees the complete old generation or the complete new one (the new one's
shards are written beside the old ones, under names that carry their content); a rerun after a
crash anywhere finishes byte-identical to an uninterrupted run, and then the folder holds only
what its manifest lists."""

from __future__ import annotations

import pytest

import mvitac.shards.writer as writer
from engine_helpers import JOBS, convert, hashes
from mvitac.converters.options import ConvertOptions
from mvitac.errors import UnlistedShardError
from mvitac.shards import read_manifest, read_split, schema
from mvitac.shards.validate import validate_dataset


class Crash(Exception):
    """Injected at a chosen moment of a conversion."""


def crash_after_shards(monkeypatch, n: int) -> None:
    """The next packing dies as the (n+1)-th final shard is being written (staging tars are not
    counted), leaving its hidden temporary file behind as a SIGKILL would."""
    done = {"shards": 0}

    class DyingTarWriter(writer.TarWriter):
        def __enter__(self):
            if ".staging" not in str(self.path):
                if done["shards"] == n:
                    super().__enter__()
                    raise Crash(f"killed while writing {self.path.name}")
                done["shards"] += 1
            return super().__enter__()

    monkeypatch.setattr(writer, "TarWriter", DyingTarWriter)


def reader_view(dataset_dir):
    """What a reader sees: the manifest's shard hashes, after checking that it describes exactly
    the bytes on disk and reads every sample once."""
    manifest = read_manifest(dataset_dir)
    keys = [s["__key__"] for split in ("train", "test")
            for s in read_split(dataset_dir, "by_video", split)]
    assert len(keys) == len(set(keys)) == 24
    return hashes(manifest)


def on_disk(dataset_dir):
    return {p.name for p in (dataset_dir / "by_video").iterdir()}


def listed(manifest):
    return set(hashes(manifest)) | {f"{split}{schema.WIDS_INDEX_SUFFIX}"
                                    for split in manifest.split_sets["by_video"].splits}


@pytest.mark.parametrize("crash_at", [0, 1, 4, "before-manifest"])
def test_crash_during_reconversion_keeps_the_old_generation_published(tmp_path, monkeypatch,
                                                                       crash_at):
    old_opts, new_opts = ConvertOptions(max_count=3, seed=0), ConvertOptions(max_count=3, seed=1)
    old = hashes(convert(tmp_path / "fresh_old", old_opts))
    new = hashes(convert(tmp_path / "fresh_new", new_opts))
    assert old != new and set(old).isdisjoint(new)  # another content, another name

    out = tmp_path / "out"
    convert(out, old_opts)
    with monkeypatch.context() as m:
        if crash_at == "before-manifest":
            import mvitac.converters.publish as publish

            def no_manifest(*args, **kwargs):
                raise Crash("killed before the manifest")
            m.setattr(publish, "write_manifest", no_manifest)
        else:
            crash_after_shards(m, crash_at)
        with pytest.raises(Crash):
            convert(out, new_opts)

    # the old generation is still the published one, every byte of it; validate names only the
    # killed run's half generation (which a glob would catch)
    assert reader_view(out / "tag") == old
    problems = validate_dataset(out / "tag", progress=False)
    assert all("not listed" in p.what for p in problems), problems
    # a glob that catches the half-written generation is refused, not read as a mix
    half = sorted(str(p) for p in (out / "tag" / "by_video").glob("*.tar") if p.name not in old)
    if half:
        from mvitac.shards import resolve_shards
        with pytest.raises(UnlistedShardError, match="not listed in .*manifest.json"):
            resolve_shards(half)

    # The rerun finishes byte-identical to an uninterrupted run and leaves only what it lists;
    # so does going back to the old options afterwards (a rerun with other flags).
    manifest = convert(out, new_opts)
    assert hashes(manifest) == new and reader_view(out / "tag") == new
    assert on_disk(out / "tag") == listed(manifest)
    manifest = convert(out, old_opts)
    assert hashes(manifest) == old and reader_view(out / "tag") == old
    assert on_disk(out / "tag") == listed(manifest)
    assert validate_dataset(out / "tag", progress=False) == []


def test_crash_before_packing_keeps_the_old_dataset_readable(tmp_path, monkeypatch):
    """Staging never touches the shards: the old manifest still describes every byte."""
    out = tmp_path / "out"
    old = hashes(convert(out, ConvertOptions(max_count=3, seed=0)))
    import engine_helpers

    def dies(*args, **kwargs):
        raise Crash("killed after staging")
    monkeypatch.setattr(engine_helpers, "write_dataset", dies)  # the helper's packing step
    with pytest.raises(Crash):
        convert(out, ConvertOptions(max_count=3, seed=1, quality=80))
    assert (out / "tag" / ".staging").is_dir()
    assert reader_view(out / "tag") == old
    assert validate_dataset(out / "tag", progress=False) == []


def test_a_rerun_part_leaves_the_merged_generation_published_until_the_next_merge(tmp_path):
    from mvitac.converters.merge import merge_parts

    out = tmp_path / "parts"
    for p in range(2):
        convert(out, ConvertOptions(num_parts=2, part=p, max_count=3))
    first = hashes(merge_parts(out / "tag"))
    assert reader_view(out / "tag") == first
    relabelled = [(n, (v, f, m + 1 if i == 0 else m, bad))  # part 0's first video, relabelled
                  for i, (n, (v, f, m, bad)) in enumerate(JOBS)]
    convert(out, ConvertOptions(num_parts=2, part=0, max_count=3), jobs=relabelled)
    assert reader_view(out / "tag") == first  # the merged generation is untouched
    second = merge_parts(out / "tag")
    assert hashes(second) != first and reader_view(out / "tag") == hashes(second)
    assert on_disk(out / "tag") == listed(second)  # part 0's first shards went at the merge
    assert validate_dataset(out / "tag", progress=False) == []


def test_a_whole_run_retires_the_parts(tmp_path):
    out = tmp_path / "out"
    for p in range(2):
        convert(out, ConvertOptions(num_parts=2, part=p, max_count=3))
    whole = convert(out, ConvertOptions(max_count=3))
    assert not list((out / "tag").glob("manifest.part-*"))
    assert on_disk(out / "tag") == listed(whole)
    assert validate_dataset(out / "tag", progress=False) == []
