"""Synthetic raw Calandra files: the raw layout read back with plain h5py, determinism, and the
learnable structure (outcome visible in touch and in the `after` frame)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mvitac.cli.synth import calandra_command
from mvitac.shards.published_splits import load_split
from mvitac.synthetic import calandra_scene as scene
from mvitac.synthetic.calandra import DEFAULT_OBJECTS, generate_calandra

PHASES = ("before", "during", "after")
DATASETS = {f"{cam}_{p}" for cam in ("kinectA_rgb", "gelsightA", "gelsightB") for p in PHASES}


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    out = tmp_path_factory.mktemp("calandra_raw")
    paths = generate_calandra(out, files=3, grasps_per_file=14, last_file_grasps=12, seed=3)
    return out, paths


def grasps(path):
    """(index, group) pairs of a file, read the plain-h5py way."""
    with h5py.File(path, "r") as f:
        for name in f["data"]:
            g = f["data"][name]
            yield int(name[1:]), {k: g[k][()] for k in g}, dict(g.attrs)


def test_files_and_tree_match_the_raw_layout(raw):
    out, paths = raw
    assert [p.name for p in paths] == [f"calandra_corl2017_{i:03d}.h5" for i in range(3)]
    assert sorted(p.name for p in out.iterdir()) == [p.name for p in paths]  # no temporaries left
    for path, n in zip(paths, (14, 14, 12)):
        with h5py.File(path, "r") as f:
            assert list(f) == ["data"]
            assert f.attrs["DEEPDISH_IO_VERSION"] == 12
            assert f["data"].attrs["TITLE"] == f"list:{n}".encode()
            names = list(f["data"])
            assert sorted(names, key=lambda s: int(s[1:])) == [f"i{i}" for i in range(n)]
            assert names[:3] == ["i0", "i1", "i10"]  # h5py's name order is not numeric order
            for name in names:
                g = f["data"][name]
                assert set(g) == DATASETS
                assert g.attrs["CLASS"] == b"GROUP" and g.attrs["TITLE"] == b"dict:11"
                assert {"CLASS", "TITLE", "VERSION", "is_gripping", "object_name"} <= set(g.attrs)
                assert g.attrs["is_gripping"].dtype == np.uint8 and g.attrs["is_gripping"] in (0, 1)
                assert isinstance(g.attrs["object_name"], bytes)
                assert g.attrs["object_name"].decode() in DEFAULT_OBJECTS
                for key in DATASETS:
                    d = g[key]
                    assert d.dtype == np.uint8 and d.compression == "gzip"
                    assert d.attrs["CLASS"] == b"CARRAY"
                    assert d.shape == ((40, 110, 3) if key.startswith("kinect") else (48, 64, 3))


def test_same_seed_same_content_other_seed_differs(tmp_path, raw):
    _, paths = raw
    again = generate_calandra(tmp_path / "a", files=1, grasps_per_file=14, seed=3)
    other = generate_calandra(tmp_path / "b", files=1, grasps_per_file=14, seed=4)
    first = list(grasps(paths[0]))
    for (i, arrays, attrs), (j, arrays2, attrs2) in zip(first, grasps(again[0])):
        assert i == j and attrs["object_name"] == attrs2["object_name"]
        assert attrs["is_gripping"] == attrs2["is_gripping"]
        assert all(np.array_equal(arrays[k], arrays2[k]) for k in arrays)
    assert any(not np.array_equal(a[1]["gelsightA_during"], b[1]["gelsightA_during"])
               for a, b in zip(first, grasps(other[0])))


def test_objects_recur_across_files_and_both_splits_get_data(raw):
    _, paths = raw
    files_of: dict[str, set] = {}
    for path in paths:
        for _, _, attrs in grasps(path):
            files_of.setdefault(attrs["object_name"].decode(), set()).add(path.name)
    assert sum(len(f) >= 2 for f in files_of.values()) >= len(files_of) // 2
    forty = load_split("calandra/mvitac-40.json")["splits"]
    every = load_split("calandra/objects.json")["splits"]
    forty_of = {o: s for s, names in forty.items() for o in names}
    every_of = {o: s for s, names in every.items() for o in names}
    combos = {(forty_of.get(o), every_of[o]) for o in files_of}
    assert combos == {(a, b) for a in ("train", "test", None) for b in ("train", "test")}


def contact_fraction(gel: np.ndarray, untouched: np.ndarray) -> float:
    """Share of pixels that differ clearly from the untouched gel (the `before` image)."""
    return float((np.abs(gel.astype(float) - untouched).mean(-1) > 12).mean())


def object_rows(kinect: np.ndarray, color) -> np.ndarray:
    """Rows where the object's colour appears (an independent colour match, not the renderer)."""
    close = np.abs(kinect.astype(int) - np.array(color)).sum(-1) < 40
    return np.nonzero(close.any(1))[0]


