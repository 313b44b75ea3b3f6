"""Neck cuts: a small object merged into a big one is cut off where the outline pinches."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wastseg.necks import neck_support, split_necks
from wastseg.params import RefineParams
from wastseg.relabel import refine

H, W = 120, 160
P = RefineParams()


def _plank_and_stone() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One segment: a plank (rows 40-79) and a stone (disc r=12) bulging out of its top edge.

    Returns the merged labels, the true stone mask and the junction (the plank's top edge
    under the stone), where the pipeline's inner edges would be.
    """
    plank = np.zeros((H, W), bool)
    plank[40:80, 10:150] = True
    stone = np.zeros((H, W), np.uint8)
    cv2.circle(stone, (80, 34), 12, 1, -1)
    stone = stone.view(bool) & ~plank
    labels = (plank | stone).astype(np.int32)
    junction = np.zeros((H, W), bool)
    junction[38:43, 60:101] = True
    return labels, stone, junction


def test_a_stone_bulging_out_of_a_plank_is_cut_off_along_the_junction() -> None:
    labels, stone, junction = _plank_and_stone()
    out = split_necks(labels, junction, P)
    assert set(np.unique(out)) == {0, 1, 2}
    piece = out == 2
    assert np.array_equal(out > 0, labels > 0)  # the foreground is untouched
    iou = (piece & stone).sum() / (piece | stone).sum()
    assert iou > 0.85
    assert (out[60, 20:140] == 1).all()  # the plank keeps its label


def test_no_support_means_no_cut() -> None:
    """A neck the depth and superpixel stages found nothing at (a mug's handle) stays whole."""
    labels, _, _ = _plank_and_stone()
    out = split_necks(labels, np.zeros((H, W), bool), P)
    assert np.array_equal(out, labels)


def test_support_share_threshold_is_honoured() -> None:
    labels, _, junction = _plank_and_stone()
    half = junction.copy()
    half[:, 80:] = False  # half the cut line supported
    assert np.array_equal(split_necks(labels, half, P), labels)
    low = dataclasses.replace(P, neck_min_support=0.3)
    assert len(np.unique(split_necks(labels, half, low))) == 3


def test_convex_objects_are_never_cut_even_where_everything_is_supported() -> None:
    labels = np.zeros((H, W), np.int32)
    cv2.ellipse(labels, (50, 60), (35, 20), 30, 0, 360, 1, -1)
    cv2.rectangle(labels, (95, 20), (150, 100), 2, -1)
    out = split_necks(labels, np.ones((H, W), bool), P)
    assert np.array_equal(out, labels)


def test_piece_size_limits() -> None:
    labels, stone, junction = _plank_and_stone()
    area = int(stone.sum())
    too_small = dataclasses.replace(P, neck_min_piece_px=area + 50)
    assert np.array_equal(split_necks(labels, junction, too_small), labels)
    too_big = dataclasses.replace(P, neck_max_piece_px=area // 2)
    assert np.array_equal(split_necks(labels, junction, too_big), labels)


def test_two_stones_on_one_plank_are_both_cut_off() -> None:
    labels, _, junction = _plank_and_stone()
    stone2 = np.zeros((H, W), np.uint8)
    cv2.circle(stone2, (40, 85), 11, 1, -1)
    labels[stone2.view(bool) & (labels == 0)] = 1
    junction[77:82, 20:61] = True
    out = split_necks(labels, junction, P)
    assert len(np.unique(out)) == 4


def test_refine_cuts_necks_only_when_switched_on() -> None:
    labels, _, junction = _plank_and_stone()
    assert refine(labels, P, junction).max() == 2
    assert refine(labels, P).max() == 1  # no support given
    off = dataclasses.replace(P, split_necks=False)
    assert refine(labels, off, junction).max() == 1


def test_neck_support_is_dilated_edges_or_ambiguous() -> None:
    e = np.zeros((9, 9), bool)
    e[4, 4] = True
    a = np.zeros((9, 9), bool)
    a[0, 0] = True
    s = neck_support(e, a)
    assert s[2:7, 2:7].all() and s[0, 0] and s.sum() == 26


def test_support_of_another_shape_is_an_error() -> None:
    with pytest.raises(ValueError, match="`support`.*shape"):
        split_necks(np.zeros((4, 4), np.int32), np.zeros((5, 4), bool), P)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_cuts_only_subdivide_segments(seed: int) -> None:
    """Every output segment lies inside one input segment; the foreground never changes."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((H, W), np.int32)
    for k in range(1, 5):
        cx, cy = (int(v) for v in rng.integers(20, [W - 20, H - 20]))
        ax = (int(rng.integers(8, 30)), int(rng.integers(8, 30)))
        cv2.ellipse(labels, (cx, cy), ax, float(rng.uniform(0, 180)), 0, 360, k, -1)
    support = rng.random((H, W)) < 0.9
    out = split_necks(labels, support, dataclasses.replace(P, neck_min_piece_px=20))
    assert np.array_equal(out > 0, labels > 0)
    for v in np.unique(out[out > 0]):
        assert len(np.unique(labels[out == v])) == 1


def test_label_stats_known_answer() -> None:
    from wastseg.labels import label_stats

    lab = np.zeros((5, 6), np.int32)
    lab[1:3, 2:5] = 3
    boxes, m = label_stats(lab)
    assert boxes.shape == (4, 4) and boxes[3].tolist() == [1, 3, 2, 5]
    assert boxes[1].tolist() == [0, 0, 0, 0] and m[1, 0] == 0
    ys, xs = np.nonzero(lab == 3)
    assert m[3].tolist() == [6, xs.sum(), ys.sum(), (xs**2).sum(), (xs * ys).sum(), (ys**2).sum()]


@pytest.mark.parametrize("seed", [0, 1])
def test_label_stats_equal_per_pixel_sums_on_random_runs(seed: int) -> None:
    from wastseg.labels import label_stats

    rng = np.random.default_rng(seed)
    # blocky labels (long runs) with speckle (runs of 1), negative ids skipped, full size
    lab = np.repeat(rng.integers(-1, 9, (480, 40)), 16, axis=1).astype(np.int32)
    speck = rng.random(lab.shape) < 0.05
    lab[speck] = rng.integers(0, 12, speck.sum())
    lab[:, -1] = 11  # a run ending on the last column
    boxes, m = label_stats(lab)
    assert boxes.shape == (12, 4)
    for v in range(12):
        ys, xs = np.nonzero(lab == v)
        xs, ys = xs.astype(np.float64), ys.astype(np.float64)
        want = [xs.size, xs.sum(), ys.sum(), (xs * xs).sum(), (xs * ys).sum(), (ys * ys).sum()]
        assert m[v].tolist() == want
        if xs.size:
            box = [ys.min(), ys.max() + 1, xs.min(), xs.max() + 1]
            assert boxes[v].tolist() == box
