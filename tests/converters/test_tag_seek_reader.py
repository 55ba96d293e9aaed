"""The exact index+seek TAG reader on H.264 / MPEG-4 files these tests write with PyAV: every
frame shows its own number in big blocks, so each converted frame is checked against its number
and byte for byte against a full sequential decode of the same file (encoded the same way)."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import av
import numpy as np
import pytest
from click.testing import CliRunner

from mvitac.cli.convert_tag import tag_command
from mvitac.converters.tag import frames as tag_frames
from mvitac.converters.tag.packet_index import IndexUnavailable, build_index
from mvitac.converters.tag.pictures import FROM_BGR, FROM_PLANES, PictureEncoder
from mvitac.converters.tag.seek_reader import StreamReader, plan
from mvitac.synthetic.tag import generate_tag
from tag_helpers import SHIPPED, SPLIT_OF_FILE, faststart_truncated, jpeg_rgb, read_shards
from video_helpers import decode_sequential, read_number, write_video


def to_rgb(picture: av.VideoFrame) -> np.ndarray:
    return picture.to_ndarray(format="rgb24")

FRAMES = 300
STREAMS = {  # keyword arguments of write_video per kind of stream
    "h264_b_gop250_vfr": dict(gop=250, bframes=3, vfr=True),
    "h264_gop30": dict(gop=30),
    "mpeg4_gop12_b": dict(codec="mpeg4", gop=12, bframes=2),
    "h264_b_gop30_vfr": dict(gop=30, bframes=2, vfr=True),
}


def _tolerant_decode(path: Path, store=None) -> dict[int, np.ndarray]:
    """Sequential decode of every packet, skipping packets that fail and frames flagged corrupt;
    frame number = rank of the pts among all packets, as counted here from the demuxer. Values:
    RGB arrays, or ``store(picture)``."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        pts = sorted(p.pts for p in container.demux(stream) if p.pts is not None)
    rank = {p: i for i, p in enumerate(pts)}
    out = {}
    with av.open(str(path)) as container:
        for packet in container.demux(container.streams.video[0]):
            try:
                pictures = packet.decode()
            except av.FFmpegError:
                continue
            out.update({rank[f.pts]: store(f) if store else f.to_ndarray(format="rgb24")
                        for f in pictures if not f.is_corrupt})
    return out


# --- one stream --------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", sorted(STREAMS))
def test_index_numbers_frames_as_sequential_decoding_and_seeking_is_exact(kind, tmp_path):
    path = tmp_path / "v.mp4"
    write_video(path, FRAMES, **STREAMS[kind])
    sequential = decode_sequential(path)
    assert [read_number(f) for f in sequential] == list(range(FRAMES))  # the writer's promise
    index = build_index(path)
    assert index.frames == index.header_frames == FRAMES
    # runs of the real shape (a few frames, long gaps), one over a GOP boundary, and the last
    wanted = sorted({f for f in range(FRAMES) if f % 47 < 6} | {28, 29, 30, 31, FRAMES - 1})
    reader = StreamReader(path, index, cores=4)  # 2 frame threads per stream
    # converted later, in another thread, as the converter does: a decoded picture must keep its
    # pixels while the decoder goes on
    with ThreadPoolExecutor(2) as pool:
        pending = dict(reader.read(wanted, lambda picture: pool.submit(to_rgb, picture)))
        got = {f: future.result() for f, future in pending.items()}
    reader.close()
    assert sorted(got) == wanted
    for f in wanted:
        assert read_number(got[f]) == f and np.array_equal(got[f], sequential[f]), f
    assert reader.stats["decoded_packets"] < FRAMES or kind.endswith("gop250_vfr")


def test_an_edit_list_cuts_frames_off_the_numbering_as_decoding_does(tmp_path):
    path = tmp_path / "v.mp4"
    write_video(path, 120, gop=30, bframes=2, lead_in=5)
    sequential = decode_sequential(path)
    assert [read_number(f) for f in sequential] == list(range(5, 120))  # 5 frames cut off
    index = build_index(path)
    assert (index.frames, index.discarded, index.header_frames) == (115, 5, 120)
    wanted = [0, 1, 2, 40, 41, 114]
    reader = StreamReader(path, index, cores=1)
    got = dict(reader.read(wanted, to_rgb))
    reader.close()
    for f in wanted:
        assert read_number(got[f]) == f + 5 and np.array_equal(got[f], sequential[f]), f
    # the header's 120 samples include the 5 cut off: frame 115 is past the end, not truncated
    assert tag_frames._reason_past_index(115, [index, index]) == "frame_past_end"


