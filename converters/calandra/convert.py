"""Calandra grasp files → mvitac shards. The engine stages one fragment per h5 file (in worker
processes with ``--workers``) and packs them; this module only says how a file becomes samples
and how samples map to splits.

Shard layout: ``OUT/calandra/<split name>/<train|test>_<phase>-NNNNNN.tar`` (e.g.
``OUT/calandra/mvitac-40/test_during-000000.tar``), so a probe reads the ``during`` phase alone.
"""

from __future__ import annotations

import errno
import hashlib
import json
import stat
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import h5py

from mvitac.errors import ConverterError
from mvitac.shards import Manifest, Sample, SkipLog, make_sample, new_manifest, schema
from mvitac.shards.manifest import load_manifest_file

from ..engine import (
    UnitLog,
    already_complete,
    holding,
    manifest_name,
    print_summary,
    republish,
    select_part,
    stage,
    unit_reports,
    write_dataset,
)
from ..images import encode_jpeg, resize_short_side
from ..options import ConvertOptions
from ..reporter import SILENT, Reporter
from . import h5read
from .report import completeness, merge_completeness, report_lines
from .splits import CalandraSplit, load_calandra_split, published_objects, published_totals

DATASET = "calandra"
JPEG_MAX_SIDE = 65_535
FIELDS = [schema.META, schema.TACTILE_LEFT, schema.TACTILE_RIGHT, schema.VISION]


@dataclass(frozen=True)
class FileJob:
    """Everything a worker needs to convert one file (picklable)."""

    path: str
    split_name: str
    split_of: dict  # object -> train/test
    known_objects: frozenset
    phases: tuple[str, ...]
    resize: int | None
    quality: int


def convert_file(job: FileJob, skips: SkipLog, tick) -> Iterator[Sample]:
    """Samples of one file, grasp by grasp in numeric index order; every bad input is a skip.

    ``skips.extra`` gets the file's facts: ``readable``, ``objects`` = {name: [grasps,
    successes]} of every labelled grasp, ``excluded`` = {name: grasps outside the split} and
    ``samples`` = [[key, object], ...] of what was written."""
    path = Path(job.path)
    facts = skips.extra
    facts.update(file=path.name, readable=False, objects={}, excluded={}, samples=[])
    try:
        # no HDF5 file locking: reading only, and locking fails on many cluster file systems
        h5 = h5py.File(path, "r", locking=False)
    except OSError as e:
        skips.add("unreadable HDF5 file (truncated or corrupt)", f"{path.name}: {e}")
        return
    with h5:
        try:
            grasps, others = h5read.grasp_groups(h5)
        except h5read.BadGrasp as e:
            skips.add(e.reason, path.name)
            return
        except (OSError, RuntimeError) as e:
            skips.add("unreadable HDF5 file (truncated or corrupt)", f"{path.name}: {e}")
            return
        facts["readable"] = True
        for reason, name in others:
            skips.add(reason, f"{path.name}:/data/{name}")
        for index, name in grasps:
            yield from _grasp_samples(h5, path, index, name, job, skips, facts)
            tick(1)


def _grasp_samples(h5, path: Path, index: int, name: str, job: FileJob, skips: SkipLog,
                   facts: dict) -> Iterator[Sample]:
    where = f"{path.name}:/data/{name}"
    try:
        group = h5[h5read.DATA_GROUP][name]
        obj, success = h5read.grasp_labels(group)
    except h5read.BadGrasp as e:
        skips.add(e.reason, f"{where} {e.detail}".strip())
        return
    except (OSError, RuntimeError, KeyError) as e:
        skips.add("unreadable grasp group", f"{where}: {e}")
        return
    counts = facts["objects"].setdefault(obj, [0, 0])
    counts[0] += 1
    counts[1] += success
    if obj not in job.known_objects:
        skips.add("unknown object (not in splits/calandra/objects.json)", f"{where}: {obj}")
        return
    if obj not in job.split_of:  # a real object that this split does not use: excluded, counted
        facts["excluded"][obj] = facts["excluded"].get(obj, 0) + 1
        return
    for phase, images in h5read.iter_phases(group, job.phases):
        if isinstance(images, h5read.BadGrasp):
            skips.add(images.reason, f"{where} {images.detail}".strip())
            continue
        key = schema.calandra_key(path.stem, index, phase)
        images = {field: resize_short_side(image, job.resize) for field, image in images.items()}
        too_large = sorted(f for f, image in images.items() if max(image.shape[:2]) > JPEG_MAX_SIDE)
        if too_large:
            skips.add(f"image side over {JPEG_MAX_SIDE:,} px (JPEG's limit; after --resize)",
                      f"{where} {phase}: {', '.join(too_large)}")
            continue
        jpegs = {field: encode_jpeg(image, job.quality) for field, image in images.items()}
        meta = {"dataset": DATASET, "episode": obj, "object": obj, "success": success,
                "file": path.name, "index": index, "phase": phase}
        facts["samples"].append([key, obj])
        yield make_sample(key, jpegs, meta)


