"""One surface: touching segments whose common boundary crosses no depth edge, no step and no
crease are joined; two objects (an edge, a step or a crease between them) are not."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from partition import assert_coarsens

from wastseg.params import Params, RefineParams
from wastseg.relabel import refine
from wastseg.surfaces import merge_surfaces

H, W = 60, 90
P = RefineParams()
FOCAL = 575.0
BELT_MM = 1200.0


def _halves(slope_mm_per_px: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A plank (rows 15-44, cols 10-79) cut in two labels at col 45; its depth falls by
    ``slope`` mm per column (a tilted plank), no edges."""
    labels = np.zeros((H, W), np.int32)
    labels[15:45, 10:45] = 1
    labels[15:45, 45:80] = 2
    cols = np.arange(W, dtype=np.float64)[None, :].repeat(H, 0)
    depth = np.where(labels > 0, 1150.0 - slope_mm_per_px * (cols - 10), BELT_MM)
    return labels, np.zeros((H, W), bool), depth


def test_two_halves_of_a_flat_plank_are_joined() -> None:
    labels, edges, depth = _halves()
    out = merge_surfaces(labels, edges, depth, FOCAL, P)
    assert np.array_equal(out, (labels > 0).astype(np.int32))


def test_two_halves_of_a_tilted_plank_are_joined() -> None:
    """2 mm per px at 1.15 m: a slope of ~45 deg, the same on both sides."""
    labels, edges, depth = _halves(slope_mm_per_px=2.0)
    out = merge_surfaces(labels, edges, depth, FOCAL, P)
    assert np.unique(out[labels > 0]).tolist() == [1]


def test_a_depth_edge_along_the_boundary_keeps_them_apart() -> None:
    labels, edges, depth = _halves()
    edges[15:45, 45] = True
    assert np.array_equal(merge_surfaces(labels, edges, depth, FOCAL, P), labels)


def test_an_edge_share_under_the_limit_still_joins() -> None:
    labels, edges, depth = _halves()
    edges[15:24, 45] = True  # 9 of 30 boundary rows: 0.3 <= 0.4
    assert np.unique(merge_surfaces(labels, edges, depth, FOCAL, P)[labels > 0]).size == 1


def test_edges_where_the_boundary_meets_the_outline_do_not_count() -> None:
    """A plank 8 px wide cut across: the outline's depth edges at the cut's two ends touch 4
    of its 8 pairs (0.5 > 0.4), but those are junction pairs; its inner pairs cross no edge."""
    labels = np.zeros((H, W), np.int32)
    labels[20:28, 10:45] = 1
    labels[20:28, 45:80] = 2
    depth = np.where(labels > 0, 1150.0, BELT_MM)
    edges = np.zeros((H, W), bool)
    edges[[20, 27], 45] = True  # dilated by one pixel: rows 20, 21, 26 and 27
    assert np.unique(merge_surfaces(labels, edges, depth, FOCAL, P)[labels > 0]).size == 1
    edges[23, 45] = True  # inside: 3 of the 4 inner pairs touch it, a real edge between them
    assert np.array_equal(merge_surfaces(labels, edges, depth, FOCAL, P), labels)


def test_a_step_keeps_them_apart() -> None:
    labels, edges, depth = _halves()
    depth[labels == 2] -= P.merge_max_step_mm + 3.0  # a second, higher object
    assert np.array_equal(merge_surfaces(labels, edges, depth, FOCAL, P), labels)
    depth[labels == 2] += 5.0  # now 3 mm: within the limit
    assert np.unique(merge_surfaces(labels, edges, depth, FOCAL, P)[labels > 0]).size == 1


def test_a_crease_keeps_them_apart() -> None:
    """A flat top and a steep face that meet without a step (a box's top and a box side the
    edge map missed): the planes meet at ~60 deg."""
    labels, edges, depth = _halves()
    cols = np.arange(W, dtype=np.float64)[None, :].repeat(H, 0)
    right = labels == 2
    depth[right] = 1150.0 + 3.5 * (cols[right] - 44.5)
    assert np.array_equal(merge_surfaces(labels, edges, depth, FOCAL, P), labels)
    wide = dataclasses.replace(P, merge_max_angle_deg=89.0, merge_max_step_mm=10.0)
    assert np.unique(merge_surfaces(labels, edges, depth, FOCAL, wide)[labels > 0]).size == 1


def test_a_plank_bent_by_25_deg_is_still_one_surface() -> None:
    """A plank that sags over what it rests on bends by 20-40 deg without a step; on the
    development pools every pair refused at 20 deg was one object's two pieces."""
    labels, edges, depth = _halves()
    cols = np.arange(W, dtype=np.float64)[None, :].repeat(H, 0)
    right = labels == 2
    per_px = np.tan(np.radians(25.0)) * 1150.0 / FOCAL  # 25 deg in metric units
    depth[right] = 1150.0 + per_px * (cols[right] - 44.5)
    assert P.merge_max_angle_deg == 30.0
    assert np.unique(merge_surfaces(labels, edges, depth, FOCAL, P)[labels > 0]).size == 1
    tight = dataclasses.replace(P, merge_max_angle_deg=20.0)
    assert np.array_equal(merge_surfaces(labels, edges, depth, FOCAL, tight), labels)


def test_a_short_boundary_or_no_depth_is_not_looked_at() -> None:
    labels, edges, depth = _halves()
    labels[15:45, 45:80] = 0
    labels[28:35, 45:80] = 2  # touches label 1 along 7 px only
    assert np.array_equal(merge_surfaces(labels, edges, depth, FOCAL, P), labels)
    labels, edges, depth = _halves()
    depth[:, 40:50] = 0.0  # no depth along the boundary
    assert np.array_equal(merge_surfaces(labels, edges, depth, FOCAL, P), labels)


def test_off_in_the_params_and_the_paper_preset() -> None:
    labels, edges, depth = _halves()
    off = dataclasses.replace(P, merge_surfaces=False)
    assert np.array_equal(merge_surfaces(labels, edges, depth, FOCAL, off), labels)
    assert Params.preset("paper").refine.merge_surfaces is False


def test_shapes_must_agree() -> None:
    labels, edges, depth = _halves()
    with pytest.raises(ValueError, match="must have one shape"):
        merge_surfaces(labels, edges, depth[:-1], FOCAL, P)


def test_refine_joins_only_with_edges_depth_and_focal_length() -> None:
    labels, edges, depth = _halves()
    assert refine(labels, P).max() == 2
    assert refine(labels, P, depth_mm=depth, edges=edges).max() == 2
    assert refine(labels, P, depth_mm=depth, edges=edges, focal_px=FOCAL).max() == 1


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), n_labels=st.integers(1, 6), step=st.floats(0.0, 30.0))
def test_the_result_coarsens_the_input_partition(seed: int, n_labels: int, step: float) -> None:
    """Whatever the labels, edges and depths: the background is kept, every input segment
    lies in one output segment, and labels are only ever replaced by smaller ones."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((H, W), np.int32)
    cuts = np.sort(rng.choice(np.arange(12, 78), n_labels - 1, replace=False))
    for j, (a, b) in enumerate(zip([10, *cuts], [*cuts, 80], strict=True)):
        labels[15:45, a:b] = j + 1
    labels[rng.random((H, W)) < 0.02] = 0
    edges = rng.random((H, W)) < 0.05
    depth = np.where(labels > 0, 1150.0 - step * (labels % 2), BELT_MM)
    out = merge_surfaces(labels, edges, depth, FOCAL, P)
    assert_coarsens(labels, out)
