"""``mvitac-probe`` end to end on tiny shards: protocol (strict, frozen, no test selection),
exclusions, results.json."""

import json

import pytest
import torch
from click.testing import CliRunner

from mvitac.cli.probe import main
from mvitac.errors import ProbeError
from mvitac.model.backbones import build_backbone
from mvitac.probe import ProbeConfig, probe
from mvitac.probe.backbones import assert_unchanged, snapshot
from probe_helpers import calandra_split, save_random_encoders, tag_split

FAST = dict(image_size=32, workers=0, progress=False, epochs=15, lr=1e-2)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("probe")
    return {"root": root,
            "train": tag_split(root, "train", 0, 8, frames=3, rough_null_every=3),
            "test": tag_split(root, "test", 8, 4, frames=3),
            "test_other": tag_split(root, "other", 12, 4, frames=3),
            "enc": save_random_encoders(root / "enc.pt"),
            "resnet": save_random_encoders(root / "resnet.pt", arch="resnet18")}


def run_cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def test_cli_writes_results_with_the_protocol(data, tmp_path):
    out = tmp_path / "run"
    result = run_cli("--encoders", data["enc"], "--train", data["train"][0], "--train",
                     *data["train"][1:2], "--test", data["root"] / "tag" / "by_video" / "test-*.tar",
                     "--task", "hard_soft", "--modality", "tactile+vision", "--out", out,
                     "--seeds", "0,1", "--protocol", "paper", "--epochs", 10, "--lr", 1e-2,
                     "--image-size", 32, "--workers", 0, "--cache-dir", tmp_path / "cache",
                     "--no-progress")
    assert result.exit_code == 0, result.output
    r = json.loads((out / "results.json").read_text())
    assert (r["task"], r["modality"], r["method"], r["num_classes"]) == (
        "hard_soft", "tactile+vision", "MViTac", 2)
    assert r["feature_dim"] == 2 * 64  # tiny backbone: 64-d per modality, concatenated
    assert r["accuracy"]["seeds"] == [0, 1] and len(r["accuracy"]["per_seed"]) == 2
    assert r["encoders"]["sha256"] and r["encoders_unchanged"] is True
    assert r["epoch_selection"].startswith("final epoch")
    assert all(s["selected_epoch"] == 10 for s in r["per_seed"])
    assert len(r["test"]["shards"]) == 2 and r["test"]["count"] == 12
    assert r["train"]["count"] == 2 * 8  # the first two train shards of 8 samples each
    assert r["chance"]["rate"] == 0.5  # test: 2 hard and 2 soft videos
    assert "top-1" in result.output


def test_null_labels_are_excluded_and_counted(data):
    r = probe(ProbeConfig(encoders=str(data["enc"]), train=data["train"], test=data["test"],
                          task="rough_smooth", cache_dir="", **FAST))
    # videos 0, 3, 6 of the 8 training videos have rough_smooth = null, 3 frames each
    assert r["train"]["excluded"] == {"rough_smooth is null": 9}
    assert r["train"]["count"] == 24 - 9 and r["test"]["excluded"] == {}


def test_tampered_encoders_file_fails_naming_the_keys(data, tmp_path):
    payload = torch.load(data["enc"], weights_only=True)
    payload["tactile"]["features.9.weight"] = payload["tactile"].pop("features.0.weight")
    torch.save(payload, tmp_path / "bad.pt")
    result = CliRunner().invoke(main, ["--encoders", str(tmp_path / "bad.pt"), "--train",
                                       data["train"][0], "--test", data["test"][0], "--task",
                                       "material", "--out", str(tmp_path / "o"), "--no-cache"])
    assert result.exit_code == 1
    assert "features.0.weight" in result.output and "features.9.weight" in result.output
    assert "Traceback" not in result.output and len(result.output.strip().splitlines()) == 1


def test_user_mistakes_are_one_line_errors(data, tmp_path):
    base = ["--train", data["train"][0], "--test", data["test"][0], "--out", tmp_path / "o",
            "--no-cache", "--image-size", 32, "--workers", 0, "--arch", "tiny"]
    grasp_on_tag = CliRunner().invoke(main, [str(a) for a in ["--encoders", "random", "--task",
                                                              "grasp", *base]])
    assert grasp_on_tag.exit_code == 1 and "tactile_left.jpg" in grasp_on_tag.output
    no_shards = CliRunner().invoke(main, [str(a) for a in ["--encoders", "random", "--task",
                                                           "material", *base[:2], "--test",
                                                           tmp_path / "none-*.tar", *base[4:]]])
    assert no_shards.exit_code == 1 and "--test" in no_shards.output
    calandra_enc = save_random_encoders(tmp_path / "six.pt", tactile_channels=6)
    wrong_channels = CliRunner().invoke(main, [str(a) for a in ["--encoders", calandra_enc,
                                                                "--task", "material", *base]])
    assert wrong_channels.exit_code == 1 and "6 channels" in wrong_channels.output
    for r in (grasp_on_tag, no_shards, wrong_channels):
        assert "Traceback" not in r.output


