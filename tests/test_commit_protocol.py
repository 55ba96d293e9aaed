"""manifest.json is the commit record: at every instant of a (re)conversion a reader sees a complete
old dataset, a complete new one, or a clear "conversion in progress or interrupted" error; and a
rerun after a crash anywhere finishes byte-identical to an uninterrupted run."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

import mvitac.shards.writer as writer
from mvitac.cli.main import main as mvitac_main
from mvitac.converters.options import ConvertOptions
from mvitac.shards import read_manifest
from mvitac.shards.reader import read_split
from mvitac.shards.validate import validate_dataset
from test_engine import convert, hashes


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
                    raise Crash(f"killed while writing {self.path.name}")
                done["shards"] += 1
            return super().__enter__()

    monkeypatch.setattr(writer, "TarWriter", DyingTarWriter)


def reader_view(dataset_dir):
    """What a reader sees: ("dataset", shard hashes) or ("unfinished", message)."""
    try:
        manifest = read_manifest(dataset_dir)
    except FileNotFoundError as e:
        return "unfinished", str(e)
    assert validate_dataset(dataset_dir, progress=False) == []  # describes exactly these bytes
    keys = [s["__key__"] for split in ("train", "test")
            for s in read_split(dataset_dir, "by_video", split)]
    assert len(keys) == len(set(keys)) == 24
    return "dataset", hashes(manifest)


@pytest.mark.parametrize("crash_at", [0, 1, 4, "before-manifest"])
def test_crash_during_reconversion_never_exposes_mixed_shards(tmp_path, monkeypatch, crash_at):
    old_opts, new_opts = ConvertOptions(max_count=3, seed=0), ConvertOptions(max_count=3, seed=1)
    old = hashes(convert(tmp_path / "fresh_old", old_opts))
    new = hashes(convert(tmp_path / "fresh_new", new_opts))
    assert old != new

    out = tmp_path / "out"
    convert(out, old_opts)
    with monkeypatch.context() as m:
        if crash_at == "before-manifest":
            import mvitac.converters.engine as engine

            def no_manifest(*args, **kwargs):
                raise Crash("killed before the manifest")
            m.setattr(engine, "commit_manifest", no_manifest)
        else:
            crash_after_shards(m, crash_at)
        with pytest.raises(Crash):
            convert(out, new_opts)

    state, detail = reader_view(out / "tag")
    assert state == "unfinished", detail
    assert "conversion in progress or interrupted" in detail and "rerun" in detail
    result = CliRunner().invoke(mvitac_main, ["validate", "--no-progress", str(out / "tag")])
    assert result.exit_code == 1 and "conversion in progress or interrupted" in result.output
    assert "Traceback" not in result.output

    # the trainer's and the probe's shard lookup refuse the folder's loose shards too
    from mvitac.shards.resolve import manifest_count
    loose = sorted(str(p) for p in (out / "tag" / "by_video").glob("train-*.tar"))
    with pytest.raises(FileNotFoundError, match="conversion in progress or interrupted"):
        manifest_count(loose)

    # The rerun finishes byte-identical to an uninterrupted run; so does going back to the old
    # options afterwards (a rerun with other flags).
    assert hashes(convert(out, new_opts)) == new
    assert reader_view(out / "tag") == ("dataset", new)
    assert hashes(convert(out, old_opts)) == old
    assert reader_view(out / "tag") == ("dataset", old)
    assert not list((out / "tag").glob(".*retracted"))


def test_crash_before_packing_keeps_the_old_dataset_readable(tmp_path, monkeypatch):
    """Staging never touches the shards: the old manifest still describes every byte."""
    out = tmp_path / "out"
    old = hashes(convert(out, ConvertOptions(max_count=3, seed=0)))
    import test_engine

    def dies(*args, **kwargs):
        raise Crash("killed after staging")
    monkeypatch.setattr(test_engine, "write_dataset", dies)  # the helper's packing step
    with pytest.raises(Crash):
        convert(out, ConvertOptions(max_count=3, seed=1, quality=80))
    assert (out / "tag" / ".staging").is_dir()
    assert reader_view(out / "tag") == ("dataset", old)


def test_a_rerun_part_retracts_the_merged_manifest_until_the_next_merge(tmp_path):
    from mvitac.converters.merge import merge_parts

    out = tmp_path / "parts"
    for p in range(2):
        convert(out, ConvertOptions(num_parts=2, part=p, max_count=3))
    merge_parts(out / "tag")
    assert reader_view(out / "tag")[0] == "dataset"
    next((out / "tag" / "by_video").glob("*-000-*.tar")).unlink()  # lose one of part 0's shards
    convert(out, ConvertOptions(num_parts=2, part=0, max_count=3))  # part 0 rewrites it
    state, detail = reader_view(out / "tag")
    assert state == "unfinished" and "conversion in progress or interrupted" in detail
    merge_parts(out / "tag")
    assert reader_view(out / "tag")[0] == "dataset"
    assert not list((out / "tag").glob(".*retracted"))