def test_an_edit_list_that_trims_whole_gops_is_not_a_cut(tmp_path):
    """Trimming past a keyframe, an edit list makes the demuxer drop the GOPs before it outright
    (not marked discarded), so the header counts more samples than come: that is no file cut
    short, and must neither lose the last frames nor call frames past the end truncated."""
    path = tmp_path / "v.mp4"
    write_video(path, 120, gop=30, bframes=2, lead_in=40)
    sequential = decode_sequential(path)
    assert [read_number(f) for f in sequential] == list(range(40, 120))
    index = build_index(path)
    assert index.header_frames == 120 and index.packets < 120  # the first GOP never comes
    assert (index.frames, index.after_cut, index.cut_short) == (80, 0, False)
    reader = StreamReader(path, index, cores=1)
    got = dict(reader.read([0, 78, 79], to_rgb))
    reader.close()
    for f in (0, 78, 79):
        assert read_number(got[f]) == f + 40 and np.array_equal(got[f], sequential[f]), f
    assert tag_frames._reason_past_index(80, [index, index]) == "frame_past_end"


def test_plan_merges_runs_closer_than_a_seek_and_starts_at_the_keyframe(tmp_path):
    path = tmp_path / "v.mp4"
    write_video(path, 120, gop=30)  # keyframes 0, 30, 60, 90; no B-frames
    index = build_index(path)
    assert index.keyframes == [0, 30, 60, 90]
    segments = plan(index, [33, 34, 35, 64, 65, 92], seek_cost=4)
    assert [(s.start, s.end, s.frames) for s in segments] == [
        (30, 35, [33, 34, 35]), (60, 65, [64, 65]), (90, 92, [92])]
    # 35 -> 60: 24 packets between them, more than a seek costs here; fewer: decoded through
    merged = plan(index, [33, 34, 35, 64, 65], seek_cost=30)
    assert [(s.start, s.end, s.frames) for s in merged] == [(30, 65, [33, 34, 35, 64, 65])]
    capped = plan(index, list(range(40)), seek_cost=30, max_frames=16)
    assert [len(s.frames) for s in capped] == [16, 16, 8]
    assert [s.start for s in capped] == [0, 0, 30]


