"""The linear classifier, the metrics and the validation split, on synthetic features."""

import functools

import numpy as np
import pytest
import torch

from mvitac.probe import evaluate
from mvitac.probe.linear import BEST_VALIDATION, FINAL_EPOCH, LinearOptions, fit_epochs, predict, train_linear
from mvitac.probe.validation import carve_validation
from probe_helpers import gaussian_blobs

blobs = functools.partial(gaussian_blobs, spread=0.3, centre_scale=3)


def numpy_predict(model, x):
    """Independent of the module's forward: logits = x Wᵀ + b (dropout is identity at test)."""
    w = model.linear.weight.detach().numpy()
    b = model.linear.bias.detach().numpy()
    return np.argmax(x @ w.T + b, axis=1)


def test_separable_features_reach_high_accuracy():
    x, y = blobs(40, 4)
    xt, yt = blobs(20, 4, seed=0)
    trained = train_linear(x, y, 4, LinearOptions(epochs=40, lr=1e-2, batch_size=32), seed=0)
    assert evaluate.top1(predict(trained.model, xt), yt) >= 0.95


def test_random_labels_stay_near_chance():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(400, 16)).astype(np.float32)
    y = rng.integers(0, 2, 400)
    xt = rng.normal(size=(400, 16)).astype(np.float32)
    yt = rng.integers(0, 2, 400)
    trained = train_linear(x, y, 2, LinearOptions(epochs=20, lr=1e-2, batch_size=64), seed=0)
    assert abs(evaluate.top1(predict(trained.model, xt), yt) - 0.5) < 0.1


def test_binary_task_has_two_outputs_and_material_twenty():
    x, y = blobs(5, 2)
    assert train_linear(x, y, 2, LinearOptions(epochs=1), 0).model.linear.out_features == 2
    x, y = blobs(2, 20)
    assert train_linear(x, y, 20, LinearOptions(epochs=1), 0).model.linear.out_features == 20


def test_defaults_are_the_papers():
    options = LinearOptions()
    assert (options.epochs, options.lr, options.dropout) == (60, 1e-4, 0.2)


def test_without_validation_the_final_epoch_is_reported():
    x, y = blobs(20, 3)
    trained = train_linear(x, y, 3, LinearOptions(epochs=7, lr=1e-2, batch_size=16), seed=3)
    assert trained.rule == FINAL_EPOCH and trained.selected_epoch == 7
    # the returned model is the one after epoch 7: training 7 epochs again gives the same weights,
    # and its predictions match an independent numpy evaluation
    again = train_linear(x, y, 3, LinearOptions(epochs=7, lr=1e-2, batch_size=16), seed=3)
    assert torch.equal(trained.model.linear.weight, again.model.linear.weight)
    shorter = train_linear(x, y, 3, LinearOptions(epochs=6, lr=1e-2, batch_size=16), seed=3)
    assert not torch.equal(trained.model.linear.weight, shorter.model.linear.weight)
    xt, _ = blobs(10, 3, seed=5)
    assert np.array_equal(predict(trained.model, xt), numpy_predict(trained.model, xt))


def test_validation_selection_never_depends_on_test_labels():
    x, y = blobs(30, 3, spread=2.0)
    xv, yv = blobs(10, 3, seed=0, spread=2.0)
    trained = train_linear(x, y, 3, LinearOptions(epochs=15, lr=1e-3, batch_size=16), seed=0,
                           validation=(xv, yv))
    assert trained.rule == BEST_VALIDATION
    val_acc = [h["val_accuracy"] for h in trained.history]
    assert trained.selected_epoch == 1 + int(np.argmax(val_acc))  # earliest best epoch
    # the selected model reproduces its recorded validation accuracy
    assert evaluate.top1(predict(trained.model, xv), yv) == max(val_acc)


def test_seeds_are_deterministic_and_distinct():
    x, y = blobs(10, 2)
    a = train_linear(x, y, 2, LinearOptions(epochs=2), seed=0).model.linear.weight
    b = train_linear(x, y, 2, LinearOptions(epochs=2), seed=0).model.linear.weight
    c = train_linear(x, y, 2, LinearOptions(epochs=2), seed=1).model.linear.weight
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_per_class_accuracy_chance_and_confusion_by_hand():
    labels = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2, 2])
    predicted = np.array([0, 1, 0, 1, 0, 2, 2, 0, 2, 1])
    # class 0: 2 of 3; class 1: 1 of 2; class 2: 3 of 5; class 3 absent
    assert evaluate.per_class_accuracy(predicted, labels, 4) == [2 / 3, 1 / 2, 3 / 5, None]
    assert evaluate.top1(predicted, labels) == 0.6
    assert evaluate.chance_rate(labels, 4) == {"rate": 0.5, "majority_class": 2}
    matrix = evaluate.confusion_matrix(predicted, labels, 4)
    assert matrix[0] == [2, 1, 0, 0] and matrix[2] == [1, 1, 3, 0] and matrix[3] == [0, 0, 0, 0]


def test_mean_std_is_the_sample_std():
    summary = evaluate.mean_std([0.5, 0.7, 0.9])
    assert summary["mean"] == pytest.approx(0.7) and summary["std"] == pytest.approx(0.2)
    assert evaluate.mean_std([0.4])["std"] == 0.0
    assert evaluate.mean_per_class([[1.0, None], [0.5, None]]) == [0.75, None]


def test_validation_is_carved_by_whole_episodes():
    episodes = [f"v{i // 5}" for i in range(50)]  # 10 episodes of 5 samples
    mask = carve_validation(episodes, 0.2)
    val = {e for e, m in zip(episodes, mask) if m}
    train = {e for e, m in zip(episodes, mask) if not m}
    assert val and train and not (val & train)
    assert mask.sum() == 10  # two whole episodes reach 20 %
    assert np.array_equal(mask, carve_validation(episodes, 0.2))  # deterministic


def test_epoch_selection_keeps_the_earliest_best_validation_epoch_weights():
    model = torch.nn.Linear(1, 1, bias=False)
    scripted = iter([0.2, 0.5, 0.5, 0.3])  # best at epoch 2 (tied with 3), final epoch worse

    def train_epoch(epoch):
        with torch.no_grad():
            model.weight.fill_(float(epoch))  # the weights say which epoch produced them
        return 1.0 / epoch

    selected, history = fit_epochs(model, range(1, 5), train_epoch, lambda: next(scripted))
    assert selected == 2 and model.weight.item() == 2.0
    assert [h["val_accuracy"] for h in history] == [0.2, 0.5, 0.5, 0.3]
    assert [h["train_loss"] for h in history] == [1.0, 0.5, 1 / 3, 0.25]

    selected, history = fit_epochs(model, range(1, 5), train_epoch)  # no validation: the last
    assert selected == 4 and model.weight.item() == 4.0 and "val_accuracy" not in history[0]
