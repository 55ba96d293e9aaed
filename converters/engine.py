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
from mvitac.runtime.lock import hold
from mvitac.shards import FragmentStore, Manifest, Sample, SkipLog, add_split, schema
from mvitac.shards.manifest import load_manifest_file
from mvitac.shards.tario import remove_temporaries, sha256_file
from mvitac.shards.writer import STAGING

from .options import ConvertOptions
from .packing import pack_splits
from .publish import commit_manifest, previous_shards, prune, write_readers_files
from .reporter import SILENT, Reporter

Convert = Callable[[object, SkipLog, Callable[[int], None]], Iterable[Sample]]
PART_MANIFEST_RE = re.compile(r"^manifest\.part-(\d{3})-of-(\d{3})\.json$")  # for merge


__all__ = ["BadInputError", "ConversionError", "UnitLog", "holding", "stage", "write_dataset"]


@contextlib.contextmanager
def holding(dataset_dir: Path, command: str, opts: ConvertOptions, reporter: Reporter = SILENT):
    """The conversion's hold on its dataset folder, for its whole run (a job-array part: the
    folder shared with the other parts, its own part alone); ``FolderBusyError`` naming the
    holder when another writer has it."""
    part = opts.part if opts.num_parts > 1 else None
    what = f"a conversion by {command}" + ("" if part is None else
                                           f" (part {opts.part} of {opts.num_parts})")
    with hold(dataset_dir, what, part=part, echo=reporter.echo,
              advice="wait for it to finish, or convert into another OUT"):
        yield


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
    """A worker's progress queue, and its exit as soon as it is re-parented: it must not outlive
    the run that started it (SIGKILL of the parent included, which no cleanup code sees). The
    parent's pid comes from the parent itself: it may already be gone when a spawned worker
    gets here."""
    global _progress_queue
    _progress_queue = progress_queue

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
    remove_temporaries(store.root)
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


def write_dataset(dataset_dir: Path, store: FragmentStore, *, manifest: dict, split_sets: dict,
                  opts: ConvertOptions, reporter: Reporter = SILENT) -> Manifest:
    """Pack every split and write the manifest (and the card, for a whole dataset); returns it
    as readers will read it. ``split_sets = {set: {"disjoint": [[a, b], ...], "splits": {split:
    [(unit, key, episode)]}}}``. The shards are written beside the published ones (names carry
    their content); the manifest then publishes them, and a whole run drops what no manifest
    lists any more (``publish``)."""
    dataset_dir = Path(dataset_dir)
    if opts.num_parts == 1:  # a part may lack a split that other parts fill: checked at merge
        check_not_empty({n: {k: len(v) for k, v in spec["splits"].items()}
                         for n, spec in split_sets.items()}, manifest["skipped"],
                        opts.allow_empty_splits)
    previous = previous_shards(dataset_dir)
    part = opts.part if opts.num_parts > 1 else None
    jobs = [(set_name, split, entries) for set_name, spec in split_sets.items()
            for split, entries in spec["splits"].items()]
    with reporter.bar(total=sum(len(e) for *_, e in jobs), desc="packing shards",
                      unit="samples") as bar:
        packed = pack_splits(dataset_dir, store, jobs, seed=opts.seed, max_count=opts.max_count,
                             max_bytes=opts.max_bytes, part=part, previous=previous,
                             progress=bar.update)
    for (set_name, split, entries), shards in zip(jobs, packed):
        add_split(manifest, set_name, split, shards, [e for *_, e in entries],
                  disjoint=split_sets[set_name].get("disjoint", []))
    manifest["parts"] = {"num_parts": opts.num_parts, "part": part}
    typed = commit_manifest(dataset_dir, manifest, manifest_name(opts), whole=part is None,
                            drop_parts=True)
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


def republish(dataset_dir: Path, manifest: Manifest, opts: ConvertOptions) -> None:
    """A rerun that found the conversion complete finishes what a kill after the commit may have
    left undone: the card and indexes of a whole dataset from its manifest, the pruning, and the
    removal of what a killed run staged (unless ``--keep-staging``)."""
    if opts.num_parts == 1:
        write_readers_files(dataset_dir, manifest)
        prune(dataset_dir, drop_parts=True)
    if not opts.keep_staging:
        staging_store(dataset_dir, opts).remove()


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
