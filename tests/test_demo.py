"""The reduced demo end to end: every artefact, every row's provenance, and MViTac clearly above
random init where 40 pre-training steps suffice (the default demo's 150 steps are measured in the
README, not here)."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from mvitac.cli.main import main
from mvitac.demo import MODALITIES, PROBES, QUICK, run_demo
from mvitac.errors import DemoError

pytestmark = pytest.mark.slow  # the reduced demo end to end: minutes

MARGIN = 0.10  # MViTac must beat random init by at least 10 points on the cells below
# (task, modality) cells where the reduced demo's 40 steps already give a wide margin (measured:
# material tactile+vision 55.6 vs 15.2 %, grasp tactile 95.5 vs 56.1 %); the synthetic nuisances
# make the other cells need the full demo's budget.
CLEAR_CELLS = [("material", "tactile+vision"), ("grasp", "tactile")]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    tables = run_demo(out, QUICK)
    return out, tables


def accuracy(out, task, modality, method):
    name = f"{task}-{modality.replace('+', '_')}-{method}"
    return json.loads((out / "probes" / name / "results.json").read_text())


def test_every_artefact_is_written(demo):
    out, tables = demo
    for name in ("results.md", "results.json", "loss_curve_tag.png", "loss_curve_calandra.png",
                 "contact_sheet_tag.png", "contact_sheet_calandra.png"):
        assert (out / name).stat().st_size > 0, name
    text = (out / "results.md").read_text()
    assert "Table I" in text and "Table II" in text and "chance" in text
    assert json.loads((out / "results.json").read_text()) == tables
    for table in tables["tables"].values():  # every row says where it comes from
        for row in (r for r in table["rows"] if r["kind"] == "ours"):
            prov = row["provenance"]
            pretrained = row["method"] == "MViTac"
            assert prov["objective"] == ("mvitac" if pretrained else "none")
            assert prov["init"] == "random" and prov["backbone"] == "resnet18"
            assert prov["steps"] == (QUICK.train_steps if pretrained else 0)
            assert prov["image_size"] == QUICK.image_size and prov["pretrain_seed"] == 0
            assert prov["split_set"] in ("official", "mvitac-40")
            assert row["provenance_text"] in text
    for _, task, _, _ in PROBES:
        for modality in MODALITIES:
            for method in ("mvitac", "random"):
                result = accuracy(out, task, modality, method)
                assert result["encoders_unchanged"] is True
                assert result["epoch_selection"]  # says how the epoch was chosen (never test)


@pytest.mark.parametrize("task, modality", CLEAR_CELLS)
def test_mvitac_beats_random_init(demo, task, modality):
    out, _ = demo
    mvitac = accuracy(out, task, modality, "mvitac")["accuracy"]["mean"]
    random = accuracy(out, task, modality, "random")["accuracy"]["mean"]
    chance = accuracy(out, task, modality, "random")["chance"]["rate"]
    assert mvitac >= random + MARGIN, (task, mvitac, random)
    assert mvitac > chance + MARGIN


def test_random_init_is_not_trivially_good(demo):
    """The nuisances keep random-init features from solving any task outright."""
    out, _ = demo
    for _, task, _, _ in PROBES:
        assert accuracy(out, task, "tactile", "random")["accuracy"]["mean"] < 0.9, task


def test_refuses_to_delete_a_foreign_folder(tmp_path):
    (tmp_path / "precious.txt").write_text("keep me")
    with pytest.raises(DemoError, match="not a demo output folder"):
        run_demo(tmp_path, QUICK)
    result = CliRunner().invoke(main, ["demo", str(tmp_path), "--quick"])
    assert result.exit_code == 1 and "not a demo output folder" in result.output
    assert "Traceback" not in result.output
    assert (tmp_path / "precious.txt").read_text() == "keep me"
