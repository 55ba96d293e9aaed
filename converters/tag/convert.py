"""Touch-and-Go raw tree → shards: the ``official`` and ``by_video`` split sets.

Each video is one unit of work for the engine (``converters.engine``): its frames that any split
names are staged once, then every split set selects from the staged samples.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from mvitac.errors import ConversionError, OptionError
from mvitac.shards import Manifest, SkipLog, make_sample, new_manifest, schema
from mvitac.shards.published_splits import load_split

from .. import engine
from ..options import ConvertOptions
from ..packing import usable_cores
from ..reporter import SILENT, Reporter
from .by_video import RULE, assign_videos, profile_videos
from .frames import (
    READER_SEQUENTIAL,
    TACTILE_VIDEO,
    VISION_VIDEO,
    has_frame_folders,
    read_frame_files,
    read_pairs,
)
from .inputs import (
    DATASET_DIR,
    Frame,
    TagInputs,
    read_inputs,
    video_fingerprints,
    videos_fingerprint,
)
from .labels import hard_soft
from .pictures import PictureEncoder

DATASET = "tag"
SOURCES = ("auto", "video", "frames")
SPLIT_SETS = {"official": ("official",), "by_video": ("by_video",), "all": ("official", "by_video")}
OFFICIAL_DISJOINT = [["rough_train", "rough_test"]]
BY_VIDEO_FILE = "tag/by_video.json"
# What a video converts to, as this code reads it: bump whenever that changes (frame numbering,
# damage rules, pixels), so that a rerun after an upgrade neither reuses staged videos nor calls
# an older finished conversion complete. 2: open-GOP leading pictures, cuts inside B-frames,
# display matrices.
VIDEO_READER = 2


# --- one video (runs in worker processes) ------------------------------------------------------


def frame_meta(f: Frame, names: list[str]) -> dict:
    """The json of a sample: every label known for the frame (null where unknown) + provenance."""
    return {
        "dataset": DATASET,
        "episode": f.video_id,
        "video_id": f.video_id,
        "frame": f.frame,
        "material": f.material,
        "material_name": names[f.material] if f.material is not None else None,
        "hard_soft": hard_soft(f.material),
        "rough_smooth": f.rough,
        "sources": f.sources,
    }


def convert_video(payload: dict, skips: SkipLog, tick) -> Iterator:
    """Yield the samples of one video (``payload`` from ``video_jobs``)."""
    video_id, video_dir = payload["video_id"], Path(payload["dir"])
    metas = {m["frame"]: m for m in payload["metas"]}
    wanted = sorted(metas)
    skipped: dict[str, str] = {}

    def skip(frame: int, reason: str) -> None:
        skipped[str(frame)] = reason
        skips.add(reason, f"{video_id}/{frame:010d}.jpg")

    source = payload["source"]
    fallback = source == "auto"  # frames the folders lack come from the mp4
    if source == "auto":
        source = "frames" if has_frame_folders(video_dir) else "video"
    skips.extra.update(source=source, skipped_frames=skipped)
    resize, quality = payload["resize"], payload["quality"]
    ticked = 0

    def count(n: int) -> None:
        nonlocal ticked
        ticked += n
        tick(n)

    encoder = PictureEncoder(resize, quality)
    if source == "frames":
        lacking: dict[int, str] = {}
        lack = (lambda f, reason: lacking.__setitem__(f, reason)) if fallback else skip
        for frame, vision, tactile in read_frame_files(video_dir, wanted, lack, count):
            if resize is not None:  # re-encoding only when asked to change the pixels
                vision, tactile = (encoder.bgr(_decode_bgr(b)) for b in (vision, tactile))
            yield _sample(video_id, frame, vision, tactile, metas[frame])
        if lacking:
            yield from _frames_from_video(video_id, video_dir, lacking, metas, skip, skips.extra,
                                          encoder, payload.get("cores", 1))
    else:
        facts = skips.extra["streams"] = {}
        for frame, vision, tactile in read_pairs(video_dir, wanted, skip, count, facts, encoder,
                                                 payload.get("cores", 1)):
            yield _sample(video_id, frame, vision, tactile, metas[frame])
    if encoder.routes:
        skips.extra["jpeg_encoded_from"] = dict(sorted(encoder.routes.items()))
    if encoder.display:
        skips.extra["display_matrix"] = dict(sorted(encoder.display.items()))
    tick(max(0, wanted[-1] + 1 - ticked))  # frames a broken video never reached


def _frames_from_video(video_id: str, video_dir: Path, lacking: dict[int, str], metas: dict,
                       skip, extra: dict, encoder: PictureEncoder, cores: int) -> Iterator:
    """``--source auto``: frames missing (or corrupt) in the extracted folders are decoded from
    the video's mp4 files instead of being lost; a frame the mp4 lacks too is skipped with the
    folder's reason."""
    if not all((video_dir / name).is_file() for name in (VISION_VIDEO, TACTILE_VIDEO)):
        for frame, reason in sorted(lacking.items()):
            skip(frame, reason)
        return
    facts = extra["streams"] = {}
    from_video = []
    for frame, vision, tactile in read_pairs(video_dir, sorted(lacking),
                                             lambda f, _: skip(f, lacking[f]), lambda n: None,
                                             facts, encoder, cores):
        from_video.append(frame)
        yield _sample(video_id, frame, vision, tactile, metas[frame])
    extra["frames_from_video"] = from_video