def test_index_is_unavailable_for_a_stream_without_timestamps(tmp_path):
    path = tmp_path / "raw.h264"
    with av.open(str(path), "w", format="h264") as container:
        stream = container.add_stream("libx264", rate=30)
        stream.width, stream.height, stream.pix_fmt = 64, 48, "yuv420p"
        for n in range(10):
            frame = av.VideoFrame.from_ndarray(np.full((48, 64, 3), 9 * n, np.uint8), "rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)
    with pytest.raises(IndexUnavailable, match="timestamp"):
        build_index(path)


# --- the converter on a tree of such videos ----------------------------------------------------


VIDEO_KINDS = {  # per video: (vision kwargs, tactile kwargs, damage)
    0: (STREAMS["h264_b_gop250_vfr"], STREAMS["h264_b_gop250_vfr"], None),
    1: (STREAMS["h264_gop30"], dict(STREAMS["h264_gop30"], frames=250), None),  # tactile shorter
    2: (STREAMS["mpeg4_gop12_b"], STREAMS["mpeg4_gop12_b"], None),
    3: (STREAMS["h264_gop30"], STREAMS["h264_gop30"], "corrupt"),  # vision frame 100 damaged
    4: (STREAMS["h264_gop30"], STREAMS["h264_gop30"], "cut"),  # vision cut at half its bytes
    5: (STREAMS["h264_b_gop30_vfr"], STREAMS["h264_b_gop30_vfr"], "raw_h264"),  # no index
}
CORRUPT_FRAME = 100


def _video_ids(n: int) -> list[str]:
    """Real ids from the official lists shipped with mvitac."""
    train = (SHIPPED / "train.txt").read_text()
    return sorted({line.split("/")[0] for line in train.split("\n") if line})[:n]


def _corrupt_packet(path: Path, frame: int) -> None:
    """Overwrite the data of one frame's packet (no B-frames: decode order = frame order)."""
    with av.open(str(path)) as container:
        packets = [p for p in container.demux(container.streams.video[0]) if p.size]
        victim = packets[frame]
        pos, size = victim.pos, victim.size
    data = bytearray(path.read_bytes())
    garbage = np.random.default_rng(0).integers(0, 256, size - 4, np.uint8)
    data[pos + 4:pos + size] = garbage.tobytes()
    path.write_bytes(bytes(data))


def _raw_h264_as_mp4(path: Path, kwargs: dict, invert: bool) -> None:
    """An Annex B elementary stream (no container timestamps) under the mp4 name: no index."""
    mp4 = path.with_suffix(".tmp.mp4")
    write_video(mp4, kwargs.get("frames", FRAMES), invert=invert,
                **{k: v for k, v in kwargs.items() if k != "frames"})
    with av.open(str(mp4)) as src, av.open(str(path), "w", format="h264") as dst:
        stream_in = src.streams.video[0]
        out = dst.add_stream_from_template(stream_in)
        for packet in src.demux(stream_in):
            if packet.size:
                packet.stream = out
                dst.mux(packet)
    mp4.unlink()


@pytest.fixture(scope="module")
def h264_tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("h264")
    raw, split_dir = generate_tag(root, videos=6, frames=60, width=32, height=24, seed=3,
                                  materials=(0, 1, 7, 8))
    old = sorted(p.name for p in (raw / "dataset").iterdir())
    ids = _video_ids(len(old))
    lines = {name: [] for name in SPLIT_OF_FILE}
    for k, (vid_old, vid) in enumerate(zip(old, ids)):
        (raw / "dataset" / vid_old).rename(raw / "dataset" / vid)
        folder = raw / "dataset" / vid
        vision, tactile, damage = VIDEO_KINDS[k]
        for name, kwargs, invert in (("video.mp4", vision, False),
                                     ("gelsight.mp4", tactile, True)):
            if damage == "raw_h264":
                _raw_h264_as_mp4(folder / name, kwargs, invert)
                continue
            write_video(folder / name, kwargs.get("frames", FRAMES), invert=invert, seed=k,
                        **{a: b for a, b in kwargs.items() if a != "frames"})
        if damage == "corrupt":
            _corrupt_packet(folder / "video.mp4", CORRUPT_FRAME)
        if damage == "cut":
            faststart_truncated(folder / "video.mp4", keep=0.5)
        # runs of 8 frames every 40, sides alternating; frames past the shorter stream and the end
        listed = sorted({f for f in range(FRAMES) if f % 40 in range(5, 13)}
                        | {96, 97, 98, 99, 100, 101, 118, 119, 120, 121, 251, 252, 299, 330})
        for f in listed:
            side = "train" if (f // 40) % 2 == 0 else "test"
            material = (0, 1, 7, 8)[k % 4]
            lines[f"{side}.txt"].append(f"{vid}/{f:010d}.jpg,{material}")
            lines[f"{side}_rough.txt"].append(f"{vid}/{f:010d}.jpg,{k % 2}")
    for name, ls in lines.items():
        (split_dir / name).write_text("\n".join(ls))
    (raw / "label.txt").write_text("\n".join(sorted(lines["train.txt"] + lines["test.txt"])))
    return raw, split_dir, ids, listed


@pytest.fixture(scope="module")
def converted(h264_tree, tmp_path_factory):
    raw, split_dir, _, _ = h264_tree
    out = tmp_path_factory.mktemp("out")
    result = CliRunner().invoke(tag_command, [str(raw), str(out), "--splits", str(split_dir),
                                              "--source", "video", "--workers", "2"])
    assert result.exit_code == 0, result.output
    return out / "tag", json.loads((out / "tag" / "manifest.json").read_text())


def _expected_reason(k: int, frame: int, cut_frames: int) -> str | None:
    tactile_frames = VIDEO_KINDS[k][1].get("frames", FRAMES)
    if k == 4 and cut_frames <= frame < FRAMES:
        return "truncated_video"
    if frame >= FRAMES:
        return "frame_past_end"
    if frame >= tactile_frames:
        return "frame_past_shorter_stream"
    if k == 3 and CORRUPT_FRAME <= frame < 120:  # up to the next keyframe (GOP 30)
        return "undecodable_frame"
    return None


@pytest.mark.slow  # H.264 trees of every kind written and converted
def test_every_converted_frame_is_its_frame_exactly(h264_tree, converted):
    raw, _, ids, listed = h264_tree
    dataset, manifest = converted
    cut = _tolerant_decode(raw / "dataset" / ids[4] / "video.mp4")
    cut_frames = len(cut)
    assert 0 < cut_frames < FRAMES and sorted(cut) == list(range(cut_frames))
    references, stored = {}, PictureEncoder(None, 95)
    seen = set()
    for split in SPLIT_OF_FILE.values():
        for key, fields in read_shards(dataset, "official", split).items():
            meta = json.loads(fields["json"])
            vid, frame = meta["video_id"], meta["frame"]
            k = ids.index(vid)
            seen.add((vid, frame))
            assert _expected_reason(k, frame, cut_frames) is None, (key, k)
            for field, stream, invert in (("vision.jpg", "video.mp4", False),
                                          ("tactile.jpg", "gelsight.mp4", True)):
                got = jpeg_rgb(fields[field])
                assert read_number(got, invert) == frame, (key, field)
                if VIDEO_KINDS[k][2] == "raw_h264":
                    continue  # decoded by OpenCV (the fallback), checked by number only
                path = raw / "dataset" / vid / stream
                # the sequential decode's picture, encoded as the converter encodes a picture
                reference = references.setdefault(path, _tolerant_decode(path, stored.picture))
                assert fields[field] == reference[frame], (key, field)
    expected = {(ids[k], f) for k in range(6) for f in listed
                if _expected_reason(k, f, cut_frames) is None}
    assert seen == expected


def test_skips_are_counted_by_reason_and_lines_add_up(h264_tree, converted):
    raw, _, ids, listed = h264_tree
    _, manifest = converted
    cut_frames = len(_tolerant_decode(raw / "dataset" / ids[4] / "video.mp4"))
    expected: dict[str, int] = {}
    for k in range(6):
        for f in listed:
            reason = _expected_reason(k, f, cut_frames)
            if reason:
                expected[reason] = expected.get(reason, 0) + 1  # counted once per frame
    assert manifest["skipped"]["counts"] == expected
    assert expected["undecodable_frame"] == len([f for f in listed if 100 <= f < 120])
    for name, report in manifest["tag"]["split_files"].items():
        assert report["lines"] == report["samples"] + sum(report["skipped"].values()), name


def test_manifest_records_the_reader_and_the_threads(h264_tree, converted):
    _, _, ids, _ = h264_tree
    _, manifest = converted
    videos = manifest["tag"]["videos"]
    assert {v: videos[v]["reader"] for v in ids} == {
        v: tag_frames.READER_SEQUENTIAL if VIDEO_KINDS[k][2] == "raw_h264"
        else tag_frames.READER_INDEXED for k, v in enumerate(ids)}
    fallback = videos[ids[5]]["streams"]
    assert "timestamp" in fallback["index_unavailable"]
    # PyAV's yuv420p pictures are encoded from their planes, OpenCV's frames from BGR: every
    # image of a stored sample once (and in the damaged video, frames encoded before the damage
    # that costs them was found)
    dataset = converted[0]
    stored = {(json.loads(f["json"])["video_id"], json.loads(f["json"])["frame"])
              for split in SPLIT_OF_FILE.values()
              for f in read_shards(dataset, "official", split).values()}
    for k, v in enumerate(ids):
        route = FROM_BGR if VIDEO_KINDS[k][2] == "raw_h264" else FROM_PLANES
        images = 2 * sum(1 for vid, _ in stored if vid == v)
        assert set(videos[v]["jpeg_encoded_from"]) == {route}, k
        encoded = videos[v]["jpeg_encoded_from"][route]
        assert encoded > images if k == 3 else encoded == images, k
    indexed = videos[ids[0]]["streams"]
    cores = len(__import__("os").sched_getaffinity(0))  # --workers 2: each has half of them
    share = max(1, cores // 2)
    assert indexed["encoder_threads"] == share
    # what the reader set on each stream's decoder: one thread up to a share of 2 cores (frame
    # threads refill after every seek), beyond that half the share each
    assert indexed["decoder_threads"] == (1 if share <= 2 else share // 2)
    # frame 0..299 of GOP 250: the listed runs after frame 250 start from the second keyframe
    assert indexed["decoding"]["vision"]["decoded_packets"] <= FRAMES
    assert videos[ids[1]]["streams"]["tactile_frames"] == 250


def test_forced_sequential_reader_gives_the_same_frames(h264_tree, converted, tmp_path,
                                                        monkeypatch):
    raw, split_dir, ids, _ = h264_tree
    dataset, _ = converted
    monkeypatch.setattr(tag_frames, "FORCE_SEQUENTIAL", True)
    result = CliRunner().invoke(tag_command, [str(raw), str(tmp_path), "--splits",
                                              str(split_dir), "--source", "video"])
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "tag" / "manifest.json").read_text())
    assert {v["reader"] for v in manifest["tag"]["videos"].values()} == {
        tag_frames.READER_SEQUENTIAL}
    a = read_shards(dataset, "official", "material_train")
    b = read_shards(tmp_path / "tag", "official", "material_train")
    # the same samples where nothing is damaged, the same numbers in the pixels (OpenCV's decoder
    # and PyAV's may round the colour conversion differently)
    damaged = {ids[3], ids[4]}
    keys = [k for k in a if json.loads(a[k]["json"])["video_id"] not in damaged]
    assert keys and all(k in b for k in keys)
    for key in keys[::5]:
        frame = json.loads(a[key]["json"])["frame"]
        assert read_number(jpeg_rgb(b[key]["vision.jpg"])) == frame
        diff = np.abs(jpeg_rgb(a[key]["vision.jpg"]).astype(int) - jpeg_rgb(b[key]["vision.jpg"]))
        assert diff.mean() < 3


def test_open_gop_leading_b_frames_decode_from_the_gop_before(tmp_path):
    """In an open GOP the B-frames shown just before a keyframe come after it in decode order
    and refer to the GOP before: a segment starting at such a frame must seek one keyframe back."""
    path = tmp_path / "open.mp4"
    write_video(path, 150, gop=25, bframes=3, open_gop=True)
    sequential = decode_sequential(path)
    index = build_index(path)
    shown_before_key = [f for f in range(1, index.frames)
                        if index.pts[f] < index.packet_pts[index.keyframe_before(index.decode_pos[f])]]
    assert shown_before_key, "the encoder wrote no leading B-frame: the test would prove nothing"
    # each such frame alone (a segment of one), then with its neighbours
    for wanted in ([f] for f in shown_before_key):
        reader = StreamReader(path, index, cores=1)
        got = dict(reader.read(wanted, to_rgb))
        reader.close()
        assert read_number(got[wanted[0]]) == wanted[0]
        assert np.array_equal(got[wanted[0]], sequential[wanted[0]])


def _leading_keyframes(index) -> list[int]:
    """Decode positions of the keyframes (but the last) that have leading pictures: frames decoded
    after the keyframe but shown before it."""
    return [k for k in index.keyframes[1:-1]
            if any(index.packet_pts[p] < index.packet_pts[k]
                   for p in range(k + 1, min(k + 8, index.packets)))]


OPEN_GOPS = {"h264_open_gop": dict(gop=25, bframes=3, open_gop=True),
             "mpeg4_b": dict(codec="mpeg4", gop=12, bframes=2)}  # FFmpeg's MPEG-4: open GOPs


def _open_gop_video(tmp_path: Path, kind: str):
    """An open-GOP video, its sequential decode, its index and its keyframes with leading
    pictures (there must be some, or a test would prove nothing)."""
    path = tmp_path / "open.mp4"
    write_video(path, 150, **OPEN_GOPS[kind])
    index = build_index(path)
    keys = _leading_keyframes(index)
    assert keys, "the encoder wrote no leading picture: the test would prove nothing"
    return path, decode_sequential(path), index, keys


@pytest.mark.parametrize("kind", sorted(OPEN_GOPS))
def test_frames_after_an_open_gop_keyframe_survive_its_leading_pictures(kind, tmp_path):
    """A segment that starts at an open GOP's keyframe feeds its leading pictures, which refer to
    the GOP before and so have no picture after the seek: by design, not damage. The frames shown
    from the keyframe on must be converted, exactly (they were lost as undecodable_frame)."""
    path, sequential, index, keys = _open_gop_video(tmp_path, kind)
    for key in keys:
        first = index.frame_of_pts[index.packet_pts[key]]
        for wanted in ([first], [first + 1], [first, first + 1, first + 2]):
            reader = StreamReader(path, index, cores=1)
            got = dict(reader.read(wanted, to_rgb))
            reader.close()
            for f in wanted:
                assert got[f] is not None, (key, f)
                assert read_number(got[f]) == f and np.array_equal(got[f], sequential[f]), f
    # every frame listed: long runs are cut into segments of MAX_SEGMENT_FRAMES, each a new seek
    reader = StreamReader(path, index, cores=1)
    got = dict(reader.read(list(range(index.frames)), to_rgb))
    reader.close()
    assert all(np.array_equal(got[f], sequential[f]) for f in range(index.frames))


def _cut_after_a_p_frame(path: Path, into_next: float) -> int:
    """Cut a moov-first mp4 in the first packet (past the middle) that follows, in decode order,
    a complete P-frame and is shown before it, ``into_next`` of the way into it (0: exactly at
    its start, so no packet is partial): the P-frame is kept, frames shown before it are lost.
    Returns how many packets are kept whole."""
    faststart_truncated(path, keep=1.0)
    with av.open(str(path)) as container:
        packets = [(p.pts, p.pos, p.size) for p in container.demux(video=0) if p.size]
    j = next(j for j in range(len(packets) // 2, len(packets) - 1)
             if packets[j + 1][0] < packets[j][0])
    with open(path, "r+b") as f:
        f.truncate(packets[j + 1][1] + int(packets[j + 1][2] * into_next))
    return j + 1


@pytest.mark.parametrize("into_next", [0.5, 0.0], ids=["inside a packet", "at a packet's start"])
def test_a_cut_inside_b_frames_never_shifts_a_frames_number(tmp_path, into_next):
    """Kept whole, a P-frame whose B-frames were cut off would be numbered as if they had never
    existed (as a sequential decode numbers it): a frame shown later than the cut may have lost
    one before it, so it is not numbered and is skipped as truncated, never paired wrongly. A cut
    exactly between two packets leaves no partial packet: the missing samples say it."""
    path = tmp_path / "v.mp4"
    write_video(path, 200, gop=60, bframes=3)
    kept = _cut_after_a_p_frame(path, into_next)
    index = build_index(path)
    assert index.cut_short and (index.partial_tail > 0) == (into_next > 0)
    assert index.after_cut >= 1 and index.frames + index.after_cut <= kept
    reader = StreamReader(path, index, cores=1)
    got = dict(reader.read(list(range(index.frames)), to_rgb))
    reader.close()
    assert [read_number(got[f]) for f in range(index.frames)] == list(range(index.frames))
    # the frames the cut may have shifted, and the lost ones, are reported as truncated
    for frame in range(index.frames, 200):
        assert tag_frames._reason_past_index(frame, [index, index]) == "truncated_video"
    assert index.facts()["frames_after_cut"] == index.after_cut


class _Overshooting:
    """A container whose seeks land a keyframe later, as a demuxer with a coarse index might."""

    def __init__(self, container, index):
        self.container, self.index = container, index

    def seek(self, offset, **kwargs):
        index = self.index
        later = [index.packet_pts[k] for k in index.keyframes
                 if index.dts[k] is not None and index.dts[k] > offset]
        return self.container.seek(later[0] if later else offset, **kwargs)

    def __getattr__(self, name):
        return getattr(self.container, name)


def test_a_seek_that_lands_past_the_keyframe_retries_from_the_start(tmp_path):
    path = tmp_path / "v.mp4"
    write_video(path, 120, gop=30, bframes=2)
    sequential = decode_sequential(path)
    index = build_index(path)
    reader = StreamReader(path, index, cores=1)
    reader.container = _Overshooting(reader.container, index)
    wanted = [31, 32, 61, 100]
    got = dict(reader.read(wanted, to_rgb))
    reader.close()
    assert reader.stats["seeks_from_start"] >= 1
    for f in wanted:
        assert read_number(got[f]) == f and np.array_equal(got[f], sequential[f]), f


@pytest.mark.parametrize("kind", sorted(OPEN_GOPS))
def test_an_open_gops_leading_pictures_are_no_damage_when_read_from_the_start(kind, tmp_path):
    """Read from the start after a missed seek, a segment still starts decoding at its keyframe
    (the packets before it are skipped): its leading pictures are no damage there either."""
    path, sequential, index, keys = _open_gop_video(tmp_path, kind)
    for key in keys[:3]:
        first = index.frame_of_pts[index.packet_pts[key]]
        wanted = [first, first + 1]
        reader = StreamReader(path, index, cores=1)
        reader.container = _Overshooting(reader.container, index)
        got = dict(reader.read(wanted, to_rgb))
        reader.close()
        assert reader.stats["seeks_from_start"] == 1
        for f in wanted:
            assert got[f] is not None, (key, f)
            assert read_number(got[f]) == f and np.array_equal(got[f], sequential[f]), f
