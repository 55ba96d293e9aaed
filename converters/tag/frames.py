"""Frame sources of one Touch-and-Go video: the two mp4 streams, or the extracted JPEG folders.

All yield only the frames asked for, in frame order, and report every frame they cannot deliver
through ``skip(frame, reason)``; frame i of video.mp4 pairs with frame i of gelsight.mp4.

Videos are read by ``read_pairs``: where both streams can be indexed (``packet_index``) only the
listed frames are decoded, by seeking (``seek_reader``); otherwise, and always when
``FORCE_SEQUENTIAL`` is set (the benchmark's "today's converter"), by the sequential fallback
``read_video_pairs``: one OpenCV pass over both streams in lockstep, skipping unwanted frames with
``grab`` (no colour conversion) and stopping after the last wanted frame. Memory stays bounded
whatever the video length.
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable, Iterator, Sequence

import av
import cv2
import numpy as np

from mvitac.shards.reader import JPEG_MAGIC

from .packet_index import IndexUnavailable, StreamIndex, build_index, video_streams
from .pictures import PictureEncoder
from .seek_reader import StreamReader

VISION_VIDEO, TACTILE_VIDEO = "video.mp4", "gelsight.mp4"
VISION_FRAMES, TACTILE_FRAMES = "video_frame", "gelsight_frame"

Skip = Callable[[int, str], None]
Tick = Callable[[int], None]

READER_INDEXED = "index+seek (PyAV)"
READER_SEQUENTIAL = "sequential (OpenCV)"
FORCE_SEQUENTIAL = False  # set by the benchmark to time the sequential reader on indexable files


def frame_file(frame: int) -> str:
    return f"{frame:010d}.jpg"


def has_frame_folders(video_dir: Path) -> bool:
    return (video_dir / VISION_FRAMES).is_dir() and (video_dir / TACTILE_FRAMES).is_dir()


def _header_count(capture: cv2.VideoCapture) -> int | None:
    """Frame count the container claims, or None when it does not say."""
    n = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    return n if n > 0 else None


def _reason_past_stream(frame: int, lengths: list[int | None], grabbed: list[bool]) -> str:
    """Why a frame after the end of decoding is missing: the headers promised it (truncated), only
    the shorter stream ended (unpaired), or it lies past the end of both."""
    known = [n for n in lengths if n is not None]
    if len(known) == 2:
        if frame < min(known):
            return "truncated_video"
        return "frame_past_shorter_stream" if frame < max(known) else "frame_past_end"
    return "frame_past_shorter_stream" if any(grabbed) else "frame_past_end"


def read_video_pairs(video_dir: Path, wanted: Sequence[int], skip: Skip, tick: Tick,
                     facts: dict) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Yield ``(frame, vision BGR, tactile BGR)`` for the ``wanted`` frames (sorted, distinct);
    ``facts`` receives the streams' header lengths and how far decoding got."""
    paths = [video_dir / VISION_VIDEO, video_dir / TACTILE_VIDEO]
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        for f in wanted:
            skip(f, "missing_video")
        facts["missing"] = missing
        return
    captures = [cv2.VideoCapture(str(p)) for p in paths]
    try:
        if not all(c.isOpened() for c in captures):
            facts["unreadable"] = [p.name for p, c in zip(paths, captures) if not c.isOpened()]
            for f in wanted:
                skip(f, "unreadable_video")
            return
        lengths = [_header_count(c) for c in captures]
        facts["vision_frames"], facts["tactile_frames"] = lengths
        turns = [int(c.get(cv2.CAP_PROP_ORIENTATION_META)) for c in captures]
        if any(turns):  # OpenCV turns these pictures itself (and ignores a mirror)
            facts["display_rotation"] = turns
        position = 0  # index of the next frame pair that grab() will return
        grabbed = [True, True]
        for f in wanted:
            # Decode up to the frame whatever the headers say: a header that undercounts
            # (estimated from duration x fps) must not drop frames that exist.
            while all(grabbed) and position <= f:
                grabbed = [c.grab() for c in captures]
                if all(grabbed):
                    position += 1
                    tick(1)
            if not all(grabbed):
                skip(f, _reason_past_stream(f, lengths, grabbed))
                continue
            images = [c.retrieve()[1] for c in captures]
            if any(image is None for image in images):
                skip(f, "undecodable_frame")
                continue
            yield f, images[0], images[1]
        facts["decoded_until"] = position
    finally:
        for c in captures:
            c.release()