# --- the whole conversion ---------------------------------------------------------------------


NOT_A_FILE = "*.h5 entry that is no regular file"


def entry_kind(path: Path) -> str | None:
    """None for a regular file (through symlinks), else what ``path`` is: h5py must never open
    a FIFO (it would wait for a writer forever), a device or a folder."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return "a broken symlink"
    except OSError as e:  # ELOOP: a symlink loop; EACCES, ...
        return "a symlink loop" if e.errno == errno.ELOOP else f"unreadable ({e.strerror})"
    if stat.S_ISREG(mode):
        return None
    kinds = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
             (stat.S_ISCHR, "a device"), (stat.S_ISBLK, "a device"))
    return next((name for test, name in kinds if test(mode)), "not a file")


def find_files(raw_dir: Path, skips: SkipLog) -> list[Path]:
    """The regular ``*.h5`` files of ``raw_dir``; every other ``*.h5`` entry is a skip in
    ``skips`` (``NOT_A_FILE``, the example naming what it is)."""
    files = []
    for p in sorted(Path(raw_dir).glob("*.h5")):
        kind = entry_kind(p)
        if kind is None:
            files.append(p)
        else:
            skips.add(NOT_A_FILE, f"{p.name}: {kind}")
    if not files:
        raise ConverterError(f"no .h5 files in {raw_dir} (expected calandra_corl2017_NNN.h5)")
    by_key: dict[str, Path] = {}
    for p in files:
        try:
            key = schema.calandra_key(p.stem, 0, "before")  # the longest phase
        except ValueError as e:
            raise ConverterError(f"file name {p.name[:80]!r}{'...' if len(p.name) > 80 else ''} "
                                 f"cannot be part of a sample key ({e}): rename it (letters, "
                                 "digits, '_' and '-', like calandra_corl2017_000.h5)") from None
        if key in by_key:
            raise ConverterError(f"{by_key[key].name} and {p.name} would give their grasps the "
                                 "same sample keys (the 'calandra_' prefix is not part of them): "
                                 "keep one of the two")
        by_key[key] = p
    return files


def unit_name(path: Path, shaping: dict) -> str:
    """A file's staging unit: its stem and a fingerprint of the options that shape its samples
    and of the file's size and mtime, so a rerun with other options or a re-downloaded file
    restages instead of reusing a fragment made differently."""
    stat = path.stat()
    facts = {**shaping, "bytes": stat.st_size, "mtime_ns": stat.st_mtime_ns}
    return f"{path.stem}-{hashlib.sha256(json.dumps(facts, sort_keys=True).encode()).hexdigest()[:8]}"


def count_grasps(path: Path) -> int:
    """Grasp groups in a file (cheap: names only), for the progress bar's total."""
    try:
        with h5py.File(path, "r", locking=False) as h5:
            return len(h5read.grasp_groups(h5)[0])
    except (OSError, RuntimeError, h5read.BadGrasp):
        return 0


def phase_splits(split: CalandraSplit, phases: Sequence[str], extras: dict[str, dict]) -> dict:
    """``{train_during: [(unit, key, object), ...], ...}`` from the staged samples."""
    splits = {split.phase_split(s, p): [] for s in split.splits for p in phases}
    for unit, facts in extras.items():
        for key, obj in facts.get("samples", []):
            phase = key.rsplit("-", 1)[1]
            splits[split.phase_split(split.split_of[obj], phase)].append((unit, key, obj))
    return splits


def check_output(dataset_dir: Path, split: str, opts: ConvertOptions) -> None:
    """One conversion per OUT/calandra: refuse to overwrite another split set's manifest."""
    path = dataset_dir / manifest_name(opts)
    try:
        sets = set(load_manifest_file(path).split_sets) if path.is_file() else set()
    except ValueError:  # unreadable: the conversion replaces it
        return
    if sets and sets != {split}:
        raise ConverterError(
            f"{dataset_dir} already holds the split set(s) {', '.join(sorted(sets))}; convert "
            f"--split {split} into another OUT (or remove {dataset_dir})")


def excluded_summary(entry: dict, counts: Iterable[dict]) -> dict:
    """``entry`` (its reason) with the grasps excluded per object, summed over ``counts``."""
    by_object = Counter()
    for c in counts:
        by_object.update(c)
    return {**entry, "grasps": sum(by_object.values()), "objects": dict(sorted(by_object.items()))}


def merge_extras(parts: list[Manifest]) -> dict:
    """``excluded`` and ``completeness`` of job-array parts (disjoint sets of files), merged."""
    excluded = [p.extras["excluded"] for p in parts]
    return {"excluded": excluded_summary(excluded[0], (e["objects"] for e in excluded)),
            "completeness": merge_completeness([p.extras["completeness"] for p in parts],
                                               published_objects())}


