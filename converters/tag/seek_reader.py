"""Decode only the listed frames of one indexed stream: per segment (a run of listed frames, or
runs close enough to merge), seek to the keyframe the segment's first frame depends on and decode
forward to its last, in PyAV. Frames are matched to their numbers by pts through the packet index
(``packet_index``), never by counting, so a seek that lands elsewhere or a frame the decoder drops
cannot shift the numbering.

A damaged packet costs the frames that do not decode: a frame whose packet yields no picture, or
one FFmpeg flags as corrupt (concealed errors), and the frames decoded after it up to the next
keyframe, which may refer to it (only itself if the demuxer marks it disposable). Decoding goes on
from that keyframe.

Not damage: the leading pictures of the keyframe decoding started at. In an open GOP (x264's
open-gop, FFmpeg's MPEG-4 encoder by default) the frames shown just before a keyframe come after
it in decode order and refer to the GOP before; decoded from a seek they have no picture, by
design. Frames shown from the keyframe on do not refer to them (MPEG-4 B-VOPs are never
references; an open-GOP I-frame is a recovery point), and a listed leading picture gets a segment
that starts a keyframe earlier (``_needed_keyframe``), so none of them is ever needed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, TypeVar

import av

from .packet_index import StreamIndex

T = TypeVar("T")

# A re-seek costs as much as decoding this many frames (seek, decoder flush, threads refilling),
# measured by ``python -m bench.convert_tag`` (its "re-seek cost" note) on 640×480 H.264 and
# MPEG-4; a gap of fewer packets between two runs is decoded through instead.
SEEK_COST_FRAMES = 4
# Listed frames of one segment are converted before they are handed on (a damage found later in
# the segment must be able to cost them): this bounds the memory to that many converted frames.
MAX_SEGMENT_FRAMES = 64


@dataclass
class Segment:
    start: int  # decode position of the keyframe to seek to
    end: int  # last decode position to feed to the decoder
    frames: list[int] = field(default_factory=list)  # listed frames, ascending


def _needed_keyframe(index: StreamIndex, frame: int) -> int:
    """The keyframe a frame's decode starts from; a frame shown before its keyframe (an open
    GOP's leading B-frame) may refer to the GOP before, so it starts one keyframe earlier."""
    pos = index.decode_pos[frame]
    key = index.keyframe_before(pos)
    while key > 0 and index.packet_pts[key] > index.pts[frame]:
        key = index.keyframe_before(key - 1)
    return key


def plan(index: StreamIndex, wanted: list[int], seek_cost: int = SEEK_COST_FRAMES,
         max_frames: int = MAX_SEGMENT_FRAMES) -> list[Segment]:
    """Segments covering the ``wanted`` frames (sorted, each < ``index.frames``)."""
    segments: list[Segment] = []
    for frame in wanted:
        key, pos = _needed_keyframe(index, frame), index.decode_pos[frame]
        last = segments[-1] if segments else None
        if (last is not None and len(last.frames) < max_frames
                and key - last.end - 1 < seek_cost):
            last.start, last.end = min(last.start, key), max(last.end, pos)
            last.frames.append(frame)
        else:
            segments.append(Segment(key, pos, [frame]))
    return segments


class _SeekMissed(Exception):
    """The seek did not land on the segment's keyframe: the segment is read from the start."""


def _decode(ctx, packet) -> list:
    try:
        return ctx.decode(packet)
    except av.FFmpegError:  # a damaged packet: its frame is missing from the output
        return []


def set_decoder_threads(ctx, cores: int) -> None:
    """Give one of a worker's two stream decoders its FFmpeg frame threads, from the worker's
    cores. Frame threads refill after every seek, so on a segment of a few dozen frames they cost
    more than they give where the cores are few: with one worker on 2 cores, single-threaded
    decoders (the encoder pool using the cores) converted 9–20 % faster than 2 frame threads per
    stream (interleaved A/B, MPEG-4 GOP 12, H.264 GOP 30 and 250). Beyond 2 cores, not measured,
    each stream gets half of them."""
    ctx.thread_count = 1 if cores <= 2 else cores // 2
    if ctx.thread_count > 1:
        ctx.thread_type = "AUTO"


