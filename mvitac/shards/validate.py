"""``mvitac validate``: re-read every shard of a dataset and check it against its manifest."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from ..runtime.lock import holder
from . import schema
from .generation import reconverted
from .manifest import conversion_unfinished, read_manifest
from .reader import decode_image, sample_meta
from .resolve import Shard, resolve_split, resolve_splits
from .tario import TMP_PREFIX, iter_tar_samples, sha256_file
from .wids_index import wids_index

MAX_PER_SHARD = 10  # sample-level problems reported per shard before summarising


@dataclass(frozen=True)
class Problem:
    where: str  # shard path, "shard path:sample key" or a split name
    what: str

    def __str__(self) -> str:
        return f"{self.where}: {self.what}"


def validate_dataset(dataset_dir: Path, *, progress: bool = True) -> list[Problem]:
    """Every problem found in ``dataset_dir`` (OUT/<dataset>); an empty list means valid. A
    folder that a writer holds is not validated: it is about to change."""
    dataset_dir = Path(dataset_dir)
    writer = holder(dataset_dir)
    if writer is not None:
        return [Problem(str(dataset_dir), f"{writer.describe()} is in progress: validate after "
                                          "it finishes")]
    try:
        manifest = read_manifest(dataset_dir)
        list(resolve_splits(dataset_dir, manifest))  # every name it holds must lie inside
    except (FileNotFoundError, ValueError) as e:
        return [Problem(str(dataset_dir), str(e))]
    problems: list[Problem] = []
    fields = set(manifest["fields"])
    shards = [(set_name, split, info)
              for set_name, entry in manifest["split_sets"].items()
              for split, info in entry["splits"].items()]
    total = sum(len(info["shards"]) for *_, info in shards)
    bar = tqdm(total=total, desc="validating", unit="shards", disable=not progress)
    for set_name, entry in manifest["split_sets"].items():
        directory = schema.shard_set_dir(dataset_dir, set_name)
        episodes: dict[str, set[str]] = {}
        listed = set()
        for split, info in entry["splits"].items():
            seen_keys: set[str] = set()
            episodes[split] = set()
            count = 0
            resolved = resolve_split(dataset_dir, set_name, split, manifest)
            problems += _check_wids_index(resolved)
            for shard in resolved.shards:
                listed.add(shard.path.name)
                count += _check_shard(shard, manifest["dataset"], fields, seen_keys,
                                      episodes[split], problems, manifest["labels"])
                bar.update(1)
            if count != info["count"]:
                problems.append(Problem(f"{set_name}/{split}", f"{count} samples read, manifest "
                                                               f"says {info['count']}"))
            if "episode_ids" in info and set(info["episode_ids"]) != episodes[split]:
                problems.append(Problem(f"{set_name}/{split}", "episodes in the shards differ "
                                                               "from the manifest's episode_ids"))
        for a, b in entry.get("disjoint", []):
            leaked = episodes.get(a, set()) & episodes.get(b, set())
            if leaked:
                shown = ", ".join(sorted(leaked)[:10])
                problems.append(Problem(f"{set_name}/{a} vs {b}",
                                        f"{len(leaked)} episodes in both splits: {shown}"))
        if directory.is_dir():
            for path in sorted(directory.glob("*.tar")):
                if path.name not in listed and not path.name.startswith(TMP_PREFIX):
                    problems.append(Problem(str(path), "shard not listed in the manifest (left "
                                                       "by a killed conversion? rerun it)"))
    bar.close()
    for folder in sorted(p for p in dataset_dir.iterdir() if p.is_dir()):
        if folder.name not in manifest["split_sets"] and not folder.name.startswith(".") \
                and any(folder.glob("*.tar")):
            problems.append(Problem(str(folder), "shards of a split set the manifest does not "
                                                 "list (left by an earlier run?)"))
    return problems


def _check_wids_index(split) -> list[Problem]:
    """A wids index that no longer matches the manifest (a folder converted by an older mvitac
    has none, which is fine: ``mvitac index`` writes it)."""
    path = split.wids_index
    if not path.is_file():
        return []
    try:
        stale = json.loads(path.read_text()) != wids_index(split)
    except (json.JSONDecodeError, UnicodeDecodeError):
        stale = True
    return [Problem(str(path), "wids index differs from the manifest (run 'mvitac index')")] \
        if stale else []


def _check_shard(shard: Shard, dataset: str, fields: set[str], seen_keys: set[str],
                 episodes: set[str], problems: list[Problem], labels: dict) -> int:
    """Check one shard against its manifest entry (re-hashing it: that is what validate is for);
    returns how many samples it holds."""
    path = shard.path
    if not path.is_file():
        again = reconverted(path)
        problems.append(Problem(str(path), "shard is missing" if again is None else
                                f"{again} (validate again)"))
        return 0
    if sha256_file(path) != shard.sha256:
        problems.append(Problem(str(path), "sha256 differs from the manifest (modified or "
                                           "corrupt)"))
    count, local = 0, []
    try:
        for sample in iter_tar_samples(path):
            count += 1
            local += [Problem(f"{path}:{sample.key}", what)
                      for what in _check_sample(sample, dataset, fields, seen_keys, episodes,
                                                labels)]
    except Exception as e:  # a truncated or corrupt tar: name the shard, keep going
        local.append(Problem(str(path), f"unreadable tar after {count} samples: {e}"))
    problems += local[:MAX_PER_SHARD]
    if len(local) > MAX_PER_SHARD:
        problems.append(Problem(str(path), f"... and {len(local) - MAX_PER_SHARD} more problems"))
    if count != shard.count:
        problems.append(Problem(str(path), f"{count} samples, manifest says {shard.count}"))
    return count


def _check_sample(sample, dataset: str, fields: set[str], seen_keys: set[str],
                  episodes: set[str], labels: dict) -> list[str]:
    found = []
    if sample.key in seen_keys:
        found.append("duplicate key")
    seen_keys.add(sample.key)
    try:
        schema.check_key(sample.key)
    except ValueError as e:
        found.append(str(e))
    if set(sample.fields) != fields:
        found.append(f"fields {sorted(sample.fields)} differ from the manifest's {sorted(fields)}")
    for name, data in sample.fields.items():
        if name.rsplit(".", 1)[-1] not in schema.SAFE_EXTENSIONS:
            found.append(f"unsafe field {name!r}")
        elif name.endswith((".jpg", ".png")) or name in ("jpg", "png"):
            try:
                decode_image(data)
            except ValueError:
                found.append(f"{name} does not decode")
    try:
        meta = sample_meta(sample.fields.get(schema.META, b""))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return found + ["json does not parse"]
    except ValueError as e:  # nested too deep to parse, or not an object
        return found + [f"json: {e}"]
    if meta.get("key") != sample.key:
        found.append(f"json key {meta.get('key')!r} differs from the sample key")
    if meta.get("dataset") != dataset:
        found.append(f"json dataset {meta.get('dataset')!r} is not {dataset!r}")
    if not meta.get("episode"):
        found.append("json has no episode")
    else:
        episodes.add(str(meta["episode"]))
    return found + _label_problems(meta, labels)


def _label_problems(meta: dict, labels: dict) -> list[str]:
    """Each label the manifest declares must be in the json, null (unknown), an index into its
    names or one of them (Calandra's phase): a probe would otherwise learn from a label that
    means nothing."""
    found = []
    for name, names in labels.items():
        if name not in meta:
            found.append(f"json lacks the label {name!r}")
            continue
        value = meta[name]
        if value is None or (isinstance(value, str) and value in names):
            continue
        if isinstance(value, bool) or not isinstance(value, int):
            found.append(f"label {name}={value!r} is not an integer")
        elif not 0 <= value < len(names):
            found.append(f"label {name}={value} is outside 0…{len(names) - 1}")
    return found


def unfinished_conversions(root: Path) -> list[Path]:
    """``root`` or its sub-folders where a conversion started and wrote no manifest yet."""
    root = Path(root)
    candidates = [root, *sorted(p for p in root.iterdir() if p.is_dir())] if root.is_dir() else []
    return [p for p in candidates
            if not (p / schema.MANIFEST).is_file() and conversion_unfinished(p)]


def find_datasets(root: Path) -> list[Path]:
    """``root`` itself if it holds a manifest, else its sub-folders that do."""
    root = Path(root)
    if (root / schema.MANIFEST).is_file():
        return [root]
    return sorted(p for p in root.iterdir() if (p / schema.MANIFEST).is_file()) if root.is_dir() else []
