"""The loss curve's chance levels: an InfoNCE term over N keys scores ln N at chance."""

import math

import pytest

from mvitac.model.loss import term_weights
from mvitac.train.metrics import chance_levels, plot_loss_curve


def records(global_batch, terms, steps=(10, 20)):
    return [{"step": s, "samples_seen": s * global_batch, "loss": 1.0,
             **{f"loss_{t}": 0.5 for t in terms}} for s in steps]


@pytest.mark.parametrize("objective, terms, total_terms", [
    ("mvitac", ("vv", "tt", "vt", "tv"), 4), ("inter", ("vt", "tv"), 2),
    ("intra", ("vv", "tt"), 2)])
def test_chance_is_ln_of_the_keys_per_term(objective, terms, total_terms):
    n, per_term, total = chance_levels(records(64, terms), term_weights(objective, 1.0))
    assert n == 64 and per_term == pytest.approx(math.log(64))
    assert total == pytest.approx(total_terms * math.log(64))


def test_lambda_weights_the_inter_terms_at_chance():
    _, per_term, total = chance_levels(records(32, ("vv", "tt", "vt", "tv")),
                                       term_weights("mvitac", 0.5))
    assert total == pytest.approx((2 + 2 * 0.5) * per_term)


def test_no_records_no_chance_line(tmp_path):
    assert chance_levels([]) is None
    metrics = tmp_path / "metrics.jsonl"
    metrics.write_text("")
    assert plot_loss_curve(metrics, tmp_path / "curve.png").stat().st_size > 0
