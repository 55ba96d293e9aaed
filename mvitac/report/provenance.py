"""Where a result comes from: the pre-training run behind its encoders and the probe that
measured it. The report keeps rows of different provenance apart and prints it beside each row.
"""

from __future__ import annotations

from pathlib import PurePosixPath

from ..shards.schema import SHARD_RE

# The fields of a result's provenance, in display order.
FIELDS = ("objective", "init", "backbone", "steps", "image_size", "pretrain_splits",
          "split_set", "protocol", "pretrain_seed")
# The fields that must agree for two results to share a table row: all but the seed (a row holds
# one result per pre-training seed, and its cells are the mean over them).
ROW_FIELDS = tuple(f for f in FIELDS if f != "pretrain_seed")


def shard_split(url: str) -> tuple[str, str, str] | None:
    """(dataset, split set, split) of a shard in the mvitac layout
    ``<out>/<dataset>/<split-set>/<split>-NNNNNN.tar``; None for other names."""
    path = PurePosixPath(str(url).replace("\\", "/"))
    match = SHARD_RE.match(path.name)
    if not match or len(path.parts) < 3:
        return None
    return path.parts[-3], path.parts[-2], match["split"]


def split_names(urls) -> list[str]:
    """Sorted ``split-set/split`` names of the shards (``?`` for shards outside the layout)."""
    return sorted({f"{found[1]}/{found[2]}" if found else "?" for found in map(shard_split, urls)})


def dataset_of(urls) -> str | None:
    datasets = {found[0] for found in map(shard_split, urls) if found}
    return datasets.pop() if len(datasets) == 1 else None


def of_result(result: dict) -> dict:
    """The provenance of a probe results.json: pre-training (objective, init, backbone, steps,
    splits, seed, from the encoders' meta; a baseline has none) and the probe (image size,
    split set of its train and test shards)."""
    encoders = result.get("encoders", {})
    meta = encoders.get("meta") or {}
    kind = encoders.get("kind")
    image = result.get("image_size") or {"used": result.get("options", {}).get("image_size")}
    probe_splits = sorted({name.split("/")[0] for part in ("train", "test")
                           for name in split_names(s["url"] for s in result.get(part, {}).get("shards", []))})
    if result.get("supervised"):
        objective, steps, seed = "supervised", None, None
        init = kind if kind in ("random", "imagenet") else f"encoders ({meta.get('objective')})"
    elif kind in ("random", "imagenet"):
        objective, init, steps, seed = "none", kind, 0, encoders.get("seed")
    else:
        objective, init = meta.get("objective"), meta.get("init")
        steps, seed = meta.get("step"), meta.get("seed")
    return {"objective": objective, "init": init,
            "backbone": encoders.get("arch") or meta.get("arch"), "steps": steps,
            "image_size": image.get("used"), "encoders_image_size": image.get("encoders_trained_at"),
            "pretrain_splits": meta.get("pretrain_splits"),
            "split_set": "+".join(probe_splits),
            # results.json written before the fair protocol existed used the paper's
            "protocol": result.get("protocol", "paper"), "pretrain_seed": seed}


def key(provenance: dict) -> tuple:
    """What tells rows apart (ROW_FIELDS): results with equal keys are seeds of one row."""
    return tuple(str(provenance.get(f)) for f in ROW_FIELDS)


def compact(provenance: dict) -> str:
    """One short line, e.g. ``mvitac · random init · resnet18 · 150 steps · 64 px · official ·
    seed 0``."""
    p = provenance
    parts = [str(p["objective"]) if p["objective"] != "none" else "no pre-training"]
    if p["init"] is not None:
        parts.append(f"{p['init']} init")
    parts.append(str(p["backbone"]))
    if p["steps"]:
        parts.append(f"{p['steps']} steps")
    parts.append(f"{p['image_size']} px")
    if p.get("pretrain_splits"):
        parts.append("pre-trained on " + ", ".join(p["pretrain_splits"]))
    parts.append(f"probe: {p['split_set']}")
    if p.get("protocol") and p["protocol"] != "paper":
        parts.append(f"{p['protocol']} probe")
    seed = p["pretrain_seed"]
    if seed is not None:
        kind = "weights" if p["objective"] == "none" else "pre-training"
        parts.append(f"{kind} seeds {', '.join(map(str, seed))}" if isinstance(seed, list)
                     else f"{kind} seed {seed}")
    return " · ".join(parts)
