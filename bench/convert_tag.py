"""TAG conversion: ``mvitac-convert tag`` vs the two-step baseline, the decode-everything floor,
the decode-only-what-is-needed floor and today's (sequential) converter, on 640×480 videos of
realistic length whose split lists have the real density and run length, at three keyframe
intervals (MPEG-4 GOP 12 as OpenCV's mp4v writer makes it, H.264 GOP 30, H.264 GOP 250 with
B-frames): the real captures' GOP is unknown and what seeking gains depends on it.

- converter: ``mvitac-convert tag RAW OUT --splits S --split-set official --workers W`` (its click
  entry point in a fresh interpreter): packet index, seek per run of listed frames, decode from the
  keyframe, JPEG-encode the listed frames, stage, pack the four official splits, manifest.
- today's converter: the same command with the sequential OpenCV reader forced
  (``mvitac.converters.tag.frames.FORCE_SEQUENTIAL``): every frame decoded up to the last listed one.
- baseline: step 1 extracts every frame of both videos to JPEG files with OpenCV
  (``VideoCapture.read`` + ``imwrite``, as the authors' extraction script does); step 2 reads the
  frame files each official split file lists and packs them into one tar per split.
- converter on 1 of the cores: the converter with 1 worker in a process tree restricted to one
  CPU (its threads then share that core): against 2 workers on 2 cores, what adding a core and a
  worker gains, which the 1 → 2 workers row cannot show where one worker's threads already
  use more than one core.
- floor (decode everything): ``grab`` every frame of both streams up to the last listed one,
  ``retrieve`` and JPEG-encode the listed ones; nothing written.
- floor (decode what is needed): PyAV, per run of consecutive listed frames: seek to the keyframe
  at or before it, decode to its last frame, JPEG-encode the listed frames; nothing written.

All encode at quality 95 (the converter's default) with the converter's own encoder, each from
what its decoder gives: the decode-everything floor, like today's converter, has OpenCV's BGR
arrays (``mvitac.converters.images.encode_jpeg_bgr``); the needed-frames floor, like the
converter, has PyAV's pictures, which it encodes from their 4:2:0 planes
(``mvitac.converters.tag.pictures.PictureEncoder``) and decodes with the converter's decoder
threads (``seek_reader.set_decoder_threads``). A note measures what the encoder's route alone is
worth (``tag_analysis.encoder_routes``).
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tarfile
import time
from dataclasses import dataclass
from pathlib import Path

from mvitac import __version__

from .child import run_child
from .harness import Scratch, bench_main, cached
from .report import Section, Target, fmt
from .tag_analysis import extrapolate_notes
from .tag_data import ENCODINGS, SPLIT_FILES, first_frame_only, listed_frames, real_density, write_tree
from .timing import interleaved, median

QUALITY = 95
GOP12 = "MPEG-4 GOP 12"
GOALS = {"baseline": 6.0, "floor": 3.0, "needed": 0.8, "today": 1.0, "scaling": 1.6}
PRELOAD = {"converter": ("mvitac.cli.convert",), "today": ("mvitac.cli.convert",),
           "one-core": ("mvitac.cli.convert",), "baseline": ("cv2",),
           "floor": ("cv2", "mvitac.converters.images"),
           "needed": ("av", "mvitac.converters.tag.pictures")}
LABELS = {"converter": "mvitac-convert tag (index + seek)",
          "today": "today's converter (sequential decode)",
          "baseline": "two-step baseline (extract all, pack)",
          "floor": "floor: decode everything, encode listed",
          "needed": "floor: decode what is needed, encode listed",
          "one-core": "mvitac-convert tag, on 1 of the cores"}
CORES = {"one-core": 1}  # variants run on fewer CPUs than the machine has


@dataclass
class TagSize:
    videos: int = 2
    frames: int = 3000  # per stream
    width: int = 640
    height: int = 480
    workers: tuple[int, ...] = (1, 2)
    repeats: int = 2


FULL = TagSize()
SMOKE = TagSize(videos=2, frames=90, width=64, height=48, workers=(1,), repeats=1)


# --- the variants (each runs in a fresh child process; ``out`` does not exist yet) ---------------


def run_converter(raw: str, splits: str, out: str, workers: int, sequential: bool = False) -> dict:
    from mvitac.cli.convert import main
    from mvitac.converters.tag import frames

    frames.FORCE_SEQUENTIAL = sequential  # in-process only: "today" runs with 1 worker
    main(["tag", raw, out, "--splits", splits, "--split-set", "official", "--workers",
          str(workers), "--allow-empty-splits"], standalone_mode=False)
    manifest = json.loads((Path(out) / "tag" / "manifest.json").read_text())
    readers = sorted({v["reader"] for v in manifest["tag"]["videos"].values()})
    return {"samples": sum(s["count"] for s in manifest["split_sets"]["official"]["splits"]
                           .values()), "readers": readers}


def run_today(raw: str, splits: str, out: str, workers: int) -> dict:
    return run_converter(raw, splits, out, workers, sequential=True)


def _extract_stream(video: str, out_dir: str) -> int:
    """The authors' extraction: every frame of one stream to a 10-digit JPEG file."""
    import cv2

    Path(out_dir).mkdir(parents=True, exist_ok=True)
    cap, count = cv2.VideoCapture(video), 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        cv2.imwrite(str(Path(out_dir) / f"{count:010d}.jpg"), bgr,
                    [cv2.IMWRITE_JPEG_QUALITY, QUALITY])
        count += 1
    cap.release()
    return count


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    tar.addfile(info, io.BytesIO(data))


