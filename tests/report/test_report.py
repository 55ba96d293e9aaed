"""``mvitac report``: results.json files merged into the paper's table shapes."""

import json

import pytest
from click.testing import CliRunner

from mvitac.cli.main import report_command
from mvitac.errors import ReportError
from mvitac.report.tables import PAPER, build_report, collect_results, render_markdown
from report_helpers import pretrained, result, write_runs


def sample_runs():
    runs = []
    for modality in ("tactile", "tactile+vision"):
        for method, base in (("MViTac", 0.8), ("random init", 0.4)):
            for task in ("material", "hard_soft", "rough_smooth"):
                runs.append(result(task, modality, method, [base, base + 0.02, base + 0.04],
                                   chance={"material": 0.186, "hard_soft": 0.661,
                                           "rough_smooth": 0.563}[task]))
    runs.append(result("grasp", "tactile+vision", "MViTac", [0.7]))
    return runs


def test_runs_merge_into_table_one_and_two(tmp_path):
    report = build_report(collect_results([write_runs(tmp_path, sample_runs())]))
    t1 = report["tables"]["table1"]
    assert t1["tasks"] == ["material", "hard_soft", "rough_smooth"]
    ours = [(r["method"], r["modality"]) for r in t1["rows"] if r["kind"] == "ours"]
    assert ours == [("random init", "tactile"), ("random init", "tactile+vision"),
                    ("MViTac", "tactile"), ("MViTac", "tactile+vision")]
    chance = t1["rows"][0]
    assert chance["kind"] == "chance" and chance["cells"]["hard_soft"]["mean"] == pytest.approx(66.1)
    mvitac = next(r for r in t1["rows"] if r["method"] == "MViTac" and r["modality"] == "tactile")
    cell = mvitac["cells"]["material"]
    assert cell["mean"] == pytest.approx(82.0) and cell["std"] == pytest.approx(2.0) and cell["n"] == 3
    assert mvitac["paper"] == {"material": 57.6, "hard_soft": 86.2, "rough_smooth": 82.1}
    random_row = next(r for r in t1["rows"] if r["method"] == "random init")
    assert random_row["paper"] == {}  # the paper has no random-init row
    paper_only = {(r["method"], r["modality"]) for r in t1["rows"] if r["kind"] == "paper only"}
    assert ("TAG (CMC)", "tactile+vision") in paper_only and ("MViTac", "tactile") not in paper_only
    t2 = report["tables"]["table2"]
    assert t2["tasks"] == ["grasp"]
    grasp = next(r for r in t2["rows"] if r["kind"] == "ours")
    assert grasp["cells"]["grasp"]["mean"] == pytest.approx(70.0) and grasp["paper"] == {"grasp": 60.3}


def test_markdown_has_the_tables_and_a_labelled_paper_column(tmp_path):
    md = render_markdown(build_report(collect_results([write_runs(tmp_path, sample_runs())])))
    assert "Table I" in md and "Table II" in md
    header = next(line for line in md.splitlines() if line.startswith("| Method"))
    assert header == ("| Method | Modality | Category | Hard/Soft | Rough/Smooth | paper: Category "
                      "| paper: Hard/Soft | paper: Rough/Smooth |")
    assert "| MViTac [2] | tactile+vision | 82.0 ± 2.0 (n=3) | 82.0 ± 2.0 (n=3) | 82.0 ± 2.0 (n=3) " \
           "| 74.9 | 91.8 | 84.1 |" in md
    assert "[1] no pre-training · random init · resnet18 · 64 px · probe: official · weights seed 0" in md
    assert ("[2] mvitac · random init · resnet18 · 150 steps · 64 px · pre-trained on "
            "official/material_train · probe: official · pre-training seed 0") in md
    assert "over linear-probe (classifier) seeds" in md and "several pre-training seeds" in md
    assert "| chance (majority class of the test set) | - | 18.6 | 66.1 | 56.3 | 18.6 | 66.1 | 56.3 |" in md
    assert "TAG (CMC) (paper only)" in md
    plain = render_markdown(build_report(collect_results([tmp_path]), paper=False))
    assert "paper" not in plain.split("\n\n")[1]


