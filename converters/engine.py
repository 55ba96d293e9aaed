"""The conversion engine every converter shares: staging units in parallel, packing, manifests,
resume and job-array parts (merged by ``merge.py``). Converters only say how one unit becomes
samples.

A unit of work is one TAG video or one Calandra file. ``stage`` turns each unit into a fragment
(``mvitac.shards.FragmentStore``), in worker processes when asked; ``write_dataset`` packs the
fragments into the final shard sets and writes the manifest and the dataset card.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import re
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Callable, Iterable, Sequence

from mvitac.errors import BadInputError, ConversionError
from mvitac.shards import FragmentStore, Manifest, Sample, SkipLog, add_split, schema
from mvitac.shards.croissant import write_croissant
from mvitac.shards.manifest import (
    RETRACTED_PREFIX,
    RETRACTED_SUFFIX,
    load_manifest_file,
    retract_manifest,
    retracted_path,
    write_card,
    write_manifest,
)
from mvitac.shards.tario import TMP_PREFIX, sha256_file
from mvitac.shards.wids_index import write_wids_indexes
from mvitac.shards.writer import STAGING

from .options import ConvertOptions
from .packing import pack_splits
from .reporter import SILENT, Reporter

Convert = Callable[[object, SkipLog, Callable[[int], None]], Iterable[Sample]]
PART_MANIFEST_RE = re.compile(r"^manifest\.part-(\d{3})-of-(\d{3})\.json$")


__all__ = ["BadInputError", "ConversionError", "UnitLog", "stage", "write_dataset"]


class UnitLog(SkipLog):
    """A unit's skip log; with ``strict`` the first skip raises. ``extra`` holds json-able facts
    about the unit (e.g. frame counts) that the converter wants in its report."""

    def __init__(self, strict: bool = False):
        super().__init__()
        self.strict = strict
        self.extra: dict = {}

    def add(self, reason: str, example: str, n: int = 1) -> None:
        if self.strict:
            raise BadInputError(f"{reason}: {example} (--strict)")
        super().add(reason, example, n)


def select_part(units: Sequence[str], num_parts: int, part: int) -> list[str]:
    """The units of one job-array part: sorted, round robin; parts are disjoint and cover all."""
    return [u for i, u in enumerate(sorted(units)) if i % num_parts == part]


# --- staging ---------------------------------------------------------------------------------


def staging_name(opts: ConvertOptions) -> str:
    """Each job-array part stages in its own folder, so parts that share OUT never touch each
    other's fragments (a finished part removes only its own)."""
    return STAGING if opts.num_parts == 1 else f"{STAGING}-part-{opts.part:03d}"


def staging_store(dataset_dir: Path, opts: ConvertOptions) -> FragmentStore:
    return FragmentStore(dataset_dir, staging_name(opts))


def _stage_unit(dataset_dir: Path, staging: str, name: str, payload, convert: Convert,
                strict: bool, tick: Callable[[int], None]) -> int:
    log = UnitLog(strict)
    store = FragmentStore(dataset_dir, staging)
    index = store.write(name, convert(payload, log, tick),
                        lambda: {"skipped": log.to_json(), "extra": log.extra})
    store.close()
    return len(index["offsets"])


_progress_queue = None
PARENT_POLL_S = 0.5


def _init_worker(progress_queue, parent: int) -> None:
    global _progress_queue
    _progress_queue = progress_queue
    _die_with_parent(parent)


