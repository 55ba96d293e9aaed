"""TAG conversion: frames/s of ``mvitac-convert tag`` vs (a) the two-step baseline of the authors'
pipeline and (b) the floor, with 1 and 2 workers, on synthetic 640×480 videos whose split files
have the real split-line density.

- converter: ``mvitac-convert tag RAW OUT --splits S --split-set official --workers W`` (run
  through its click entry point in a fresh interpreter): one decoding pass per video up to its
  last listed frame, JPEG-encoding only the listed frames, staging, packing the four official
  splits into shards, manifest.
- baseline: step 1 extracts every frame of both videos to JPEG files with OpenCV
  (``VideoCapture.read`` + ``imwrite``, as the authors' extraction script does), one process per
  stream when W > 1; step 2 reads the frame files each official split file lists and packs them,
  with their labels, into one WebDataset tar per split (``webdataset.TarWriter``).
- floor: decode both videos once (``grab`` every frame up to the last listed one, ``retrieve``
  only the listed ones) and JPEG-encode each listed frame once; nothing is written. Per video in
  W processes.

All three encode with OpenCV at quality 95 (the converter's default, OpenCV's imwrite default).
Synthetic data: ``mvitac synth tag --size 640x480`` (two generators in parallel, merged), whose
split files are then thinned to the real density (``bench.tag_data``).
"""

from __future__ import annotations

import io
import json
import multiprocessing as mp
import os
import shutil
import tarfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from mvitac import __version__

from .common import (Scratch, Section, Target, bench_main, cached, fmt, interleaved, median,
                     run_child)
from .tag_data import (SPLIT_FILES, first_frame_only, generate, listed_frames, real_density,
                       thin_split_files, video_frame_counts)

BASELINE_TARGET, FLOOR_TARGET = 3.0, 0.8
PRELOAD = {"converter": ("converters.cli",), "baseline": ("cv2",), "floor": ("cv2",),
           "seek": ("cv2",)}
QUALITY = 95


@dataclass
class TagSize:
    generators: int = 2  # parallel `mvitac synth tag` runs, merged (2 videos each)
    frames: int = 450  # per video
    width: int = 640
    height: int = 480
    workers: tuple[int, ...] = (1, 2)
    repeats: int = 3


FULL = TagSize()
SMOKE = TagSize(generators=1, frames=60, width=64, height=48, workers=(1,), repeats=1)



# --- the three ways (each runs in a fresh child process) -----------------------------------------


def run_converter(raw: str, splits: str, out: str, workers: int) -> dict:
    from converters.cli import main

    shutil.rmtree(out, ignore_errors=True)
    # the fixed-cost run lists frame 0 in train.txt only: its other splits are empty on purpose
    main(["tag", raw, out, "--splits", splits, "--split-set", "official", "--workers",
          str(workers), "--allow-empty-splits"], standalone_mode=False)
    manifest = json.loads((Path(out) / "tag" / "manifest.json").read_text())
    splits_info = manifest["split_sets"]["official"]["splits"]
    return {"samples": sum(s["count"] for s in splits_info.values())}


def _extract_stream(video: str, out_dir: str) -> int:
    """The authors' extraction: every frame of one stream to a 10-digit JPEG file."""
    import cv2

    Path(out_dir).mkdir(parents=True, exist_ok=True)
    cap = cv2.VideoCapture(video)
    count = 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        cv2.imwrite(str(Path(out_dir) / f"{count:010d}.jpg"), bgr,
                    [cv2.IMWRITE_JPEG_QUALITY, QUALITY])
        count += 1
    cap.release()
    return count


def _pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(workers, mp_context=mp.get_context("fork"))


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    tar.addfile(info, io.BytesIO(data))


def run_baseline(raw: str, splits: str, out: str, workers: int) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    out_path = Path(out)
    tasks = [(str(video / f"{stream}.mp4"), str(out_path / video.name / folder))
             for video in sorted((Path(raw) / "dataset").iterdir())
             for stream, folder in (("video", "video_frame"), ("gelsight", "gelsight_frame"))]
    if workers == 1:
        extracted = sum(_extract_stream(*t) for t in tasks)
    else:
        with _pool(workers) as pool:
            extracted = sum(pool.map(_extract_stream, *zip(*tasks)))
    samples = 0
    for name in SPLIT_FILES:
        label = "rough_smooth" if "rough" in name else "material"
        with tarfile.open(out_path / f"{name.removesuffix('.txt')}.tar", "w") as tar:
            for line in (Path(splits) / name).read_text().split("\n"):
                if not line.strip():
                    continue
                ref, value = line.split(",")
                video, frame_file = ref.split("/")
                files = [out_path / video / folder / frame_file
                         for folder in ("video_frame", "gelsight_frame")]
                if not all(f.is_file() for f in files):
                    continue  # past the end of the shorter stream
                key = f"{video}-{frame_file.split('.')[0]}"
                _add(tar, f"{key}.vision.jpg", files[0].read_bytes())
                _add(tar, f"{key}.tactile.jpg", files[1].read_bytes())
                _add(tar, f"{key}.json", json.dumps({"episode": video, label: int(value)}).encode())
                samples += 1
    return {"samples": samples, "extracted": extracted}


