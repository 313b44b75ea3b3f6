"""Side faces: a segment whose points lie, seen from above, on its neighbour's edge is the
neighbour's side and joins it; a neighbour that reaches away from the edge is another object."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from flat_belt import flat_belt
from hypothesis import given, settings
from hypothesis import strategies as st
from partition import assert_coarsens

from wastseg import pipeline
from wastseg.params import Params, RefineParams
from wastseg.relabel import refine
from wastseg.types import Frame, Intrinsics
from wastseg.walls import (
    LOW_REACH,
    MIN_DEPTH_SHARE,
    MIN_SPREAD,
    _far_count,
    _nearest,
    _spread,
    merge_walls,
)

H, W = 60, 200
FX = 575.0
CAMERA = (FX, FX, 0.0, 30.0)  # the optical axis at column 0: sides facing -x are visible
BELT_MM, TOP_MM = 1200.0, 1140.0
EDGE_COL = 120  # the top's first column
P = RefineParams()


def _box(side_depth=None) -> tuple[np.ndarray, np.ndarray, slice]:
    """A 60 mm high top (label 1, cols 120-179) and, left of it, label 2: by default the top's
    side, every point of which lies at the camera x of the top's edge, from the top's depth
    down to the belt's."""
    x_edge = EDGE_COL * TOP_MM / FX
    first = int(np.ceil(FX * x_edge / BELT_MM))
    cols = slice(first, EDGE_COL)
    labels = np.zeros((H, W), np.int32)
    depth = np.full((H, W), BELT_MM)
    labels[15:45, EDGE_COL:180] = 1
    depth[15:45, EDGE_COL:180] = TOP_MM
    labels[15:45, cols] = 2
    u = np.arange(cols.start, cols.stop, dtype=np.float64)
    depth[15:45, cols] = FX * x_edge / u if side_depth is None else side_depth
    return labels, depth, cols


def test_the_geometry_gives_a_side_a_few_pixels_wide() -> None:
    _, depth, cols = _box()
    assert 4 <= cols.stop - cols.start <= 8
    assert (depth[15:45, cols] > TOP_MM).all() and (depth[15:45, cols] <= BELT_MM).all()


def test_a_side_below_the_edge_joins_its_top() -> None:
    labels, depth, _ = _box()
    out = merge_walls(labels, depth, CAMERA, P)
    assert np.array_equal(out, (labels > 0).astype(np.int32))


def test_a_flat_neighbour_beside_the_top_stays_apart() -> None:
    """A 20 mm high object beside the top: its points reach ~10 mm beyond the edge."""
    labels, depth, _ = _box(side_depth=1180.0)
    assert np.array_equal(merge_walls(labels, depth, CAMERA, P), labels)


def test_a_slope_leaning_away_from_the_edge_stays_apart() -> None:
    """The visible part of a stone under the top's edge: its surface rises towards the top
    over 20 columns, ~30 mm seen from above."""
    labels, depth, cols = _box()
    labels[15:45, 100 : cols.start] = 2
    depth[15:45, 100:EDGE_COL] = np.linspace(1195.0, 1165.0, EDGE_COL - 100)
    assert np.array_equal(merge_walls(labels, depth, CAMERA, P), labels)


def test_the_offset_threshold_is_honoured() -> None:
    labels, depth, _ = _box(side_depth=1180.0)
    wide = dataclasses.replace(P, wall_max_offset_mm=20.0)
    assert merge_walls(labels, depth, CAMERA, wide).max() == 1


@pytest.mark.parametrize(
    "change", [{"wall_max_offset_mm": 0.0}, {"wall_max_px": 100}], ids=["off", "side too large"]
)
def test_off_and_size_limit(change) -> None:
    labels, depth, _ = _box()
    out = merge_walls(labels, depth, CAMERA, dataclasses.replace(P, **change))
    assert np.array_equal(out, labels)


def test_a_side_larger_than_its_top_is_not_joined() -> None:
    labels, depth, _ = _box()
    labels[15:45, 125:180] = 0  # the top keeps 5 columns: smaller than the side
    assert np.array_equal(merge_walls(labels, depth, CAMERA, P), labels)


def test_a_side_without_depth_is_not_looked_at() -> None:
    labels, depth, cols = _box()
    depth[15:45, cols] = 0.0
    assert np.array_equal(merge_walls(labels, depth, CAMERA, P), labels)


def test_a_side_mostly_without_depth_is_not_judged_by_its_rim() -> None:
    # a dark stone beside the top: depth only on its column next to the edge, which lies on it
    labels, depth, cols = _box()
    dark = depth.copy()
    dark[15:45, cols.start : cols.stop - 1] = 0.0
    assert (dark[15:45, cols] > 0).mean() < MIN_DEPTH_SHARE
    assert np.array_equal(merge_walls(labels, dark, CAMERA, P), labels)
    patchy = depth.copy()
    patchy[15:45, cols.start : cols.start + 2] = 0.0  # a third without depth still decides
    assert (patchy[15:45, cols] > 0).mean() >= MIN_DEPTH_SHARE
    assert np.array_equal(merge_walls(labels, patchy, CAMERA, P), (labels > 0).astype(np.int32))


