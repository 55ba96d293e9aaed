"""``mvitac validate``: re-read every shard of a dataset and check it against its manifest."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from ..errors import RemoteError, ShardError
from ..runtime.lock import holder
from . import schema
from .croissant import CROISSANT, build_croissant
from .generation import reconverted
from .manifest import conversion_unfinished
from .model import Manifest, is_remote
from .reader import decode_image, sample_meta
from .resolve import Shard, Split, dataset_folder, read_dataset_manifest, resolve_splits
from .tario import TMP_PREFIX, sha256_file
from .tarread import read_shard
from .wids_index import wids_index

MAX_PER_SHARD = 10  # sample-level problems reported per shard before summarising


@dataclass(frozen=True)
class Problem:
    where: str  # shard path, "shard path:sample key" or a split name
    what: str

    def __str__(self) -> str:
        return f"{self.where}: {self.what}"


def validate_dataset(dataset_dir: Path | str, *, progress: bool = True) -> list[Problem]:
    """Every problem found in ``dataset_dir`` (OUT/<dataset>, or its URL); an empty list means
    valid. A folder that a writer holds is not validated: it is about to change. At a URL every
    listed shard is read and checked (size, sha256, samples); what cannot be listed there (files
    the manifest does not name) and the derived files are not."""
    dataset_dir = dataset_folder(dataset_dir)
    remote = isinstance(dataset_dir, str)
    writer = None if remote else holder(dataset_dir)
    if writer is not None:
        return [Problem(str(dataset_dir), f"{writer.describe()} is in progress: validate after "
                                          "it finishes")]
    try:
        manifest = read_dataset_manifest(dataset_dir)  # checked: every name it holds lies inside
    except (FileNotFoundError, ValueError) as e:
        return [Problem(str(dataset_dir), str(e))]
    problems: list[Problem] = []
    splits = list(resolve_splits(dataset_dir, manifest))
    bar = tqdm(total=sum(len(s.shards) for s in splits), desc="validating", unit="shards",
               disable=not progress)
    for set_name, entry in manifest.split_sets.items():
        episodes = {}
        for split in (s for s in splits if s.split_set == set_name):
            episodes[split.split] = _check_split(split, manifest, problems, bar)
        for a, b in entry.disjoint:
            leaked = episodes[a] & episodes[b]
            if leaked:
                shown = ", ".join(sorted(leaked)[:10])
                problems.append(Problem(f"{set_name}/{a} vs {b}",
                                        f"{len(leaked)} episodes in both splits: {shown}"))
    bar.close()
    if remote:
        return problems
    return problems + _unlisted(dataset_dir, manifest, splits) + _stale(
        Path(dataset_dir) / CROISSANT, build_croissant(manifest), "croissant.json")


def _unlisted(dataset_dir: Path, manifest: Manifest, splits: list[Split]) -> list[Problem]:
    """Shards in the folder that the manifest does not list."""
    problems = []
    for set_name in manifest.split_sets:
        listed = {shard.path.name for split in splits if split.split_set == set_name
                  for shard in split.shards}
        for path in sorted(schema.shard_set_dir(dataset_dir, set_name).glob("*.tar")):
            if path.name not in listed and not path.name.startswith(TMP_PREFIX):
                problems.append(Problem(str(path), "shard not listed in the manifest (left by a "
                                                   "killed conversion? rerun it)"))
    for folder in sorted(p for p in dataset_dir.iterdir() if p.is_dir()):
        if folder.name not in manifest.split_sets and not folder.name.startswith(".") \
                and any(folder.glob("*.tar")):
            problems.append(Problem(str(folder), "shards of a split set the manifest does not "
                                                 "list (left by an earlier run?)"))
    return problems


def _stale(path: Path, expected: dict, what: str) -> list[Problem]:
    """A derived file (croissant.json, a wids index) that no longer describes the manifest; none
    is fine: a folder converted by an older mvitac has none, and ``mvitac index`` writes it."""
    try:
        stale = path.is_file() and json.loads(path.read_text()) != expected
    except (json.JSONDecodeError, UnicodeDecodeError):
        stale = True  # not json at all: it describes nothing
    return [Problem(str(path), f"{what} differs from the manifest (run 'mvitac index')")] if stale else []


def _check_split(split: Split, manifest, problems: list[Problem], bar) -> set[str]:
    """Check a split's wids index and shards; returns the episodes its samples name."""
    info = manifest.split(split.split_set, split.split)
    seen_keys: set[str] = set()
    episodes: set[str] = set()
    if not is_remote(split.dataset_dir):
        problems += _stale(split.wids_index, wids_index(split), "wids index")
    read = [_check_shard(shard, manifest, seen_keys, episodes, problems) for shard in split.shards]
    bar.update(len(read))
    if not all(read):  # a shard missing or refused: what the split holds is unknown, and named
        return episodes
    if split.count != info.count:  # each shard held what the manifest lists for it
        problems.append(Problem(split.name, f"{split.count} samples in its shards, manifest says "
                                            f"{info.count}"))
    if set(info.episode_ids) != episodes:
        problems.append(Problem(split.name, "episodes in the shards differ from the manifest's "
                                            "episode_ids"))
    return episodes


