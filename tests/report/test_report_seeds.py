"""Cells over pre-training seeds and paired claims, against hand computations."""

import json

import pytest

from mvitac.report.seeds import mean_ci, paired, seed_cell, t975, verdict
from mvitac.report.tables import build_report, collect_results, render_markdown
from report_helpers import pretrained, result, write_runs


def entry(seed, mean, constant=0):
    return {"seed": seed, "mean": mean, "std": 0.0, "n": 1, "spread": "one", "source": f"s{seed}",
            "constant": constant}


def test_t_interval_by_hand():
    assert t975(2) == 4.303 and t975(1000) == 1.96
    mean, std, ci = mean_ci([50.0, 60.0, 70.0])
    assert (mean, std) == (60.0, 10.0)
    assert ci == pytest.approx([60 - 4.303 * 10 / 3 ** 0.5, 60 + 4.303 * 10 / 3 ** 0.5])
    assert mean_ci([42.0]) == (42.0, 0.0, None)


def test_a_cell_is_the_mean_over_seeds_in_seed_order():
    cell = seed_cell([entry(2, 70.0), entry(0, 50.0, constant=1), entry(1, 60.0)])
    assert cell["seeds"] == [50.0, 60.0, 70.0] and cell["seed_ids"] == [0, 1, 2]
    assert cell["mean"] == 60.0 and cell["n"] == 3 and cell["constant"] == 1
    assert cell["ci95"] == pytest.approx(mean_ci([50, 60, 70])[2])
    single = seed_cell([entry(0, 55.0)])
    assert single["ci95"] is None and single["seeds"] == [55.0]


def test_paired_differences_by_seed_index_and_the_verdicts():
    a = seed_cell([entry(0, 60.0), entry(1, 70.0), entry(2, 65.0)])
    b = seed_cell([entry(0, 50.0), entry(1, 62.0), entry(2, 57.0)])
    c = paired(a, b)
    assert c["diffs"] == [10.0, 8.0, 8.0] and c["wins"] == 3 and c["n"] == 3
    assert c["pairs"] == [[0, 0], [1, 1], [2, 2]]
    assert c["ci95"] == pytest.approx(mean_ci([10, 8, 8])[2]) and c["verdict"] == "holds"
    assert paired(b, a)["verdict"] == "reversed"
    noisy = seed_cell([entry(0, 40.0), entry(1, 80.0), entry(2, 60.0)])
    assert paired(noisy, b)["verdict"] == "not shown"  # 2 of 3 above, the interval spans 0
    assert paired(a, None) is None
    assert verdict(None) == "not shown" and verdict([0.5, 2.0]) == "holds"


def test_the_report_pairs_mvitac_with_random_init_seed_by_seed(tmp_path):
    runs = []
    for seed, (ours, base) in enumerate(((0.80, 0.50), (0.70, 0.55), (0.75, 0.45))):
        runs.append(result("material", "tactile", "MViTac", [ours], encoders=pretrained(seed=seed)))
        runs.append(result("material", "tactile", "random init", [base],
                           encoders={"kind": "random", "arch": "resnet18", "seed": seed}))
    report = build_report(collect_results([write_runs(tmp_path, runs)]))
    table = report["tables"]["table1"]
    row = next(r for r in table["rows"] if r["method"] == "MViTac")
    cell = row["cells"]["material"]
    assert cell["seeds"] == pytest.approx([80.0, 70.0, 75.0]) and cell["mean"] == pytest.approx(75.0)
    assert row["provenance"]["pretrain_seed"] == [0, 1, 2]
    claim = next(c for c in table["claims"] if c["lower"] == "random init")
    assert claim["diffs"] == pytest.approx([30.0, 15.0, 30.0]) and claim["verdict"] == "holds"
    md = render_markdown(report)
    assert "| MViTac [2] | tactile | 75.0 [62.6, 87.4] (3 seeds) |" in md
    # by hand: differences 30, 15, 30; mean 25, std 8.66, half-width 4.303 * 8.66 / sqrt 3 = 21.5
    assert "MViTac above random init · tactile · Category: +25.0 points [+3.5, +46.5], 3/3" in md
    assert json.loads(json.dumps(report)) == report  # plain json
