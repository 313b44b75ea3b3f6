"""Per-object measures by object size (wastseg.metrics.by_size, ``wastseg eval --by-size``)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wastseg.metrics import (
    COCO_AREA_BOUNDS,
    FrameMetrics,
    ObjectScore,
    by_size,
    evaluate_frame,
    parse_size_bounds,
    summarize,
)


def _frame(objs: list[tuple[int, float, str]], f: float = 0.9) -> FrameMetrics:
    """A frame of objects ``(area_px, P_i, error)``, each with overlap F ``f``."""
    objects = tuple(
        ObjectScore(i + 1, i + 1, p, f, f, err, i + 1, area)
        for i, (area, p, err) in enumerate(objs)
    )
    ps = [o.p_paper for o in objects]
    raw = float(np.mean(ps)) if ps else math.nan
    clipped = float(np.mean(np.clip(ps, 0, 1))) if ps else math.nan
    return FrameMetrics(raw, clipped, f, f, f, f, f, f, 1.0, len(ps), len(ps), objects)


def test_coco_classes_known_answer() -> None:
    # a sliver at -40 (small), objects on both sides of the 32² bound, one large plank
    frames = [
        _frame([(150, -40.0, "merged"), (1023, 0.8, "ok")]),
        _frame([(1024, 0.9, "ok"), (9216, 0.95, "ok"), (500, 0.5, "split")], f=0.7),
    ]
    small, medium, large = by_size(frames)
    assert [c.name for c in (small, medium, large)] == ["small", "medium", "large"]
    assert (small.lo_px, small.hi_px, medium.hi_px, large.hi_px) == (0, 1024, 9216, None)
    # 1023 px is small, 1024 px medium, 9216 px large: a class holds lo <= area < hi
    assert (small.n_objects, medium.n_objects, large.n_objects) == (3, 1, 1)
    assert small.paper_raw == pytest.approx((-40.0 + 0.8 + 0.5) / 3)
    assert small.paper_clipped == pytest.approx((0.0 + 0.8 + 0.5) / 3)
    assert small.raw_cost == pytest.approx((41.0 + 0.2 + 0.5) / 5)
    assert small.errors == {"ok": 1, "missed": 0, "merged": 1, "split": 1, "boundary": 0}
    assert small.share == pytest.approx(0.6)
    # overlap F 0.9 in frame 0, 0.7 in frame 1; %75 counts F > 0.75
    assert small.overlap_f == pytest.approx((0.9 + 0.9 + 0.7) / 3)
    assert small.pct75 == pytest.approx(2 / 3)
    assert medium.pct75 == 0.0 and medium.paper_raw == pytest.approx(0.9)


def test_classes_from_a_labelled_frame() -> None:
    gt = np.zeros((40, 60), np.int32)
    gt[2:38, 2:38] = 1  # 1296 px
    gt[10:14, 45:49] = 2  # 16 px, inside a segment that also covers object 1
    pred = np.zeros_like(gt)
    pred[2:38, 2:38] = 1
    pred[10:14, 40:50] = 1
    small, medium, large = by_size([evaluate_frame(pred, gt)])
    assert small.paper_raw == pytest.approx((16 - 1320) / 16)
    assert medium.paper_raw == pytest.approx((1296 - 40) / 1296)
    assert large.n_objects == 0 and math.isnan(large.paper_raw) and math.isnan(large.overlap_f)
    assert all(math.isnan(b) for b in large.ci["paper_raw"])
    assert large.raw_cost == 0.0


def test_custom_bounds_name_their_classes() -> None:
    cls = by_size([_frame([(100, 1.0, "ok"), (400, 1.0, "ok"), (5000, 1.0, "ok")])], (300, 1000))
    assert [c.name for c in cls] == ["0-300 px", "300-1000 px", ">= 1000 px"]
    assert [c.n_objects for c in cls] == [1, 1, 1]


def test_the_interval_resamples_whole_frames() -> None:
    # the same frame 10 times: every resample is that frame, so each interval is a point
    cls = by_size([_frame([(100, 0.2, "ok"), (2000, 0.9, "ok")])] * 10)
    assert cls[0].ci["paper_raw"] == pytest.approx((0.2, 0.2))
    assert cls[1].ci["paper_clipped"] == pytest.approx((0.9, 0.9))
    # one catastrophe in 30 frames widens the small class's raw interval, not the medium's
    frames = [_frame([(100, 1.0, "ok"), (2000, 0.9, "ok")])] * 29
    frames.append(_frame([(100, -29.0, "merged"), (2000, 0.9, "ok")]))
    small, medium, _ = by_size(frames)
    assert small.ci["paper_raw"][1] == pytest.approx(1.0) and small.ci["paper_raw"][0] < -0.9
    assert medium.ci["paper_raw"] == pytest.approx((0.9, 0.9))
    assert by_size(frames, ci=False)[0].ci == {}


areas = st.integers(1, 20_000)
scores = st.floats(-50.0, 1.0, allow_nan=False)
frames_st = st.lists(
    st.lists(st.tuples(areas, scores, st.sampled_from(["ok", "merged", "split"])), max_size=6),
    min_size=1,
    max_size=6,
)
bounds_st = st.lists(st.integers(1, 20_000), min_size=1, max_size=4, unique=True).map(sorted)


@settings(max_examples=60, deadline=None)
@given(frames_st, bounds_st)
def test_the_classes_add_up_to_the_set(objs, bounds) -> None:
    frames = [_frame(o) for o in objs]
    cls = by_size(frames, bounds, ci=False)
    n = sum(len(o) for o in objs)
    assert len(cls) == len(bounds) + 1
    assert sum(c.n_objects for c in cls) == n
    flat = [a for o in objs for a, _, _ in o]
    for c in cls:  # a class holds exactly the objects of its range
        hi = math.inf if c.hi_px is None else c.hi_px
        assert c.n_objects == sum(1 for a in flat if c.lo_px <= a < hi)
    if n == 0:
        assert all(math.isnan(c.share) for c in cls)
        return
    s = summarize(frames, ci=False)
    # the classes' costs are what the set's raw mean loses, and their means weight back to it
    assert sum(c.raw_cost for c in cls) == pytest.approx(1.0 - s.paper_raw_objects, abs=1e-9)
    mean = sum(c.paper_raw * c.n_objects for c in cls if c.n_objects) / n
    assert mean == pytest.approx(s.paper_raw_objects, abs=1e-9)
    assert sum(c.share for c in cls) == pytest.approx(1.0)


def test_bad_bounds_and_no_frames_are_errors() -> None:
    assert parse_size_bounds("coco") == COCO_AREA_BOUNDS
    assert parse_size_bounds("300,1000") == (300, 1000)
    for text in ("a,b", "1000,300", "0,10", "300,300", ""):
        with pytest.raises(ValueError, match="size bounds"):
            parse_size_bounds(text)
    with pytest.raises(ValueError, match="at least one FrameMetrics"):
        by_size([])
    with pytest.raises(ValueError, match="strictly increasing"):
        by_size([_frame([(10, 1.0, "ok")])], (5, 5))


def _wastseg(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "wastseg", *args], capture_output=True, text=True, check=False
    )


def test_eval_by_size_prints_the_table_and_writes_it_to_json(small_recording, tmp_path) -> None:
    out = _wastseg(
        "eval", str(small_recording), "--no-paper", "--by-size", "300,1000",
        "--json", str(tmp_path / "e.json"),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    text = out.stdout.split("By object size (visible GT px):")[1]
    rows = [
        [c.strip() for c in ln.split("|")[1:-1]]
        for ln in text.splitlines()
        if ln.startswith("| ") and "---" not in ln
    ][1:]
    data = json.loads((tmp_path / "e.json").read_text())
    assert data["by_size"]["bounds_px"] == [300, 1000]
    objects = [o for f in data["frames"] if f["method"] == "wastseg" for o in f["objects"]]
    all_rows = [r for r in rows if r[0] == "all"]
    assert [r[2] for r in all_rows] == ["0-300 px", "300-1000 px", ">= 1000 px"]
    ranges = ((0, 300), (300, 1000), (1000, math.inf))
    counts = [sum(1 for o in objects if lo <= o["area_px"] < hi) for lo, hi in ranges]
    assert [int(r[3]) for r in all_rows] == counts
    table = data["by_size"]["table"]["wastseg"]["all"]
    assert [c["n_objects"] for c in table] == counts
    total_cost = sum(c["raw_cost"] for c in table)
    raw = data["table"]["wastseg"]["all"]["paper_raw_objects"]
    assert total_cost == pytest.approx(1.0 - raw, abs=1e-9)
    # the flag before the recording: the recording is not taken for the bounds
    first = _wastseg("eval", "--no-paper", "--by-size", str(small_recording))
    assert first.returncode == 0, first.stderr
    assert "By object size (visible GT px; COCO areas" in first.stdout
    bad = _wastseg("eval", str(small_recording), "--by-size", "1000,300")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    lines = [ln for ln in bad.stderr.splitlines() if ln.startswith("wastseg: error:")]
    assert len(lines) == 1 and "--by-size" in lines[0], bad.stderr