def test_batchnorm_backbones_are_unchanged_and_the_check_would_catch_drift(data):
    r = probe(ProbeConfig(encoders=str(data["resnet"]), train=data["train"][:2],
                          test=data["test"][:1], task="material", cache_dir="", **FAST))
    assert r["encoders_unchanged"] and r["feature_dim"] == 512
    assert r["num_classes"] == 20 and len(r["per_class_accuracy"]) == 20
    net = build_backbone("resnet18", 3).eval()
    before = snapshot(net)
    net.train()(torch.randn(2, 3, 32, 32))  # what a probe in train mode would do
    with pytest.raises(RuntimeError, match="running_mean"):
        assert_unchanged(net, before, "tactile")


def test_cached_and_uncached_runs_give_the_same_accuracy(data, tmp_path):
    kwargs = dict(encoders=str(data["enc"]), train=data["train"], test=data["test"],
                  task="material", modality="tactile+vision", seeds=[0, 1], **FAST)
    cold = probe(ProbeConfig(cache_dir=str(tmp_path / "c"), **kwargs))
    warm = probe(ProbeConfig(cache_dir=str(tmp_path / "c"), **kwargs))
    off = probe(ProbeConfig(cache_dir="", **kwargs))
    assert cold["train"]["feature_cache"]["tactile"] == "miss"
    assert warm["train"]["feature_cache"] == {"tactile": "hit", "vision": "hit"}
    assert cold["accuracy"] == warm["accuracy"] == off["accuracy"]
    assert cold["per_class_accuracy"] == warm["per_class_accuracy"] == off["per_class_accuracy"]
    assert cold["accuracy"]["mean"] > 0.6 > 0.25 == cold["chance"]["rate"]  # well above chance


@pytest.mark.parametrize("protocol", ["paper", "fair"])
def test_validation_selection_does_not_look_at_the_test_set(data, protocol):
    kwargs = dict(encoders=str(data["enc"]), train=data["train"], task="material",
                  val_fraction=0.25, seeds=[0, 1], cache_dir="", protocol=protocol, **FAST)
    a = probe(ProbeConfig(test=data["test"], **kwargs))
    b = probe(ProbeConfig(test=data["test_other"], **kwargs))
    assert a["protocol"] == protocol
    assert a["epoch_selection"].startswith("best validation" if protocol == "paper" else "fair")
    assert [s["selected_epoch"] for s in a["per_seed"]] == [s["selected_epoch"] for s in b["per_seed"]]
    assert [s["history"] for s in a["per_seed"]] == [s["history"] for s in b["per_seed"]]
    if protocol == "fair":  # the same (L2, epochs) chosen from the same validation accuracies
        assert [s["selection"] for s in a["per_seed"]] == [s["selection"] for s in b["per_seed"]]
    val = set(a["validation"]["episode_ids"])
    if protocol == "paper":  # fit on the rest of train, the selected epoch's weights kept
        assert val and a["train"]["episodes"] == 8 - len(val)
        assert a["train"]["count"] + a["validation"]["count"] == 24
    else:  # chosen on validation, then refit on all of train
        assert val and a["train"]["episodes"] == 8 and a["train"]["count"] == 24
        assert 0 < a["validation"]["count"] < 24


def test_grasp_probe_uses_during_and_six_channels(tmp_path):
    train = calandra_split(tmp_path, "train", ["a", "b", "c"])
    test = calandra_split(tmp_path, "test", ["d", "e"])
    r = probe(ProbeConfig(encoders="random", arch="tiny", train=train, test=test, task="grasp",
                          modality="tactile+vision", cache_dir="", **FAST))
    assert r["encoders"]["tactile_channels"] == 6 and r["method"] == "random init"
    assert r["train"]["count"] == 12 and sum(r["train"]["excluded"].values()) == 24
    assert r["accuracy"]["mean"] == 1.0  # the left finger's colour shows the outcome


def test_probe_raises_probe_error_for_code_callers(data):
    with pytest.raises(ProbeError, match="--task: 'x' is not one of material, hard_soft"):
        probe(ProbeConfig(encoders="random", train=data["train"], test=data["test"], task="x"))


def test_imagenet_without_cached_weights_is_a_one_line_error(data, tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "empty-torch-home"))
    result = CliRunner().invoke(main, ["--encoders", "imagenet", "--train", data["train"][0],
                                       "--test", data["test"][0], "--task", "material",
                                       "--out", str(tmp_path / "o"), "--no-cache"])
    assert result.exit_code == 1 and "ImageNet weights not found" in result.output
    assert "--encoders random" in result.output and "Traceback" not in result.output


def test_the_same_shard_in_train_and_test_is_refused(data, tmp_path):
    result = CliRunner().invoke(main, ["--encoders", str(data["enc"]), "--train", data["train"][0],
                                       "--train", data["test"][0], "--test", data["test"][0],
                                       "--task", "material", "--out", str(tmp_path / "o"),
                                       "--no-cache"])
    assert result.exit_code == 1 and "both --train and --test" in result.output