def read_pairs(video_dir: Path, wanted: Sequence[int], skip: Skip, tick: Tick, facts: dict,
               encoder: PictureEncoder, cores: int = 1) -> Iterator[tuple[int, bytes, bytes]]:
    """Yield ``(frame, vision JPEG, tactile JPEG)`` for the ``wanted`` frames (sorted, distinct),
    encoded by ``encoder`` on this worker's ``cores``; ``facts`` records which reader read the
    video and what it found."""
    paths = [video_dir / VISION_VIDEO, video_dir / TACTILE_VIDEO]
    indexes, why = None, "FORCE_SEQUENTIAL" if FORCE_SEQUENTIAL else None
    several = {p.name: found for p in paths if p.is_file() and (found := video_streams(p))}
    if several:  # which stream of a file with several was read (a manifest note says so)
        facts["video_streams"] = several
    if all(p.is_file() for p in paths) and not FORCE_SEQUENTIAL:
        try:
            indexes = [build_index(p) for p in paths]
        except (IndexUnavailable, av.FFmpegError) as e:
            why = f"no packet index: {e}"
    if indexes is None:
        facts["reader"] = READER_SEQUENTIAL
        if why:
            facts["index_unavailable"] = why
        for frame, vision, tactile in read_video_pairs(video_dir, wanted, skip, tick, facts):
            yield frame, encoder.bgr(vision), encoder.bgr(tactile)
        return
    facts.update(reader=READER_INDEXED, vision_frames=indexes[0].frames,
                 tactile_frames=indexes[1].frames, encoder_threads=cores,
                 index={"vision": indexes[0].facts(), "tactile": indexes[1].facts()})
    yield from _indexed_pairs(paths, indexes, list(wanted), skip, tick, facts, encoder, cores)


def _indexed_pairs(paths: list[Path], indexes: list[StreamIndex], wanted: list[int], skip: Skip,
                   tick: Tick, facts: dict, encoder: PictureEncoder, cores: int) -> Iterator:
    """Pairs from the seeking readers; the listed frames are encoded (``pictures``) by a pool of
    ``cores`` threads while decoding goes on (decoders and encoders release the GIL), in order."""
    paired = min(ix.frames for ix in indexes)
    decodable = [f for f in wanted if f < paired]
    readers = [StreamReader(p, ix, cores) for p, ix in zip(paths, indexes)]
    facts["decoder_threads"] = readers[0].decoder_threads  # as set, per stream
    previous = -1
    try:
        with ThreadPoolExecutor(max(1, cores)) as pool:
            encode = functools.partial(pool.submit, encoder.picture)
            streams = [r.read(decodable, encode) for r in readers]
            for (frame, vision), (_, tactile) in zip(*streams):
                tick(frame - previous)
                previous = frame
                if vision is None or tactile is None:
                    skip(frame, "undecodable_frame")
                else:
                    yield frame, vision.result(), tactile.result()
        facts["decoding"] = {"vision": readers[0].stats, "tactile": readers[1].stats}
    finally:
        for r in readers:
            r.close()
    for frame in wanted[len(decodable):]:
        skip(frame, _reason_past_index(frame, indexes))


def _reason_past_index(frame: int, indexes: list[StreamIndex]) -> str:
    """Why a frame at or past the shorter stream's end is missing: both streams promised it
    (truncated), it exists in one stream only (unpaired), or in neither. A stream cut short
    promised what its header counts, less the packets an edit list discards (never frames); any
    other stream, its frames (a header may also count samples an edit list trims)."""
    promised = [max(ix.frames, (ix.header_frames or 0) - ix.discarded) if ix.cut_short
                else ix.frames for ix in indexes]
    if frame < min(promised):
        return "truncated_video"
    return "frame_past_shorter_stream" if frame < max(promised) else "frame_past_end"


def _is_jpeg(data: bytes) -> bool:
    """Starts like a JPEG and decodes (at 1/8 scale: cheap)."""
    if data[:2] != JPEG_MAGIC:
        return False
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_8)
    return image is not None


def read_frame_files(video_dir: Path, wanted: Sequence[int], skip: Skip,
                     tick: Tick) -> Iterator[tuple[int, bytes, bytes]]:
    """Yield ``(frame, vision JPEG bytes, tactile JPEG bytes)`` from the extracted folders,
    untouched; a missing or undecodable file is a skip."""
    folders = [video_dir / VISION_FRAMES, video_dir / TACTILE_FRAMES]
    previous = -1
    for f in wanted:
        tick(f - previous)  # advance the bar as the video source would: one per frame index
        previous = f
        paths = [folder / frame_file(f) for folder in folders]
        if not all(p.is_file() for p in paths):
            skip(f, "missing_frame_file")
            continue
        data = [p.read_bytes() for p in paths]
        if not all(_is_jpeg(d) for d in data):
            skip(f, "corrupt_frame_file")
            continue
        yield f, data[0], data[1]
