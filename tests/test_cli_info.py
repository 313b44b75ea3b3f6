"""``wastseg info`` run as a user runs it: a subprocess, its exit code, stdout and stderr."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import coarse_sensor
import numpy as np
import pytest
from coarse_sensor import K, coarse
from mcap.reader import make_reader

from wastseg.io import write_recording
from wastseg.types import Frame, GroundTruth, Intrinsics

ROSBAG2 = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "rosbag2-mcap"
H, W = 24, 32


def _frames(n: int = 6):  # noqa: ANN202
    k = Intrinsics(40.0, 41.0, 15.5, 11.5, W, H)
    yy, xx = np.mgrid[0:H, 0:W]
    out = []
    for i in range(n):
        rgb = np.stack([xx * 5 + i, yy * 7, xx + yy], -1).astype(np.uint8)
        depth = ((900 + xx + yy).astype(np.float32) / np.float32(1000)).astype(np.float32)
        labels = np.zeros((H, W), np.uint16)
        labels[3:9, 4:12] = 1
        gt = GroundTruth(labels, {1: "brick"}, "belt" if i == 0 else "simple")
        out.append((Frame(rgb, depth, k, 10**18 + i * 33_000_000), gt))
    return out


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wastseg", "info", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def assert_one_line_error(p: subprocess.CompletedProcess, *parts: str) -> None:
    assert p.returncode == 2, p
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("wastseg: error: ")
    for part in parts:
        assert part in lines[0]


@pytest.fixture(scope="module")
def rec(tmp_path_factory) -> Path:
    return write_recording(
        tmp_path_factory.mktemp("cli") / "r.mcap",
        _frames(),
        family="ros2",
        color_format="png",
        chunk_size=3000,
    )


def test_info_text(rec):
    p = run(rec)
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""
    out = p.stdout
    assert "frames        6 at 32x24" in out
    assert "colour        /camera/color/image (sensor_msgs/msg/CompressedImage, png)" in out
    assert "depth         /camera/depth/image (sensor_msgs/msg/Image, 16UC1)" in out
    assert "fx=40.00 fy=41.00 cx=15.50 cy=11.50 from calibration topic" in out
    assert "ground truth  6 frames (1 belt, 5 simple)" in out
    assert "compression   zstd" in out
    assert "profile       ros2" in out
    assert "(0.165 s)" in out
    assert "depth step    - (too few pixels with depth in frame 0)" in out  # 32 x 24 px


def test_info_reports_the_sensors_depth_step(tmp_path):
    """A coarse sensor (disparity in 1/4 px, fx * baseline = 40.5 px m) 1.4 m above a table:
    12 mm between depth values, and the crease radius and least step edge the edges take for
    it."""
    table = np.full((coarse_sensor.H, coarse_sensor.W), 1.4)
    frames = [
        Frame(np.zeros(table.shape + (3,), np.uint8), coarse(table, i), K, 10**18 + i * 33_000_000)
        for i in range(2)
    ]
    path = write_recording(tmp_path / "coarse.mcap", frames, color_format="png")
    p = run(path)
    assert p.returncode == 0, p.stderr
    line = next(x for x in p.stdout.splitlines() if x.startswith("depth step"))
    m = re.fullmatch(
        r"depth step    (\d+\.\d) mm at 1\.40 m \(frame 0\); creases over 6 px, "
        r"step edges from (\d+) mm",
        line,
    )
    assert m and 11.5 <= float(m[1]) <= 12.7 and 17 <= int(m[2]) <= 19, line
    d = json.loads(run(path, "--json").stdout)["depth_step"]
    assert d["frame"] == 0 and d["crease_radius_px"] == 6 and 1390 <= d["at_depth_mm"] <= 1410
    assert d["step_mm"] == pytest.approx(float(m[1]), abs=0.05)
    assert d["step_edge_mm"] == pytest.approx(1.5 * d["step_mm"], abs=0.05)


def test_info_json(rec):
    p = run(rec, "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["frame_count"] == 6 and (d["width"], d["height"]) == (W, H)
    assert d["depth_topic"] == "/camera/depth/image"
    assert d["intrinsics"] == {
        "fx": 40.0,
        "fy": 41.0,
        "cx": 15.5,
        "cy": 11.5,
        "width": W,
        "height": H,
    }
    assert d["scene_kind_counts"] == {"belt": 1, "simple": 5, "complex": 0}
    topics = {t["topic"]: t for t in d["topics"]}
    assert topics["/camera/depth/image"]["message_count"] == 6
    assert topics["/camera/color/image"]["image_encoding"] == "png"
    assert d["summary_complete"] is True and d["chunks_skipped"] == []


def test_check_clean(rec):
    p = run(rec, "--check")
    assert p.returncode == 0, p.stderr
    assert "check         6 frames decoded, no problem" in p.stdout


def test_check_lists_a_corrupt_chunk_and_exits_1(rec, tmp_path):
    with open(rec, "rb") as f:
        cis = list(make_reader(f).get_summary().chunk_indexes)
    ci = cis[len(cis) // 2]
    data = bytearray(rec.read_bytes())
    mid = ci.chunk_start_offset + 1 + 8 + 28 + 4 + len(ci.compression) + 8 + ci.compressed_size // 2
    for b in range(mid, mid + 8):
        data[b] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    p = run(bad, "--check")
    assert p.returncode == 1, p
    assert "Traceback" not in p.stderr
    assert f"  {bad}: chunk at offset {ci.chunk_start_offset} is corrupt" in p.stdout
    p = run(bad, "--check", "--json")
    assert p.returncode == 1
    assert any(str(ci.chunk_start_offset) in q for q in json.loads(p.stdout)["problems"])


def test_truncated_file_warns_and_describes(rec, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(rec.read_bytes()[: rec.stat().st_size // 2])
    p = run(cut)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    warns = p.stderr.strip().splitlines()
    assert warns and all(w.startswith("wastseg: warning: ") for w in warns)
    assert "summary       missing or damaged" in p.stdout
    p = run(cut, "--check")
    assert p.returncode == 1
    assert "no footer" in p.stdout


@pytest.mark.parametrize("content", [b"", b"not mcap at all", b"\x89MCAP0\r\n\x01"])
def test_unreadable_files_give_one_line(tmp_path, content):
    p = tmp_path / "x.mcap"
    p.write_bytes(content)
    assert_one_line_error(run(p), str(p))


def test_missing_file_and_bad_topic(rec, tmp_path):
    assert_one_line_error(run(tmp_path / "nope.mcap"), "nope.mcap", "cannot open")
    assert_one_line_error(
        run(rec, "--depth-topic", "/x"),
        "depth topic '/x' not found",
        "/camera/depth/image [sensor_msgs/msg/Image, 16UC1]",
    )


@pytest.mark.skipif(not ROSBAG2.is_dir(), reason="../shared/data/rosbag2-mcap is absent")
def test_rosbag2_files(tmp_path):
    files = sorted(ROSBAG2.glob("*.mcap"))
    assert files
    for f in files[:4]:  # every file is covered by tests/io/test_bad_recordings.py
        assert_one_line_error(run(f), str(f), "no image topics; found: ")
