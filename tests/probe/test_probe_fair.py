"""The fair probe: standardised with training statistics, (L2, epochs) chosen on validation, refit
on all of train; what it ends on (training loss, constant classifier) is reported."""

import functools

import numpy as np
import pytest
import torch

from mvitac.probe import evaluate, fair
from mvitac.probe.config import ProbeConfig
from mvitac.probe.linear import LinearOptions, predict, train_linear
from probe_helpers import gaussian_blobs

OPTIONS = fair.FairOptions(epochs=20, lr=1e-2, batch_size=32, l2_grid=(1e-3, 1e-1))

blobs = functools.partial(gaussian_blobs, spread=1.0, centre_scale=1)


def episodes_mask(n, every=4):
    """A validation mask of whole pseudo-episodes: every ``every``-th block of 5 samples."""
    return (np.arange(n) // 5) % every == 0


def test_predictions_are_the_standardised_linear_map_of_the_training_statistics():
    x, y = blobs(30, 3)
    xt, _ = blobs(10, 3, seed=4)
    trained = fair.train_fair(x, y, 3, OPTIONS, 0, episodes_mask(len(y)))
    mean, std = x.mean(0), x.std(0)  # all of train (the refit), never the test features
    np.testing.assert_allclose(trained.model.mean.numpy(), mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(trained.model.scale.numpy(), std, rtol=1e-4)
    w = trained.model.linear.weight.detach().numpy()
    b = trained.model.linear.bias.detach().numpy()
    by_hand = np.argmax(((xt - mean) / std) @ w.T + b, axis=1)
    assert np.array_equal(predict(trained.model, xt), by_hand)


def test_the_scale_of_the_features_does_not_matter():
    """An encoder whose features are 100 times smaller gets the same classifier decisions; under
    the paper's fixed protocol it cannot move its logits and ends on one class."""
    x, y = blobs(40, 2, spread=1.5)
    xt, yt = blobs(20, 2, seed=7, spread=1.5)
    mask = episodes_mask(len(y))
    big = fair.train_fair(x, y, 2, OPTIONS, 0, mask)
    small = fair.train_fair(x / 100, y, 2, OPTIONS, 0, mask)
    assert (big.l2, big.epochs) == (small.l2, small.epochs)
    agree = np.mean(predict(big.model, xt) == predict(small.model, xt / 100))
    assert agree > 0.97
    paper = train_linear(x / 1000, y, 2, LinearOptions(epochs=3), seed=0)
    state = fair.final_state(paper.model, x / 1000, y, predict(paper.model, xt / 1000))
    assert state["constant_classifier"] and state["predicted_classes"] == 1


def test_the_choice_is_the_best_validation_entry_with_ties_to_the_simpler_classifier():
    x, y = blobs(30, 4, spread=2.0)
    trained = fair.train_fair(x, y, 4, OPTIONS, 1, episodes_mask(len(y)))
    assert {g["l2"] for g in trained.grid} == {1e-3, 1e-1}
    assert {g["epochs"] for g in trained.grid} == {5, 10, 20}
    best = max(g["val_accuracy"] for g in trained.grid)
    ties = [g for g in trained.grid if g["val_accuracy"] == best]
    top_l2 = max(g["l2"] for g in ties)
    expected = min(g["epochs"] for g in ties if g["l2"] == top_l2)
    assert (trained.l2, trained.epochs) == (top_l2, expected)
    assert len(trained.history) == trained.epochs  # the refit ran the chosen epoch count


def test_the_grid_trains_each_l2_weight_as_if_alone():
    x, y = blobs(20, 2)
    z = torch.from_numpy(x)
    labels = torch.from_numpy(y)
    got = {}

    def keep(tag):
        return lambda epoch, models: got.setdefault(tag, models)

    fair.fit_grid(z, labels, 2, [1e-3, 1.0], OPTIONS, 3, [7], keep("both"))
    fair.fit_grid(z, labels, 2, [1.0], OPTIONS, 3, [7], keep("alone"))
    torch.testing.assert_close(got["both"][1].linear.weight, got["alone"][0].linear.weight)
    assert not torch.allclose(got["both"][0].linear.weight, got["both"][1].linear.weight)


def test_final_training_loss_is_the_cross_entropy_by_hand():
    x, y = blobs(15, 3)
    trained = fair.train_fair(x, y, 3, OPTIONS, 0, episodes_mask(len(y)))
    state = fair.final_state(trained.model, x, y, predict(trained.model, x))
    w = trained.model.linear.weight.detach().numpy().astype(np.float64)
    b = trained.model.linear.bias.detach().numpy().astype(np.float64)
    logits = ((x - x.mean(0)) / x.std(0)) @ w.T + b
    logp = logits - logits.max(1, keepdims=True)
    logp -= np.log(np.exp(logp).sum(1, keepdims=True))
    assert state["final_train_loss"] == pytest.approx(-logp[np.arange(len(y)), y].mean(), rel=1e-4)
    assert state["train_accuracy"] == evaluate.top1(np.argmax(logits, 1), y)
    assert not state["constant_classifier"]


def test_one_class_in_train_is_flagged_constant():
    x, _ = blobs(10, 2)
    y = np.zeros(len(x), np.int64)
    trained = fair.train_fair(x, y, 2, OPTIONS, 0, episodes_mask(len(y)))
    assert fair.final_state(trained.model, x, y, predict(trained.model, x))["constant_classifier"]


def test_protocol_defaults():
    common = dict(encoders="random", train=["a.tar"], test=["b.tar"])
    fair_config = ProbeConfig(task="material", **common).resolved()
    assert (fair_config.protocol, fair_config.epochs, fair_config.lr,
            fair_config.val_fraction) == ("fair", 100, 1e-3, 0.2)
    paper = ProbeConfig(task="material", protocol="paper", **common).resolved()
    assert (paper.epochs, paper.lr, paper.dropout, paper.val_fraction) == (60, 1e-4, 0.2, None)
    supervised = ProbeConfig(task="material", supervised=True, **common).resolved()
    assert (supervised.epochs, supervised.lr) == (60, 1e-4)
