"""Measurements behind the TAG conversion benchmark's notes: what a re-seek costs, what each JPEG
route costs, and the real dataset's conversion time extrapolated from the measured per-frame
costs."""

from __future__ import annotations

import os
import time
from pathlib import Path

from .tag_data import REAL_LISTED, REAL_SPAN, REAL_VIDEOS


def seek_cost(video: str, seeks: int = 12, frames: int = 150) -> dict:
    """Milliseconds of a re-seek (seek + decoder flush + decoding until the first picture comes
    out, less one frame's decode) and of one frame decoded in sequence, with the decoder threads
    of a 1-worker run; also the demux-only index pass per frame."""
    import av

    from mvitac.converters.tag.packet_index import build_index
    from mvitac.converters.tag.seek_reader import set_decoder_threads

    start = time.perf_counter()
    index = build_index(Path(video))
    index_ms = 1000 * (time.perf_counter() - start) / index.frames
    with av.open(video) as container:
        stream = container.streams.video[0]
        ctx = stream.codec_context
        set_decoder_threads(ctx, len(os.sched_getaffinity(0)))
        start, count = time.perf_counter(), 0
        for _ in container.decode(stream):
            count += 1
            if count == frames:
                break
        frame_ms = 1000 * (time.perf_counter() - start) / count
        keys = [index.dts[k] for k in index.keyframes[1:]]
        keys = keys[::max(1, len(keys) // seeks)][:seeks] or [index.dts[0]]
        times = []
        for dts in keys:
            start = time.perf_counter()
            container.seek(dts, stream=stream, backward=True)
            ctx.flush_buffers()
            next(container.decode(stream))
            times.append(1000 * (time.perf_counter() - start))
    seek_ms = max(0.0, sum(times) / len(times) - frame_ms)
    return {"seek_ms": seek_ms, "frame_ms": frame_ms, "frames": seek_ms / frame_ms,
            "index_ms_per_frame": index_ms}


def encoder_routes(video: str, every: int = 10, images: int = 120) -> dict:
    """Milliseconds per image of the two ways to JPEG-encode a decoded picture, on the same
    pictures (every ``every``-th of the video) in one process, alternating which goes first: from
    its 4:2:0 planes (the converter) and through BGR (swscale's ``bgr24`` + OpenCV's encoder:
    what a BGR-decoding pipeline pays after the decode)."""
    import av

    from mvitac.converters.images import encode_jpeg_bgr
    from mvitac.converters.tag.pictures import FROM_PLANES, PictureEncoder

    encoder = PictureEncoder(None, 95)
    spent = {"planes": 0.0, "bgr": 0.0}
    routes = {"planes": encoder.picture,
              "bgr": lambda p: encode_jpeg_bgr(p.to_ndarray(format="bgr24"), 95)}
    count, size = 0, None
    with av.open(video) as container:
        for i, picture in enumerate(container.decode(video=0)):
            size = f"{picture.width}×{picture.height}"
            if i % every:
                continue
            for name in (("planes", "bgr") if count % 2 == 0 else ("bgr", "planes")):
                start = time.perf_counter()
                routes[name](picture)
                spent[name] += time.perf_counter() - start
            count += 1
            if count == images:
                break
    return {"planes_ms": 1000 * spent["planes"] / count, "bgr_ms": 1000 * spent["bgr"] / count,
            "images": count, "size": size, "all_from_planes": encoder.routes[FROM_PLANES] == count}


def extrapolate_notes(measured: dict, size) -> list[str]:
    """The full real dataset (REAL_LISTED listed frames of REAL_VIDEOS videos spanning at least
    REAL_SPAN frames) at the measured per-frame costs, per encoding."""
    out = []
    for encoding, m in measured.items():
        s, listed = m["seconds"], m["listed"]
        index_s = 2 * m["seek"]["index_ms_per_frame"] / 1000  # both streams, per frame pair
        bench_index = index_s * size.videos * size.frames
        per_listed = {w: max(0.0, s[("converter", w)] - m["fixed"][w] - bench_index / w) / listed
                      for w in size.workers}
        w2 = max(size.workers)
        real = {w: REAL_SPAN * index_s / w + REAL_LISTED * per_listed[w] + m["fixed"][w]
                for w in size.workers}
        best = min(size.workers, key=lambda w: real[w])  # the faster setting on these cores
        sixteen = (real[best] - m["fixed"][best]) * len(os.sched_getaffinity(0)) / 16 \
            + m["fixed"][best]
        baseline = REAL_SPAN * s[("baseline", 1)] / (size.videos * size.frames)
        today = REAL_SPAN * s[("today", 1)] / (size.videos * size.frames)
        out.append(
            f"{encoding}, the full real dataset ({REAL_LISTED:,} listed frames of {REAL_VIDEOS} "
            f"videos, ≥ {REAL_SPAN:,} frame pairs) at these measured costs (index pass "
            f"{1000 * index_s:.3f} ms per frame pair, {1000 * per_listed[1]:.1f} ms per listed "
            f"frame with 1 worker, {1000 * per_listed[w2]:.1f} ms per worker with {w2}): "
            f"{_hours(real[best])} on {len(os.sched_getaffinity(0))} cores (this machine, its "
            f"faster setting: {best} worker(s)), "
            f"{_hours(sixteen)} on 16 cores (assuming 16 workers scale linearly: 126 videos keep "
            f"them busy; not measured), vs today's converter {_hours(today)} and the baseline "
            f"{_hours(baseline)} on 2 cores (1 process each, their decoders' own threads).")
    return out


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"