class StreamReader:
    """One open stream; ``read(wanted, convert)`` yields ``(frame, convert(picture) or None)``
    where ``picture`` is the decoded ``av.VideoFrame`` (``convert`` may hand it to a thread: a
    frame keeps its own buffers while the decoder goes on)."""

    def __init__(self, path: Path, index: StreamIndex, cores: int):
        self.index = index
        self.container = av.open(str(path))
        self.stream = self.container.streams.video[0]
        set_decoder_threads(self.stream.codec_context, cores)
        self.stats = {"segments": 0, "decoded_packets": 0, "seeks_from_start": 0}

    @property
    def decoder_threads(self) -> int:
        return self.stream.codec_context.thread_count

    def close(self) -> None:
        self.container.close()

    def read(self, wanted: list[int], convert: Callable[[av.VideoFrame], T]
             ) -> Iterator[tuple[int, T | None]]:
        for segment in plan(self.index, wanted):
            self.stats["segments"] += 1
            try:
                results = self._segment(segment, convert, from_start=False)
            except (_SeekMissed, av.FFmpegError):  # the seek missed the keyframe or failed
                self.stats["seeks_from_start"] += 1
                try:
                    results = self._segment(segment, convert, from_start=True)
                except av.FFmpegError:  # not even the start can be read: nothing decodes
                    results = {}
            for frame in segment.frames:
                yield frame, results.get(frame)

    def _segment(self, segment: Segment, convert, from_start: bool) -> dict[int, T]:
        """Converted listed frames of a segment that decoded cleanly."""
        index, ctx = self.index, self.stream.codec_context
        target = index.dts[0 if from_start else segment.start]
        self.container.seek(target if target is not None else 0, stream=self.stream,
                            backward=True, any_frame=False)
        ctx.flush_buffers()
        want, clean, converted = set(segment.frames), set(), {}

        def take(frames) -> None:
            for picture in frames:
                n = index.frame_of_pts.get(picture.pts)
                if n is None or picture.is_corrupt:
                    continue
                clean.add(n)
                if n in want:
                    converted[n] = convert(picture)

        fed = []
        try:
            for packet in self.container.demux(self.stream):
                if packet.size == 0 and packet.pts is None:
                    break
                pos = index.pos_of_pts.get(packet.pts)
                if pos is None or pos < segment.start:
                    continue  # landed before the keyframe: demuxing on is cheap
                if not fed and pos != segment.start and not from_start:
                    raise _SeekMissed  # from the start, a missing keyframe is damage instead
                fed.append(pos)
                take(_decode(ctx, packet))
                if pos >= segment.end:
                    break
        except av.FFmpegError:
            pass  # unreadable data: what was not decoded counts as damaged below
        take(_decode(ctx, None))  # drain the decoder's delayed frames
        ctx.flush_buffers()
        self.stats["decoded_packets"] += len(fed)
        # from the start too, packets before the segment's keyframe were skipped, not fed
        damaged = self._damaged(fed, clean, start=segment.start)
        return {n: v for n, v in converted.items() if index.decode_pos[n] not in damaged}

    def _damaged(self, fed: list[int], clean: set[int], start: int) -> set[int]:
        """Decode positions that did not decode or may refer to one that did not, decoding having
        started at the keyframe at decode position ``start``."""
        index, damaged = self.index, set()
        frame_at = {index.decode_pos[n]: n for n in
                    (index.frame_of_pts.get(index.packet_pts[p]) for p in fed) if n is not None}
        for pos in fed:
            n = frame_at.get(pos)
            if n is None or n in clean or index.packet_pts[pos] < index.packet_pts[start]:
                continue  # not a frame, decoded cleanly, or a leading picture of ``start``
            last = pos if index.disposable[pos] else index.next_keyframe(pos) - 1
            damaged.update(range(pos, last + 1))
        return damaged
