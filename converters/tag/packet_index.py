"""The packet index of one mp4 video stream: a demux-only pass (PyAV, nothing decoded) that gives
every frame its presentation-order number exactly as a sequential decode numbers it.

A sequential decoder outputs one frame per packet, in presentation (pts) order, except for packets
the demuxer marks discarded (the part an edit list cuts off: decoded as references, never shown).
So frame *i* is the packet of the *i*-th smallest pts among the packets that are not discarded,
whatever the frame rate (variable rates only change the gaps between pts) and whatever the decode
order (B-frames only permute it). The index keeps, per frame, its packet's position in decode
order, and the decode positions of the keyframes, which is all the seeking reader needs.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
from pathlib import Path

import av


class IndexUnavailable(Exception):
    """The stream cannot be numbered exactly from its packets (the reason is the message)."""


@dataclass
class StreamIndex:
    pts: list[int]  # per frame (presentation order): its packet's pts
    packet_pts: list[int]  # per packet (decode order)
    dts: list[int | None]  # per packet (decode order): where to seek to reach it
    disposable: list[bool]  # per packet: no other frame refers to it
    decode_pos: list[int]  # per frame: its packet's position in decode order
    keyframes: list[int]  # decode positions of keyframe packets, ascending
    frame_of_pts: dict[int, int]  # pts -> frame number (discarded packets have none)
    pos_of_pts: dict[int, int]  # pts -> decode position
    header_frames: int | None  # what the container's header claims
    packets: int  # packets in decode order
    discarded: int  # packets an edit list discards
    partial_tail: int  # packets cut off at the end of a truncated file (not numbered)
    cut_short: bool = False  # the file lacks the data of samples its header promises
    after_cut: int = 0  # frames of a truncated file shown after one the cut may have lost

    @property
    def frames(self) -> int:
        return len(self.pts)

    def keyframe_before(self, decode_pos: int) -> int:
        """Decode position of the last keyframe at or before ``decode_pos``."""
        return self.keyframes[bisect_right(self.keyframes, decode_pos) - 1]

    def next_keyframe(self, decode_pos: int) -> int:
        """Decode position of the first keyframe after ``decode_pos`` (``packets`` if none)."""
        k = bisect_right(self.keyframes, decode_pos)
        return self.keyframes[k] if k < len(self.keyframes) else self.packets

    def facts(self) -> dict:
        return {"frames": self.frames, "header_frames": self.header_frames,
                "keyframes": len(self.keyframes), "discarded_packets": self.discarded,
                "partial_packets": self.partial_tail, "frames_after_cut": self.after_cut}


def video_streams(path: Path) -> dict | None:
    """``{"streams": [container index of each video stream], "read": the one read}`` for a file
    with more than one video stream, None for one (or none, or a file FFmpeg cannot open). Both
    readers read the first: PyAV's ``streams.video[0]``, and OpenCV takes the first it finds."""
    try:
        with av.open(str(path)) as container:
            indices = [s.index for s in container.streams.video]
    except av.FFmpegError:
        return None
    return {"streams": indices, "read": indices[0]} if len(indices) > 1 else None


def build_index(path: Path) -> StreamIndex:
    """Index the first video stream of ``path``; raises ``IndexUnavailable`` (or an ``av`` error
    for a file FFmpeg cannot open) where the numbering could not be exact."""
    with av.open(str(path)) as container:
        if not container.streams.video:
            raise IndexUnavailable("no video stream")
        stream = container.streams.video[0]
        header = stream.frames or None
        rows = []  # (pts, dts, keyframe, discard, corrupt, disposable) in decode order
        for packet in container.demux(stream):
            if packet.size == 0 and packet.pts is None:
                continue  # the demuxer's end-of-stream marker
            rows.append((packet.pts, packet.dts, packet.is_keyframe, packet.is_discard,
                         packet.is_corrupt, packet.is_disposable))
    # a file cut short ends in packets whose data is not all there: they are not frames
    partial = 0
    while rows and rows[-1][4]:
        rows.pop()
        partial += 1
    cut = partial > 0 or (header is not None and len(rows) < header
                          and _samples_with_data(path) < header)
    return _numbered(rows, header, partial, cut)


def _samples_with_data(path: Path) -> int:
    """Packets of the first video stream, edit lists ignored. A header may count more samples
    than the demuxer gives without a cut: an edit list that trims whole GOPs off the start drops
    them unmarked. Ignoring it, every sample whose data the file holds comes."""
    with av.open(str(path), options={"ignore_editlist": "1"}) as container:
        return sum(1 for packet in container.demux(container.streams.video[0]) if packet.size)


def _numbered(rows: list[tuple], header: int | None, partial: int,
              cut: bool = False) -> StreamIndex:
    if not rows:
        raise IndexUnavailable("no packets")
    if any(r[0] is None for r in rows):
        raise IndexUnavailable("packets without a presentation timestamp")
    if len({r[0] for r in rows}) != len(rows):
        raise IndexUnavailable("two packets share a presentation timestamp")
    if not rows[0][2]:
        raise IndexUnavailable("the stream does not start with a keyframe")
    shown = sorted((r[0], pos) for pos, r in enumerate(rows) if not r[3])
    after_cut = 0
    if cut:  # the file was cut short: a packet ends at the cut, or whole samples are missing
        # The packets lost at the cut follow the last one kept in decode order, so their pts lie
        # above its dts. A kept frame shown later than that (a P-frame whose B-frames were lost,
        # with B-frames) may come after a lost frame: its number would be off, so it gets none.
        last_dts = rows[-1][1]
        if last_dts is None:
            raise IndexUnavailable("a stream cut short without decode timestamps")
        after_cut = sum(1 for p, _ in shown if p > last_dts)
        shown = [(p, pos) for p, pos in shown if p <= last_dts]
    return StreamIndex(pts=[p for p, _ in shown], packet_pts=[r[0] for r in rows],
                       dts=[r[1] for r in rows], disposable=[r[5] for r in rows],
                       decode_pos=[pos for _, pos in shown],
                       keyframes=[pos for pos, r in enumerate(rows) if r[2]],
                       frame_of_pts={p: i for i, (p, _) in enumerate(shown)},
                       pos_of_pts={r[0]: pos for pos, r in enumerate(rows)},
                       header_frames=header, packets=len(rows),
                       discarded=sum(1 for r in rows if r[3]), partial_tail=partial,
                       cut_short=cut, after_cut=after_cut)