def _decode_bgr(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)


def _sample(video_id: str, frame: int, vision: bytes, tactile: bytes, meta: dict):
    return make_sample(schema.tag_key(video_id, frame),
                       {schema.VISION: vision, schema.TACTILE: tactile}, meta)


# --- the whole conversion ----------------------------------------------------------------------


def video_jobs(inputs: TagInputs, videos: list[str], fingerprints: dict[str, str], *,
               source: str, opts: ConvertOptions) -> list[tuple[str, dict]]:
    """``(unit, payload)`` per video. The unit (its staged fragment's name) is the video id and a
    digest of what its samples depend on: its files' sizes and mtimes, the frames and labels its
    split lines give, the pixel options and the reader; so a rerun reuses a fragment only if it
    would be made the same, and never stages into another run's fragment."""
    by_video = inputs.frames_by_video()
    # each worker process's share of the usable cores (at least 1): its threads (decoders,
    # encoder pool) are sized to it, so workers x share fill the cores, no more
    cores = max(1, usable_cores() // opts.workers)
    jobs = []
    for v in videos:
        payload = {"video_id": v, "dir": str(inputs.raw_root / DATASET_DIR / v), "source": source,
                   "resize": opts.resize, "quality": opts.quality, "cores": cores,
                   "metas": [frame_meta(f, inputs.names) for f in by_video[v]]}
        shaping = {k: payload[k] for k in ("video_id", "source", "resize", "quality", "metas")}
        shaping.update(files=fingerprints[v], video_reader=VIDEO_READER)
        digest = hashlib.sha256(json.dumps(shaping, sort_keys=True).encode()).hexdigest()
        jobs.append((f"{v}-{digest[:8]}", payload))
    return jobs


def by_video_assignment(inputs: TagInputs, videos: list[str]) -> tuple[dict[str, str], dict]:
    """The published split when it covers any of these videos, else the same rule applied to the
    given split files. Returns (assignment, what was used)."""
    published = load_split(BY_VIDEO_FILE)["videos"]
    covered = [v for v in videos if v in published]
    if covered:
        return published, {"assignment": "published", "file": f"splits/{BY_VIDEO_FILE}",
                           "videos_not_covered": sorted(set(videos) - set(covered))}
    material = inputs.lines["material_train"] + inputs.lines["material_test"]
    rough = inputs.lines["rough_train"] + inputs.lines["rough_test"]
    try:
        assignment = assign_videos(profile_videos(material, rough))
    except ValueError as e:
        raise ConversionError(f"by-video split of the given split files: {e}") from None
    return assignment, {"assignment": "computed from the given split files",
                        "rule": " ".join(RULE.split()), "videos_not_covered": []}


def split_files_line(record: dict) -> str:
    """The output line saying which split files a conversion reads (``record``: its source entry)."""
    if record["split_files"] == "shipped":
        return (f"split files: the official lists shipped with mvitac ({record['split_dir']}, "
                "sha256 in its SHA256SUMS)")
    if not record["differs_from_shipped"]:
        return f"split files: {record['split_dir']} (the same as the shipped official lists)"
    return (f"split files: {record['split_dir']}: {', '.join(record['differs_from_shipped'])} "
            "differ from the official lists shipped with mvitac (recorded in manifest.json sources)")


def convert_tag(raw_root: Path, out: Path, split_dir: Path | None = None, *, source: str = "auto",
                split_set: str = "all", opts: ConvertOptions = ConvertOptions(),
                reporter: Reporter = SILENT) -> Manifest:
    """Convert a raw Touch-and-Go tree; returns the manifest written to OUT/tag/.
    ``split_dir`` None reads the official split files shipped with mvitac (splits/tag/official).
    Raises ``ConverterError`` (``converters.errors``) for inputs or options it cannot use, and
    ``FolderBusyError`` when another writer holds OUT/tag."""
    if source not in SOURCES:
        raise OptionError(f"--source must be one of {', '.join(SOURCES)}")
    split_set = split_set.replace("-", "_")  # by-video is by_video, the folder's name
    if split_set not in SPLIT_SETS:
        raise OptionError(f"--split-set must be one of {', '.join(SPLIT_SETS)}")
    dataset_dir = schema.dataset_dir(out, DATASET)
    line_skips = engine.UnitLog(opts.strict)
    inputs = read_inputs(raw_root, split_dir, line_skips)
    reporter.echo(split_files_line(next(s for s in inputs.sources if "split_files" in s)))
    with engine.holding(dataset_dir, "mvitac-convert tag", opts, reporter):
        return _convert(inputs, dataset_dir, line_skips, source, split_set, opts, reporter)


def _convert(inputs: TagInputs, dataset_dir: Path, line_skips: SkipLog, source: str,
             split_set: str, opts: ConvertOptions, reporter: Reporter) -> Manifest:
    all_videos = sorted(inputs.frames_by_video())
    videos = engine.select_part(all_videos, opts.num_parts, opts.part)
    fingerprints = video_fingerprints(inputs, all_videos)
    options = {**opts.output_options(), "source": source, "split_set": split_set,
               "inputs_sha256": {s["file"]: s["sha256"] for s in inputs.sources if "file" in s},
               "videos_fingerprint": videos_fingerprint(fingerprints),
               "video_reader": VIDEO_READER}
    done = engine.already_complete(dataset_dir, options, opts)
    if done is not None:
        reporter.echo(f"{dataset_dir} is already complete with these options and inputs")
        engine.republish(dataset_dir, done, opts)
        engine.print_summary(done, engine.skip_log(done), reporter.echo)
        return done

    wanted = SPLIT_SETS[split_set]
    if "by_video" in wanted:  # fails here, before any video is decoded
        assignment, used = by_video_assignment(inputs, all_videos)
        unassigned = [v for v in videos if v not in assignment]
        if unassigned and opts.strict:
            raise engine.BadInputError(f"video_not_in_by_video_split: {unassigned[0]} (--strict)")

    jobs = video_jobs(inputs, videos, fingerprints, source=source, opts=opts)
    unit_of = {payload["video_id"]: unit for unit, payload in jobs}
    total = sum(max(m["frame"] for m in p["metas"]) + 1 for _, p in jobs)
    store = engine.stage(dataset_dir, jobs, convert_video, opts=opts, desc="TAG videos",
                         unit="frames", total=total, reporter=reporter)
    skips, by_unit = engine.unit_reports(store, [unit_of[v] for v in videos], opts.strict)
    if opts.part == 0:  # line-level skips are counted once, in part 0
        skips.merge(line_skips)
    extras = {v: by_unit[unit_of[v]] for v in videos}
    staged = {v: set(store.keys(unit_of[v])) for v in videos}

    split_sets, report = {}, {"split_files": _file_report(inputs, videos, staged, extras, opts)}
    if "official" in wanted:
        split_sets["official"] = {"disjoint": OFFICIAL_DISJOINT,
                                  "splits": _official_splits(inputs, staged)}
    if "by_video" in wanted:
        split_sets["by_video"] = {"disjoint": [["train", "test"]],
                                  "splits": _by_video_splits(assignment, staged, skips)}
        report["by_video"] = used
    facts = ("source", "streams", "frames_from_video", "jpeg_encoded_from", "display_matrix")
    report["videos"] = {v: {k: extras[v].get(k) for k in facts} for v in videos}
    for v in videos:  # which reader decoded the video (None: it came from the frame folders)
        report["videos"][v]["reader"] = (extras[v].get("streams") or {}).get("reader")

    manifest = new_manifest(DATASET, options=options, sources=inputs.sources,
                            fields=[schema.VISION, schema.TACTILE, schema.META],
                            labels={"material": inputs.names,
                                    "hard_soft": list(schema.HARD_SOFT_NAMES),
                                    "rough_smooth": list(schema.ROUGH_SMOOTH_NAMES)})
    manifest["skipped"] = skips.to_json()
    manifest["notes"] = _notes(inputs, split_sets, report)
    manifest["tag"] = report
    for spec in split_sets.values():  # the samples of video v are in its unit's fragment
        spec["splits"] = {split: [(unit_of[v], key, episode) for v, key, episode in entries]
                          for split, entries in spec["splits"].items()}
    manifest = engine.write_dataset(dataset_dir, store, manifest=manifest, split_sets=split_sets,
                                    opts=opts, reporter=reporter)
    engine.print_summary(manifest, skips, reporter.echo)
    return manifest


def _official_splits(inputs: TagInputs, staged: dict[str, set[str]]) -> dict:
    splits = {}
    for split, refs in inputs.official.items():
        entries = []
        for ref in refs:
            f = inputs.frames[ref]
            key = schema.tag_key(f.video_id, f.frame)
            if key in staged.get(f.video_id, ()):
                entries.append((f.video_id, key, f.video_id))
        splits[split] = entries
    return splits


def _by_video_splits(assignment: dict[str, str], staged: dict[str, set[str]],
                     skips: SkipLog) -> dict:
    splits: dict[str, list] = {"train": [], "test": []}
    for video, keys in sorted(staged.items()):
        side = assignment.get(video)
        for key in sorted(keys):
            if side is None:
                skips.add("video_not_in_by_video_split", key)
            else:
                splits[side].append((video, key, video))
    return splits


def _file_report(inputs: TagInputs, videos: list[str], staged: dict[str, set[str]],
                 extras: dict[str, dict], opts: ConvertOptions) -> dict:
    """Per split file: lines, samples made from them and every skipped line by reason, so that
    ``lines == samples + sum(skipped)`` (summed over parts when converted in parts)."""
    mine = set(videos)
    report = {}
    for name, stats in inputs.files.items():
        skipped = dict(stats["skipped"]) if opts.part == 0 else {}
        samples = 0
        for ref in inputs.official[stats["split"]]:
            f = inputs.frames[ref]
            if f.video_id not in mine:
                continue
            if schema.tag_key(f.video_id, f.frame) in staged[f.video_id]:
                samples += 1
            else:
                reason = extras[f.video_id].get("skipped_frames", {}).get(str(f.frame), "unknown")
                skipped[reason] = skipped.get(reason, 0) + 1
        report[name] = {"split": stats["split"], "lines": stats["lines"], "samples": samples,
                        "skipped": dict(sorted(skipped.items()))}
    return report


def _notes(inputs: TagInputs, split_sets: dict, report: dict) -> list[str]:
    notes = []
    if "official" in split_sets:
        splits = split_sets["official"]["splits"]
        train = {e[2] for e in splits["material_train"]}
        test = {e[2] for e in splits["material_test"]}
        notes.append(f"official material_train and material_test are split by touch segment, not "
                     f"by video: they share {len(train & test)} of {len(test)} test videos, so "
                     "they are not declared disjoint (use by_video for a leakage-free split)")
    if "by_video" in report:
        notes.append(f"by_video assignment: {report['by_video']['assignment']}")
    unequal = sorted(v for v, r in report["videos"].items()
                     if r["streams"] and r["streams"].get("vision_frames")
                     != r["streams"].get("tactile_frames"))
    if unequal:
        notes.append(f"{len(unequal)} videos have streams of different length; frames are paired "
                     "up to the shorter stream")
    turned = sorted(v for v, r in report["videos"].items() if r.get("display_matrix")
                    or (r["streams"] or {}).get("display_rotation"))
    if turned:
        notes.append(f"{len(turned)} videos carry a display matrix: their images are stored as "
                     "shown, turned (and mirrored) as ffmpeg shows them; the sequential reader "
                     "turns but does not mirror (tag.videos.<id>.display_matrix, "
                     "streams.display_rotation)")
    sequential = sorted(v for v, r in report["videos"].items()
                        if r["reader"] == READER_SEQUENTIAL
                        and not {"missing", "unreadable"} & set(r["streams"] or {}))
    if sequential:
        notes.append(f"{len(sequential)} videos could not be indexed and were read sequentially "
                     "with OpenCV: their frames are numbered and paired in decode order, so a "
                     "packet lost from one stream shifts its pairs, and a change of frame size "
                     "is scaled to the first size (tag.videos.<id>.streams.index_unavailable)")
    several = sorted(v for v, r in report["videos"].items()
                     if (r["streams"] or {}).get("video_streams"))
    if several:
        notes.append(f"{len(several)} videos have an mp4 file with more than one video stream: "
                     "the first was read (tag.videos.<id>.streams.video_streams names the "
                     "streams and the one read)")
    patched = {v: len(r["frames_from_video"]) for v, r in report["videos"].items()
               if r.get("frames_from_video")}
    if patched:
        notes.append(f"{sum(patched.values())} frames missing from the frame folders of "
                     f"{len(patched)} videos were decoded from their mp4 files instead "
                     "(tag.videos.<id>.frames_from_video)")
    if inputs.train_test_overlap:
        notes.append(f"{inputs.train_test_overlap} frames were listed in both a train and a test "
                     "list of the same task: they are kept in the test split only (skipped "
                     "reason train_test_overlap)")
    if inputs.label_txt["disagreements"]:
        notes.append(f"label.txt disagrees with the material lists on "
                     f"{inputs.label_txt['disagreements']} frames; the lists were used")
    return notes
