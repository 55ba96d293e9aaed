"""The reduced demo end to end: every artefact, every row's provenance, cells over seeds with
their intervals, claims whose verdicts follow from the per-seed values, and the leakage audit.
(The default demo's numbers are measured in docs/demo-results.md, not here: the reduced demo's
20 steps and two seeds check the plumbing, not the science.)"""

from __future__ import annotations

import json
import math

import pytest
from click.testing import CliRunner

from mvitac.cli.main import main
from mvitac.demo import MODALITIES, PROBES, QUICK, run_demo
from mvitac.errors import DemoError
from mvitac.report.seeds import t975

pytestmark = pytest.mark.slow  # the reduced demo end to end: minutes


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    tables = run_demo(out, QUICK)
    return out, tables


def our_rows(tables):
    for table in tables["tables"].values():
        for row in table["rows"]:
            if row["kind"] == "ours":
                yield table, row


def test_every_artefact_is_written(demo):
    out, tables = demo
    for name in ("results.md", "results.json", "audit.json", "loss_curve_tag.png",
                 "loss_curve_calandra.png", "contact_sheet_tag.png", "contact_sheet_calandra.png"):
        assert (out / name).stat().st_size > 0, name
    text = (out / "results.md").read_text()
    assert "Table I" in text and "Table II" in text and "chance" in text and "Claims" in text
    assert json.loads((out / "results.json").read_text()) == tables
    assert tables["demo"]["size"]["seeds"] == list(QUICK.seeds)
    for _, row in our_rows(tables):  # every row says where it comes from
        prov = row["provenance"]
        pretrained = row["objective_method"] == "MViTac"
        assert prov["objective"] == ("mvitac" if pretrained else "none")
        assert prov["init"] == "random" and prov["backbone"] == "resnet18"
        assert prov["steps"] == (QUICK.train_steps if pretrained else 0)
        assert prov["image_size"] == QUICK.image_size and prov["pretrain_seed"] == list(QUICK.seeds)
        assert prov["split_set"] in ("official", "mvitac-40") and prov["protocol"] in QUICK.protocols
        assert row["provenance_text"] in text
    for probe in (out / "probes").iterdir():
        result = json.loads((probe / "results.json").read_text())
        assert result["encoders_unchanged"] is True and result["protocol"] in QUICK.protocols
        assert result["epoch_selection"]  # says how the epoch was chosen (never test)
    names = {p.name for p in (out / "probes").iterdir()}
    expected = {f"{task}-{m.replace('+', '_')}-{slug}-s{s}-{protocol}" for _, task, _, _ in PROBES
                for m in MODALITIES for slug in ("mvitac", "random") for s in QUICK.seeds
                for protocol in QUICK.protocols}
    assert names == expected


def test_each_cell_is_the_mean_over_seeds_with_its_t_interval(demo):
    _, tables = demo
    n = len(QUICK.seeds)
    for table, row in our_rows(tables):
        for task in table["tasks"]:
            cell = row["cells"][task]
            assert len(cell["seeds"]) == n and cell["n"] == n
            mean = sum(cell["seeds"]) / n
            std = math.sqrt(sum((v - mean) ** 2 for v in cell["seeds"]) / (n - 1))
            half = t975(n - 1) * std / math.sqrt(n)
            assert cell["mean"] == pytest.approx(mean)
            assert cell["ci95"] == pytest.approx([mean - half, mean + half])


def test_claims_follow_from_the_per_seed_values(demo):
    out, tables = demo
    text = (out / "results.md").read_text()
    table = tables["tables"]["table1"]
    rows = [r for r in table["rows"] if r["kind"] == "ours"]
    claims = table["claims"]
    assert {c["claim"] for c in claims} >= {"MViTac above random init",
                                            "MViTac tactile+vision above tactile"}
    for claim in claims:
        if "vs" in claim["modality"]:  # tactile+vision row above the tactile row of MViTac
            modalities = ("tactile+vision", "tactile")
        else:
            modalities = (claim["modality"], claim["modality"])
        upper, lower = (next(r for r in rows if r["method"] == name and r["modality"] == m)
                        for name, m in zip((claim["upper"], claim["lower"]), modalities))
        by_hand = [a - b for a, b in zip(upper["cells"][claim["task"]]["seeds"],
                                         lower["cells"][claim["task"]]["seeds"])]
        diffs = claim["diffs"]
        assert diffs == pytest.approx(by_hand) and len(diffs) == len(QUICK.seeds)
        assert claim["wins"] == sum(d > 0 for d in diffs)
        low, high = claim["ci95"]
        expected = "holds" if low > 0 else "reversed" if high < 0 else "not shown"
        assert claim["verdict"] == expected
        assert f"{claim['wins']}/{claim['n']} seeds above: {claim['verdict']}" in text


def test_the_demo_audits_its_splits(demo):
    out, _ = demo
    audit = json.loads((out / "audit.json").read_text())
    tag = next(d for d in audit["datasets"] if d["dataset"] == "tag")["split_sets"]
    official = next(p for p in tag["official"]["pairs"] if p["test"] == "material_test")
    by_video = tag["by_video"]["pairs"][0]
    assert official["shared_group_count"] > 0 and by_video["shared_group_count"] == 0
    assert audit["lists"][0]["pairs"]["material"]["shared_group_count"] == \
        official["shared_group_count"]


def test_refuses_to_delete_a_foreign_folder(tmp_path):
    (tmp_path / "precious.txt").write_text("keep me")
    with pytest.raises(DemoError, match="not a demo output folder"):
        run_demo(tmp_path, QUICK)
    result = CliRunner().invoke(main, ["demo", str(tmp_path), "--quick"])
    assert result.exit_code == 1 and "not a demo output folder" in result.output
    assert "Traceback" not in result.output
    assert (tmp_path / "precious.txt").read_text() == "keep me"
