"""The reduced demo end to end: every artefact, and MViTac clearly above random init."""

from __future__ import annotations

import json

import pytest

from mvitac.demo import MODALITIES, PROBES, QUICK, run_demo

MARGIN = 0.10  # MViTac must beat random init by at least 10 points on the tasks below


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
    for _, task, _, _ in PROBES:
        for modality in MODALITIES:
            for method in ("mvitac", "random"):
                result = accuracy(out, task, modality, method)
                assert result["encoders_unchanged"] is True
                assert result["epoch_selection"]  # says how the epoch was chosen (never test)


@pytest.mark.parametrize("task", ["material", "rough_smooth", "grasp"])
def test_mvitac_beats_random_init(demo, task):
    out, _ = demo
    mvitac = accuracy(out, task, "tactile", "mvitac")["accuracy"]["mean"]
    random = accuracy(out, task, "tactile", "random")["accuracy"]["mean"]
    chance = accuracy(out, task, "tactile", "random")["chance"]["rate"]
    assert mvitac >= random + MARGIN, (task, mvitac, random)
    assert mvitac > chance + MARGIN


def test_refuses_to_delete_a_foreign_folder(tmp_path):
    import click

    (tmp_path / "precious.txt").write_text("keep me")
    with pytest.raises(click.ClickException, match="not a demo output folder"):
        run_demo(tmp_path, QUICK)
    assert (tmp_path / "precious.txt").read_text() == "keep me"