def test_published_numbers_are_the_papers():
    table1 = {(m, mod): v for m, mod, v in PAPER["table1"]}
    assert table1[("SSVTP (InfoNCE)", "tactile")] == {"material": 46.1, "hard_soft": 79.7,
                                                      "rough_smooth": 75.8}
    assert table1[("ResNet18 supervised", "tactile")]["hard_soft"] == 89.1
    assert [v["grasp"] for _, _, v in PAPER["table2"]] == [56.3, 60.3, 73.1]


def test_rows_carry_provenance_and_never_merge_across_it(tmp_path):
    runs = [result("material", "tactile", "MViTac", [0.5], encoders=pretrained(steps=40)),
            result("material", "tactile", "MViTac", [0.7], encoders=pretrained(steps=150)),
            result("hard_soft", "tactile", "MViTac", [0.9], encoders=pretrained(steps=150))]
    table = build_report(collect_results([write_runs(tmp_path, runs)]))["tables"]["table1"]
    ours = {r["method"]: r for r in table["rows"] if r["kind"] == "ours"}
    assert set(ours) == {"MViTac (steps 40)", "MViTac (steps 150)"}
    assert ours["MViTac (steps 40)"]["cells"]["material"]["mean"] == pytest.approx(50.0)
    assert ours["MViTac (steps 40)"]["cells"]["hard_soft"] is None  # not merged with 150 steps
    assert ours["MViTac (steps 150)"]["cells"]["hard_soft"]["mean"] == pytest.approx(90.0)
    prov = ours["MViTac (steps 150)"]["provenance"]
    assert {k: prov[k] for k in ("objective", "init", "backbone", "steps", "image_size",
                                 "split_set", "pretrain_seed")} == {
        "objective": "mvitac", "init": "random", "backbone": "resnet18", "steps": 150,
        "image_size": 64, "split_set": "official", "pretrain_seed": 0}
    assert ours["MViTac (steps 150)"]["cells"]["material"]["spread"].startswith("one classifier")


def test_each_ablation_row_says_whether_it_reproduces_the_papers_ordering(tmp_path):
    """Paired over three pre-training seeds: inter-modal only is below MViTac by 10-30 points in
    every seed of every cell; intra-only is below in one cell, above in one and mixed in one."""
    runs = []
    for task, inter, intra in (("material", -0.3, -0.2), ("hard_soft", -0.1, 0.15),
                               ("rough_smooth", -0.2, None)):
        for seed, jitter in enumerate((0.0, 0.02, -0.01)):
            runs += [result(task, "tactile", "MViTac", [0.6 + jitter], encoders=pretrained(seed=seed)),
                     result(task, "tactile", "inter-modal only (SSVTP-style)",
                            [0.6 + inter + jitter / 2], encoders=pretrained("inter", seed=seed))]
            mixed = (-0.05, 0.05, 0.0)[seed] if intra is None else intra
            runs.append(result(task, "tactile", "intra-modal only", [0.6 + mixed + jitter / 2],
                               encoders=pretrained("intra", seed=seed)))
    table = build_report(collect_results([write_runs(tmp_path, runs)]))["tables"]["table1"]
    notes = {r["method"]: r["paper_ordering"] for r in table["rows"] if r["kind"] == "ours"}
    assert notes["inter-modal only (SSVTP-style)"].endswith(
        "reproduced: holds in 3, not shown in 0, reversed in 0 of 3 cells (paired over 3 seeds)")
    assert "SSVTP" in notes["inter-modal only (SSVTP-style)"]
    assert notes["intra-modal only"].endswith(
        "not shown to hold: holds in 1, not shown in 1, reversed in 1 of 3 cells (paired over 3 seeds)")
    assert "publishes no intra-only row" in notes["intra-modal only"]
    md = render_markdown(build_report(collect_results([tmp_path])))
    assert "- intra-modal only (tactile): the paper publishes no intra-only row" in md
    # by hand: differences -15, -14, -15.5 points; mean -14.83, std 0.764, t(2) = 4.303
    assert ("MViTac above intra-modal only · tactile · Hard/Soft: -14.8 points [-16.7, -12.9], "
            "0/3 seeds above: reversed") in md


