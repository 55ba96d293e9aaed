"""Decoded pictures → JPEG (``converters.tag.pictures``): the colours come back as the source had
them whichever route a picture takes (its own 4:2:0 planes, or BGR through swscale)."""

from __future__ import annotations

import av
import numpy as np
import pytest
import simplejpeg
from av.sidedata.sidedata import Type as SideData

from mvitac.converters.tag.pictures import FROM_BGR, FROM_PLANES, PictureEncoder, encode_yuv420

# flat patches of known colours, 16 px wide, so that the 4:2:0 chroma of a patch's interior is
# its own colour: black and white test the range, the primaries the matrix
COLOURS = [(0, 0, 0), (255, 255, 255), (200, 30, 60), (30, 200, 60), (40, 60, 220), (128, 128, 128)]


def patches(width: int = 16 * len(COLOURS), height: int = 48) -> np.ndarray:
    rgb = np.zeros((height, width, 3), np.uint8)
    for i, colour in enumerate(COLOURS):
        rgb[:, 16 * i:16 * (i + 1)] = colour
    return rgb


# FFmpeg's AVColorSpace / AVColorRange values a decoder tags its frames with
AVCOL_SPC_BT709, AVCOL_RANGE_JPEG = 1, 2


def picture(rgb: np.ndarray, **reformat) -> av.VideoFrame:
    """What a decoder hands over: the RGB source converted (swscale) to a video format, tagged
    with the matrix and range it was converted to (as a decoder tags them; PyAV before 17 leaves
    a reformatted frame untagged)."""
    frame = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(**reformat)
    if reformat.get("dst_colorspace") == "ITU709":
        frame.colorspace = AVCOL_SPC_BT709
    if reformat.get("dst_color_range") == "JPEG":
        frame.color_range = AVCOL_RANGE_JPEG
    return frame


def interiors(rgb: np.ndarray) -> np.ndarray:
    """Mean colour of each patch away from its edges (JPEG blocks and chroma blur them)."""
    return np.array([rgb[8:-8, 16 * i + 4:16 * (i + 1) - 4].reshape(-1, 3).mean(axis=0)
                     for i in range(len(COLOURS))])


FORMATS = {  # name: (reformat arguments, route the encoder should take)
    "yuv420p limited": (dict(format="yuv420p"), FROM_PLANES),
    "yuvj420p": (dict(format="yuvj420p"), FROM_PLANES),
    "yuv420p tagged full range": (dict(format="yuv420p", dst_color_range="JPEG"), FROM_PLANES),
    "yuv420p BT.709": (dict(format="yuv420p", dst_colorspace="ITU709"), FROM_BGR),
    "yuv444p": (dict(format="yuv444p"), FROM_BGR),
    "yuv444p tagged full range": (dict(format="yuv444p", dst_color_range="JPEG"), FROM_BGR),
    "yuv422p": (dict(format="yuv422p"), FROM_BGR),
}


@pytest.mark.parametrize("name", sorted(FORMATS))
def test_colours_survive_every_route(name):
    reformat, route = FORMATS[name]
    source = patches()
    encoder = PictureEncoder(None, 95)
    data = encoder.picture(picture(source, **reformat))
    assert dict(encoder.routes) == {route: 1}
    got = interiors(simplejpeg.decode_jpeg(data))
    # within 3 levels of the source colour per channel (video formats round; JPEG at q95 too)
    assert np.abs(got - np.array(COLOURS)).max() <= 3, (name, got.round())


def test_planes_and_bgr_routes_store_the_same_picture():
    """The planes route is only a shortcut: it must decode to what the BGR route gives."""
    rng = np.random.default_rng(0)
    source = np.clip(patches() + rng.integers(-20, 20, (48, 96, 1)), 0, 255).astype(np.uint8)
    frame = picture(source, format="yuv420p")
    encoder = PictureEncoder(None, 95)
    via_planes = simplejpeg.decode_jpeg(encoder.picture(frame)).astype(int)
    via_bgr = simplejpeg.decode_jpeg(encoder.bgr(frame.to_ndarray(format="bgr24"))).astype(int)
    assert via_planes.shape == via_bgr.shape == source.shape
    assert np.abs(via_planes - via_bgr).mean() < 2
    assert encoder.routes == {FROM_PLANES: 1, FROM_BGR: 1}


