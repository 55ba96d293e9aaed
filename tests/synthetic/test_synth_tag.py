"""Synthetic raw Touch-and-Go: layout, formats, determinism and learnable structure."""

from __future__ import annotations

import re
from collections import defaultdict

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from mvitac.cli.synth import tag_command
from mvitac.synthetic.tag import CATEGORY_REFERENCE, generate_tag
from tag_helpers import SMALL, SOFT, decode_all, jpeg_rgb, read_list

LINE = re.compile(r"^\d{8}_\d{6}/\d{10}\.jpg,-?\d+$")
LISTS = ("train.txt", "test.txt", "train_rough.txt", "test_rough.txt")


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return generate_tag(tmp_path_factory.mktemp("synth"), seed=3, extract_frames=True, **SMALL)


@pytest.fixture(scope="module")
def ideal(tmp_path_factory):
    """The same plan without capture nuisances or annotation mistakes: the bare generative rule."""
    return generate_tag(tmp_path_factory.mktemp("ideal"), seed=3, nuisance=False, label_noise=0.0,
                        **SMALL)


def test_layout(tree):
    raw, split_dir = tree
    assert raw.name == "touch_and_go" and split_dir.name == "tag_splits"
    assert (raw / "label.txt").is_file() and (raw / "category_reference.txt").is_file()
    videos = sorted(p.name for p in (raw / "dataset").iterdir())
    assert len(videos) == SMALL["videos"]
    assert all(re.match(r"^\d{8}_\d{6}$", v) for v in videos)
    for v in videos:
        names = {p.name for p in (raw / "dataset" / v).iterdir()}
        assert names == {"video.mp4", "gelsight.mp4", "time1.npy", "time2.npy", "video_frame",
                         "gelsight_frame"}
    assert sorted(p.name for p in split_dir.iterdir()) == sorted(LISTS)


def test_category_file_has_the_shipped_typos(tree):
    text = (tree[0] / "category_reference.txt").read_text()
    for typo in ("Metal:4\n", "Tile': 6\n", "Leather':7\n", "Ruber: 10\n", "Wood: 3 \n"):
        assert typo in text


def test_line_formats(tree):
    raw, split_dir = tree
    for path in [raw / "label.txt", *(split_dir / n for n in LISTS)]:
        text = path.read_text()
        assert not text.endswith("\n") and not text.startswith("\n")
        lines = text.split("\n")
        assert lines and all(LINE.match(line) for line in lines), path.name


def test_label_txt_is_a_superset_with_inconclusive_lines(tree):
    raw, split_dir = tree
    labels = {(v, f): c for v, f, c in read_list(raw / "label.txt")}
    assert -1 in labels.values()
    for name in ("train.txt", "test.txt"):
        for v, f, c in read_list(split_dir / name):
            assert labels[(v, f)] == c
    for name in ("train_rough.txt", "test_rough.txt"):
        for v, f, c in read_list(split_dir / name):
            assert labels[(v, f)] >= 0 and c in (0, 1)


def test_videos_streams_and_timestamps(tree):
    raw, split_dir = tree
    counts, unequal = {}, 0
    for folder in sorted((raw / "dataset").iterdir()):
        n = []
        for video, times in (("video.mp4", "time1.npy"), ("gelsight.mp4", "time2.npy")):
            capture = cv2.VideoCapture(str(folder / video))
            assert capture.isOpened()
            assert int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)) == SMALL["width"]
            assert int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)) == SMALL["height"]
            decoded = len(decode_all(folder / video))
            t = np.load(folder / times)
            assert t.dtype == np.float64 and len(t) == decoded and np.all(np.diff(t) > 0)
            extracted = folder / ("video_frame" if video == "video.mp4" else "gelsight_frame")
            assert len(list(extracted.glob("*.jpg"))) == decoded
            n.append(decoded)
        counts[folder.name] = min(n)
        unequal += n[0] != n[1]
    assert unequal >= 2  # real captures have streams of different length
    for name in LISTS:  # a clean synthetic tree names only frames that both streams have
        assert all(f < counts[v] for v, f, _ in read_list(split_dir / name))