def _check_shard(shard: Shard, manifest, seen_keys: set[str], episodes: set[str],
                 problems: list[Problem]) -> bool:
    """Check one shard against its manifest entry (re-hashing it: that is what validate is for),
    reading it as every reader does (``tarread``); False when it is missing or refused."""
    path = shard.url
    if not is_remote(path):
        if not shard.path.is_file():
            again = reconverted(shard.path)
            problems.append(Problem(path, "shard is missing" if again is None else
                                    f"{again} (validate again)"))
            return False
        if sha256_file(path) != shard.sha256:
            problems.append(Problem(path, "sha256 differs from the manifest (modified or corrupt)"))
    local, read = [], True
    try:
        for raw in read_shard(shard):
            local += [Problem(f"{path}:{raw['__key__']}", what)
                      for what in _check_sample(raw, manifest, seen_keys, episodes)]
    except ShardError as e:  # what every reader refuses: name the shard, keep going
        local.append(Problem(path, f"every reader refuses it: {e}"))
        read = False
    except RemoteError as e:  # at a URL: missing, or the server does not answer
        local.append(Problem(path, str(e)))
        read = False
    problems += local[:MAX_PER_SHARD]
    if len(local) > MAX_PER_SHARD:
        problems.append(Problem(str(path), f"... and {len(local) - MAX_PER_SHARD} more problems"))
    return read


def _check_sample(raw: dict, manifest, seen_keys: set[str], episodes: set[str]) -> list[str]:
    key, fields = raw["__key__"], {f: d for f, d in raw.items() if not f.startswith("__")}
    found = []
    if key in seen_keys:
        found.append("duplicate key")
    seen_keys.add(key)
    try:
        schema.check_key(key)
    except ValueError as e:
        found.append(str(e))
    if set(fields) != set(manifest.fields):
        found.append(f"fields {sorted(fields)} differ from the manifest's {sorted(manifest.fields)}")
    for name, data in fields.items():
        if name.rsplit(".", 1)[-1].lower() in schema.IMAGE_EXTENSIONS:
            try:
                decode_image(data)
            except ValueError:
                found.append(f"{name} does not decode")
    try:
        meta = sample_meta(fields.get(schema.META, b""))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return found + ["json does not parse"]
    except ValueError as e:  # nested too deep to parse, or not an object
        return found + [f"json: {e}"]
    if meta.get("key") != key:
        found.append(f"json key {meta.get('key')!r} differs from the sample key")
    if meta.get("dataset") != manifest.dataset:
        found.append(f"json dataset {meta.get('dataset')!r} is not {manifest.dataset!r}")
    if not meta.get("episode"):
        found.append("json has no episode")
    else:
        episodes.add(str(meta["episode"]))
    return found + _label_problems(meta, manifest.labels)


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