def _leaning_box(lean: float = 0.15, lowest_mm: float = 0.0):
    """The top of :func:`_box` with a side whose points, seen from above, lie ``lean`` mm
    outward of the edge per mm below it (the sensor's blur mixes the belt into a side's lower
    pixels), down to ``lowest_mm`` above the belt: labels, depth, heights above the belt."""
    labels = np.zeros((H, W), np.int32)
    depth = np.full((H, W), BELT_MM)
    labels[15:45, EDGE_COL:180] = 1
    depth[15:45, EDGE_COL:180] = TOP_MM
    x_edge = EDGE_COL * TOP_MM / FX
    u = np.arange(W, dtype=np.float64)
    # column u sees the point with u z = FX (x_edge - lean drop), z = TOP_MM + drop
    drop = (FX * x_edge - u * TOP_MM) / (u + lean * FX)
    side = (u < EDGE_COL) & (drop <= BELT_MM - TOP_MM - lowest_mm)
    labels[15:45, side] = 2
    depth[15:45, side] = TOP_MM + drop[side]
    return labels, depth, BELT_MM - depth


def test_a_side_that_leans_with_its_drop_joins_when_heights_are_known() -> None:
    labels, depth, height = _leaning_box()
    side = labels == 2
    offset = EDGE_COL * TOP_MM / FX - np.nonzero(side)[1] * depth[side] / FX
    assert np.mean(offset > P.wall_max_offset_mm) > 0.4  # the fixed offset refuses it
    assert np.array_equal(merge_walls(labels, depth, CAMERA, P), labels)
    joined = merge_walls(labels, depth, CAMERA, P, height)
    assert np.array_equal(joined, (labels > 0).astype(np.int32))
    q10, q25, q75 = np.percentile(height[side], [10, 25, 75])
    assert q10 <= LOW_REACH * 60.0 and q75 - q25 >= MIN_SPREAD * 60.0
    # the lean allowed is a parameter; 0 is the fixed offset alone
    upright = dataclasses.replace(P, wall_lean=0.0)
    assert np.array_equal(merge_walls(labels, depth, CAMERA, upright, height), labels)
    # a top higher than wall_lean_max_mm lies on a pile: no lean below it (this top is 60 mm)
    assert P.wall_lean_max_mm == 100.0
    low_cap = dataclasses.replace(P, wall_lean_max_mm=55.0)
    assert np.array_equal(merge_walls(labels, depth, CAMERA, low_cap, height), labels)
    high_cap = dataclasses.replace(P, wall_lean_max_mm=65.0)
    assert merge_walls(labels, depth, CAMERA, high_cap, height).max() == 1
    steep = _leaning_box(lean=0.4)
    assert np.array_equal(merge_walls(steep[0], steep[1], CAMERA, P, steep[2]), steep[0])
    # refine passes the heights on
    assert refine(labels, P, depth_mm=depth, camera=CAMERA, height_mm=height).max() == 1


def _flat_neighbour(first_col: int, depth_mm: float):
    """The top of :func:`_box` with, from ``first_col`` to its edge, a flat neighbour at
    ``depth_mm``: labels, depth, heights above the belt, and how far (mm) the neighbour
    reaches beyond the edge seen from above."""
    labels, depth, _ = _box()
    labels[15:45, :EDGE_COL] = 0
    labels[15:45, first_col:EDGE_COL] = 2
    depth[15:45, :EDGE_COL] = np.where(labels[15:45, :EDGE_COL] == 2, depth_mm, BELT_MM)
    reach = EDGE_COL * TOP_MM / FX - first_col * depth_mm / FX
    return labels, depth, BELT_MM - depth, reach


def test_a_leaning_strip_that_stops_halfway_or_a_flat_neighbour_stays_apart() -> None:
    # a strip of the same lean whose lowest points are 20 mm above the belt: spread enough,
    # but no side of the top reaching down; the visible edge of something under it
    labels, depth, height = _leaning_box(lowest_mm=20.0)
    q10, q25, q75 = np.percentile(height[labels == 2], [10, 25, 75])
    assert q10 > LOW_REACH * 60.0 and q75 - q25 >= MIN_SPREAD * 60.0
    assert np.array_equal(merge_walls(labels, depth, CAMERA, P, height), labels)
    # a sliver 5 mm high reaching 12 mm beyond the edge: low enough and within the lean's
    # 4 + 0.2 x 55 mm, but flat: a side's heights spread over its drop
    labels, depth, height, offset = _flat_neighbour(109, 1195.0)
    assert 11.0 < offset < 4.0 + 0.2 * 55.0
    assert np.array_equal(merge_walls(labels, depth, CAMERA, P, height), labels)
    # a flat neighbour 30 mm high reaching 8 mm beyond the edge seen from above: within the
    # lean's 4 + 0.2 x 30 mm, but its heights bunch at its own top and reach no lower
    labels, depth, height, offset = _flat_neighbour(113, 1170.0)
    assert 7.5 < offset < 4.0 + 0.2 * 30.0
    assert np.array_equal(merge_walls(labels, depth, CAMERA, P, height), labels)
    with pytest.raises(ValueError, match="shape"):
        merge_walls(labels, depth, CAMERA, P, height[:-1])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), m=st.integers(1, 50), k=st.integers(1, 30))