def test_extracted_frames_are_the_decoded_video(tree):
    raw, _ = tree
    folder = sorted((raw / "dataset").iterdir())[0]
    frames = decode_all(folder / "gelsight.mp4")
    for i in (1, len(frames) // 2, len(frames) - 2):
        jpg = jpeg_rgb((folder / "gelsight_frame" / f"{i:010d}.jpg").read_bytes()).astype(int)
        error = np.abs(jpg - frames[i]).mean()
        assert error < 4  # JPEG loss only
        assert all(error < np.abs(jpg - frames[j]).mean() for j in (i - 1, i + 1))  # this frame


def test_splits_are_official_style(tree):
    _, split_dir = tree
    videos = {n: {v for v, _, _ in read_list(split_dir / n)} for n in LISTS}
    assert videos["train.txt"] & videos["test.txt"]  # material split by touch: shared videos
    assert not videos["train_rough.txt"] & videos["test_rough.txt"]  # rough split by video
    frames = {n: {(v, f) for v, f, _ in read_list(split_dir / n)} for n in LISTS}
    assert not frames["train.txt"] & frames["test.txt"]
    per_class = defaultdict(set)
    for name in ("train.txt", "test.txt"):
        for v, _, c in read_list(split_dir / name):
            per_class[c].add(v)
    assert set(per_class) == set(SMALL["materials"])
    assert all(len(v) >= 2 for v in per_class.values())


def test_deterministic(tree, tmp_path):
    raw, split_dir = tree
    again_raw, again_splits = generate_tag(tmp_path, seed=3, **SMALL)
    for name in LISTS:
        assert (split_dir / name).read_bytes() == (again_splits / name).read_bytes()
    assert (raw / "label.txt").read_bytes() == (again_raw / "label.txt").read_bytes()
    video = sorted((raw / "dataset").iterdir())[1].name
    for stream in ("video.mp4", "gelsight.mp4"):
        a = decode_all(raw / "dataset" / video / stream)
        b = decode_all(again_raw / "dataset" / video / stream)
        assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    other_raw, other_splits = generate_tag(tmp_path / "other", seed=4, **SMALL)
    assert (split_dir / "train.txt").read_bytes() != (other_splits / "train.txt").read_bytes()


def _listed_images(raw, lines, stream):
    """(decoded frame, class) of every listed frame, decoded from the mp4 files, video by video."""
    by_video = defaultdict(list)
    for v, f, c in lines:
        by_video[v].append((f, c))
    for v, items in sorted(by_video.items()):
        frames = decode_all(raw / "dataset" / v / stream)
        for f, c in items:
            yield frames[f], c


def _features(raw, lines, stream):
    """Tiny, blurred thumbnails of the listed frames."""
    x, y = [], []
    for frame, c in _listed_images(raw, lines, stream):
        x.append(cv2.resize(frame, (8, 6), interpolation=cv2.INTER_AREA).ravel() / 255.0)
        y.append(c)
    return np.array(x), np.array(y)


def _spectra(raw, lines, stream):
    """Phase-free features: log magnitude of the low spatial frequencies of each colour channel
    (a texture's layout and profile, wherever its stripes fall)."""
    x, y = [], []
    for frame, c in _listed_images(raw, lines, stream):
        small = cv2.resize(frame, (32, 24), interpolation=cv2.INTER_AREA).astype(float)
        spectrum = np.abs(np.fft.fft2(small - small.mean((0, 1)), axes=(0, 1)))
        low = np.concatenate([spectrum[:6, :8], spectrum[-5:, :8]], axis=0)
        x.append(np.log1p(low).ravel())
        y.append(c)
    return np.array(x), np.array(y)


def _nearest_centroid_accuracy(train, test) -> float:
    (xtr, ytr), (xte, yte) = train, test
    classes = np.unique(ytr)
    centroids = np.stack([xtr[ytr == c].mean(0) for c in classes])
    predicted = classes[np.argmin(((xte[:, None] - centroids[None]) ** 2).sum(-1), axis=1)]
    return float((predicted == yte).mean())


@pytest.mark.parametrize("stream", ["video.mp4", "gelsight.mp4"])
def test_material_is_learnable_from_each_modality(ideal, stream):
    raw, split_dir = ideal
    train = _spectra(raw, read_list(split_dir / "train.txt"), stream)
    test = _spectra(raw, read_list(split_dir / "test.txt"), stream)
    chance = 1 / len(SMALL["materials"])
    assert _nearest_centroid_accuracy(train, test) > 2 * chance


def test_hardness_is_visible_in_touch(ideal):
    raw, split_dir = ideal
    def soft(data):
        x, materials = data
        return x, np.array([int(c in SOFT) for c in materials])

    train = soft(_features(raw, read_list(split_dir / "train.txt"), "gelsight.mp4"))
    test = soft(_features(raw, read_list(split_dir / "test.txt"), "gelsight.mp4"))
    assert _nearest_centroid_accuracy(train, test) > 0.75


def test_cli(tmp_path):
    result = CliRunner().invoke(tag_command, [str(tmp_path / "o"), "--videos", "2", "--frames",
                                              "60", "--size", "32x24"])
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "o" / "touch_and_go" / "dataset").iterdir())) == 2
    bad = CliRunner().invoke(tag_command, [str(tmp_path / "p"), "--size", "big"])
    assert bad.exit_code == 2 and "WIDTHxHEIGHT" in bad.output and "Traceback" not in bad.output
    assert CATEGORY_REFERENCE.count("\n") == 21


