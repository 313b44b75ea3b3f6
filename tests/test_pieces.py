"""Edge pieces: a small piece that depth edges cut off a segment's rim, or at another height,
becomes an object of its own; a face cut off inside the segment at its height does not."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from flat_belt import flat_belt
from hypothesis import given, settings
from hypothesis import strategies as st

from wastseg import pipeline
from wastseg.params import Params, RefineParams
from wastseg.pieces import split_edge_pieces
from wastseg.relabel import refine
from wastseg.types import Frame, Intrinsics

H, W = 60, 80
P = RefineParams()
BELT_MM = 1200.0
STONE = (slice(55, 63), slice(120, 124))  # 32 px: below every other stage's piece sizes


def _plank() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One segment (a plank, rows 15-44, cols 10-69), no edges, flat depth 1150 mm."""
    labels = np.zeros((H, W), np.int32)
    labels[15:45, 10:70] = 1
    edges = np.zeros((H, W), bool)
    depth = np.full((H, W), BELT_MM, np.float32)
    depth[labels > 0] = 1150.0
    return labels, edges, depth


def _ring(y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
    """The one-pixel outline of the box [y0, y1) x [x0, x1)."""
    m = np.zeros((H, W), bool)
    m[y0:y1, x0:x1] = True
    m[y0 + 1 : y1 - 1, x0 + 1 : x1 - 1] = False
    return m


def test_a_stone_on_the_rim_cut_off_by_an_edge_gets_its_own_label() -> None:
    """The visible part of a stone beside the plank (cols 62-69) was relabeled into it."""
    labels, edges, depth = _plank()
    edges[15:45, 61] = True  # the junction the depth edges found
    out = split_edge_pieces(labels, edges, depth, P)
    assert set(np.unique(out)) == {0, 1, 2}
    assert (out[15:45, 62:70] == 2).all()
    assert (out[15:45, 10:61] == 1).all()
    assert (out[edges] == 1).all()  # edge pixels keep their label
    assert np.array_equal(out > 0, labels > 0)


def test_a_face_cut_off_inside_the_segment_at_its_height_stays() -> None:
    """A crease outlines a face inside the plank: same depth, not on the rim."""
    labels, edges, depth = _plank()
    edges |= _ring(22, 36, 30, 46)
    assert np.array_equal(split_edge_pieces(labels, edges, depth, P), labels)


def test_a_piece_inside_the_segment_at_another_height_gets_its_own_label() -> None:
    """A stone lying on the plank, 30 mm above it, outlined by edges."""
    labels, edges, depth = _plank()
    edges |= _ring(22, 36, 30, 46)
    depth[23:35, 31:45] -= 30.0
    out = split_edge_pieces(labels, edges, depth, P)
    assert (out[23:35, 31:45] == 2).all()
    assert (out[16:21, 12:68] == 1).all()


def test_the_height_threshold_is_honoured() -> None:
    labels, edges, depth = _plank()
    edges |= _ring(22, 36, 30, 46)
    depth[23:35, 31:45] -= P.edge_piece_step_mm - 1.0  # a little under the threshold
    assert np.array_equal(split_edge_pieces(labels, edges, depth, P), labels)
    off = dataclasses.replace(P, edge_piece_step_mm=0.0)
    depth[23:35, 31:45] -= 50.0
    assert np.array_equal(split_edge_pieces(labels, edges, depth, off), labels)


@pytest.mark.parametrize(
    ("cols", "changes"),
    [(slice(68, 70), False), (slice(62, 70), True), (slice(40, 70), False)],
    ids=["under the minimum", "in range", "at the maximum or above"],
)
def test_piece_size_limits(cols: slice, changes: bool) -> None:
    """min 10 <= piece < max: a 60-px rim piece is cut; 2 cols (60 px) with min 61 are not;
    the bigger side of the cut is the segment's main piece, so a 'piece' that large keeps."""
    labels, edges, depth = _plank()
    edges[15:45, cols.start - 1] = True
    p = dataclasses.replace(P, edge_piece_min_px=61) if cols.start == 68 else P
    if cols.start == 40:
        p = dataclasses.replace(P, edge_piece_max_px=30 * 29)  # the piece (30 x 29) is too big
    out = split_edge_pieces(labels, edges, depth, p)
    assert (not np.array_equal(out, labels)) == changes


def test_off_by_default_in_the_paper_preset_and_with_max_zero() -> None:
    labels, edges, depth = _plank()
    edges[15:45, 61] = True
    off = dataclasses.replace(P, edge_piece_max_px=0)
    assert np.array_equal(split_edge_pieces(labels, edges, depth, off), labels)
    assert Params().preset("paper").refine.edge_piece_max_px == 0


def test_shapes_must_agree() -> None:
    labels, edges, depth = _plank()
    with pytest.raises(ValueError, match="must have one shape"):
        split_edge_pieces(labels, edges[:, :-1], depth, P)


def test_refine_applies_edge_pieces_only_with_edges_and_depth() -> None:
    labels, edges, depth = _plank()
    edges[15:45, 61] = True
    assert refine(labels, P).max() == 1
    assert refine(labels, P, depth_mm=depth, edges=edges).max() == 2


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n_cuts=st.integers(0, 6),
    step=st.floats(0.0, 60.0),
)
def test_the_result_refines_the_input_partition(seed: int, n_cuts: int, step: float) -> None:
    """Whatever the edges and depths: the foreground and the edge pixels' labels are kept and
    every output segment lies inside one input segment."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((H, W), np.int32)
    labels[10:50, 5:40] = 1
    labels[10:50, 40:75] = 2
    labels[rng.random((H, W)) < 0.03] = 0
    edges = np.zeros((H, W), bool)
    for _ in range(n_cuts):
        if rng.random() < 0.5:
            edges[:, rng.integers(0, W)] = True
        else:
            edges[rng.integers(0, H), :] = True
    depth = np.where(labels > 0, 1150.0 - step * (rng.random((H, W)) < 0.5), BELT_MM)
    depth = depth.astype(np.float32)
    out = split_edge_pieces(labels, edges, depth, P)
    assert np.array_equal(out > 0, labels > 0)
    assert np.array_equal(out[edges], labels[edges])
    for j in np.unique(out[out > 0]):
        assert np.unique(labels[out == j]).size == 1


def test_pipeline_gives_a_stone_beside_a_plank_its_own_object() -> None:
    """End to end on a small frame: the visible strip of a stone, lower than the plank it
    touches, comes out as its own object; without edge pieces it is part of the plank."""
    h, w = 120, 160
    k = Intrinsics.default_for(w, h)
    rng, rgb, model = flat_belt(k, 5)
    depth = np.full((h, w), 1.2, np.float32)
    depth[30:90, 20:120] = 1.14  # a plank, 60 mm high
    depth[STONE] = 1.17  # the stone's visible strip, 30 mm high
    depth += rng.normal(0, 5e-4, depth.shape).astype(np.float32)
    frame = Frame(rgb, depth, k, 0)
    on = np.asarray(pipeline.run(frame, model, Params()).layers["labels"])
    no_pieces = Params().replace("refine.edge_piece_max_px", 0)
    off = np.asarray(pipeline.run(frame, model, no_pieces).layers["labels"])
    stone_on = np.bincount(on[STONE][on[STONE] > 0]).argmax()
    stone_off = np.bincount(off[STONE][off[STONE] > 0]).argmax()
    assert on[60, 70] > 0 and stone_on != on[60, 70]
    assert stone_off == off[60, 70]  # the relabeling alone hands the strip to the plank
