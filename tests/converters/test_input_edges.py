"""Inputs at the edges of what the converters read: an mp4 with two video streams (the one read is
named), Calandra ``*.h5`` entries that are no regular file (counted skips, a FIFO never opened),
names too long for a file system."""

from __future__ import annotations

import json
import os
from pathlib import Path

import av
import numpy as np
import pytest
from click.testing import CliRunner

from mvitac.cli.convert_tag import tag_command
from mvitac.synthetic.tag import generate_tag
from tag_helpers import decode_all, jpeg_rgb, read_shards


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return generate_tag(tmp_path_factory.mktemp("raw"), seed=4, videos=2, frames=60, width=64,
                        height=48)


def two_stream_copy(path: Path) -> None:
    """Rewrite ``path`` with two video streams: its own pictures first, their negatives second."""
    frames = decode_all(path)
    tmp = path.with_name("two-streams.mp4")
    with av.open(str(tmp), "w") as container:
        streams = [container.add_stream("mpeg4", rate=30) for _ in range(2)]
        for s in streams:
            s.width, s.height, s.pix_fmt = frames[0].shape[1], frames[0].shape[0], "yuv420p"
            s.codec_context.qscale = 1
        for rgb in frames:
            for s, image in zip(streams, (rgb, 255 - rgb)):
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
                container.mux(s.encode(frame))
        for s in streams:
            container.mux(s.encode(None))
    os.replace(tmp, path)


def test_a_video_with_two_streams_says_which_it_read(tree, tmp_path):
    import shutil

    raw, splits = tmp_path / "raw", tmp_path / "splits"
    shutil.copytree(tree[0], raw)
    shutil.copytree(tree[1], splits)
    video = sorted(p.name for p in (raw / "dataset").iterdir())[0]
    original = decode_all(raw / "dataset" / video / "video.mp4")
    two_stream_copy(raw / "dataset" / video / "video.mp4")
    result = CliRunner().invoke(tag_command, [str(raw), str(tmp_path / "out"), "--splits",
                                              str(splits), "--source", "video", "--no-progress"])
    assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "out" / "tag" / "manifest.json").read_text())
    facts = manifest["tag"]["videos"][video]["streams"]["video_streams"]
    assert facts == {"video.mp4": {"streams": [0, 1], "read": 0}}
    assert any("1 videos have an mp4 file with more than one video stream: the first was read"
               in note for note in manifest["notes"])
    samples = read_shards(tmp_path / "out" / "tag", "by_video", "train") | read_shards(
        tmp_path / "out" / "tag", "by_video", "test")
    key, sample = next((k, s) for k, s in sorted(samples.items()) if k.startswith(video))
    frame = int(key.rsplit("-", 1)[1])
    got = jpeg_rgb(sample["vision.jpg"]).astype(int)
    assert np.abs(got - original[frame]).mean() < 12  # the first stream, not its negative