def test_nuisances_vary_between_videos_and_labels_are_sometimes_wrong(tree, ideal):
    """Lighting, wear and pose differ between videos (not in the ideal set), and about
    LABEL_NOISE of the labelled frames carry a wrong material (the ideal set's labels are the
    truth, for the same plan)."""
    from mvitac.synthetic.tag import LABEL_NOISE

    def brightness(root):
        return [decode_all(v / "video.mp4")[0].mean() for v in sorted((root / "dataset").iterdir())]

    assert np.std(brightness(tree[0])) > 3 * np.std(brightness(ideal[0])) + 1
    truth = {(v, f): c for name in ("train.txt", "test.txt")
             for v, f, c in read_list(ideal[1] / name)}
    noisy = {(v, f): c for name in ("train.txt", "test.txt")
             for v, f, c in read_list(tree[1] / name)}
    assert noisy.keys() == truth.keys()
    wrong = sum(noisy[k] != truth[k] for k in truth) / len(truth)
    assert 0.4 * LABEL_NOISE < wrong < 2 * LABEL_NOISE


def _structure_key(texture):
    """A texture up to a mirror image: its set of orientations mod pi, and its profile."""
    return frozenset(round(a % np.pi, 6) for a in texture.angles), texture.ridged


def test_a_mirror_image_or_a_rescale_keeps_every_material_structure():
    """The paper's views flip and crop (rescale) the image: the label must survive both. Each
    material's orientations are closed under the mirror (theta -> pi - theta), no material's scale
    is its own (all share the base cycles), and the default pool's eight structures differ."""
    from mvitac.synthetic.tag_plan import DEFAULT_MATERIALS, ROUGH_MATERIALS
    from mvitac.synthetic.tag_render import is_soft, material_texture

    textures = {m: material_texture(m) for m in range(20)}
    for m, texture in textures.items():
        mirrored = frozenset(round((np.pi - a) % np.pi, 6) for a in texture.angles)
        assert mirrored == _structure_key(texture)[0], m
    assert len({t.cycles for t in textures.values()}) == 1
    default = [textures[m] for m in DEFAULT_MATERIALS]
    assert len({_structure_key(t) for t in default}) == len(DEFAULT_MATERIALS)
    # no part of a structure gives another label away in the default pool
    ridged = [m for m in DEFAULT_MATERIALS if textures[m].ridged]
    assert sum(is_soft(m) for m in ridged) == len(ridged) // 2
    assert sum(m in ROUGH_MATERIALS for m in ridged) == len(ridged) // 2
    for layout in {textures[m].angles for m in DEFAULT_MATERIALS}:
        members = [m for m in DEFAULT_MATERIALS if textures[m].angles == layout]
        assert sorted(is_soft(m) for m in members) == [False, True]


def test_a_flipped_frame_shows_the_same_structure():
    """Rendered, not only declared: the amplitude spectrum (blind to where the stripes fall) of
    every default material's height map, mirrored, is closest to its own, not another's."""
    from mvitac.synthetic.tag_plan import DEFAULT_MATERIALS
    from mvitac.synthetic.tag_render import _grating, material_texture

    def spectrum(height_map):
        return np.abs(np.fft.fft2(height_map - height_map.mean()))

    own = {m: spectrum(_grating(64, 64, material_texture(m), phase=0.4))
           for m in DEFAULT_MATERIALS}
    for m in DEFAULT_MATERIALS:
        flipped = spectrum(_grating(64, 64, material_texture(m), phase=1.9)[:, ::-1])
        distances = {o: float(np.abs(flipped - own[o]).mean()) for o in DEFAULT_MATERIALS}
        assert min(distances, key=distances.get) == m, (m, distances)
