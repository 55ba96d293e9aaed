"""``mvitac-convert calandra`` on synthetic raw files, checked against an independent reading of
the raw files (plain h5py) and of the shards (plain tarfile + OpenCV)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tracemalloc
from collections import Counter
from pathlib import Path

import h5py
import numpy as np
import pytest

from calandra_helpers import (
    PHASES,
    decode_rgb,
    error_line,
    raw_grasps,
    raw_image,
    run,
    shard_hashes,
    shard_samples,
    split_file,
)
from mvitac.converters.calandra.convert import convert_calandra
from mvitac.converters.merge import merge_parts
from mvitac.converters.options import ConvertOptions
from mvitac.shards import read_split, schema, tactile_image
from mvitac.shards.validate import validate_dataset
from mvitac.synthetic.calandra import generate_calandra
from shard_helpers import manifest_json, shard_file


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    out = tmp_path_factory.mktemp("raw")
    generate_calandra(out, files=3, grasps_per_file=13, last_file_grasps=11, seed=5)
    return out


@pytest.fixture(scope="module")
def converted(raw, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    result = run(raw, out, "--split", "mvitac-40", "--shard-max-count", "10")
    return out, result.output


@pytest.fixture
def raw_copy(raw, tmp_path):
    """A private copy of the raw files, to edit or move."""
    copy = tmp_path / "raw"
    shutil.copytree(raw, copy)
    return copy


def split_of(shard: Path) -> str:
    return schema.SHARD_RE.match(shard.name)["split"]


def expected_keys(raw, split_name: str, phases=PHASES) -> dict[str, set[str]]:
    """Keys each split should hold, from the raw attributes and the split json alone."""
    split_of = {o: s for s, names in split_file(split_name)["splits"].items() for o in names}
    want: dict[str, set[str]] = {}
    for (stem, index), g in raw_grasps(raw).items():
        if g["object"] in split_of:
            for phase in phases:
                want.setdefault(f"{split_of[g['object']]}_{phase}", set()).add(
                    f"{stem.removeprefix('calandra_')}-{index:06d}-{phase}")
    return want


def mean_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(float) - b.astype(float)).mean())


def test_counts_per_split_and_excluded_objects(raw, converted):
    out, output = converted
    got = shard_samples(out / "calandra" / "mvitac-40")
    want = expected_keys(raw, "mvitac-40")
    assert {s: set(k) for s, k in got.items()} == want
    manifest = manifest_json(out / "calandra")
    splits = manifest["split_sets"]["mvitac-40"]["splits"]
    assert {s: i["count"] for s, i in splits.items()} == {s: len(k) for s, k in want.items()}
    forty = {o for names in split_file("mvitac-40")["splits"].values() for o in names}
    outside = Counter(g["object"] for g in raw_grasps(raw).values() if g["object"] not in forty)
    assert outside and manifest["excluded"]["objects"] == dict(outside)
    assert manifest["skipped"]["counts"] == {}
    assert "download looks incomplete: 3 of 38 files, 37 of 9,296 grasps" in output


def test_indices_labels_and_pixels_match_the_raw_groups(raw, converted):
    out, _ = converted
    grasps = raw_grasps(raw)
    got = shard_samples(out / "calandra" / "mvitac-40")
    high = [s for s in got["train_during"].values() if json.loads(s["json"])["index"] >= 10]
    assert high  # i10.. exist, so h5py's name order would have mislabelled them
    for split, samples in got.items():
        for key, fields in samples.items():
            meta = json.loads(fields["json"])
            stem = meta["file"].removesuffix(".h5")
            g = grasps[(stem, meta["index"])]
            assert key == f"{stem.removeprefix('calandra_')}-{meta['index']:06d}-{meta['phase']}"
            assert split == f"{'train' if split.startswith('train') else 'test'}_{meta['phase']}"
            assert (meta["object"], meta["episode"], meta["success"]) == (g["object"], g["object"],
                                                                         g["success"])
            assert meta["dataset"] == "calandra"
            if meta["phase"] == "during" and split.startswith("test"):  # pixel check on a subset
                same_file = [k for k in grasps if k[0] == stem]
                for field, ds in (("vision.jpg", "kinectA_rgb"), ("tactile_left.jpg", "gelsightA"),
                                  ("tactile_right.jpg", "gelsightB")):
                    image = decode_rgb(fields[field])
                    diffs = {k: mean_abs(image, raw_image(grasps[k], f"{ds}_during"))
                             for k in same_file}
                    # JPEG keeps the image close to its own raw grasp, closer than to any other
                    assert min(diffs, key=diffs.get) == (stem, meta["index"]) and diffs[
                        (stem, meta["index"])] < 6


def test_rgb_order_and_left_right_stacking(raw, converted):
    out, _ = converted
    grasps = raw_grasps(raw)
    samples = list(read_split(out / "calandra", "mvitac-40", "train_during"))
    assert samples
    for sample in samples[:4]:
        meta = sample["json"]
        g = grasps[(meta["file"].removesuffix(".h5"), meta["index"])]
        kinect = raw_image(g, "kinectA_rgb_during")
        assert mean_abs(sample["vision.jpg"], kinect) < 6  # JPEG error on the σ=3 noise
        assert mean_abs(sample["vision.jpg"], kinect[..., ::-1]) > 15  # a BGR swap would show
        a, b = raw_image(g, "gelsightA_during"), raw_image(g, "gelsightB_during")
        six = tactile_image(sample)
        assert six.shape == a.shape[:2] + (6,)
        assert mean_abs(six, np.concatenate([a, b], -1)) < 6  # [A.R, A.G, A.B, B.R, B.G, B.B]
        assert mean_abs(six, np.concatenate([b, a], -1)) > 15  # left/right swapped would show
        assert mean_abs(six[..., :3], a[..., ::-1]) > 15


def test_validate_passes_and_no_object_is_in_train_and_test(converted):
    out, _ = converted
    assert validate_dataset(out / "calandra", progress=False) == []
    got = shard_samples(out / "calandra" / "mvitac-40")
    objects = {side: {json.loads(f["json"])["object"] for s, ks in got.items() if s.startswith(side)
                      for f in ks.values()} for side in ("train", "test")}
    assert objects["train"] and objects["test"] and not objects["train"] & objects["test"]
    manifest = manifest_json(out / "calandra")
    assert ["train_during", "test_during"] in manifest["split_sets"]["mvitac-40"]["disjoint"]


def test_objects_split_and_phase_filter(raw, tmp_path):
    run(raw, tmp_path, "--split", "objects", "--phases", "during")
    folder = tmp_path / "calandra" / "objects"
    got = shard_samples(folder)
    assert {s: set(k) for s, k in got.items()} == expected_keys(raw, "objects", ("during",))
    assert sorted({split_of(p) for p in folder.glob("*.tar")}) == ["test_during", "train_during"]
    manifest = manifest_json(tmp_path / "calandra")
    assert manifest["excluded"]["grasps"] == 0  # every synthetic object is one of the 105


def test_deterministic_across_runs_and_workers(raw, converted, tmp_path):
    out, _ = converted
    run(raw, tmp_path, "--split", "mvitac-40", "--shard-max-count", "10", "--workers", "2")
    assert shard_hashes(tmp_path / "calandra") == shard_hashes(out / "calandra")


def test_resume_reuses_staging_and_finished_output(raw_copy, tmp_path):
    args = ("--split", "mvitac-40", "--phases", "during", "--keep-staging")
    late = raw_copy / "calandra_corl2017_002.h5"
    held_back = late.rename(tmp_path / late.name)
    run(raw_copy, tmp_path / "out", *args)
    held_back.rename(late)  # the rest of the download arrives: not "already complete"
    again = run(raw_copy, tmp_path / "out", *args)
    assert "2 of 3 units already staged" in again.output
    assert {s: set(k) for s, k in shard_samples(tmp_path / "out" / "calandra" / "mvitac-40").items()} \
        == expected_keys(raw_copy, "mvitac-40", ("during",))
    first = shard_hashes(tmp_path / "out" / "calandra")
    shard_file(tmp_path / "out" / "calandra" / "mvitac-40", "train_during-000000").unlink()
    again = run(raw_copy, tmp_path / "out", *args)
    assert "3 of 3 units already staged" in again.output
    assert shard_hashes(tmp_path / "out" / "calandra") == first
    assert "already complete" in run(raw_copy, tmp_path / "out", *args).output
    # another phase set restages (fragments depend on it) and drops the old phase's shards
    run(raw_copy, tmp_path / "out", "--split", "mvitac-40", "--phases", "before")
    folder = tmp_path / "out" / "calandra" / "mvitac-40"
    assert {split_of(p) for p in folder.glob("*.tar")} == {"train_before", "test_before"}
    assert validate_dataset(tmp_path / "out" / "calandra", progress=False) == []


def test_parts_merge_to_the_whole(raw, converted, tmp_path):
    out, _ = converted
    for part in (0, 1):
        run(raw, tmp_path, "--split", "mvitac-40", "--shard-max-count", "10", "--num-parts", "2",
            "--part", str(part))
    from mvitac.converters.calandra.convert import merge_extras

    merged = merge_parts(tmp_path / "calandra", {"calandra": merge_extras})
    whole = manifest_json(out / "calandra")
    for split, info in whole["split_sets"]["mvitac-40"]["splits"].items():
        assert merged.split("mvitac-40", split).count == info["count"]
    # the parts' exclusions and completeness add up to the whole run's, not part 0's
    assert merged.extras["excluded"] == whole["excluded"]
    assert merged.extras["completeness"] == whole["completeness"]
    assert validate_dataset(tmp_path / "calandra", progress=False) == []


def test_resize_and_quality(raw, tmp_path):
    run(raw, tmp_path, "--split", "objects", "--phases", "during", "--resize", "24",
        "--quality", "80")
    sample = next(iter(read_split(tmp_path / "calandra", "objects", "train_during")))
    assert sample["tactile_left.jpg"].shape == (24, 32, 3)  # 48x64 -> short side 24
    assert sample["vision.jpg"].shape == (24, 66, 3)  # 40x110 -> 24x66


# --- bad input -------------------------------------------------------------------------------


def corrupt_first_chunk(path, dataset: str) -> None:
    with h5py.File(path, "r") as f:
        info = f[dataset].id.get_chunk_info(0)
    with open(path, "r+b") as f:
        f.seek(info.byte_offset)
        f.write(b"\xff" * min(info.size, 64))


def _replace(group, name: str, **dataset) -> None:
    del group[name]
    group.create_dataset(name, **dataset)


def _partly_written(group, name: str) -> None:
    _replace(group, name, shape=(48, 64, 3), dtype=np.uint8, chunks=(16, 64, 3))
    group[name][:16] = 200  # the first of three chunks; the others would read as black


BAD_CASES = {  # edit, skip reason, skips, samples lost
    "missing dataset": (lambda f: f["data/i3"].__delitem__("gelsightB_during"),
                        "missing dataset gelsightB_<phase>", 1),
    "never written": (lambda f: _replace(f["data/i3"], "gelsightA_during", shape=(48, 64, 3),
                                         dtype=np.uint8), "image data never written", 1),
    "partly written": (lambda f: _partly_written(f["data/i3"], "gelsightB_before"),
                       "image data partly never written (chunks missing)", 1),
    "too wide for JPEG": (lambda f: _replace(f["data/i4"], "kinectA_rgb_after",
                                             data=np.zeros((1, 70_000, 3), np.uint8)),
                          "image side over 65,535 px (JPEG's limit; after --resize)", 1),
    "a broken link": (lambda f: f["data"].__setitem__("i99", h5py.SoftLink("/nowhere")),
                      "unreadable /data node (a broken link?)", 1, 0),
    "a name that is not UTF-8": (lambda f: f["data"].create_group(b"i3\xe9"),
                                 "not a grasp group (want /data/i<N>)", 1, 0),
    "one index twice": (lambda f: f.copy(f["data/i3"], f["data"], "i03"),
                        "two grasp groups with one index (e.g. i3 and i03)", 2, 3),
    "object name not UTF-8": (lambda f: f["data/i5"].attrs.__setitem__("object_name",
                                                                      "lim\xe9".encode("latin-1")),
                              "object_name is not text", 1, 3),
    "missing attribute": (lambda f: f["data/i4"].attrs.__delitem__("is_gripping"),
                          "missing attribute is_gripping", 1),
    "wrong shape": (lambda f: (f["data/i5"].__delitem__("kinectA_rgb_before"),
                               f["data/i5"].create_dataset("kinectA_rgb_before",
                                                           data=np.zeros((40, 110), np.uint8))),
                    "wrong shape (want H x W x 3)", 1),
    "wrong dtype": (lambda f: (f["data/i6"].__delitem__("gelsightA_after"),
                               f["data/i6"].create_dataset("gelsightA_after",
                                                           data=np.zeros((48, 64, 3), np.float32))),
                    "wrong dtype (want uint8)", 1),
    "unknown object": (lambda f: f["data/i7"].attrs.__setitem__("object_name", np.bytes_(b"mystery")),
                       "unknown object (not in splits/calandra/objects.json)", 1),
    "not a bool": (lambda f: f["data/i8"].attrs.__setitem__("is_gripping", np.uint8(7)),
                   "is_gripping is not a bool", 1),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_is_a_counted_skip_or_a_strict_failure(raw_copy, tmp_path, case):
    edit, reason, n, *lost = BAD_CASES[case]
    target = raw_copy / "calandra_corl2017_001.h5"
    with h5py.File(target, "r+") as f:
        edit(f)
    run(raw_copy, tmp_path / "out", "--split", "objects")
    manifest = manifest_json(tmp_path / "out" / "calandra")
    assert manifest["skipped"]["counts"] == {reason: n}
    assert manifest["skipped"]["examples"][reason][0].startswith("calandra_corl2017_001.h5:/data/")
    total = sum(i["count"] for i in manifest["split_sets"]["objects"]["splits"].values())
    lost = lost[0] if lost else 3 if case in ("missing attribute", "unknown object", "not a bool") else 1
    assert total == 37 * 3 - lost
    strict = run(raw_copy, tmp_path / "strict", "--split", "objects", "--strict", expect=1)
    assert reason in error_line(strict) and "calandra_corl2017_001.h5:/data/" in error_line(strict)


def test_truncated_and_corrupt_files_do_not_stop_the_others(raw_copy, tmp_path):
    truncated = raw_copy / "calandra_corl2017_000.h5"
    truncated.write_bytes(truncated.read_bytes()[: truncated.stat().st_size // 2])
    corrupt_first_chunk(raw_copy / "calandra_corl2017_002.h5", "data/i2/gelsightA_during")
    result = run(raw_copy, tmp_path, "--split", "objects")
    manifest = manifest_json(tmp_path / "calandra")
    assert manifest["skipped"]["counts"] == {"unreadable HDF5 file (truncated or corrupt)": 1,
                                             "unreadable grasp data": 1}
    files = {json.loads(f["json"])["file"] for s in shard_samples(tmp_path / "calandra" / "objects")
             .values() for f in s.values()}
    assert files == {"calandra_corl2017_001.h5", "calandra_corl2017_002.h5"}
    total = sum(i["count"] for i in manifest["split_sets"]["objects"]["splits"].values())
    assert total == (13 + 11) * 3 - 1
    assert "2 of 38 files" in result.output


def test_user_mistakes_get_one_line_errors(raw, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    result = run(empty, tmp_path / "o", "--split", "objects", expect=1)
    assert error_line(result) == f"Error: no .h5 files in {empty} (expected calandra_corl2017_NNN.h5)"
    result = run(raw, tmp_path / "o", "--split", "mvitac-41", expect=2)
    assert "Invalid value for '--split'" in result.output and "Traceback" not in result.output
    result = run(raw, tmp_path / "o", "--split", "objects", "--phases", "durin", expect=2)
    assert "Invalid value for '--phases'" in result.output
    run(raw, tmp_path / "o", "--split", "objects", "--phases", "during")
    result = run(raw, tmp_path / "o", "--split", "mvitac-40", expect=1)
    assert "already holds the split set(s) objects" in error_line(result)


def _successes(dataset_dir: Path) -> dict[str, int]:
    return {key: json.loads(fields["json"])["success"]
            for split in shard_samples(dataset_dir / "objects").values()
            for key, fields in split.items()}


def test_a_file_replaced_by_one_of_the_same_size_is_converted_again(raw_copy, tmp_path):
    """A re-download of the same size (a corrected release, a re-fetched corrupt file) must not
    pass for the file converted: the run compared sources by name and size only."""
    run(raw_copy, tmp_path, "--split", "objects", "--phases", "during")
    moved = raw_copy.rename(raw_copy.with_name("raw-moved"))  # a move keeps sizes and mtimes
    assert "already complete" in run(moved, tmp_path, "--split", "objects", "--phases",
                                     "during").output
    raw_copy = moved
    target = raw_copy / "calandra_corl2017_001.h5"
    size = target.stat().st_size
    with h5py.File(target, "r+") as f:
        attrs = f["data/i0"].attrs
        old = attrs["is_gripping"]
        attrs["is_gripping"] = (1 - old).astype(old.dtype)  # same type: same file size
    assert target.stat().st_size == size
    result = run(raw_copy, tmp_path, "--split", "objects", "--phases", "during")
    assert "already complete" not in result.output
    assert _successes(tmp_path / "calandra")["corl2017_001-000000-during"] == 1 - int(old)


def test_two_files_whose_grasps_would_share_keys_are_refused_up_front(raw_copy, tmp_path):
    shutil.copy(raw_copy / "calandra_corl2017_001.h5", raw_copy / "corl2017_001.h5")
    result = run(raw_copy, tmp_path, "--split", "objects", expect=1)
    assert error_line(result) == ("Error: calandra_corl2017_001.h5 and corl2017_001.h5 would give "
                                  "their grasps the same sample keys (the 'calandra_' prefix is "
                                  "not part of them): keep one of the two")
    assert not (tmp_path / "calandra").exists()  # refused before anything was staged


# --- memory on a real-size file --------------------------------------------------------------


@pytest.mark.slow  # real-size images, RSS measured in a child process
def test_real_size_file_converts_in_bounded_memory(tmp_path):
    """Peak traced allocations (numpy buffers from h5py reads, OpenCV, JPEG bytes) while converting
    a real-size file must stay below what holding two grasps would take, independent of the file's
    length; the published loaders hold the whole file (~24 MB per grasp, ~6 GB per file)."""
    raw = tmp_path / "raw"
    generate_calandra(raw, files=1, grasps_per_file=3, real_size=True, seed=2,
                      objects=["lime", "metal_can"])
    with h5py.File(raw / "calandra_corl2017_000.h5", "r") as f:
        per_grasp = sum(f["data/i0"][k].nbytes for k in f["data/i0"])
    assert per_grasp > 20e6
    tracemalloc.start()
    try:
        manifest = convert_calandra(raw, tmp_path / "out", split="mvitac-40", phases=PHASES,
                                    opts=ConvertOptions())
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert sum(i.count for i in manifest.split_sets["mvitac-40"].splits.values()) == 9
    assert peak < 2 * per_grasp, f"peak {peak / 1e6:.0f} MB"
    sample = next(iter(read_split(tmp_path / "out" / "calandra", "mvitac-40", "train_during")))
    assert sample["tactile_left.jpg"].shape == (960, 1280, 3)
    assert sample["vision.jpg"].shape == (293, 807, 3)
    # the whole process (interpreter, libraries, HDF5 caches) in a fresh subprocess: peak RSS
    if not Path("/proc/self/status").is_file():
        return  # VmHWM is Linux's; the traced peak above still holds
    child = subprocess.run([sys.executable, "-c", RSS_PROBE, str(raw), str(tmp_path / "rss")],
                           capture_output=True, text=True, check=True)
    peak_kb, torch_loaded = child.stdout.split()[-2:]
    assert int(peak_kb) < 400_000, f"peak RSS {int(peak_kb) / 1e3:.0f} MB"
    assert torch_loaded == "False"  # converters must not pay torch's ~0.9 GB import


RSS_PROBE = """
import sys
from pathlib import Path
from mvitac.converters.calandra.convert import convert_calandra
from mvitac.converters.options import ConvertOptions
convert_calandra(Path(sys.argv[1]), Path(sys.argv[2]), split="mvitac-40",
                 phases=("before", "during", "after"), opts=ConvertOptions())
