"""Probe results.json files as mvitac-probe writes them, for the report's tests."""

import json

TEST_SHARDS = {"material": "m", "hard_soft": "m", "rough_smooth": "r", "grasp": "g"}


def pretrained(objective="mvitac", steps=150, seed=0):
    """The encoders part of a probe results.json for an encoders.pt from mvitac-train."""
    return {"kind": "file", "arch": "resnet18",
            "meta": {"arch": "resnet18", "objective": objective, "init": "random", "step": steps,
                     "seed": seed, "image_size": 64, "pretrain_splits": ["official/material_train"]}}


RANDOM = {"kind": "random", "arch": "resnet18", "seed": 0}


def result(task, modality, method, accs, chance=0.5, test_sha=None, encoders=None):
    mean = sum(accs) / len(accs)
    std = (sum((a - mean) ** 2 for a in accs) / (len(accs) - 1)) ** 0.5 if len(accs) > 1 else 0.0
    if encoders is None:
        encoders = RANDOM if method == "random init" else pretrained()
    split = {"material": "official/material", "hard_soft": "official/material",
             "rough_smooth": "official/rough", "grasp": "mvitac-40/train"}[task]
    return {"format": 1, "task": task, "modality": modality, "method": method, "encoders": encoders,
            "image_size": {"used": 64, "encoders_trained_at": encoders.get("meta", {}).get("image_size")},
            "train": {"shards": [{"url": f"out/tag/{split}_train-000000.tar"}]},
            "accuracy": {"mean": mean, "std": std, "n": len(accs), "per_seed": accs},
            "chance": {"rate": chance, "majority_class": 0},
            "test": {"count": 10, "shards": [{"url": f"out/tag/{split}_test-000000.tar",
                                              "sha256": test_sha or TEST_SHARDS[task]}]}}


def write_runs(root, results):
    for i, r in enumerate(results):
        run = root / f"run{i}" / r["task"]
        run.mkdir(parents=True)
        (run / "results.json").write_text(json.dumps(r))
    return root