@pytest.mark.parametrize("size, short, expected", [
    ((65, 49), None, (49, 65)),  # odd sizes: chroma planes round up
    ((640, 480), 240, (240, 320)),
    ((65, 49), 20, (20, 27)),
])
def test_sizes_and_resizing_from_planes(size, short, expected):
    width, height = size
    source = np.zeros((height, width, 3), np.uint8)
    source[:, : width // 2] = (200, 30, 60)
    source[:, width // 2:] = (40, 60, 220)
    frame = picture(source, format="yuv420p")
    planes = PictureEncoder(short, 95)
    bgr = PictureEncoder(short, 95)
    a = simplejpeg.decode_jpeg(planes.picture(frame)).astype(int)
    b = simplejpeg.decode_jpeg(bgr.bgr(frame.to_ndarray(format="bgr24"))).astype(int)
    assert a.shape[:2] == b.shape[:2] == expected
    assert planes.routes == {FROM_PLANES: 1}
    # the same resized picture; the edge between the halves resamples a little differently
    assert np.median(np.abs(a - b)) <= 2
    assert np.abs(a[:, 2: expected[1] // 2 - 4] - (200, 30, 60)).max() <= 6


@pytest.mark.parametrize("width, height", [(65, 49), (299, 224), (64, 49), (65, 48)])
def test_odd_sized_planes_are_encoded_from_their_own_pixels_only(width, height):
    """TurboJPEG reads a 4:2:0 luma plane rounded up to even size: what lies just past an odd-sized
    plane (the next row's start, or memory after the array) must not reach the JPEG."""
    level = (200, 90, 160)  # flat Y, Cb, Cr
    chroma = ((height + 1) // 2, (width + 1) // 2)
    u, v = (np.full(chroma, c, np.uint8) for c in level[1:])
    outputs = []
    for beyond in (0, 255):
        block = np.full((height + 2, width + 2), beyond, np.uint8)
        block[:height, :width] = level[0]
        outputs.append(encode_yuv420(block[:height, :width], u, v, 95))
    assert outputs[0] == outputs[1]
    decoded = simplejpeg.decode_jpeg(outputs[0], colorspace="GRAY")[..., 0].astype(int)
    assert decoded.shape == (height, width)
    # the last column and row are the plane's own value, like every other pixel
    assert np.abs(decoded - level[0]).max() <= 2


def test_an_odd_sized_picture_gives_the_same_jpeg_every_time():
    source = np.random.default_rng(1).integers(0, 256, (49, 65, 3), dtype=np.uint8)
    frame = picture(source, format="yuv420p")
    encoder = PictureEncoder(None, 95)
    assert len({encoder.picture(frame) for _ in range(20)}) == 1
    resized = PictureEncoder(33, 95)  # 44×33: odd height after resizing
    assert len({resized.picture(frame) for _ in range(20)}) == 1


TAGGED_VIDEOS = {  # name: (reformat arguments, the stream's AVColorSpace and AVColorRange tags)
    "BT.709": (dict(format="yuv420p", dst_colorspace="ITU709"), AVCOL_SPC_BT709, 1),
    "BT.601 full range": (dict(format="yuv420p", dst_color_range="JPEG"), 6, AVCOL_RANGE_JPEG),
}


def write_tagged_video(path, reformat: dict, colorspace: int, color_range: int) -> None:
    """Eight frames of the colour patches, encoded with the matrix and range the stream is
    tagged with (as a camera that records BT.709 or full range writes them)."""
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=30)
        stream.width, stream.height, stream.pix_fmt = 96, 48, "yuv420p"
        ctx = stream.codec_context
        ctx.colorspace, ctx.color_range = colorspace, color_range
        for n in range(8):
            frame = picture(patches(), **reformat)
            frame.colorspace, frame.color_range, frame.pts = colorspace, color_range, n
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)


@pytest.mark.parametrize("sequential", [False, True], ids=["index+seek", "sequential"])
@pytest.mark.parametrize("name", sorted(TAGGED_VIDEOS))
def test_both_video_readers_keep_a_tagged_videos_colours(tmp_path, monkeypatch, name,
                                                         sequential):
    """The indexed reader (PyAV) and the sequential fallback (OpenCV) must both apply the
    stream's own matrix and range: OpenCV before 4.13 converted BT.709 as BT.601 (colours
    ~20 levels off), PyAV before 17 did so for every picture it converted to BGR."""
    from mvitac.converters.tag import frames

    for stream in (frames.VISION_VIDEO, frames.TACTILE_VIDEO):
        write_tagged_video(tmp_path / stream, *TAGGED_VIDEOS[name])
    monkeypatch.setattr(frames, "FORCE_SEQUENTIAL", sequential)
    facts, skips = {}, []
    pairs = list(frames.read_pairs(tmp_path, [2, 5], lambda f, r: skips.append((f, r)),
                                   lambda n: None, facts, PictureEncoder(None, 95)))
    assert facts["reader"] == (frames.READER_SEQUENTIAL if sequential else frames.READER_INDEXED)
    assert [f for f, *_ in pairs] == [2, 5] and not skips
    for _, vision, tactile in pairs:
        for data in (vision, tactile):
            got = interiors(simplejpeg.decode_jpeg(data))
            assert np.abs(got - np.array(COLOURS)).max() <= 4, (name, got.round())


def write_turned_video(path, degrees: int, hflip: bool = False, pix_fmt: str = "yuv420p",
                       vflip: bool = False) -> None:
    """Six frames of a picture with a distinct corner, coded 96×48, whose display matrix turns it
    by ``degrees`` counterclockwise (then mirrors it): a camera held upright."""
    source = patches()
    source[:12, :12] = (255, 255, 0)  # the top-left corner: where it ends up shows the turn
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=30)
        stream.width, stream.height, stream.pix_fmt = 96, 48, pix_fmt
        stream.set_display_rotation(degrees, hflip=hflip, vflip=vflip)
        for n in range(6):
            frame = av.VideoFrame.from_ndarray(source, format="rgb24")
            frame.pts = n
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)


def opencv_first_frame(path) -> np.ndarray:
    """RGB, as OpenCV's reader shows it (it turns pictures by their display matrix)."""
    import cv2

    capture = cv2.VideoCapture(str(path))
    ok, bgr = capture.read()
    capture.release()
    assert ok
    return bgr[..., ::-1].astype(int)


def shown_by_matrix(coded: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """The picture as FFmpeg's display matrix says to show it, pixel by pixel: libavutil's
    display.h maps a coded pixel (x, y) to (a·x + c·y, b·x + d·y) (then translated into view)."""
    a, b, _, c, d = (int(v) >> 16 for v in matrix[:5])
    h, w = coded.shape[:2]
    y, x = np.mgrid[0:h, 0:w]
    x2, y2 = a * x + c * y, b * x + d * y
    x2, y2 = x2 - x2.min(), y2 - y2.min()
    shown = np.zeros((y2.max() + 1, x2.max() + 1) + coded.shape[2:], coded.dtype)
    shown[y2, x2] = coded[y, x]
    return shown


DISPLAY = [(90, False, False), (-90, False, False), (180, False, False), (0, True, False),
           (0, False, True), (90, True, False), (90, False, True), (-90, True, True)]
WRITES_MATRICES = pytest.mark.skipif(
    not hasattr(av.video.stream.VideoStream, "set_display_rotation"),
    reason="writing a display matrix needs PyAV 18")


@WRITES_MATRICES
@pytest.mark.parametrize("pix_fmt", ["yuv420p", "yuv444p"], ids=["planes", "bgr"])
@pytest.mark.parametrize("degrees, hflip, vflip", DISPLAY)
def test_the_index_reader_stores_a_picture_as_its_display_matrix_shows_it(
        tmp_path, degrees, hflip, vflip, pix_fmt):
    """Every quarter turn and mirror, on both JPEG routes: the stored image is the coded one
    moved pixel by pixel where the matrix says (computed here from libavutil's definition)."""
    from mvitac.converters.tag import frames

    for stream in (frames.VISION_VIDEO, frames.TACTILE_VIDEO):
        write_turned_video(tmp_path / stream, degrees, hflip, pix_fmt, vflip)
    with av.open(str(tmp_path / frames.VISION_VIDEO)) as container:
        picture = next(container.decode(video=0))
        matrix = np.frombuffer(bytes(picture.side_data.get(SideData.DISPLAYMATRIX)), np.int32)
        expected = shown_by_matrix(picture.to_ndarray(format="rgb24"), matrix).astype(int)
    encoder = PictureEncoder(None, 95)
    pairs = list(frames.read_pairs(tmp_path, [1], lambda f, r: None, lambda n: None, {}, encoder))
    for data in pairs[0][1:]:
        got = simplejpeg.decode_jpeg(data).astype(int)
        assert got.shape == expected.shape
        assert np.abs(got - expected).mean() < 3
    assert sum(encoder.display.values()) == 2


@WRITES_MATRICES
@pytest.mark.parametrize("degrees", [90, -90, 180])
def test_both_readers_turn_a_turned_video_alike(tmp_path, monkeypatch, degrees):
    """The fallback (OpenCV) turns pictures itself: for a turn, both readers store the picture
    OpenCV shows (an independent reference); OpenCV ignores a mirror (see docs/convert-tag.md)."""
    from mvitac.converters.tag import frames

    for stream in (frames.VISION_VIDEO, frames.TACTILE_VIDEO):
        write_turned_video(tmp_path / stream, degrees)
    shown = opencv_first_frame(tmp_path / frames.VISION_VIDEO)
    for sequential in (False, True):
        monkeypatch.setattr(frames, "FORCE_SEQUENTIAL", sequential)
        encoder = PictureEncoder(None, 95)
        pairs = list(frames.read_pairs(tmp_path, [1], lambda f, r: None, lambda n: None, {},
                                       encoder))
        for data in pairs[0][1:]:
            got = simplejpeg.decode_jpeg(data).astype(int)
            assert got.shape == shown.shape and np.abs(got - shown).mean() < 3, sequential
        turned = f"turned {degrees % 360}°"
        assert dict(encoder.display) == ({} if sequential else {turned: 2})


@WRITES_MATRICES
@pytest.mark.parametrize("sequential", [False, True], ids=["index+seek", "sequential"])
def test_the_manifest_tells_how_videos_were_turned_and_read(tmp_path, monkeypatch, sequential):
    import json

    from click.testing import CliRunner

    from mvitac.cli.convert_tag import tag_command
    from mvitac.converters.tag import frames
    from mvitac.synthetic.tag import CATEGORY_REFERENCE

    raw, splits, video = tmp_path / "raw", tmp_path / "splits", "20220318_020426"
    (raw / "dataset" / video).mkdir(parents=True)
    splits.mkdir()
    for stream in (frames.VISION_VIDEO, frames.TACTILE_VIDEO):
        write_turned_video(raw / "dataset" / video / stream, 90)
    (raw / "category_reference.txt").write_text(CATEGORY_REFERENCE)
    lines = "\n".join(f"{video}/{f:010d}.jpg,0" for f in (1, 2, 3))
    (raw / "label.txt").write_text(lines)
    for name, text in (("train.txt", lines), ("train_rough.txt", lines.replace(",0", ",1")),
                       ("test.txt", ""), ("test_rough.txt", "")):
        (splits / name).write_text(text)
    monkeypatch.setattr(frames, "FORCE_SEQUENTIAL", sequential)
    out = tmp_path / "out"
    result = CliRunner().invoke(tag_command, [str(raw), str(out), "--splits", str(splits),
                                              "--split-set", "official", "--allow-empty-splits"])
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "tag" / "manifest.json").read_text())
    facts, notes = manifest["tag"]["videos"][video], " ".join(manifest["notes"])
    # the index+seek reader turned 3 listed pairs; OpenCV turns pictures before we see them
    assert facts["display_matrix"] == (None if sequential else {"turned 90°": 6})
    assert facts["streams"].get("display_rotation") == ([270, 270] if sequential else None)
    assert "1 videos carry a display matrix" in notes
    assert ("1 videos could not be indexed and were read sequentially" in notes) == sequential