def run_baseline(raw: str, splits: str, out: str, workers: int) -> dict:
    out_path = Path(out)
    extracted = sum(_extract_stream(str(video / f"{stream}.mp4"), str(out_path / video.name / f))
                    for video in sorted((Path(raw) / "dataset").iterdir())
                    for stream, f in (("video", "video_frame"), ("gelsight", "gelsight_frame")))
    samples = 0
    for name in SPLIT_FILES:
        label = "rough_smooth" if "rough" in name else "material"
        with tarfile.open(out_path / f"{name.removesuffix('.txt')}.tar", "w") as tar:
            for line in filter(str.strip, (Path(splits) / name).read_text().split("\n")):
                ref, value = line.split(",")
                video, frame_file = ref.split("/")
                files = [out_path / video / folder / frame_file
                         for folder in ("video_frame", "gelsight_frame")]
                if not all(f.is_file() for f in files):
                    continue
                key = f"{video}-{frame_file.split('.')[0]}"
                _add(tar, f"{key}.vision.jpg", files[0].read_bytes())
                _add(tar, f"{key}.tactile.jpg", files[1].read_bytes())
                _add(tar, f"{key}.json", json.dumps({"episode": video, label: int(value)}).encode())
                samples += 1
    return {"samples": samples, "extracted": extracted}


def _floor_video(video_dir: str, wanted: list[int]) -> dict:
    """Decode both streams up to the last wanted frame, encode the wanted ones."""
    import cv2

    from mvitac.converters.images import encode_jpeg_bgr

    caps = [cv2.VideoCapture(str(Path(video_dir) / n)) for n in ("video.mp4", "gelsight.mp4")]
    wanted_set = set(wanted)
    stats = {"decoded_pairs": 0, "encoded_images": 0, "decode_s": 0.0, "encode_s": 0.0}
    for frame in range(max(wanted) + 1):
        t0 = time.perf_counter()
        ok = all(c.grab() for c in caps)
        images = [c.retrieve()[1] for c in caps] if ok and frame in wanted_set else []
        t1 = time.perf_counter()
        stats["decode_s"] += t1 - t0
        if not ok:
            break
        stats["decoded_pairs"] += 1
        for image in images:
            encode_jpeg_bgr(image, QUALITY)
            stats["encoded_images"] += 1
        stats["encode_s"] += time.perf_counter() - t1
    for c in caps:
        c.release()
    return stats


def _runs(frames: list[int]) -> list[list[int]]:
    runs: list[list[int]] = []
    for f in frames:
        if runs and f == runs[-1][-1] + 1:
            runs[-1].append(f)
        else:
            runs.append([f])
    return runs