def calandra_manifest(chosen: CalandraSplit, phases: Sequence[str], options_json: dict,
                      sources: list, skips: SkipLog, extras: dict[str, dict],
                      published: dict[str, dict]) -> dict:
    """The manifest before packing: options, sources, skips, exclusions, completeness, notes."""
    manifest = new_manifest(DATASET, options=options_json, fields=FIELDS, sources=sources,
                            labels={"success": list(schema.GRASP_NAMES), "phase": list(phases)})
    manifest["skipped"] = skips.to_json()
    manifest["excluded"] = excluded_summary({"reason": f"object not in split {chosen.name}"},
                                            (f.get("excluded", {}) for f in extras.values()))
    manifest["completeness"] = completeness(extras, published, published_totals())
    manifest["notes"] = [
        f"split set {chosen.name!r}: object-wise {' / '.join(chosen.splits)}; one split per phase "
        f"({', '.join(phases)}), e.g. test_during. 'after' shows the outcome: never a probe input "
        "for outcome prediction.",
        "tactile_left.jpg = gelsightA, tactile_right.jpg = gelsightB, vision.jpg = kinectA_rgb; "
        "6-channel tactile input = [A.R, A.G, A.B, B.R, B.G, B.B].",
    ]
    return manifest


def convert_calandra(raw_dir: Path, out: Path, *, split: str, phases: Sequence[str],
                     opts: ConvertOptions, reporter: Reporter = SILENT) -> Manifest:
    """Convert every ``*.h5`` in ``raw_dir`` (this part's share of them) into
    ``out/calandra``; returns the manifest. Reports the summary and the completeness report.
    Raises ``ConverterError`` (``converters.errors``) for inputs or options it cannot use, and
    ``FolderBusyError`` when another writer holds OUT/calandra."""
    entry_skips = UnitLog(opts.strict)  # --strict: an entry that is no file stops the run
    files = find_files(raw_dir, entry_skips)
    chosen = load_calandra_split(split)
    dataset_dir = schema.dataset_dir(out, DATASET)
    with holding(dataset_dir, "mvitac-convert calandra", opts, reporter):
        return _convert(files, entry_skips, chosen, dataset_dir, tuple(phases), opts, reporter)


def _convert(files: list[Path], entry_skips: SkipLog, chosen: CalandraSplit, dataset_dir: Path,
             phases: tuple, opts: ConvertOptions, reporter: Reporter) -> Manifest:
    split, published = chosen.name, published_objects()
    options_json = {**opts.output_options(), "split": split, "phases": list(phases)}
    part_label = f"{opts.part} of {opts.num_parts}" if opts.num_parts > 1 else None
    check_output(dataset_dir, split, opts)
    part_stems = set(select_part([p.stem for p in files], opts.num_parts, opts.part))
    mine = [p for p in files if p.stem in part_stems]
    # size and mtime, as in the staging units: a file replaced by one of the same size (a
    # re-download) must not be taken for the one converted
    sources = [{"file": p.name, "bytes": st.st_size, "mtime_ns": st.st_mtime_ns}
               for p, st in ((p, p.stat()) for p in mine)]
    done = already_complete(dataset_dir, options_json, opts)
    if done is not None and done.sources == sources:
        reporter.echo(f"{dataset_dir} is already complete with these options and files; "
                      "nothing to do")
        republish(dataset_dir, done, opts)
        _report(done, published, part_label, reporter.echo)
        return done

    shaping = {k: options_json[k] for k in ("split", "phases", "resize", "quality")}
    by_unit = {unit_name(p, shaping): p for p in mine}
    jobs = [(u, FileJob(str(p), split, chosen.split_of, frozenset(published), phases, opts.resize,
                        opts.quality)) for u, p in by_unit.items()]
    store = stage(dataset_dir, jobs, convert_file, opts=opts, desc="calandra", unit="grasps",
                  total=sum(count_grasps(p) for p in by_unit.values()), reporter=reporter)
    skips, extras = unit_reports(store, list(by_unit), opts.strict)
    if opts.part == 0:  # entries of the folder are counted once, in part 0
        skips.merge(entry_skips)

    manifest = calandra_manifest(chosen, phases, options_json, sources, skips, extras, published)
    splits = phase_splits(chosen, phases, extras)
    manifest = write_dataset(dataset_dir, store, manifest=manifest, opts=opts, split_sets={
        split: {"disjoint": chosen.disjoint_pairs(phases), "splits": splits}}, reporter=reporter)
    print_summary(manifest, skips, reporter.echo)
    _report(manifest, published, part_label, reporter.echo)
    return manifest


def _report(manifest: Manifest, published: dict, part_label: str | None, echo) -> None:
    excluded = manifest.extras["excluded"]
    if excluded["grasps"]:
        echo(f"excluded {excluded['grasps']:,} grasps of {len(excluded['objects'])} objects "
             f"outside the split (manifest.json 'excluded')")
    for line in report_lines(manifest.extras["completeness"], published, part_label):
        echo(line)

