"""The ``--supervised`` baseline: backbones trained end to end with labels."""

import torch

from mvitac.probe import ProbeConfig, probe
from mvitac.probe.backbones import resolve_encoders
from mvitac.probe.supervised import SupervisedNet, scan_labels
from mvitac.shards import resolve_shards
from mvitac.shards.tasks import get_task
from probe_helpers import save_random_encoders, tag_split


def test_supervised_network_concatenates_tactile_and_vision():
    enc = resolve_encoders("random", 3, arch="tiny")
    both = SupervisedNet(enc.tactile, enc.vision, num_classes=2, dropout=0.2)
    assert both.head.linear.in_features == 128 and both.head.linear.out_features == 2
    logits = both.eval()(torch.rand(3, 3, 32, 32), torch.rand(3, 3, 32, 32))
    assert logits.shape == (3, 2)
    alone = SupervisedNet(enc.tactile, None, num_classes=20, dropout=0.2)
    assert alone.head.linear.in_features == 64


def test_supervised_run_trains_end_to_end(tmp_path):
    train = tag_split(tmp_path, "train", 0, 8, frames=3, rough_null_every=4)
    test = tag_split(tmp_path, "test", 8, 4, frames=3)
    labels, episodes, excluded = scan_labels(resolve_shards(train), get_task("rough_smooth"), "")
    assert len(labels) == 18 and excluded == {"rough_smooth is null": 6}
    assert len(set(episodes.values())) == 6
    enc = save_random_encoders(tmp_path / "enc.pt")
    before = torch.load(enc, weights_only=True)["tactile"]["features.0.weight"].clone()
    r = probe(ProbeConfig(encoders=str(enc), train=train, test=test, task="rough_smooth",
                          modality="tactile+vision", supervised=True, epochs=3, lr=1e-3,
                          batch_size=8, image_size=32, workers=0, progress=False,
                          val_fraction=0.25, out=str(tmp_path / "out")))
    assert r["method"] == "supervised" and r["supervised"] is True
    assert r["train"]["count"] + r["validation"]["count"] == 18
    assert r["test"]["count"] == 12 and 0 <= r["accuracy"]["mean"] <= 1
    assert r["epoch_selection"].startswith("best validation")
    assert len(r["per_seed"][0]["history"]) == 3
    # the encoders file is only the initialisation: it is not modified
    assert torch.equal(torch.load(enc, weights_only=True)["tactile"]["features.0.weight"], before)
    assert (tmp_path / "out" / "results.json").is_file()


def test_training_changes_a_copy_of_the_backbones_not_the_initialisation(tmp_path):
    from mvitac.probe.supervised import train_supervised

    train = resolve_shards(tag_split(tmp_path, "train", 0, 4, frames=2))
    test = resolve_shards(tag_split(tmp_path, "test", 4, 4, frames=2))
    task = get_task("hard_soft")
    labels, _, _ = scan_labels(train, task, "")
    test_labels, _, _ = scan_labels(test, task, "")
    initial = resolve_encoders("random", 3, arch="tiny")
    before = {k: v.clone() for k, v in initial.tactile.state_dict().items()}
    config = ProbeConfig(encoders="random", train=train.urls, test=test.urls, task="hard_soft",
                         modality="tactile", epochs=2, lr=1e-2, batch_size=4, image_size=32,
                         workers=0, progress=False)
    result, model = train_supervised(config, task, initial, labels, {}, test_labels, train, test,
                                     seed=0, device=torch.device("cpu"))
    trained = model.tactile.state_dict()
    assert any(not torch.equal(before[k], trained[k]) for k in before)  # end to end: it learned
    assert all(torch.equal(before[k], v) for k, v in initial.tactile.state_dict().items())
    assert model.vision is None and result["selected_epoch"] == 2