def _needed_stream(path: Path, wanted: list[int], threads: int) -> dict:
    """Seek to the keyframe at or before each run, decode to its end, encode the run's frames."""
    import av

    from mvitac.converters.tag.pictures import PictureEncoder
    from mvitac.converters.tag.seek_reader import set_decoder_threads

    encoder = PictureEncoder(None, QUALITY)

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        packets = [(p.pts, p.dts, p.is_keyframe) for p in container.demux(stream) if p.size]
        pts = sorted(p[0] for p in packets)
        keys = sorted((p[0], p[1]) for p in packets if p[2])
        ctx = stream.codec_context
        set_decoder_threads(ctx, threads)  # as the converter's reader decodes
        stats = {"decoded": 0, "encoded": 0}
        for run in _runs(wanted):
            first, last = pts[run[0]], pts[run[-1]]
            key_dts = max((k for k in keys if k[0] <= first), default=keys[0])[1]
            container.seek(key_dts, stream=stream, backward=True)
            todo = set(pts[f] for f in run)
            for frame in container.decode(stream):
                stats["decoded"] += 1
                if frame.pts in todo:
                    todo.discard(frame.pts)
                    encoder.picture(frame)  # as the converter encodes a picture
                    stats["encoded"] += 1
                if not todo or frame.pts > last:
                    break
    return stats


def run_floor(raw: str, splits: str, out: str, workers: int) -> dict:
    per_video = [_floor_video(str(Path(raw) / "dataset" / v), sorted(fs))
                 for v, fs in sorted(listed_frames(Path(splits)).items())]
    return {k: sum(v[k] for v in per_video) for k in per_video[0]}


