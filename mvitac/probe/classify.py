"""The classifier stage of a probe, on features already extracted: one classifier per seed under
the configured protocol (fair or paper), the test set evaluated once per seed, and what each
classifier ended on (final training loss, a constant classifier flagged)."""

from __future__ import annotations

from . import evaluate, fair
from .config import ProbeConfig
from .linear import LinearOptions, predict, train_linear
from .validation import validation_split


def _paper_seed(config, task, x_train, y_train, mask, seed, device):
    """(``TrainedLinear``, the samples it was fit on) under the paper protocol."""
    options = LinearOptions(config.epochs, config.lr, config.batch_size, config.dropout)
    validation, fit = None, (x_train, y_train)
    if mask is not None:  # fit on the rest of train
        validation, fit = (x_train[mask], y_train[mask]), (x_train[~mask], y_train[~mask])
    return train_linear(*fit, task.num_classes, options, seed, validation, device), fit


def classify(config: ProbeConfig, task, train: tuple, test: tuple, device) -> dict:
    """``train`` = (features, labels, episodes), ``test`` = (features, labels). Returns
    ``per_seed``, ``epoch_selection``, ``protocol`` and, with a validation split,
    ``validation`` and the training part's counts (``fit``)."""
    x_train, y_train, episodes = train
    x_test, y_test = test
    mask, validation = validation_split(episodes, config.val_fraction)
    per_seed, rule, out = [], None, {"protocol": config.protocol}
    for seed in config.seeds:
        if config.protocol == "fair":
            options = fair.FairOptions(config.epochs, config.lr, config.batch_size,
                                       tuple(config.l2_grid))
            trained = fair.train_fair(x_train, y_train, task.num_classes, options, seed, mask,
                                      device)
            model, fit_data, rule = trained.model, (x_train, y_train), fair.RULE
            selected, history = trained.epochs, trained.history
            chosen = {"l2": trained.l2, "epochs": trained.epochs, "grid": trained.grid}
        else:
            trained, fit_data = _paper_seed(config, task, x_train, y_train, mask, seed, device)
            model, rule = trained.model, trained.rule
            selected, history, chosen = trained.selected_epoch, trained.history, None
        predicted = predict(model, x_test, device)  # the test set, once, after training
        result = evaluate.seed_result(seed, predicted, y_test, task.num_classes, selected, history)
        result.update(fair.final_state(model, *fit_data, predicted, device))
        if chosen is not None:
            result["selection"] = chosen
        per_seed.append(result)
    out.update(per_seed=per_seed, epoch_selection=rule,
               constant_classifier_seeds=sum(r["constant_classifier"] for r in per_seed))
    if validation is not None:
        out["validation"] = validation
        if config.protocol == "paper":  # the classifier was fit on the rest only
            out["fit"] = {"count": int((~mask).sum()),
                          "class_counts": evaluate.class_counts(y_train[~mask], task.num_classes),
                          "episodes": len(set(episodes) - set(validation["episode_ids"]))}
    return out
