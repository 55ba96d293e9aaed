"""Feature extraction: eval mode, frozen, the test transform, and the on-disk cache."""

import shutil

import numpy as np
import pytest
import torch
from torch import nn

from mvitac.model.augment import test_transform
from mvitac.model.backbones import build_backbone
from mvitac.probe.backbones import resolve_encoders
from mvitac.probe.features import extract_features, load_features, shard_fingerprints
from mvitac.shards import iter_tar_samples, resolve_shards, schema
from mvitac.shards.reader import decode_image
from mvitac.shards.tasks import get_task
from probe_helpers import calandra_split, save_random_encoders, tag_split

SIZE = 32


class BNDropNet(nn.Module):
    """A backbone with BatchNorm and Dropout: in train mode both would change the features."""

    out_dim = 8

    def __init__(self, channels=3):
        super().__init__()
        self.conv = nn.Conv2d(channels, 8, 3)
        self.bn = nn.BatchNorm2d(8)
        self.drop = nn.Dropout(0.5)

    def forward(self, x):
        return self.drop(self.bn(self.conv(x)).mean(dim=(2, 3)))


@pytest.fixture(scope="module")
def tag(tmp_path_factory):
    root = tmp_path_factory.mktemp("shards")
    return resolve_shards(tag_split(root, "train", 0, 4, frames=3))


def test_extraction_is_eval_mode_and_leaves_batchnorm_untouched(tag):
    torch.manual_seed(0)
    net = BNDropNet().train()  # handed over in train mode on purpose
    before = {k: v.clone() for k, v in net.state_dict().items()}
    fs = extract_features({"tactile": net}, tag, get_task("material"), SIZE, batch_size=5,
                          progress=False)
    after = net.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # running stats, num_batches
    assert not net.training
    again = extract_features({"tactile": net}, tag, get_task("material"), SIZE, batch_size=3,
                             progress=False)
    assert np.array_equal(fs.features["tactile"], again.features["tactile"])  # dropout off


def test_features_match_an_independent_forward_pass(tag):
    net = build_backbone("resnet18", 3).eval()
    fs = extract_features({"tactile": net}, tag, get_task("material"), SIZE, batch_size=4,
                          progress=False)
    samples = {s.key: s for path in tag.urls for s in iter_tar_samples(path)}
    assert fs.keys == sorted(samples)
    key = fs.keys[5]
    image = decode_image(samples[key].fields[schema.TACTILE])
    with torch.no_grad():
        expected = net(test_transform(SIZE)(image)[None]).numpy()[0]
    assert np.allclose(fs.features["tactile"][5], expected, atol=1e-5)
    assert fs.features["tactile"].shape == (12, 512)


def test_grasp_reads_during_only_with_six_channels(tmp_path):
    urls = resolve_shards(calandra_split(tmp_path, "train", ["a", "b"], grasps=3))
    task = get_task("grasp")
    net = build_backbone("tiny", task.tactile_channels)  # a 3-channel net would fail on 6 channels
    fs = extract_features({"tactile": net}, urls, task, SIZE, progress=False)
    assert len(fs.keys) == 6 and all(k.endswith("-during") for k in fs.keys)
    assert all(m["phase"] == "during" for m in fs.metas)
    assert sum(fs.excluded.values()) == 12


def probe_features(enc, urls, cache):
    encoders = resolve_encoders(str(enc), 3)
    backbones = {s: encoders.backbone(s) for s in ("tactile", "vision")}
    return load_features(backbones, {s: encoders.identity(s) for s in backbones}, resolve_shards(urls),
                         get_task("material"), SIZE, cache, progress=False)


def test_cached_features_equal_uncached(tmp_path, tag):
    enc = save_random_encoders(tmp_path / "enc.pt")
    first = probe_features(enc, tag.urls, tmp_path / "cache")
    assert first.cache == {"tactile": "miss", "vision": "miss"}
    second = probe_features(enc, tag.urls, tmp_path / "cache")
    assert second.cache == {"tactile": "hit", "vision": "hit"}
    uncached = probe_features(enc, tag.urls, None)
    assert uncached.cache == {"tactile": "off", "vision": "off"}
    for s in ("tactile", "vision"):
        assert np.array_equal(first.features[s], second.features[s])
        assert np.array_equal(first.features[s], uncached.features[s])
    assert second.keys == uncached.keys and second.metas == uncached.metas
    assert not list((tmp_path / "cache").glob("*.pkl"))