@pytest.fixture(scope="module")
def ideal(tmp_path_factory):
    """Nuisance-free captures: the contact shows the outcome without ambiguity."""
    return generate_calandra(tmp_path_factory.mktemp("ideal"), files=2, grasps_per_file=14, seed=3,
                             nuisance=False)


def test_outcome_is_visible_in_touch_and_in_the_after_frame(ideal):
    paths = ideal
    seen = {True: 0, False: 0}
    for path in paths:
        for _, arrays, attrs in grasps(path):
            success = bool(attrs["is_gripping"])
            seen[success] += 1
            for finger in "AB":
                before = arrays[f"gelsight{finger}_before"]
                during = contact_fraction(arrays[f"gelsight{finger}_during"], before)
                after = contact_fraction(arrays[f"gelsight{finger}_after"], before)
                assert (during > 0.1 and after > 0.1) if success else (during < 0.06 and after < 0.01)
            # left and right fingers see different images of the same contact
            assert not np.array_equal(arrays["gelsightA_during"], arrays["gelsightB_during"])
            color = scene.object_look(attrs["object_name"].decode()).color
            h = arrays["kinectA_rgb_after"].shape[0]
            rows_after = object_rows(arrays["kinectA_rgb_after"], color)
            rows_before = object_rows(arrays["kinectA_rgb_before"], color)
            assert rows_before.min() > 0.5 * h  # on the table
            assert (rows_after.mean() < 0.5 * h) == success  # lifted only when it succeeded
    assert seen[True] and seen[False]


def test_with_nuisances_touch_predicts_the_outcome_well_not_perfectly(raw):
    """Default data: contact size follows the grasp quality, which sets the outcome's odds; the
    `after` frame still shows the outcome (contact only when the object was lifted)."""
    _, paths = raw
    during, after = {True: [], False: []}, {True: [], False: []}
    for path in paths:
        for _, arrays, attrs in grasps(path):
            success = bool(attrs["is_gripping"])
            before = arrays["gelsightA_before"]
            during[success].append(contact_fraction(arrays["gelsightA_during"], before))
            after[success].append(contact_fraction(arrays["gelsightA_after"], before))
    assert np.mean(during[True]) > 1.5 * np.mean(during[False])
    assert min(after[True]) > 0.01 and max(after[False]) < 0.01
    # the best threshold on the contact size misclassifies some grasps: not a trivial task
    values = sorted(during[True] + during[False])
    errors = min(sum(v <= t for v in during[True]) + sum(v > t for v in during[False])
                 for t in values)
    assert errors >= 1
    assert scene.success_probability(0.5, 0.5) == pytest.approx(0.5)
    assert scene.success_probability(0.9, 0.5) > 0.95 and scene.success_probability(0.1, 0.5) < 0.05


def test_colours_are_channel_and_finger_asymmetric(raw):
    _, paths = raw
    _, arrays, _ = next(grasps(paths[0]))
    a = arrays["gelsightA_before"].reshape(-1, 3).mean(0)
    b = arrays["gelsightB_before"].reshape(-1, 3).mean(0)
    assert a[2] > a[0] + 40 and b[0] > b[2] + 40  # A bluish, B warm: swaps are visible
    assert all(abs(c[0] - c[2]) >= 100 for c in scene.PALETTE)


def test_real_size_and_cli(tmp_path):
    result = CliRunner().invoke(calandra_command, [str(tmp_path), "--files", "1", "--grasps", "1",
                                                   "--real-size", "--seed", "1"])
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "calandra_corl2017_000.h5", "r") as f:
        g = f["data/i0"]
        assert g["kinectA_rgb_during"].shape == (293, 807, 3)
        assert g["gelsightA_during"].shape == g["gelsightB_after"].shape == (960, 1280, 3)
