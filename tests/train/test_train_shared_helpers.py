"""The helpers the trainer shares with the probe and the reader: derived seeds, --device values,
remote URLs, sample counts and worker error messages."""

import hashlib

import pytest
import torch

from mvitac.errors import DeviceError, one_line_message
from mvitac.runtime.distributed import resolve_device
from mvitac.runtime.seeding import derive_seed, seeded
from mvitac.shards import resolve_shards
from mvitac.shards.model import is_remote
from mvitac.train.data import segment_seed
from train_helpers import write_shards


def test_derived_seeds_are_a_sha256_of_the_parts():
    expected = int.from_bytes(hashlib.sha256(b"views:7:1:0").digest()[:4], "little") & 0x7FFFFFFF
    assert derive_seed("views", 7, 1, 0) == expected
    # the segment seed kept its values: sha256("mvitac-train:<seed>:<step>")
    manual = hashlib.sha256(b"mvitac-train:0:3").digest()
    assert segment_seed(0, 3) == int.from_bytes(manual[:4], "little") & 0x7FFFFFFF
    # no arithmetic collisions: rank 1 / worker 0 and rank 0 / worker 1000 differ
    assert derive_seed("shard-stream", 1, 0) != derive_seed("shard-stream", 0, 1000)
    assert 0 <= derive_seed("x") < 2 ** 31


def test_seeded_blocks_repeat_and_leave_the_global_rng_alone():
    torch.manual_seed(123)
    outside = torch.get_rng_state()
    with seeded(5, "cpu"):
        a = torch.rand(3)
    with seeded(5, torch.device("cpu")):
        b = torch.rand(3)
    assert torch.equal(a, b) and torch.equal(torch.get_rng_state(), outside)


def test_device_values_are_the_same_for_trainer_and_probe():
    assert resolve_device("cpu") == torch.device("cpu")
    if not torch.cuda.is_available():
        assert resolve_device("auto") == torch.device("cpu")
        for value in ("cuda", "cuda:1"):
            with pytest.raises(DeviceError, match="CUDA is not available"):
                resolve_device(value)
    else:
        assert resolve_device("cuda", local_rank=0) == torch.device("cuda", 0)
        assert resolve_device("cuda:0") == torch.device("cuda", 0)
    for value in ("gpu", "cuda:x", "mps"):
        with pytest.raises(DeviceError, match="unknown device"):
            resolve_device(value)


def test_remote_urls_and_sample_counts(tmp_path):
    assert is_remote("https://host/a.tar") and is_remote("pipe:curl -s x") and is_remote("s3://b/a")
    assert not is_remote(tmp_path / "a.tar") and not is_remote("shards/train-000000.tar")
    shards = write_shards(tmp_path / "s", "tag", samples=7, shards=2)
    assert resolve_shards(shards).count == 7  # no manifest: from the tar headers
    assert resolve_shards([str(shards[0]), "https://host/a.tar"]).count is None
    bad = tmp_path / "bad.tar"
    bad.write_bytes(b"not a tar")
    with pytest.raises(ValueError, match="cannot read shard .*bad.tar"):
        resolve_shards([bad])


def test_worker_errors_keep_their_last_line_without_the_type():
    wrapped = ValueError("Caught ValueError in DataLoader worker process 0.\nOriginal Traceback "
                         "(most recent call last):\n  File \"x.py\", line 1, in f\n"
                         "mvitac.probe.config.ProbeError: sample 'k' lacks tactile.jpg\n")
    assert one_line_message(wrapped) == "sample 'k' lacks tactile.jpg"
    assert one_line_message(ValueError("plain message")) == "plain message"
    assert one_line_message(KeyError()) == "KeyError"