# VmHWM: this process's own peak RSS (ru_maxrss would include the forking parent's peak)
hwm = next(l for l in open("/proc/self/status") if l.startswith("VmHWM")).split()[1]
print(hwm, "torch" in sys.modules)
"""


def test_deepdish_written_file_converts(tmp_path):
    try:
        import deepdish as dd
    except (ImportError, AttributeError) as e:  # 0.3.7 uses numpy aliases that numpy 2 removed
        pytest.skip(f"deepdish is not usable here: {e}")
    rng = np.random.default_rng(0)
    grasps = []
    for i in range(12):
        g = {f"{cam}_{p}": rng.integers(0, 255, (8, 12, 3), dtype=np.uint8)
             for cam in ("kinectA_rgb", "gelsightA", "gelsightB") for p in PHASES}
        grasps.append({**g, "is_gripping": bool(i % 2), "object_name": b"lime"})
    try:
        dd.io.save(str(tmp_path / "calandra_corl2017_000.h5"), {"data": grasps}, compression="zlib")
    except AttributeError as e:
        pytest.skip(f"deepdish does not work with this numpy: {e}")
    manifest = convert_calandra(tmp_path, tmp_path / "out", split="mvitac-40", phases=("during",),
                                opts=ConvertOptions())
    assert manifest.split("mvitac-40", "train_during").count == 12