def test_cache_key_changes_with_the_encoder_file_and_the_shards(tmp_path, tag):
    cache = tmp_path / "cache"
    enc = save_random_encoders(tmp_path / "enc.pt", seed=0)
    probe_features(enc, tag.urls, cache)
    entries = set(cache.glob("*.npy"))
    save_random_encoders(tmp_path / "enc.pt", seed=1)  # same path, other weights
    other = probe_features(enc, tag.urls, cache)
    assert other.cache == {"tactile": "miss", "vision": "miss"}
    assert len(set(cache.glob("*.npy")) - entries) == 2
    # a changed shard (one sample removed) misses too, and gives features of the new content
    shards = [shutil.copy(p, tmp_path / f"copy{i}.tar") for i, p in enumerate(tag.urls)]
    assert probe_features(enc, shards, cache).cache["tactile"] == "hit"  # same bytes, other path
    fewer = drop_first_sample(shards[0])
    changed = probe_features(enc, shards, cache)
    assert changed.cache["tactile"] == "miss" and len(changed.keys) == 12 - fewer


def drop_first_sample(path):
    """Rewrite a shard without its first sample; returns how many samples it dropped."""
    from mvitac.shards import TarWriter

    samples = list(iter_tar_samples(path))
    with TarWriter(path) as tw:
        for s in samples[1:]:
            tw.write(s)
    return 1


def test_fingerprints_are_shard_hashes(tag):
    from mvitac.shards import sha256_file

    assert [f["sha256"] for f in shard_fingerprints(tag)] == [sha256_file(p) for p in tag.urls]


def test_worker_processes_give_the_same_features_and_one_line_errors(tmp_path, tag):
    net = build_backbone("tiny", 3)
    task = get_task("material")
    serial = extract_features({"tactile": net}, tag, task, SIZE, workers=0, progress=False)
    parallel = extract_features({"tactile": net}, tag, task, SIZE, workers=2, progress=False)
    assert serial.keys == parallel.keys
    assert np.array_equal(serial.features["tactile"], parallel.features["tactile"])
    from mvitac.errors import ProbeError

    with pytest.raises(ProbeError) as info:  # grasp on TAG shards, raised inside a worker
        extract_features({"tactile": build_backbone("tiny", 6)}, tag, get_task("grasp"), SIZE,
                         workers=1, progress=False)
    assert "has no 'phase'" in str(info.value) and "\n" not in str(info.value)


def test_a_corrupt_cache_entry_is_extracted_again(tmp_path, tag):
    enc = save_random_encoders(tmp_path / "enc.pt")
    first = probe_features(enc, tag.urls, tmp_path / "cache")
    for npy in (tmp_path / "cache").glob("*.npy"):
        npy.write_bytes(b"not numpy")
    again = probe_features(enc, tag.urls, tmp_path / "cache")
    assert again.cache == {"tactile": "miss", "vision": "miss"}
    assert np.array_equal(first.features["tactile"], again.features["tactile"])


def test_an_image_that_does_not_decode_is_named(tmp_path, tag):
    from mvitac.errors import UnsafeShardError
    from mvitac.shards import Sample, TarWriter

    samples = list(iter_tar_samples(tag.urls[0]))
    broken = tmp_path / "broken.tar"
    with TarWriter(broken) as tw:
        for s in samples:
            fields = dict(s.fields)
            if s.key == samples[1].key:
                fields[schema.TACTILE] = b"not a jpeg"
            tw.write(Sample(s.key, fields))
    for workers in (0, 1):  # refused from its header by the reader, in a worker or not
        with pytest.raises(UnsafeShardError, match=rf"^sample '{samples[1].key}' .*neither JPEG"):
            extract_features({"tactile": build_backbone("tiny", 3)}, resolve_shards([broken]),
                             get_task("material"), SIZE, workers=workers, progress=False)
