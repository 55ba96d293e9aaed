"""No colour shortcut in the synthetic Touch-and-Go camera images: a linear classifier on the six
colour statistics of a converted vision image (per-channel mean and std) must stay near the
majority-class rate on every TAG task. (The generator once painted each material in its own
hue: these six numbers solved material, hard/soft and rough/smooth up to the label-noise cap.)"""

from __future__ import annotations

import io
import json
import tarfile

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from mvitac.cli.convert_tag import tag_command
from mvitac.synthetic.tag import generate_tag

# Enough touches that a real shortcut shows: 16 videos x 3 touches, a quarter of them in test.
COLOUR_SET = dict(videos=16, frames=90)
SLACK = 0.12  # above the majority rate; the old generator was 40-70 points above it
TASKS = {"material": ("material_train", "material_test"),
         "hard_soft": ("material_train", "material_test"),
         "rough_smooth": ("rough_train", "rough_test")}


@pytest.fixture(scope="module")
def official(tmp_path_factory):
    root = tmp_path_factory.mktemp("colour")
    raw, splits = generate_tag(root / "raw", seed=0, **COLOUR_SET)
    result = CliRunner().invoke(tag_command, [str(raw), str(root / "out"), "--splits", str(splits),
                                              "--split-set", "official"])
    assert result.exit_code == 0, result.output
    return root / "out" / "tag" / "official"


def colour_statistics(folder, split):
    """(N x 6 per-channel mean and std of vision.jpg, list of the sample jsons), read with
    tarfile and PIL only."""
    images, metas = {}, {}
    for path in sorted(folder.glob(f"{split}-*.tar")):
        with tarfile.open(path) as tar:
            for member in tar:
                key, _, field = member.name.partition(".")
                data = tar.extractfile(member).read()
                if field == "vision.jpg":
                    rgb = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), np.float64)
                    images[key] = np.concatenate([rgb.mean((0, 1)), rgb.std((0, 1))])
                elif field == "json":
                    metas[key] = json.loads(data)
    keys = sorted(images)
    return np.stack([images[k] for k in keys]), [metas[k] for k in keys]


def fit_softmax(x, y, classes, l2=1e-3, steps=2000, lr=0.5):
    """Multinomial logistic regression by full-batch gradient descent on standardised inputs."""
    mean, std = x.mean(0), x.std(0) + 1e-9
    z = (x - mean) / std
    w, b = np.zeros((x.shape[1], classes)), np.zeros(classes)
    onehot = np.eye(classes)[y]
    for _ in range(steps):
        logits = z @ w + b
        p = np.exp(logits - logits.max(1, keepdims=True))
        p /= p.sum(1, keepdims=True)
        w -= lr * (z.T @ (p - onehot) / len(y) + l2 * w)
        b -= lr * (p - onehot).mean(0)
    return lambda x_new: np.argmax(((x_new - mean) / std) @ w + b, axis=1)


def test_the_reference_classifier_finds_a_colour_code():
    """The classifier used below does find a label written in colour statistics."""
    rng = np.random.default_rng(0)
    y = rng.integers(0, 5, 400)
    x = rng.normal(0, 3, (400, 6)) + 4 * y[:, None]
    predict = fit_softmax(x[:300], y[:300], 5)
    assert np.mean(predict(x[300:]) == y[300:]) > 0.8


@pytest.mark.parametrize("task", list(TASKS))
def test_colour_statistics_give_no_label(official, task):
    train_split, test_split = TASKS[task]
    x_train, m_train = colour_statistics(official, train_split)
    x_test, m_test = colour_statistics(official, test_split)
    pairs = [(x, m[task]) for x, m in zip(x_train, m_train) if m[task] is not None]
    x_tr, y_tr = np.stack([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    test = [(x, m[task]) for x, m in zip(x_test, m_test) if m[task] is not None]
    x_te, y_te = np.stack([p[0] for p in test]), np.array([p[1] for p in test])
    classes = int(max(y_tr.max(), y_te.max())) + 1
    accuracy = float(np.mean(fit_softmax(x_tr, y_tr, classes)(x_te) == y_te))
    majority = np.bincount(y_te).max() / len(y_te)
    assert accuracy <= majority + SLACK, (task, accuracy, majority)