def run_needed(raw: str, splits: str, out: str, workers: int) -> dict:
    threads = max(1, len(os.sched_getaffinity(0)) // workers)
    total = {"decoded": 0, "encoded": 0}
    for video, frames in sorted(listed_frames(Path(splits)).items()):
        for name in ("video.mp4", "gelsight.mp4"):
            for k, v in _needed_stream(Path(raw) / "dataset" / video / name, sorted(frames),
                                       threads).items():
                total[k] += v
    return total


RUNNERS = {"converter": run_converter, "today": run_today, "baseline": run_baseline,
           "floor": run_floor, "needed": run_needed, "one-core": run_converter}


# --- the benchmark -------------------------------------------------------------------------------


def _measure(encoding: str, size: TagSize, root: Path, repeats: int, density, run_length):
    key = (f"tag-{encoding.split()[0]}-{encoding.split()[2]}-{size.videos}v-{size.frames}f-"
           f"{size.width}x{size.height}-{__version__}")
    make = lambda d: write_tree(d, encoding, videos=size.videos, frames=size.frames,  # noqa: E731
                                width=size.width, height=size.height, density=density,
                                run=round(run_length))
    started = time.perf_counter()
    generated, reused = cached(key.replace(" ", ""), make, root)
    made = "reused" if reused else f"written in {time.perf_counter() - started:.0f} s"
    raw, splits = generated / "touch_and_go", generated / "tag_splits"
    variants, values = {}, {}
    jobs = ([(kind, 1) for kind in RUNNERS if kind != "one-core" or len(size.workers) > 1]
            + [("converter", w) for w in size.workers if w > 1])
    for kind, w in jobs:
        def once(r, kind=kind, w=w):
            # the previous repeat's output goes outside the timing: deleting it is not conversion
            shutil.rmtree(root / f"out-{kind}", ignore_errors=True)
            result = run_child(f"bench.convert_tag:{RUNNERS[kind].__name__}",
                               {"raw": str(raw), "splits": str(splits),
                                "out": str(root / f"out-{kind}"), "workers": w},
                               preload=PRELOAD[kind], cores=CORES.get(kind))
            values[(kind, w)] = result.value
            return result
        variants[(kind, w)] = once
    runs = interleaved(variants, repeats)
    first_only = first_frame_only(splits, root / f"first-{encoding[:5]}")
    fixed = {}
    for w in size.workers:
        shutil.rmtree(root / "out-fixed", ignore_errors=True)
        fixed[w] = run_child("bench.convert_tag:run_converter",
                             {"raw": str(raw), "splits": str(first_only),
                              "out": str(root / "out-fixed"), "workers": w},
                             preload=PRELOAD["converter"]).seconds
    first_video = sorted((raw / "dataset").iterdir())[0] / "video.mp4"
    return {"seconds": {k: median([r.seconds for r in v]) for k, v in runs.items()},
            "cores": {k: median([r.cores for r in v]) for k, v in runs.items()},
            "rss": {k: max(r.peak_rss for r in v) for k, v in runs.items()},
            "values": values, "fixed": fixed, "made": made,
            "listed": sum(len(f) for f in listed_frames(splits).values()),
            "seek": run_child("bench.tag_analysis:seek_cost", {"video": str(first_video)},
                              preload=("av",)).value,
            "routes": run_child("bench.tag_analysis:encoder_routes", {"video": str(first_video)},
                                preload=("av", "mvitac.converters.tag.pictures")).value,
            "load": os.getloadavg()}


def _targets(encoding: str, m: dict, workers: tuple[int, ...]) -> list[Target]:
    s = m["seconds"]
    conv = s[("converter", 1)]
    suffix = "" if encoding == GOP12 else f", {encoding}"
    targets = [Target(f"converter vs baseline, 1 worker(s){suffix}", s[("baseline", 1)] / conv,
                      GOALS["baseline"] if encoding == GOP12 else None),
               Target(f"converter vs floor, 1 worker(s){suffix}", s[("floor", 1)] / conv,
                      GOALS["floor"] if encoding == GOP12 else None),
               Target(f"converter vs decode-what-is-needed floor, 1 worker(s){suffix}",
                      s[("needed", 1)] / conv, GOALS["needed"]),
               Target(f"converter vs today's converter, 1 worker(s){suffix}",
                      s[("today", 1)] / conv, GOALS["today"])]
    if len(workers) > 1:
        targets.append(Target(f"converter scaling 1 → {workers[-1]} workers{suffix}",
                              conv / s[("converter", workers[-1])], GOALS["scaling"]))
        targets.append(Target(f"converter scaling with the cores: 1 worker on 1 core → "
                              f"{workers[-1]} workers on {workers[-1]}{suffix}",
                              s[("one-core", 1)] / s[("converter", workers[-1])], None))
    return targets


def run(smoke: bool = False, repeats: int | None = None, workdir: str | None = None) -> Section:
    size = SMOKE if smoke else FULL
    repeats = repeats or size.repeats
    started = time.perf_counter()
    density, run_length, density_source = real_density()
    measured = {}
    with Scratch(workdir) as root:
        root = Path(root) / "tag"
        shutil.rmtree(root, ignore_errors=True)
        root.mkdir(parents=True)
        for encoding in ENCODINGS:
            measured[encoding] = _measure(encoding, size, root, repeats, density, run_length)
    rows, targets = [], []
    for encoding, m in measured.items():
        conv = m["seconds"][("converter", 1)]
        pairs = size.videos * size.frames
        for (kind, w), t in sorted(m["seconds"].items(), key=lambda kv: (kv[0][1],
                                                                          list(RUNNERS).index(
                                                                              kv[0][0]))):
            samples = m["values"][(kind, w)].get("samples", m["values"][("converter", 1)]
                                                 ["samples"])
            rows.append([encoding, LABELS[kind], str(w), fmt(t), fmt(pairs / t), fmt(samples / t),
                         fmt(t / conv), f"{m['cores'][(kind, w)]:.2f}",
                         f"{m['rss'][(kind, w)] / 2**20:,.0f}"])
        targets += _targets(encoding, m, size.workers)
    section = Section(
        "convert_tag", "TAG conversion",
        f"{size.videos} videos per encoding, {size.frames:,} frames per stream "
        f"({size.width}×{size.height}, panning camera-like texture; "
        + "; ".join(f"{e}: {m['made']}" for e, m in measured.items()) + "), split lists at the "
        f"real density {100 * density:.2f} % in runs of {round(run_length)} frames "
        f"({measured[GOP12]['listed']} listed frames per encoding; `--split-set official`). "
        f"Median of {repeats} interleaved repeats per variant, each in a fresh interpreter; times "
        "exclude interpreter start-up. Load average (1 min) when each encoding started: "
        + ", ".join(f"{e} {m['load'][0]:.1f}" for e, m in measured.items())
        + f" on {len(os.sched_getaffinity(0))} cores (a shared machine).",
        ["encoding", "variant", "workers", "seconds", "frame pairs/s", "samples/s",
         "time / converter's", "cores busy", "peak RSS MiB"], rows, targets=targets)
    section.notes.append(f"real density: {density_source}.")
    section.notes += _notes(measured, size)
    section.notes += extrapolate_notes(measured, size)
    section.seconds = time.perf_counter() - started
    return section


def _notes(measured: dict, size: TagSize) -> list[str]:
    from mvitac.converters.tag.seek_reader import SEEK_COST_FRAMES

    notes = []
    for encoding, m in measured.items():
        readers = m["values"][("converter", 1)]["readers"]
        today = m["values"][("today", 1)]["readers"]
        needed = m["values"][("needed", 1)]
        floor = m["values"][("floor", 1)]
        decode_ms = 1000 * floor["decode_s"] / floor["decoded_pairs"]
        encode_ms = 2000 * floor["encode_s"] / floor["encoded_images"]  # per frame pair
        share = floor["encoded_images"] / 2 / floor["decoded_pairs"]
        bound = (decode_ms + share * encode_ms) / (share * (decode_ms + encode_ms))
        notes.append(
            f"{encoding}, where the time goes (the decode-everything floor, timed inside): "
            f"decoding a frame pair costs {decode_ms:.2f} ms, JPEG-encoding a pair "
            f"{encode_ms:.2f} ms; {100 * share:.1f} % of the pairs are listed, so even a "
            "converter that decoded only the listed frames and did nothing else could be at most "
            f"{bound:.2f}× faster than this floor (encoding the listed frames is work both do).")
        routes = m["routes"]
        saved = floor["encoded_images"] * (routes["bgr_ms"] - routes["planes_ms"]) / 1000
        as_converter = m["seconds"][("floor", 1)] - saved
        notes.append(
            f"{encoding}, the JPEG route: encoding a decoded {routes['size']} picture from its "
            "4:2:0 planes "
            f"(the converter) costs {routes['planes_ms']:.2f} ms, through BGR (swscale + OpenCV, "
            f"as a BGR decoder such as the decode-everything floor's pays it) "
            f"{routes['bgr_ms']:.2f} ms ({routes['images']} pictures of the first video.mp4, "
            "alternating, one process"
            + ("" if routes["all_from_planes"] else "; some of them took the BGR route anyway")
            + "). Had the decode-everything floor the converter's route, "
            f"it would take about {as_converter:.2f} s and the converter would be "
            f"{as_converter / m['seconds'][('converter', 1)]:.2f}× faster than it: that much of "
            "the ratio comes from decoding only what is needed, the rest from the JPEG route.")
        notes.append(
            f"{encoding}: the converter read every video with {', '.join(readers)} (today's: "
            f"{', '.join(today)}); the needed-frames floor decoded {needed['decoded']:,} frames "
            f"for {needed['encoded']:,} listed images of {2 * size.videos * size.frames:,}; "
            f"re-seek cost measured on the first video.mp4: {m['seek']['seek_ms']:.2f} ms = "
            f"{m['seek']['frames']:.1f} frame decodes ({m['seek']['frame_ms']:.2f} ms each; the "
            f"reader merges runs whose gap is shorter than SEEK_COST_FRAMES = {SEEK_COST_FRAMES}); "
            "fixed cost of a run (lists naming frame 0 of each video only): "
            + ", ".join(f"{m['fixed'][w]:.2f} s with {w} worker(s)" for w in size.workers) + ".")
        if len(size.workers) > 1:
            w1, w2 = size.workers[0], size.workers[-1]
            s, fixed = m["seconds"], m["fixed"]
            notes.append(
                f"{encoding}, scaling {w1} → {w2} workers without the fixed cost of a run: "
                f"{(s[('converter', w1)] - fixed[w1]) / (s[('converter', w2)] - fixed[w2]):.2f}×; "
                f"cores busy {m['cores'][('converter', w1)]:.2f} with {w1} worker and "
                f"{m['cores'][('converter', w2)]:.2f} with {w2} (of {len(os.sched_getaffinity(0))}"
                "; the load average above is other users' work on the same cores). One worker's "
                "decoder and encoder threads already keep that many cores busy, so more workers "
                f"can gain at most {len(os.sched_getaffinity(0)) / m['cores'][('converter', w1)]:.2f}"
                "× here; they pay off where cores outnumber what one video's threads use. With the "
                f"cores, {w1} worker on 1 core → {w2} workers on {w2}, without the fixed cost of a "
                "run (taken as the 1-worker one's on all cores): "
                f"{(s[('one-core', 1)] - fixed[w1]) / (s[('converter', w2)] - fixed[w2]):.2f}×.")
    return notes


def main() -> None:
    bench_main(run, __doc__)


if __name__ == "__main__":
    main()