def test_the_nearest_distances_are_the_all_pairs_minimum(seed: int, m: int, k: int) -> None:
    rng = np.random.default_rng(seed)
    points, edge = rng.uniform(-30, 30, (m, 2)), rng.uniform(-20, 20, (k, 2))
    dist = np.sqrt(((points[:, None, :] - edge[None, :, :]) ** 2).sum(-1)).min(1)
    np.testing.assert_allclose(_nearest(points, edge), dist)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**16), m=st.integers(0, 40), k=st.integers(0, 20))
def test_the_height_spread_is_numpys(seed: int, m: int, k: int) -> None:
    rng = np.random.default_rng(seed)
    side, edge = rng.uniform(0, 80, m), rng.uniform(0, 80, k)
    side[rng.random(m) < 0.2] = np.nan
    edge[rng.random(k) < 0.2] = np.nan
    got = _spread(side, edge, 3)
    if np.isfinite(side).sum() < 3 or np.isfinite(edge).sum() < 3:
        assert np.isnan(got).all()
    else:
        want = (np.nanmedian(edge), *np.nanpercentile(side, [10, 25, 75]))
        np.testing.assert_allclose(got, want)


def test_off_in_the_paper_preset() -> None:
    assert Params.preset("paper").refine.wall_max_offset_mm == 0.0
    assert P.wall_max_offset_mm > 0


def test_shapes_must_agree() -> None:
    labels, depth, _ = _box()
    with pytest.raises(ValueError, match="shape"):
        merge_walls(labels, depth[:-1], CAMERA, P)


def test_refine_joins_sides_only_with_depth_and_camera() -> None:
    labels, depth, _ = _box()
    assert refine(labels, P, depth_mm=depth).max() == 2
    assert refine(labels, P, depth_mm=depth, camera=CAMERA).max() == 1


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), n_labels=st.integers(1, 7), step=st.floats(0.0, 80.0))
def test_the_result_coarsens_the_input_partition(seed: int, n_labels: int, step: float) -> None:
    """Whatever the labels and depths: the background is kept, every input segment lies in one
    output segment, and labels are only ever replaced by smaller ones."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((H, W), np.int32)
    cuts = np.sort(rng.choice(np.arange(62, 178), n_labels - 1, replace=False))
    for j, (a, b) in enumerate(zip([60, *cuts], [*cuts, 180], strict=True)):
        labels[15:45, a:b] = j + 1
    labels[rng.random((H, W)) < 0.02] = 0
    depth = np.where(labels > 0, TOP_MM + step * rng.random((H, W)), BELT_MM)
    depth[rng.random((H, W)) < 0.05] = 0.0
    out = merge_walls(labels, depth, CAMERA, P)
    assert_coarsens(labels, out)
    height = np.where(depth > 0, BELT_MM - depth, np.nan)
    assert_coarsens(labels, merge_walls(labels, depth, CAMERA, P, height))


def test_pipeline_gives_a_brick_its_side_face() -> None:
    """End to end: a box right of the optical axis shows its left side, 6 px wide, which the
    depth edges cut off its top; with side faces on the box is one object, off it is two."""
    h, w = 120, 240
    k = Intrinsics(FX, FX, 20.0, 60.0, w, h)
    rng, rgb, model = flat_belt(k, 5)
    x_edge = (140 - k.cx) * 1.14 / k.fx  # the top's left edge at column 140
    u = np.arange(w, dtype=np.float64)
    top = (u >= 140) & (u < 200)
    side = (u >= k.cx + k.fx * x_edge / 1.2) & (u < 140)
    depth = np.full((h, w), 1.2, np.float32)
    depth[30:90, top] = 1.14
    depth[30:90, side] = k.fx * x_edge / (u[side] - k.cx)
    depth += rng.normal(0, 5e-4, depth.shape).astype(np.float32)
    frame = Frame(rgb, depth, k, 0)
    on = np.asarray(pipeline.run(frame, model, Params()).layers["labels"])
    off_params = Params().replace("refine.wall_max_offset_mm", 0.0)
    off = np.asarray(pipeline.run(frame, model, off_params).layers["labels"])
    box = (slice(30, 90), slice(130, 200))
    assert np.unique(on[box][on[box] > 0]).size == 1
    assert np.unique(off[box][off[box] > 0]).size == 2
    assert off[60, 137] != off[60, 170]  # the side is the segment the top lost


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    m=st.integers(1, 60),
    k=st.integers(1, 40),
    tol=st.floats(0.5, 20.0),
)
def test_the_far_count_is_exact(seed: int, m: int, k: int, tol: float) -> None:
    """The grid search counts the points farther than tol from every edge point exactly as
    the all-pairs distances do."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(-30, 30, (m, 2))
    edge = rng.uniform(-20, 20, (k, 2))
    dist = np.sqrt(((points[:, None, :] - edge[None, :, :]) ** 2).sum(-1)).min(1)
    assert _far_count(points, edge, tol) == int((dist > tol).sum())