def _floor_video(video_dir: str, wanted: list[int]) -> dict:
    """Decode both streams up to the last wanted frame, encode the wanted ones; the time of the
    two parts is kept apart (for the analysis of the baseline ratio)."""
    import cv2

    caps = [cv2.VideoCapture(str(Path(video_dir) / n)) for n in ("video.mp4", "gelsight.mp4")]
    wanted_set, last = set(wanted), max(wanted)
    stats = {"decoded_pairs": 0, "encoded_images": 0, "decode_s": 0.0, "encode_s": 0.0}
    for frame in range(last + 1):
        t0 = time.perf_counter()
        ok = all(c.grab() for c in caps)
        images = [c.retrieve()[1] for c in caps] if ok and frame in wanted_set else []
        t1 = time.perf_counter()
        stats["decode_s"] += t1 - t0
        if not ok:
            break
        stats["decoded_pairs"] += 1
        for image in images:
            cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, QUALITY])
            stats["encoded_images"] += 1
        stats["encode_s"] += time.perf_counter() - t1
    for c in caps:
        c.release()
    return stats


def run_floor(raw: str, splits: str, out: str, workers: int) -> dict:
    frames = listed_frames(Path(splits))
    jobs = [(str(Path(raw) / "dataset" / v), sorted(fs)) for v, fs in sorted(frames.items())]
    if workers == 1:
        per_video = [_floor_video(*j) for j in jobs]
    else:
        with _pool(workers) as pool:
            per_video = list(pool.map(_floor_video, *zip(*jobs)))
    return {k: sum(v[k] for v in per_video) for k in per_video[0]}


SEEK_GAP = 30  # frames: a longer gap to the next listed frame is skipped by seeking


def _seek_video(video_dir: str, wanted: list[int]) -> dict:
    """What-if (not the converter's method): seek over the gaps between runs of listed frames
    (``CAP_PROP_POS_FRAMES``: FFmpeg decodes from the keyframe before the target) instead of
    decoding every frame; encode the listed ones."""
    import cv2

    caps = [cv2.VideoCapture(str(Path(video_dir) / n)) for n in ("video.mp4", "gelsight.mp4")]
    position, encoded = 0, 0  # index of the frame the next grab returns
    for frame in wanted:
        if frame - position > SEEK_GAP:
            for c in caps:
                c.set(cv2.CAP_PROP_POS_FRAMES, frame)
            position = frame
        ok = True
        while ok and position <= frame:
            ok = all(c.grab() for c in caps)
            position += 1
        if not ok:
            break
        for c in caps:
            cv2.imencode(".jpg", c.retrieve()[1], [cv2.IMWRITE_JPEG_QUALITY, QUALITY])
            encoded += 1
    for c in caps:
        c.release()
    return {"encoded_images": encoded}


def run_seek(raw: str, splits: str, out: str, workers: int) -> dict:
    frames = listed_frames(Path(splits))
    jobs = [(str(Path(raw) / "dataset" / v), sorted(fs)) for v, fs in sorted(frames.items())]
    if workers == 1:
        per_video = [_seek_video(*j) for j in jobs]
    else:
        with _pool(workers) as pool:
            per_video = list(pool.map(_seek_video, *zip(*jobs)))
    return {"encoded_images": sum(v["encoded_images"] for v in per_video)}


def seek_is_exact(video: Path, wanted: list[int]) -> tuple[int, int]:
    """(frames identical, frames compared) between seeking as ``_seek_video`` does and decoding
    every frame in order, for one stream."""
    import cv2

    cap, sequential, frame = cv2.VideoCapture(str(video)), {}, 0
    wanted_set = set(wanted)
    while frame <= max(wanted):
        ok, image = cap.read()
        if not ok:
            break
        if frame in wanted_set:
            sequential[frame] = image
        frame += 1
    cap.release()
    cap, position, same = cv2.VideoCapture(str(video)), 0, 0
    for frame in wanted:
        if frame - position > SEEK_GAP:
            cap.set(cv2.CAP_PROP_POS_FRAMES, frame)
            position = frame
        while position <= frame:
            ok, image = cap.read()
            position += 1
        same += frame in sequential and ok and (image == sequential[frame]).all()
    cap.release()
    return int(same), len(wanted)