def test_conflicts_are_errors(tmp_path):
    twice = [result("material", "tactile", "MViTac", [0.5]), result("material", "tactile", "MViTac", [0.6])]
    with pytest.raises(ReportError, match="two results for MViTac"):
        build_report(collect_results([write_runs(tmp_path / "a", twice)]))
    mixed = [result("material", "tactile", "MViTac", [0.5]),
             result("material", "tactile", "random init", [0.4], test_sha="other")]
    with pytest.raises(ReportError, match="different test"):
        build_report(collect_results([write_runs(tmp_path / "b", mixed)]))


def test_command_prints_and_writes(tmp_path):
    write_runs(tmp_path / "runs", sample_runs())
    out = tmp_path / "report"
    res = CliRunner().invoke(report_command, [str(tmp_path / "runs"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "Table I" in res.output
    assert json.loads((out / "results.json").read_text())["tables"]["table1"]["rows"]
    assert (out / "results.md").read_text().startswith("## Table I")
    # a report written inside the runs' folder is not read back as a probe's results
    again = CliRunner().invoke(report_command, [str(tmp_path / "runs"), "--out",
                                                str(tmp_path / "runs" / "tables")])
    assert again.exit_code == 0, again.output
    third = CliRunner().invoke(report_command, [str(tmp_path / "runs")])
    assert third.exit_code == 0 and third.output == res.output.split("\nwritten:")[0]
    missing = CliRunner().invoke(report_command, [str(tmp_path / "nothing")])
    assert missing.exit_code == 1 and "Traceback" not in missing.output


def test_real_probe_results_fill_the_table(tmp_path):
    from mvitac.probe import ProbeConfig, probe
    from mvitac.report.tables import build_tables, write_tables
    from probe_helpers import tag_split

    train = tag_split(tmp_path, "train", 0, 4, frames=2)
    test = tag_split(tmp_path, "test", 4, 4, frames=2)
    runs = []
    for modality in ("tactile", "tactile+vision"):
        for task in ("material", "hard_soft"):
            out = tmp_path / "probes" / f"{task}-{modality}"
            r = probe(ProbeConfig(encoders="random", arch="tiny", train=train, test=test, task=task,
                                  modality=modality, out=str(out), epochs=2, image_size=32,
                                  workers=0, progress=False, cache_dir=str(tmp_path / "cache")))
            runs.append((out, r))
    tables = build_tables([out for out, _ in runs])
    rows = {(row["method"], row["modality"]): row for row in tables["tables"]["table1"]["rows"]}
    for out, r in runs:
        cell = rows[("random init", r["modality"])]["cells"][r["task"]]
        assert cell["mean"] == pytest.approx(100 * r["accuracy"]["mean"])
        assert cell["source"] == str(out / "results.json")
    assert rows[("random init", "tactile")]["cells"]["rough_smooth"] is None
    assert "table2" not in tables["tables"]  # no grasp run
    md, js = write_tables(tables, tmp_path / "demo")
    assert md.name == "results.md" and json.loads(js.read_text()) == tables


@pytest.mark.parametrize("change, expected", [
    (lambda r: r.update(format=99), "format 99, this mvitac reads 1"),
    (lambda r: r["accuracy"].update(mean="high"), "is not a number"),
])
def test_a_results_json_the_tables_cannot_use_is_one_line(tmp_path, change, expected):
    """A string mean was a ValueError traceback; an unknown format was reported as if known."""
    r = result("material", "tactile", "random init", [0.5])
    change(r)
    write_runs(tmp_path, [r])
    run = CliRunner().invoke(report_command, [str(tmp_path)])
    assert run.exit_code == 1 and expected in run.output and "Traceback" not in run.output