def test_a_run_folder_stands_for_its_encoders_file(data, tmp_path):
    run = tmp_path / "run"
    save_random_encoders(run / "encoders.pt", objective="inter")
    r = probe(ProbeConfig(encoders=str(run), train=data["train"][:1], test=data["test"][:1],
                          task="hard_soft", seeds=[0], cache_dir="", **FAST))
    assert r["encoders"]["path"] == str((run / "encoders.pt").resolve())
    assert r["method"] == "inter-modal only (SSVTP-style)"


def test_probes_the_encoders_the_trainer_exports(data, tmp_path):
    from mvitac.cli.train import main as train_main

    train_main([*data["train"][:2], "--out", str(tmp_path / "run"), "--steps", "2",
                "--batch-size", "4", "--image-size", "32", "--workers", "0", "--backbone", "tiny",
                "--init", "random", "--no-progress", "--shuffle-buffer", "4",
                "--objective", "intra"])
    r = probe(ProbeConfig(encoders=str(tmp_path / "run"), train=data["train"], test=data["test"],
                          task="hard_soft", seeds=[0], cache_dir="", **FAST))
    assert r["method"] == "intra-modal only" and r["encoders"]["meta"]["step"] == 2
    assert r["encoders_unchanged"]


def test_probe_uses_the_encoders_image_size_and_warns_when_told_otherwise(data, tmp_path, capfd):
    enc = save_random_encoders(tmp_path / "enc40.pt", image_size=40)
    common = dict(encoders=str(enc), train=data["train"][:1], test=data["test"], task="hard_soft",
                  cache_dir="", workers=0, progress=False, epochs=2, seeds=[0])
    default = probe(ProbeConfig(**common))
    assert default["image_size"] == {"used": 40, "encoders_trained_at": 40}
    assert default["options"]["image_size"] == 40
    assert "warning" not in capfd.readouterr().err
    told = probe(ProbeConfig(**common, image_size=32))
    assert told["image_size"] == {"used": 32, "encoders_trained_at": 40}
    warnings = [line for line in capfd.readouterr().err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "32 px" in warnings[0] and "40 px" in warnings[0]
    # no recorded size (random encoders, or an old encoders.pt): the paper's 224
    old = probe(ProbeConfig(**{**common, "encoders": str(data["enc"])}))
    assert old["image_size"] == {"used": 224, "encoders_trained_at": None}
    assert "warning" not in capfd.readouterr().err


def test_a_seed_given_twice_is_refused():
    """--seeds 0,0,0 reported "3 seeds" with a std of 0: one run three times."""
    from mvitac.probe.config import parse_seeds

    assert parse_seeds("2,0,1") == [2, 0, 1]
    with pytest.raises(ValueError, match="seed 0 is given twice"):
        parse_seeds("0,1,0")


@pytest.mark.parametrize("supervised", [False, True])
def test_test_samples_that_are_training_samples_are_refused(tmp_path_factory, supervised):
    """by_video/train with official/material_test shares frames: the classifier would be scored
    on samples it was fit on (the count was only recorded in results.json)."""
    from shard_helpers import convert_tag, manifest_paths, tar_samples

    folder = convert_tag(tmp_path_factory.mktemp("shared"))
    train, test = (manifest_paths(folder, "by_video", "train"),
                   manifest_paths(folder, "official", "material_test"))
    shared = set(tar_samples(train)) & set(tar_samples(test))
    assert shared  # the premise, from plain tarfile
    out = tmp_path_factory.mktemp("probe")
    result = run_cli("--encoders", "random", "--arch", "tiny", "--train",
                     str(folder / "by_video" / "train-*.tar"), "--test",
                     str(folder / "official" / "material_test-*.tar"), "--task", "material",
                     "--out", str(out), "--seeds", "0", "--epochs", "1", "--workers", "0",
                     "--image-size", "32", "--no-cache", "--device", "cpu", "--batch-size", "8",
                     *(["--supervised"] if supervised else []))
    assert result.exit_code == 1
    assert f"{len(shared):,} test samples are training samples too" in result.output
    assert not (out / "results.json").exists()


def test_an_existing_results_json_is_replaced_only_with_overwrite(data, tmp_path):
    out = tmp_path / "run"
    args = ["--encoders", data["enc"], "--train", data["train"][0], "--test", data["test"][0],
            "--task", "hard_soft", "--out", out, "--seeds", "0", "--epochs", 2, "--image-size",
            32, "--workers", 0, "--no-cache", "--no-progress"]
    assert run_cli(*args).exit_code == 0
    first = (out / "results.json").read_bytes()
    result = CliRunner().invoke(main, [str(a) for a in [*args, "--seeds", "1"]])
    assert result.exit_code == 1 and result.output.count("\n") == 1
    assert result.output == (f"Error: {out / 'results.json'} exists: pass --overwrite to replace "
                             "it, or choose another --out\n")
    assert (out / "results.json").read_bytes() == first
    assert run_cli(*args, "--seeds", "1", "--overwrite").exit_code == 0
    assert json.loads((out / "results.json").read_text())["accuracy"]["seeds"] == [1]
