"""`wastseg segment`, `eval` and `bench` as a user runs them: a real process, real files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from wastseg.background import fit_gmm
from wastseg.io import open_recording
from wastseg.io.dataset import read_dataset
from wastseg.io.writer import write_recording
from wastseg.params import Params
from wastseg.pipeline import run as run_pipeline


def wastseg(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wastseg", *args], capture_output=True, text=True, cwd=cwd
    )


def _assert_one_line_error(out: subprocess.CompletedProcess, pattern: str) -> None:
    assert out.returncode == 2, out
    assert "Traceback" not in out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("wastseg: error:")]
    assert len(lines) == 1 and pattern in lines[0], out.stderr


def test_segment_writes_the_pipeline_labels_as_a_dataset(small_recording, tmp_path) -> None:
    out = wastseg("segment", str(small_recording), "--out", str(tmp_path / "ds"))
    assert out.returncode == 0, out.stderr
    ds = read_dataset(tmp_path / "ds")
    with open_recording(small_recording) as rec:
        scenes = [i for i in range(len(rec)) if i not in set(rec.belt_indices())]
        assert [f.index for f in ds.frames] == scenes
        model = fit_gmm((rec[i] for i in rec.belt_indices()), Params().background)
        expected = run_pipeline(rec[scenes[1]], model, Params()).labels
        assert ds.frames[1].log_time_ns == int(rec.timestamps_ns[scenes[1]])
    assert np.array_equal(ds.frames[1].labels, expected)
    assert ds.params == Params().to_dict()
    assert ds.source is not None and ds.source.path == str(small_recording.resolve())


def test_eval_prints_table_1_with_baselines_json_and_chart(small_recording, tmp_path) -> None:
    out = wastseg(
        "eval",
        str(small_recording),
        "--baselines",
        "--json",
        str(tmp_path / "ev.json"),
        "--chart",
        str(tmp_path / "ev.png"),
    )
    assert out.returncode == 0, out.stderr
    rows = [ln for ln in out.stdout.splitlines() if ln.startswith("| ")]
    methods = {ln.split("|")[2].strip() for ln in rows[1:]}
    assert methods == {"wastseg", "paper", "blobs", "felzenszwalb", "watershed", "normals"}
    kinds = {ln.split("|")[1].strip() for ln in rows[1:]}
    assert kinds == {"simple", "complex", "all"}
    data = json.loads((tmp_path / "ev.json").read_text())
    assert data["table"]["wastseg"]["all"]["n_frames"] == 4
    png = cv2.imread(str(tmp_path / "ev.png"))
    assert png is not None and png.shape[2] == 3


def test_eval_of_a_dataset_against_itself_is_perfect(small_recording, tmp_path) -> None:
    assert wastseg("segment", str(small_recording), "--out", str(tmp_path / "a")).returncode == 0
    out = wastseg("eval", "--pred", str(tmp_path / "a"), "--gt", str(tmp_path / "a"))
    assert out.returncode == 0, out.stderr
    all_row = [ln for ln in out.stdout.splitlines() if ln.startswith("| all |")][0]
    assert "| 100.00% | [100.0%, 100.0%] | 100.00% | [100.0%, 100.0%] | 1.000 | 1.000 |" in all_row


def test_eval_lists_the_objects_that_cost_the_raw_mean(small_recording, tmp_path) -> None:
    out = wastseg(
        "eval", str(small_recording), "--no-paper", "--worst", "3", "--json", str(tmp_path / "e")
    )
    assert out.returncode == 0, out.stderr
    text = out.stdout.split("Objects that cost wastseg's raw paper mean most")[1]
    rows = [
        ln.split("|")[1:-1] for ln in text.splitlines() if ln.startswith("| ") and "---" not in ln
    ]
    rows = [[c.strip() for c in r] for r in rows[1:]]  # without the header
    data = json.loads((tmp_path / "e").read_text())
    objects = [
        (o["p_paper"], f["index"], o["gt_id"])
        for f in data["frames"]
        if f["method"] == "wastseg"
        for o in f["objects"]
    ]
    worst = sorted(objects, key=lambda t: t[0])[:3]
    assert [(float(r[5]), int(r[0]), int(r[3])) for r in rows] == [
        (pytest.approx(p, abs=0.005), i, g) for p, i, g in worst
    ]
    assert float(rows[0][7]) == pytest.approx((1 - worst[0][0]) / len(objects), abs=1e-4)
    _assert_one_line_error(wastseg("eval", str(small_recording), "--worst", "-1"), "--worst")


def test_bench_reports_stages_and_that_a_relabel_change_reruns_only_downstream(
    small_recording,
) -> None:
    out = wastseg("bench", str(small_recording), "--frames", "2", "--repeats", "1", "--json")
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert rep["frames"] == 2 and rep["median_ms"]["total"] > 0 and rep["cores"] == 1
    assert rep["relabel_change_reran"][:2] == ["relabel", "refine"]
    assert "superpixels" not in rep["relabel_change_reran"]


def test_recording_without_belt_frames_needs_a_background(small_recording, tmp_path) -> None:
    with open_recording(small_recording) as rec:
        frames = [rec[i] for i in range(len(rec)) if i not in set(rec.belt_indices())]
    bare = write_recording(tmp_path / "bare.mcap", frames)  # no ground truth, no belt frames
    out = wastseg("segment", str(bare), "--out", str(tmp_path / "x"))
    _assert_one_line_error(out, "no belt-only frames")
    out = wastseg("eval", str(bare), "--background", str(small_recording))
    _assert_one_line_error(out, "no ground-truth topics")
    ok = wastseg(
        "segment",
        str(bare),
        "--background",
        str(small_recording),
        "--save-background",
        str(tmp_path / "belt.npz"),
        "--out",
        str(tmp_path / "y"),
    )
    assert ok.returncode == 0, ok.stderr
    again = wastseg(
        "segment",
        str(bare),
        "--background",
        str(tmp_path / "belt.npz"),
        "--out",
        str(tmp_path / "z"),
    )
    assert again.returncode == 0, again.stderr
    a, b = read_dataset(tmp_path / "y"), read_dataset(tmp_path / "z")
    assert all(np.array_equal(f.labels, g.labels) for f, g in zip(a.frames, b.frames, strict=True))
    plane = wastseg("segment", str(bare), "--background", "plane", "--out", str(tmp_path / "p"))
    assert plane.returncode == 0, plane.stderr


@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        (["--params", "missing.toml"], "missing.toml: cannot read"),
        (["--params", "bad.toml"], "bad.toml: relabel.w_lab: 99.0 is outside the allowed range"),
        (["--params", "bad.toml", "--preset", "paper"], "either --params or --preset"),
    ],
)
def test_bad_params_are_one_line_errors(small_recording, tmp_path, args, pattern) -> None:
    (tmp_path / "bad.toml").write_text("[relabel]\nw_lab = 99.0\n")
    out = wastseg(
        "segment", str(small_recording), "--out", str(tmp_path / "o"), *args, cwd=tmp_path
    )
    _assert_one_line_error(out, pattern)
