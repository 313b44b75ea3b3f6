"""Bootstrap confidence intervals of the summary means (wastseg.metrics.bootstrap_ci)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wastseg.evaluate import evaluate
from wastseg.metrics import (
    CI_FIELDS,
    FrameMetrics,
    ObjectScore,
    bootstrap_ci,
    bootstrap_delta_ci,
    evaluate_frame,
    summarize,
)
from wastseg.types import Frame, GroundTruth, Intrinsics


def _frame(ps: list[float], f: float = 0.9) -> FrameMetrics:
    """A frame whose objects score ``ps`` and whose overlap / boundary F are ``f``."""
    objects = tuple(
        ObjectScore(gt_id=i + 1, pred_id=i + 1, p_paper=p, overlap_f=f, boundary_f=f, error="ok")
        for i, p in enumerate(ps)
    )
    raw = float(np.mean(ps)) if ps else math.nan
    clipped = float(np.mean(np.clip(ps, 0, 1))) if ps else math.nan
    return FrameMetrics(raw, clipped, f, f, f, f, f, f, 1.0, len(ps), len(ps), objects)


def test_one_catastrophe_makes_the_raw_interval_wide_and_leaves_the_clipped_one_tight() -> None:
    # 30 frames of one perfect object, but one object scores -29: the raw mean is 0.0, yet
    # a third of the resamples miss that frame ((29/30)^30 = 0.36), so the upper bound is 1.0
    frames = [_frame([1.0])] * 29 + [_frame([-29.0])]
    s = summarize(frames)
    assert s.paper_raw_objects == pytest.approx(0.0)
    lo, hi = s.ci["paper_raw_objects"]
    assert hi == pytest.approx(1.0)
    assert lo < -0.9  # resamples with two or more copies of the catastrophe
    clo, chi = s.ci["paper_clipped_objects"]
    assert s.paper_clipped_objects == pytest.approx(29 / 30)
    assert chi == pytest.approx(1.0) and 0.85 < clo < s.paper_clipped_objects


def test_identical_frames_give_a_point_interval() -> None:
    s = summarize([_frame([0.5, 0.7], f=0.8)] * 12)
    assert s.ci["paper_raw_objects"] == pytest.approx((0.6, 0.6))
    assert s.ci["overlap_f"] == pytest.approx((0.8, 0.8))
    assert set(s.ci) == set(CI_FIELDS)


def test_frames_are_resampled_whole_objects_weighted_by_count() -> None:
    # one frame of 9 objects at 1.0, one of 1 object at 0.0. A resample of two frames is
    # (a, a) a quarter of the time, (b, b) a quarter, and (a, b) half: its object mean is then
    # 9 / 10 = 0.9 (objects weighted by count), where a mean of frame means would be 0.5
    a, b = _frame([1.0] * 9), _frame([0.0])
    ci = bootstrap_ci([a, b], n_resamples=1000)["paper_raw_objects"]
    assert ci == (0.0, 1.0)
    middle = bootstrap_ci([a, b], level=0.4, n_resamples=1000)["paper_raw_objects"]
    assert middle == pytest.approx((0.9, 0.9))


def test_objects_of_one_frame_are_drawn_together() -> None:
    # 15 frames of two objects; frame 0 holds two catastrophes (-29 each). A resample with k
    # copies of frame 0 has the mean 1 - 2k, and k ~ Binomial(15, 1/15) is 3 or more with
    # probability 0.084 but 4 or more with only 0.016: the lower bound is 1 - 2 * 3 = -5.
    # Resampling single objects would draw the two apart (bound -4: too narrow).
    frames = [_frame([-29.0, -29.0])] + [_frame([1.0, 1.0])] * 14
    lo, hi = bootstrap_ci(frames)["paper_raw_objects"]
    assert lo == pytest.approx(-5.0)
    assert hi == pytest.approx(1.0)


def test_paired_delta_cancels_what_the_frames_share() -> None:
    rng = np.random.default_rng(2)
    fs = rng.uniform(0.2, 1.0, 25)
    a = [_frame([float(p)], f=float(f)) for p, f in zip(rng.uniform(-3, 1, 25), fs, strict=True)]
    # B gains 0.05 overlap F on every frame: frames differ widely, the change does not
    b = [_frame([o.p_paper for o in fm.objects], f=fm.overlap_f + 0.05) for fm in a]
    d = bootstrap_delta_ci(a, b)
    assert d["overlap_f"] == pytest.approx((0.05, 0.05))
    assert d["paper_raw_objects"] == (0.0, 0.0)
    lo, hi = bootstrap_ci(b)["overlap_f"]
    assert hi - lo > 0.1  # unpaired, the frames' spread would hide a 0.05 gain
    # B better on half the frames and worse on the other half by as much: 0 inside
    c = [_frame([fm.objects[0].p_paper + (0.5 if k % 2 else -0.5)]) for k, fm in enumerate(a)]
    lo, hi = bootstrap_delta_ci(a, c)["paper_raw_objects"]
    assert lo < 0 < hi
    with pytest.raises(ValueError, match="25 frames for A but 24 for B"):
        bootstrap_delta_ci(a, b[:-1])
    with pytest.raises(ValueError, match="bootstrap_delta_ci needs at least one"):
        bootstrap_delta_ci([], [])


def test_seeded_and_reproducible() -> None:
    rng = np.random.default_rng(5)
    frames = [_frame(list(rng.uniform(-2, 1, 4)), f=float(rng.uniform())) for _ in range(20)]
    assert bootstrap_ci(frames, seed=3) == bootstrap_ci(frames, seed=3)
    a, b = bootstrap_ci(frames, seed=3), bootstrap_ci(frames, seed=4)
    for k in CI_FIELDS:
        width = a[k][1] - a[k][0]
        assert width > 0
        # 2000 resamples: the bounds move by a small part of the width between seeds
        assert abs(a[k][0] - b[k][0]) < 0.15 * width and abs(a[k][1] - b[k][1]) < 0.15 * width


def test_frames_without_objects() -> None:
    empty = _frame([], f=1.0)
    ci = bootstrap_ci([empty, empty])
    assert all(math.isnan(v) for v in ci["paper_raw_objects"])
    assert ci["overlap_f"] == (1.0, 1.0)
    # mixed: resamples that drew only empty frames have no object mean and are left out
    ci = bootstrap_ci([empty, _frame([0.25])])
    assert ci["paper_raw_objects"] == pytest.approx((0.25, 0.25))
    s = summarize([empty, empty])
    assert json.dumps(s.to_dict(), allow_nan=False)
    assert s.to_dict()["ci"]["paper_raw_objects"] == [None, None]


def test_errors() -> None:
    with pytest.raises(ValueError, match="at least one"):
        bootstrap_ci([])
    with pytest.raises(ValueError, match=r"level must be in \(0, 1\), got 1.5"):
        bootstrap_ci([_frame([1.0])], level=1.5)
    with pytest.raises(ValueError, match="n_resamples must be >= 1, got 0"):
        bootstrap_ci([_frame([1.0])], n_resamples=0)
    assert summarize([_frame([1.0])], ci=False).ci == {}


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.lists(st.floats(-50, 1, allow_nan=False), min_size=0, max_size=6),
            st.floats(0, 1, allow_nan=False),
        ),
        min_size=1,
        max_size=15,
    ),
    st.floats(0.5, 0.99),
)
def test_interval_lies_within_the_frames_range(rows, level) -> None:
    frames = [_frame(ps, f) for ps, f in rows]
    ci = bootstrap_ci(frames, level=level, n_resamples=200)
    per_frame = [np.mean(ps) for ps, _ in rows if ps]
    lo, hi = ci["paper_raw_objects"]
    if per_frame:
        # a ratio of sums over drawn frames is a weighted mean of their frame means
        assert min(per_frame) - 1e-9 <= lo <= hi <= max(per_frame) + 1e-9
        clo, chi = ci["paper_clipped_objects"]
        assert 0.0 <= clo <= chi <= 1.0
    else:
        assert math.isnan(lo) and math.isnan(hi)
    flo, fhi = ci["overlap_f"]
    fs = [f for _, f in rows]
    assert min(fs) - 1e-9 <= flo <= fhi <= max(fs) + 1e-9


def test_eval_table_prints_the_interval() -> None:
    k = Intrinsics(100.0, 100.0, 29.5, 19.5, 60, 40)
    gt = np.zeros((40, 60), np.uint16)
    gt[5:15, 5:15], gt[20:30, 30:40] = 1, 2
    items = [
        (
            i,
            Frame(np.zeros((40, 60, 3), np.uint8), np.full((40, 60), 1.2, np.float32), k, i),
            GroundTruth(gt, {1: "stone", 2: "brick"}, "complex"),
        )
        for i in range(6)
    ]
    # every frame alike: the interval is the point, printed after the column it bounds
    ev = evaluate(items, {"oracle": lambda f: gt}, boundary_tol_px=1)
    md = ev.to_markdown()
    assert "| P raw | P raw 95% CI | P clipped | P clipped 95% CI |" in md
    assert "| complex | oracle | 6 | 12 | 100.00% | [100.0%, 100.0%] | 100.00% |" in md
    data = json.loads(ev.to_json())
    assert data["table"]["oracle"]["all"]["ci"]["paper_raw_objects"] == [1.0, 1.0]
    # real frames through evaluate_frame: a missed object widens the interval
    s = summarize([evaluate_frame(np.zeros_like(gt), gt), evaluate_frame(gt, gt)] * 5)
    lo, hi = s.ci["paper_raw_objects"]
    assert lo < s.paper_raw_objects == 0.5 < hi


def test_chart_draws_the_interval_as_a_whisker() -> None:
    k = Intrinsics(100.0, 100.0, 29.5, 19.5, 60, 40)
    gt = np.zeros((40, 60), np.uint16)
    gt[5:15, 5:15] = 1
    items = [
        (
            i,
            Frame(
                np.zeros((40, 60, 3), np.uint8), np.full((40, 60), 1.2, np.float32), k, i, str(i)
            ),
            GroundTruth(gt, {1: "stone"}, "complex"),
        )
        for i in range(20)
    ]
    # found on even frames, missed on odd ones: mean 0.5, interval about [0.3, 0.7]
    ev = evaluate(items, {"m": lambda f: gt if int(f.key) % 2 == 0 else np.zeros_like(gt)})
    lo, hi = ev.table["m"]["complex"].ci["paper_clipped_objects"]
    assert 0.2 < lo < 0.5 < hi < 0.8

    def black_above_bar(metric: str) -> int:
        img = cv2.imdecode(np.frombuffer(ev.chart_png(metric), np.uint8), cv2.IMREAD_COLOR)
        # plot: y = 40 + 310 * (1 - v) for v in [0, 1] at the default 720 x 420; the bar of
        # the only method starts at x = 60 + 0.1 * 640
        y_mean, y_hi = int(40 + 310 * 0.5), int(40 + 310 * (1 - hi))
        x0 = 60 + 64
        band = img[y_hi : y_mean - 2, x0 : x0 + 500]
        return int((band.sum(axis=2) == 0).sum())

    assert black_above_bar("paper_clipped_objects") > 0  # the whisker over the bar
    assert black_above_bar("pct75") == 0  # no interval, no whisker