# --- the benchmark -------------------------------------------------------------------------------


def run(smoke: bool = False, repeats: int | None = None, workdir: str | None = None) -> Section:
    size = SMOKE if smoke else FULL
    repeats = repeats or size.repeats
    started = time.perf_counter()
    density, run_length, density_source = real_density()
    with Scratch(workdir) as root:
        root = Path(root) / "tag"
        shutil.rmtree(root, ignore_errors=True)
        root.mkdir(parents=True)
        gen_start = time.perf_counter()
        key = f"tag-{size.generators * 2}v-{size.frames}f-{size.width}x{size.height}-{__version__}"
        make = lambda d: generate(d, generators=size.generators, frames=size.frames,  # noqa: E731
                                  width=size.width, height=size.height)
        generated, reused = cached(key, make, root)
        made = ("reused from the cache" if reused else
                f"made by `mvitac synth tag` in {time.perf_counter() - gen_start:.0f} s")
        raw, splits = generated / "touch_and_go", root / "tag_splits"
        shutil.copytree(generated / "tag_splits", splits)  # thinned here, the cache stays intact
        counts = video_frame_counts(raw)
        pairs = sum(max(c) for c in counts.values())
        thinned = thin_split_files(splits, pairs, density, round(run_length))
        kinds = {"converter": run_converter, "baseline": run_baseline, "floor": run_floor,
                 "seek": run_seek}
        variants, values = {}, {}
        for w in size.workers:
            for kind, fn in kinds.items():
                def once(r, kind=kind, w=w, fn=fn):
                    result = run_child(f"bench.convert_tag:{fn.__name__}",
                                       {"raw": str(raw), "splits": str(splits),
                                        "out": str(root / f"out-{kind}"), "workers": w},
                                       preload=PRELOAD[kind])
                    values[(kind, w)] = result.value
                    return result
                variants[(kind, w)] = once
        runs = interleaved(variants, repeats)
        fixed_splits = first_frame_only(splits, root / "first_frame_splits")
        fixed = {w: run_child("bench.convert_tag:run_converter",
                              {"raw": str(raw), "splits": str(fixed_splits),
                               "out": str(root / "out-fixed"), "workers": w},
                              preload=PRELOAD["converter"]).seconds for w in size.workers}
        first_video = sorted(listed_frames(splits).items())[0]
        exact = seek_is_exact(raw / "dataset" / first_video[0] / "video.mp4",
                              sorted(first_video[1]))
    seconds = {k: median([r.seconds for r in v]) for k, v in runs.items()}
    cores = {k: median([r.cores for r in v]) for k, v in runs.items()}
    rss = {k: max(r.peak_rss for r in v) for k, v in runs.items()}
    samples = values[("converter", size.workers[0])]["samples"]
    rows, targets = [], []
    for w in size.workers:
        conv = seconds[("converter", w)]
        for kind, label in (("converter", "mvitac-convert tag"),
                            ("baseline", "two-step baseline (extract all, pack)"),
                            ("floor", "floor (decode once, encode listed)"),
                            ("seek", "what-if: seek over gaps, encode listed")):
            t = seconds[(kind, w)]
            rows.append([label, str(w), fmt(t), fmt(pairs / t), fmt(samples / t),
                         fmt(t / conv), f"{cores[(kind, w)]:.2f}",
                         f"{rss[(kind, w)] / 2**20:,.0f}"])
        targets.append(Target(f"converter vs baseline, {w} worker(s)",
                              seconds[("baseline", w)] / conv, BASELINE_TARGET))
        targets.append(Target(f"converter vs floor, {w} worker(s)",
                              seconds[("floor", w)] / conv, FLOOR_TARGET))
    floor = values[("floor", size.workers[0])]
    decode_ms = 1000 * floor["decode_s"] / floor["decoded_pairs"]
    encode_ms = 2000 * floor["encode_s"] / floor["encoded_images"]  # per frame pair
    listed_share = floor["encoded_images"] / 2 / pairs
    bound = (decode_ms + encode_ms) / (decode_ms + listed_share * encode_ms)
    baseline_samples = values[("baseline", size.workers[0])]["samples"]
    section = Section(
        "convert_tag", "TAG conversion",
        f"{len(counts)} synthetic videos ({size.width}×{size.height}, {pairs:,} frame pairs in "
        f"all, {made}), split files thinned to the "
        f"real split-line density {100 * density:.2f} % (runs of {round(run_length)} frames; "
        f"here {thinned['listed']} listed frames = {100 * thinned['density']:.2f} %), "
        f"{samples} samples in the four official splits (`--split-set official`: the splits the "
        f"baseline packs too). Median of {repeats} interleaved "
        "repeats, each in a fresh interpreter; times exclude interpreter start-up.",
        ["variant", "workers", "seconds", "frame pairs/s", "samples/s",
         "time / converter's", "cores busy", "peak RSS MiB"], rows, targets=targets)
    section.notes.append(f"real density: {density_source}; real videos run past their last "
                         "listed frame, so the real density is at most this and the baseline's "
                         "extra work (every frame) at least what is measured here.")
    section.notes.append(
        f"where the time goes (the 1-worker floor, timed inside): decoding a {size.width}×"
        f"{size.height} frame pair "
        f"costs {decode_ms:.2f} ms, JPEG-encoding one {encode_ms:.2f} ms. Extracting every pair "
        f"costs at least decode + encode; converting costs decode + {100 * listed_share:.1f} % of "
        f"the encodes, so skipping encodes alone can make the converter at most "
        f"{bound:.2f}× faster than the baseline; the rest of the baseline's cost is writing and "
        "re-reading the frame files (and the frames after the last listed one).")
    section.notes.append(
        "fixed cost of a converter run (the same command on split files that list only frame 0 "
        "of each video): " + ", ".join(f"{fixed[w]:.2f} s with {w} worker(s)"
                                        for w in size.workers)
        + "; with W > 1 the converter starts W spawned interpreters (which import the converter "
        "again) and a multiprocessing Manager for the progress bar. Real videos are 10-50k frames, "
        "so this weighs far less there than on these short synthetic ones.")
    for w in size.workers:
        extra = seconds[("converter", w)] - seconds[("floor", w)]
        if extra > 0 and seconds[("floor", w)] / seconds[("converter", w)] < FLOOR_TARGET:
            section.notes.append(
                f"converter vs floor with {w} worker(s): the converter takes {extra:.2f} s more "
                f"than the floor; {fixed[w]:.2f} s of it is the fixed cost of a run (above), the "
                "rest is writing every sample twice (staging fragment, then shards; each tar "
                "fsynced and hashed), two colour conversions per image (BGR→RGB→BGR around "
                "the JPEG encoder) and the manifest. The fixed part shrinks relative to the work "
                "on real videos, which are 20-100× longer than these.")
    if len(size.workers) > 1:
        w1, w2 = size.workers[0], size.workers[-1]
        section.notes.append(
            f"scaling from {w1} to {w2} workers: the converter runs "
            f"{seconds[('converter', w1)] / seconds[('converter', w2)]:.2f}× faster, the baseline "
            f"{seconds[('baseline', w1)] / seconds[('baseline', w2)]:.2f}×, the floor "
            f"{seconds[('floor', w1)] / seconds[('floor', w2)]:.2f}× (ideal {w2 / w1:.0f}×). "
            f"OpenCV's FFmpeg decoder runs threads of its own: with {w1} worker the converter "
            f"kept {cores[('converter', w1)]:.2f} cores busy on average and the floor "
            f"{cores[('floor', w1)]:.2f} (of {os.cpu_count()}), so a second process has little "
            "idle CPU left to use on this machine. The converter has one unit of work per video "
            "(here "
            f"{len(counts)}) and packs the shards in one process afterwards; the baseline's "
            "extraction has one task per stream (twice as many), so it balances better.")
    seek_ratio = seconds[("baseline", size.workers[0])] / seconds[("seek", size.workers[0])]
    section.notes.append(
        f"'what-if: seek over gaps' is not what the converter does: it seeks "
        f"(CAP_PROP_POS_FRAMES) over every gap of more than {SEEK_GAP} frames between listed "
        f"frames instead of decoding through it, then encodes the listed frames (nothing "
        f"written). Seeking returned the same pixels as decoding in order for {exact[0]} of "
        f"{exact[1]} listed frames of {first_video[0]}/video.mp4. A converter working this way "
        f"could beat the decode-everything floor; this one would be {seek_ratio:.1f}× the "
        f"baseline with {size.workers[0]} worker(s) before writing its shards.")
    if baseline_samples != samples:
        section.notes.append(f"sample counts differ: converter {samples}, baseline "
                             f"{baseline_samples}")
    section.notes.append("frame pairs/s counts every frame pair of the videos (the work a "
                         "conversion stands for); samples/s counts the samples written.")
    section.seconds = time.perf_counter() - started
    return section


def main() -> None:
    bench_main(run, __doc__)


if __name__ == "__main__":
    main()