def _die_with_parent(parent: int) -> None:
    """A worker must not outlive the run that started it (SIGKILL of the parent included, which
    no cleanup code sees): exit as soon as this process is re-parented. The parent's pid comes
    from the parent itself: it may already be gone by the time a spawned worker gets here."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()


def _worker(dataset_dir, staging, name, payload, convert, strict) -> int:
    pending, last = 0, time.monotonic()

    def tick(n: int) -> None:
        nonlocal pending, last
        pending += n
        if time.monotonic() - last > 0.2:
            _progress_queue.put(pending)
            pending, last = 0, time.monotonic()

    count = _stage_unit(dataset_dir, staging, name, payload, convert, strict, tick)
    _progress_queue.put(pending)
    return count


def stage(dataset_dir: Path, jobs: Sequence[tuple[str, object]], convert: Convert, *,
          opts: ConvertOptions, desc: str, unit: str, total: int | None = None,
          reporter: Reporter = SILENT) -> FragmentStore:
    """Make a fragment for every ``(unit_name, payload)`` job not already staged.

    ``convert(payload, skips, tick)`` must be a module-level function (it runs in worker processes
    when ``opts.workers`` > 1) that yields the unit's samples, records bad inputs in ``skips`` and
    calls ``tick(n)`` after processing ``n`` frames or grasps (the progress bar's rate)."""
    dataset_dir = Path(dataset_dir)
    store = staging_store(dataset_dir, opts)
    _remove_temporaries(store.root)
    todo = [(name, payload) for name, payload in jobs if not store.verify(name)]
    if len(todo) < len(jobs):
        reporter.echo(f"resuming: {len(jobs) - len(todo)} of {len(jobs)} units already staged")
    with reporter.bar(total=total, desc=desc, unit=unit) as bar:
        if opts.workers == 1 or len(todo) <= 1:
            for name, payload in todo:
                _stage_unit(dataset_dir, staging_name(opts), name, payload, convert, opts.strict,
                            bar.update)
        else:
            _stage_parallel(dataset_dir, todo, convert, opts, bar)
    return store


def _stage_parallel(dataset_dir, todo, convert, opts, bar) -> None:
    ctx = mp.get_context("spawn")  # fork after OpenCV/torch threads started is unsafe
    progress = ctx.SimpleQueue()  # no Manager: one process less that could outlive a kill
    with ProcessPoolExecutor(opts.workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(progress, os.getpid())) as pool:
        futures = {pool.submit(_worker, dataset_dir, staging_name(opts), name, payload, convert,
                               opts.strict) for name, payload in todo}
        try:
            while futures:
                done, futures = wait(futures, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(progress, bar)
                for future in done:
                    future.result()  # re-raises a worker's error (BadInputError under --strict)
            _drain(progress, bar)
        except BaseException:
            for future in futures:
                future.cancel()
            raise


def _drain(progress, bar) -> None:
    while not progress.empty():
        bar.update(progress.get())


def _remove_temporaries(folder: Path, part: int | None = None, shards_only: bool = False) -> None:
    """Leftovers of an interrupted run are hidden temporary files; drop them. In a split-set
    folder (``shards_only``) only this part's shard temporaries go: another job-array part may be
    writing its own shard there right now."""
    if not folder.exists():
        return
    for tmp in folder.glob(f"{TMP_PREFIX}*"):
        if shards_only:
            m = schema.SHARD_RE.match(tmp.name[len(TMP_PREFIX):].rsplit(".", 1)[0])
            mine = m is not None and m["part"] == (None if part is None else f"{part:03d}")
            if not mine:
                continue
        tmp.unlink(missing_ok=True)


def unit_reports(store: FragmentStore, units: Iterable[str],
                 strict: bool = False) -> tuple[SkipLog, dict[str, dict]]:
    """All units' skips merged, and each unit's ``extra`` facts. With ``strict`` a skip that a
    resumed unit recorded (staged by an earlier run without --strict) fails the run too."""
    skips, extras = SkipLog(), {}
    for name in units:
        report = store.index(name)["report"]
        skips.merge(report.get("skipped", {}))
        extras[name] = report.get("extra", {})
    if strict:
        fail_on_skips(skips, "staged by an earlier run")
    return skips, extras


def skip_log(manifest: Manifest) -> SkipLog:
    """The skips a manifest records, as the log they were written from."""
    return SkipLog.from_json({"counts": manifest.skipped, "examples": manifest.skip_examples})


def fail_on_skips(skips: SkipLog, where: str) -> None:
    """``--strict`` on every path: raise for the first recorded skip (reasons in sorted order)."""
    for reason in sorted(skips.counts):
        if skips.counts[reason]:
            example = (skips.examples.get(reason) or ["?"])[0]
            raise BadInputError(f"{reason}: {example} (--strict; {skips.total():,} skipped "
                                f"inputs {where})")


# --- packing and manifests --------------------------------------------------------------------


def manifest_name(opts: ConvertOptions) -> str:
    if opts.num_parts == 1:
        return schema.MANIFEST
    return f"manifest.part-{opts.part:03d}-of-{opts.num_parts:03d}.json"


def _previous_shards(dataset_dir: Path, opts: ConvertOptions) -> dict:
    """Shards an earlier run recorded (its manifest, or the one an interrupted rerun retracted)."""
    path = Path(dataset_dir) / manifest_name(opts)
    if not path.is_file():
        path = retracted_path(dataset_dir, manifest_name(opts))
    try:
        old = load_manifest_file(path) if path.is_file() else None
    except ValueError:  # unreadable: every shard is written again
        old = None
    return {} if old is None else {(set_name, split): {s.name: s for s in info.shards}
                                   for set_name, split, info in old.splits()}


def write_dataset(dataset_dir: Path, store: FragmentStore, *, manifest: dict, split_sets: dict,
                  opts: ConvertOptions, reporter: Reporter = SILENT) -> Manifest:
    """Pack every split and write the manifest (and the card, for a whole dataset); returns it
    as readers will read it.

    ``split_sets = {set: {"disjoint": [[a, b], ...], "splits": {split: [(unit, key, episode)]}}}``.
    """
    dataset_dir = Path(dataset_dir)
    if opts.num_parts == 1:  # a part may lack a split that other parts fill: checked at merge
        check_not_empty({n: {k: len(v) for k, v in spec["splits"].items()}
                         for n, spec in split_sets.items()}, manifest["skipped"],
                        opts.allow_empty_splits)
    previous = _previous_shards(dataset_dir, opts)
    part = opts.part if opts.num_parts > 1 else None
    # From here on shards change: no manifest may describe them until the new one is written. A
    # part's shards are also described by the merged manifest.json, which goes too.
    for name in {manifest_name(opts), schema.MANIFEST}:
        retract_manifest(dataset_dir, name)
    for set_name, spec in split_sets.items():
        _remove_dropped_splits(schema.shard_set_dir(dataset_dir, set_name), set(spec["splits"]),
                               part)
    if part is None:
        _remove_earlier_outputs(dataset_dir, set(split_sets))
    jobs = [(set_name, split, entries) for set_name, spec in split_sets.items()
            for split, entries in spec["splits"].items()]
    for set_name in split_sets:
        _remove_temporaries(schema.shard_set_dir(dataset_dir, set_name), part, shards_only=True)
    with reporter.bar(total=sum(len(e) for *_, e in jobs), desc="packing shards",
                      unit="samples") as bar:
        packed = pack_splits(dataset_dir, store, jobs, seed=opts.seed, max_count=opts.max_count,
                             max_bytes=opts.max_bytes, part=part, previous=previous,
                             progress=bar.update)
    for (set_name, split, entries), shards in zip(jobs, packed):
        add_split(manifest, set_name, split, shards, [e for *_, e in entries],
                  disjoint=split_sets[set_name].get("disjoint", []))
    manifest["parts"] = {"num_parts": opts.num_parts, "part": part}
    typed = commit_manifest(dataset_dir, manifest, manifest_name(opts), with_readers=part is None)
    if not opts.keep_staging:
        store.remove()
    else:
        store.close()
    return typed


def check_not_empty(counts: dict[str, dict[str, int]], skipped: dict,
                    allow_empty_splits: bool = False) -> None:
    """A run that produced no sample, or a split with none (unless allowed), fails before
    anything is written."""
    why = ", ".join(f"{reason} {n:,}" for reason, n in sorted(skipped.get("counts", {}).items()))
    why = f"skipped inputs: {why}" if why else "no input was selected"
    if not any(n for splits in counts.values() for n in splits.values()):
        raise ConversionError(f"the conversion produced no sample ({why}); nothing was written")
    empty = [f"{s}/{split}" for s, splits in sorted(counts.items())
             for split, n in sorted(splits.items()) if n == 0]
    if empty and not allow_empty_splits:
        raise ConversionError(f"split {empty[0]} has no sample ({why}); nothing was written "
                              "(--allow-empty-splits writes it anyway)")


def commit_manifest(dataset_dir: Path, manifest: dict, name: str, with_readers: bool) -> Manifest:
    """Write the manifest last (atomically): the dataset exists from this instant. Before it,
    ``with_readers``, the files derived from it (the card, croissant.json, the wids indexes)."""
    typed = Manifest.from_json(manifest, Path(dataset_dir) / name)  # what readers will get
    if with_readers:
        write_card(dataset_dir, typed)
        write_croissant(dataset_dir, typed)
        write_wids_indexes(dataset_dir, typed)
    write_manifest(dataset_dir, manifest, name)
    retracted_path(dataset_dir, name).unlink(missing_ok=True)
    return typed


def _remove_dropped_splits(directory: Path, keep: set[str], part: int | None) -> None:
    """Shards of this part whose split is no longer produced (e.g. a phase left out on rerun)."""
    if not directory.is_dir():
        return
    mine = None if part is None else f"{part:03d}"
    for path in directory.glob("*.tar"):
        m = schema.SHARD_RE.match(path.name)
        if m and m["split"] not in keep and m["part"] == mine:
            path.unlink()


def _earlier_split_sets(dataset_dir: Path) -> set[str]:
    """Split sets that earlier runs' manifests (whole, retracted or of job-array parts) list."""
    names: set[str] = set()
    for path in dataset_dir.glob("*manifest*.json*"):
        try:
            names.update(load_manifest_file(path).split_sets)  # checked: plain names only
        except (OSError, ValueError):  # unreadable: it names nothing to remove
            continue
    return names


def _remove_earlier_outputs(dataset_dir: Path, produced: set[str]) -> None:
    """A whole run replaces what earlier runs wrote here: the shards and wids indexes of split
    sets it no longer makes (e.g. --split-set official after all), and the shards and manifests
    of job-array parts. A glob of a split's shards would still find them, and they match no
    manifest."""
    for set_name in _earlier_split_sets(dataset_dir) | produced:
        directory = schema.shard_set_dir(dataset_dir, set_name)
        if not directory.is_dir():
            continue
        dropped = set_name not in produced
        for path in directory.glob("*.tar"):
            m = schema.SHARD_RE.match(path.name)
            if m and (dropped or m["part"] is not None):
                path.unlink()
        if dropped:
            for index in directory.glob(f"*{schema.WIDS_INDEX_SUFFIX}"):
                index.unlink()
            with contextlib.suppress(OSError):  # only if nothing else is in it
                directory.rmdir()
    for path in dataset_dir.iterdir():
        name = path.name.removeprefix(RETRACTED_PREFIX).removesuffix(RETRACTED_SUFFIX)
        if PART_MANIFEST_RE.match(name):
            path.unlink()


def already_complete(dataset_dir: Path, options_json: dict, opts: ConvertOptions) -> Manifest | None:
    """The existing manifest when a previous run with the same options finished and every shard
    still hashes to what the manifest records; otherwise None."""
    path = Path(dataset_dir) / manifest_name(opts)
    try:
        manifest = load_manifest_file(path) if path.is_file() else None
    except ValueError:  # unreadable: convert again
        return None
    if manifest is None or manifest.options != options_json:
        return None
    if opts.strict:
        fail_on_skips(skip_log(manifest), "in the finished conversion")
    for set_name, _, info in manifest.splits():
        for shard in info.shards:
            p = schema.shard_set_dir(dataset_dir, set_name) / shard.name
            if not p.is_file() or sha256_file(p) != shard.sha256:
                return None
    return manifest


def print_summary(manifest: Manifest, skips: SkipLog, echo) -> None:
    """End-of-run summary: samples per split and every skip reason with its count."""
    for set_name, split, info in manifest.splits():
        echo(f"  {set_name}/{split}: {info.count:,} samples, {info.episodes} episodes, "
             f"{len(info.shards)} shards")
    if skips.total():
        echo(f"skipped {skips.total():,} inputs (see manifest.json 'skipped'):")
        for line in skips.summary_lines():
            echo(line)
    else:
        echo("skipped nothing")
