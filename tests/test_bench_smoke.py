"""The benchmarks at tiny sizes (so they do not rot) and their helpers against hand-made
expectations. No timing assertions: only that every script runs and reports what it measured."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # bench/ is not installed
from bench import child, convert_calandra, harness, report, run_all, tag_data, timing  # noqa: E402


@pytest.mark.slow  # every benchmark at smoke size
def test_run_all_smoke_writes_every_section(tmp_path, monkeypatch):
    monkeypatch.setenv("MVITAC_BENCH_CACHE", "off")
    out = tmp_path / "RESULTS.md"
    code = run_all.main(["--smoke", "--workdir", str(tmp_path / "work"), "--out", str(out)])
    doc = out.read_text()
    assert code == 0, doc
    for title in ("TAG conversion", "Calandra conversion", "Loader: augmented samples/s",
                  "Training step (CPU)", "Probe: cached features", "## GPU"):
        assert title in doc
    assert "FAILED" not in doc
    assert "python -m bench.run_all --smoke" in doc
    # every benchmark's targets are in the summary; the GPU one is not measured on a CPU machine
    summary = doc.split("## Targets", 1)[1].split("\n## ", 1)[0]
    rows = [line.split("|")[2].strip() for line in summary.splitlines() if line.startswith("|")]
    for encoding in ("", ", H.264 GOP 30", ", H.264 GOP 250 (B-frames)"):  # GOP 12 unsuffixed
        for name in ("converter vs baseline", "converter vs floor",
                     "converter vs decode-what-is-needed floor", "converter vs today's converter"):
            assert f"{name}, 1 worker(s){encoding}" in rows
    assert sum("loader vs per-file baseline over HTTP" in r for r in rows) == 2  # 1 worker
    assert "peak RSS, 250-grasp file" in summary and "accuracy difference" in summary
    gpu_row = next(line for line in summary.splitlines() if "end-to-end vs model-only" in line)
    if not torch.cuda.is_available():
        assert "not measured" in gpu_row


def test_tag_trees_list_runs_at_the_density_and_the_needed_floor_encodes_them(tmp_path):
    from bench.convert_tag import _needed_stream

    raw, splits = tag_data.write_tree(tmp_path, "H.264 GOP 250 (B-frames)", videos=1, frames=300,
                                      width=64, height=48, density=0.1, run=10)
    listed = tag_data.listed_frames(splits)
    (video, frames), = listed.items()
    assert frames == {f for f in range(300) if f % 100 < 10}  # period run / density = 100
    stats = _needed_stream(raw / "dataset" / video / "video.mp4", sorted(frames), threads=1)
    # one keyframe below 250: each run is decoded from frame 0 to its last frame
    assert stats == {"encoded": 30, "decoded": 10 + 110 + 210}


def test_latency_server_serves_the_folder_on_loopback_and_stops_by_itself(tmp_path):
    import time
    import urllib.error
    import urllib.request

    from bench.http_store import LatencyServer

    (tmp_path / "a.bin").write_bytes(b"shard bytes")
    with LatencyServer(tmp_path, latency=0.02, lifetime=1.0) as server:
        url = server.url(tmp_path / "a.bin")
        assert url.startswith("http://127.0.0.1:")
        assert urllib.request.urlopen(url, timeout=5).read() == b"shard bytes"
        time.sleep(1.5)  # past its lifetime: it has shut down
        with pytest.raises((urllib.error.URLError, ConnectionError, TimeoutError)):
            urllib.request.urlopen(url, timeout=2).read()


def test_thinning_keeps_runs_at_the_asked_density(tmp_path):
    lines = {"train.txt": [f"20220101_000000/{f:010d}.jpg,3" for f in range(0, 1000)],
             "test.txt": [f"20220101_000000/{f:010d}.jpg,5" for f in range(1000, 1200)],
             "train_rough.txt": [f"20220101_000000/{f:010d}.jpg,1" for f in range(0, 600)],
             "test_rough.txt": []}
    for name, ls in lines.items():
        (tmp_path / name).write_text("\n".join(ls))
    info = tag_data.thin_split_files(tmp_path, total_frames=1200, density=0.1, run=20)
    kept = tag_data.listed_frames(tmp_path)["20220101_000000"]
    assert abs(len(kept) / 1200 - 0.1) < 0.01
    assert info["listed"] == len(kept)
    assert all(f % info["period"] < 20 for f in kept)
    text = (tmp_path / "train.txt").read_text()
    assert not text.endswith("\n") and text.split("\n")[0] == "20220101_000000/0000000000.jpg,3"
    # rough lines are thinned with the same rule, so a frame keeps all of its labels
    rough_lines = (tmp_path / "train_rough.txt").read_text().split("\n")
    rough = {int(ln.split("/")[1][:10]) for ln in rough_lines}
    assert rough == {f for f in kept if f < 600}


def test_real_density_of_the_official_split_files():
    density, run, source = tag_data.real_density()
    assert abs(density - tag_data.REAL_DENSITY) < 0.001  # the recorded figures are current
    assert round(run) == tag_data.REAL_RUN
    assert (f"{tag_data.REAL_LISTED:,} listed frames of {tag_data.REAL_VIDEOS} videos over "
            f"{tag_data.REAL_SPAN:,} frames up to each video's last listed frame, "
            f"{tag_data.REAL_RUNS:,} runs") in source


def test_extrapolation_is_linear_in_grasps():
    assert convert_calandra.extrapolate((4, 100), (8, 140), 250) == pytest.approx(140 + 10 * 242)
    assert convert_calandra.extrapolate((4, 100), (8, 100), 250) == 100


def test_interleaving_rotates_the_order():
    calls = []
    out = timing.interleaved({n: (lambda r, n=n: calls.append((r, n)) or r) for n in "abc"}, 3)
    assert [n for _, n in calls] == list("abc" "bca" "cab")
    assert out == {"a": [0, 1, 2], "b": [0, 1, 2], "c": [0, 1, 2]}


def test_targets_and_formatting():
    assert report.Target("x", 2.4, 3.0).verdict() == "MISSED by 20 %"
    assert report.Target("x", 3.0, 3.0).met
    assert report.Target("x", 0.5, 1.0, unit="GiB", higher_is_better=False).verdict() == "met"
    assert report.Target("x", None, 1.0).verdict() == "not measured"
    assert report.fmt(1234.4) == "1,234"
    assert report.fmt(0.012345) == "0.0123" and report.fmt(12.345) == "12.3"
    text = report.table(["a", "bb"], [["1", "2"]])
    assert text.splitlines() == ["| a | bb |", "|---|----|", "| 1 | 2  |"]


def test_child_process_reports_its_own_peak_memory():
    # 200 MiB allocated in the child: its high-water mark must show it, and not the parent's size
    run = child.run_child("bench.child:_allocate", {"mib": 200})
    assert run.value == 200
    assert 200 * child.MIB <= run.peak_rss < 200 * child.MIB + 300 * child.MIB
    assert run.seconds > 0


def test_child_failure_is_reported(tmp_path):
    with pytest.raises(RuntimeError, match="failed"):
        child.run_child("bench.child:_allocate", {"mib": -1})


def test_cache_off_generates_into_scratch(tmp_path, monkeypatch):
    monkeypatch.setenv("MVITAC_BENCH_CACHE", "off")
    made = []
    folder, reused = harness.cached("x", lambda d: made.append((d / "f").write_text("1")), tmp_path)
    assert not reused and (folder / "f").read_text() == "1" and folder.parent.parent == tmp_path
    folder2, reused2 = harness.cached("x", lambda d: made.append(1), tmp_path)
    assert reused2 and folder2 == folder and len(made) == 1
    assert Path(folder / ".complete").exists()


def test_data_of_a_changed_generator_is_written_anew(tmp_path, monkeypatch):
    monkeypatch.setenv("MVITAC_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(harness, "REPO", tmp_path)
    monkeypatch.setattr(harness, "GENERATORS", ("gen/*.py",))
    (tmp_path / "gen").mkdir()
    (tmp_path / "gen" / "render.py").write_text("TEXTURE = 'gratings'\n")
    made = []
    first, _ = harness.cached("x", lambda d: made.append(d), tmp_path)
    assert harness.cached("x", lambda d: made.append(d), tmp_path) == (first, True)
    (tmp_path / "gen" / "render.py").write_text("TEXTURE = 'weaves'\n")
    second, reused = harness.cached("x", lambda d: made.append(d), tmp_path)
    assert not reused and second != first and len(made) == 2


def test_gpu_script_code_path_on_cpu(tmp_path):
    # figures need CUDA; on CPU the smoke mode only checks that the script's code still runs
    from bench import gpu

    with timing.one_thread():
        section = gpu.run(smoke=True, workdir=str(tmp_path), workers=0, device="cpu")
    assert [r[0] for r in section.rows] == ["loader only", "model only (batch resident on the GPU)",
                                            "end to end (loader → step)"]
    assert section.targets[0].measured is not None


def test_gpu_script_refuses_without_cuda(monkeypatch):
    from bench import gpu

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(SystemExit, match="needs a CUDA GPU"):
        gpu.require_cuda()