def test_h5_entries_that_are_no_regular_file_are_counted_skips(tmp_path):
    """A folder, a FIFO (h5py would wait on it for ever), a device and a symlink loop named *.h5:
    each a counted skip naming what it is, in a real process that must not hang."""
    import subprocess
    import sys

    from mvitac.synthetic.calandra import generate_calandra

    raw = tmp_path / "raw"
    generate_calandra(raw, files=1, grasps_per_file=4, seed=7)
    (raw / "calandra_corl2017_folder.h5").mkdir()
    os.mkfifo(raw / "calandra_corl2017_fifo.h5")
    (raw / "calandra_corl2017_null.h5").symlink_to("/dev/null")
    (raw / "calandra_corl2017_loop.h5").symlink_to(raw / "calandra_corl2017_loop.h5")
    convert = Path(sys.executable).parent / "mvitac-convert"
    command = [str(convert), "calandra", str(raw), str(tmp_path / "out"), "--split", "objects",
               "--no-progress", "--allow-empty-splits"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    manifest = json.loads((tmp_path / "out" / "calandra" / "manifest.json").read_text())
    reason = "*.h5 entry that is no regular file"
    assert manifest["skipped"]["counts"][reason] == 4
    assert sorted(manifest["skipped"]["examples"][reason]) == [
        "calandra_corl2017_fifo.h5: a FIFO", "calandra_corl2017_folder.h5: a folder",
        "calandra_corl2017_loop.h5: a symlink loop", "calandra_corl2017_null.h5: a device"]
    assert f"skipped        4  {reason}" in result.stdout
    strict = subprocess.run([*command, "--strict"], capture_output=True, text=True, timeout=300)
    assert strict.returncode == 1 and "a FIFO (--strict)" in strict.stderr


@pytest.fixture
def cut_server(tmp_path):
    """An HTTP server that promises a whole shard, sends half of it and hangs up."""
    import http.server
    import threading

    from train_helpers import write_shards

    data = write_shards(tmp_path / "tag", "tag", samples=8, shards=1)[0].read_bytes()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data[: len(data) // 2])
            self.wfile.flush()
            self.connection.shutdown(2)

        def log_message(self, *args):
            pass

    class Quiet(http.server.ThreadingHTTPServer):
        def handle_error(self, request, client_address):  # the client hung up too: expected
            pass

    server = Quiet(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}/train-000000.tar"
    server.shutdown()


def test_a_cut_download_is_one_line_naming_the_url(cut_server, tmp_path, capsys, monkeypatch):
    from mvitac.cli.train import main
    from mvitac.errors import RemoteError
    from mvitac.shards import shard_pipeline

    monkeypatch.setenv("MVITAC_RETRY_PAUSE", "0")
    with pytest.raises(RemoteError) as error:
        list(shard_pipeline([cut_server], split_by_node=False))
    said = str(error.value)
    assert said.startswith(f"{cut_server}: reading failed 4 times (") and "\n" not in said
    assert "received 25600 of 51200 bytes" in said or "payload" in said.lower()
    assert main([cut_server, "--out", str(tmp_path / "run"), "--steps", "1", "--backbone",
                 "tiny", "--init", "random", "--image-size", "32", "--batch-size", "2",
                 "--workers", "0", "--no-progress", "--device", "cpu"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.startswith("Error: ")  # the trainer may say which reading it was doing
    assert f"{cut_server}: reading failed 4 times" in err


def test_names_too_long_are_refused_in_one_line_or_counted(tmp_path):
    """A Calandra file name whose sample keys would not fit a tar member name (and whose staging
    file name would pass 255 bytes) is refused in one line; an object name over 255 bytes is a
    counted skip (no published object comes near), shown shortened."""
    import h5py

    from mvitac.converters.calandra.convert import convert_calandra
    from mvitac.converters.options import ConvertOptions
    from mvitac.errors import ConverterError
    from mvitac.synthetic.calandra import generate_calandra

    raw = tmp_path / "raw"
    (path,) = generate_calandra(raw, files=1, grasps_per_file=3, seed=7)
    long = path.rename(raw / f"calandra_{'x' * 240}.h5")
    with pytest.raises(ConverterError, match=r"cannot be part of a sample key \(sample key of "
                                             r"\d+ characters: at most 82"):
        convert_calandra(raw, tmp_path / "out", split="objects", phases=("during",),
                         opts=ConvertOptions())
    path = long.rename(path)
    with h5py.File(path, "r+") as h5:
        h5["data/i0"].attrs["object_name"] = ("o" * 300).encode()
    manifest = convert_calandra(raw, tmp_path / "out", split="objects", phases=("during",),
                                opts=ConvertOptions(allow_empty_splits=True))
    reason = "object_name longer than 255 bytes"
    assert manifest.skipped[reason] == 1
    (example,) = manifest.skip_examples[reason]
    assert example.endswith(f"{'o' * 60}... (300 bytes)") and len(example) < 120
    assert not any(len(name) > 255 for name in manifest.extras["completeness"]["per_object"])


def test_a_tag_video_id_is_never_longer_than_its_fixed_format(tmp_path):
    """Video ids come from split lines, whose format fixes them at 15 characters: a longer one
    is a malformed line, counted, never a file or key name."""
    from mvitac.converters.tag.labels import read_lines

    path = tmp_path / "train.txt"
    path.write_text(f"{'2' * 300}_000000/0000000001.jpg,3\n20220101_000000/0000000001.jpg,3")
    good, bad = read_lines(path)
    assert [line.video_id for line in good] == ["20220101_000000"] and len(bad) == 1
