"""Two visible parts of an object that another lies across become one object; look-alikes
don't. ``join_occluded`` is the collinear rule for planks, ``join_hidden`` the shape-free one
(the pieces' convex hull) for any convex object."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from flat_belt import flat_belt
from hypothesis import given, settings
from hypothesis import strategies as st
from partition import assert_coarsens

from wastseg import pipeline
from wastseg.labels import label_stats
from wastseg.occlusion import PLANE_INSET_PX, _boxes, _scan, join_hidden, join_occluded
from wastseg.params import Params, RefineParams
from wastseg.types import Frame, Intrinsics

H, W = 100, 200
FX = 575.0
BELT_MM = 1200.0
P = RefineParams()


def _scene(brick_mm: float = 1100.0, tilt_mm_per_px: float = 0.0):
    """A plank (rows 40-59, x 10-189, 25 mm thick) under a brick (x 80-119, rows 20-79)."""
    depth = np.full((H, W), BELT_MM)
    labels = np.zeros((H, W), np.int32)
    x = np.arange(W, dtype=float)
    plank_z = BELT_MM - 25.0 - tilt_mm_per_px * (x - 10)
    depth[40:60, 10:190] = plank_z[10:190]
    labels[40:60, 10:80] = 1
    labels[40:60, 120:190] = 3
    depth[20:80, 80:120] = brick_mm
    labels[20:80, 80:120] = 2
    return labels, depth


def test_the_two_halves_of_a_plank_under_a_brick_are_joined() -> None:
    labels, depth = _scene()
    out = join_occluded(labels, depth, P)
    assert out[50, 20] == out[50, 180] and out[50, 100] != out[50, 20]
    assert len(np.unique(out)) == 3  # background, plank, brick


def test_a_tilted_plank_is_joined_too() -> None:
    labels, depth = _scene(tilt_mm_per_px=0.4)  # 72 mm lower at one end than the other
    out = join_occluded(labels, depth, P)
    assert out[50, 20] == out[50, 180]


def test_no_join_when_the_object_between_is_below_the_parts() -> None:
    """Two pieces beside a lower object are two objects, not one occluded one."""
    labels, depth = _scene(brick_mm=BELT_MM - 10.0)  # 10 mm high: below the plank's top
    assert np.array_equal(join_occluded(labels, depth, P), labels)


def test_no_join_across_belt_or_off_axis_or_of_other_widths() -> None:
    labels, depth = _scene()
    gap = labels.copy()
    gap[20:80, 80:120] = 0  # nothing in between: belt
    assert np.array_equal(join_occluded(gap, depth, P), gap)
    shifted = labels.copy()
    shifted[40:60, 120:190] = 0
    shifted[62:82, 120:190] = 3  # parallel but beside, not in line
    assert np.array_equal(join_occluded(shifted, depth, P), shifted)
    narrow = labels.copy()
    narrow[40:52, 120:190] = 0  # the right part is 8 px wide, the left 20
    assert np.array_equal(join_occluded(narrow, depth, P), narrow)


def test_parts_at_different_heights_are_not_joined() -> None:
    labels, depth = _scene()
    depth[40:60, 120:190] -= 60.0  # the right part lies 6 cm higher: another object
    assert np.array_equal(join_occluded(labels, depth, P), labels)


def test_small_parts_and_switch() -> None:
    labels, depth = _scene()
    big = dataclasses.replace(P, join_min_px=2000)
    assert np.array_equal(join_occluded(labels, depth, big), labels)


def test_depth_of_another_shape_is_an_error() -> None:
    with pytest.raises(ValueError, match="`depth_mm`.*shape"):
        join_occluded(np.zeros((4, 4), np.int32), np.zeros((4, 5)), P)


def test_refine_joins_only_with_depth_and_when_switched_on() -> None:
    from wastseg.relabel import refine

    labels, depth = _scene()
    assert refine(labels, P, depth_mm=depth).max() == 2
    assert refine(labels, P).max() == 3
    neither = dataclasses.replace(P, join_occluded=False, hidden_max_gap_ratio=0.0)
    assert refine(labels, neither, depth_mm=depth).max() == 3
    hidden_only = dataclasses.replace(P, join_occluded=False)
    assert refine(labels, hidden_only, depth_mm=depth).max() == 3  # needs the focal length
    assert refine(labels, hidden_only, depth_mm=depth, focal_px=FX).max() == 2


# -- join_hidden ----------------------------------------------------------------------------


def _brick_under_stone(stone_mm: float = 1100.0, tilt=(0.0, 0.0)):
    """A brick (rows 30-69, x 40-119, 50 mm high) whose middle (x 65-94) a stone covers
    (rows 20-79): the two visible ends are 25 x 40 px, wider across the brick than along it,
    so the collinear rule cannot take their axis for the brick's."""
    depth = np.full((H, W), BELT_MM)
    labels = np.zeros((H, W), np.int32)
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    brick = BELT_MM - 50.0 - tilt[0] * (xx - 40) - tilt[1] * (yy - 30)
    depth[30:70, 40:120] = brick[30:70, 40:120]
    labels[30:70, 40:65] = 1
    labels[30:70, 95:120] = 3
    depth[20:80, 65:95] = stone_mm
    labels[20:80, 65:95] = 2
    return labels, depth


def test_the_two_ends_of_a_brick_under_a_stone_are_joined() -> None:
    labels, depth = _brick_under_stone()
    assert np.array_equal(join_occluded(labels, depth, P), labels)  # not collinear parts
    out = join_hidden(labels, depth, FX, P)
    assert out[50, 50] == out[50, 110] and out[50, 80] != out[50, 50]
    assert len(np.unique(out)) == 3


def test_a_tilted_brick_is_joined_too() -> None:
    labels, depth = _brick_under_stone(tilt=(0.3, 0.4))  # 24 mm along it, 16 mm across it
    out = join_hidden(labels, depth, FX, P)
    assert out[50, 50] == out[50, 110]


def test_a_dropout_strip_across_a_plank_is_a_hidden_middle() -> None:
    labels, depth = _brick_under_stone()
    labels[20:80, 65:95] = 0
    depth[20:80, 65:95] = 0.0  # no depth at all between the ends: the sensor lost it
    out = join_hidden(labels, depth, FX, P)
    assert out[50, 50] == out[50, 110]


def test_pieces_without_any_depth_are_left_alone_without_a_warning() -> None:
    labels, depth = _brick_under_stone()
    depth[labels == 1] = 0.0  # one end's whole depth lost, and the other's, too
    depth[labels == 3] = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a division by a zero depth used to warn here
        out = join_hidden(labels, depth, FX, P)
    assert np.array_equal(out, labels)


def test_hidden_look_alikes_are_not_joined() -> None:
    labels, depth = _brick_under_stone()
    belt = labels.copy()
    belt[20:80, 65:95] = 0
    belt_depth = depth.copy()
    belt_depth[20:80, 65:95] = BELT_MM  # belt between the ends: two bricks
    assert np.array_equal(join_hidden(belt, belt_depth, FX, P), belt)
    low = _brick_under_stone(stone_mm=BELT_MM - 20.0)  # the middle object is below the tops
    assert np.array_equal(join_hidden(*low, FX, P), low[0])
    step = depth.copy()
    step[30:70, 95:120] -= 40.0  # the right end 4 cm higher: another object
    assert np.array_equal(join_hidden(labels, step, FX, P), labels)
    small_step = depth.copy()
    small_step[30:70, 95:120] -= 10.0  # 1 cm: one tilted plane would fit both within 3 mm,
    assert np.array_equal(join_hidden(labels, small_step, FX, P), labels)  # but each is level
    touching = labels.copy()
    touching[30:70, 65:95] = 0
    touching[30:70, 65:80] = 1  # the left piece reaches the right one under the stone:
    touching[30:70, 80:95] = 3  # a 40 px boundary is the one-surface joins' to decide
    assert np.array_equal(join_hidden(touching, depth, FX, P), touching)


def test_ends_meeting_in_a_corner_beside_the_occluder_are_joined() -> None:
    """A short contact (a few pixel pairs, a corner the stone does not cover) is no reason
    to keep the two ends apart; a long one is."""
    labels, depth = _brick_under_stone()
    corner = labels.copy()
    corner[68:70, 65:80], corner[68:70, 80:95] = 1, 3  # the stone leaves a 2 px strip free
    depth[68:70, 65:95] = BELT_MM - 50.0
    corner[70:80, 65:95] = 2
    out = join_hidden(corner, depth, FX, P)
    assert out[50, 50] == out[50, 110]


def test_a_bent_plank_under_a_brick_is_joined() -> None:
    """The hull's straight edge spans a plank bowed by 5 px: a crescent of belt up to 5 px
    wide along its outline is inside the hull, about 10 % of the gap. It is the outline's
    shape, not belt seen in the hidden middle: a strip narrower than the shave's square."""
    labels, depth = _scene()
    for x in range(10, 190):
        cut = int(np.rint(5 * np.sin(np.pi * (x - 10) / 180)))
        if cut and labels[59, x] in (1, 3):
            labels[60 - cut : 60, x], depth[60 - cut : 60, x] = 0, BELT_MM
    out = join_hidden(labels, depth, FX, P)
    assert out[50, 20] == out[50, 180] != out[50, 100]
    # a belt gap as wide as the crescent but across the plank still keeps two planks apart
    gap = labels.copy()
    gap[40:60, 120:126], depth[40:60, 120:126] = 0, BELT_MM
    assert np.array_equal(join_hidden(gap, depth, FX, P), gap)


def test_an_end_face_does_not_tilt_a_short_pieces_plane() -> None:
    """A 20 px stub of the plank beyond the brick with its end face (4 px ramping 25 mm down
    to the belt, seen in perspective) in its segment: fitted to all its pixels the stub's plane
    tilts more than MAX_TILT_DEG; fitted to its inner pixels it is the plank's."""
    labels, depth = _scene()
    labels[40:60, 140:], depth[40:60, 140:] = 0, BELT_MM
    labels[40:60, 140:144] = 3
    depth[40:60, 140:144] = BELT_MM - 25.0 + np.arange(1, 5) * 5.0
    out = join_hidden(labels, depth, FX, P)
    assert out[50, 20] == out[50, 130] != out[50, 100]


def test_a_hidden_middle_larger_than_the_ends_is_not_joined() -> None:
    """Two stubs 5 px long either side of a 70 px occluder: the hidden part would be 3.5 times
    what shows, more than ``hidden_max_gap_ratio`` (0.6) allows."""
    depth = np.full((H, W), BELT_MM)
    labels = np.zeros((H, W), np.int32)
    depth[30:70, 40:120] = BELT_MM - 50.0
    labels[30:70, 40:50], labels[30:70, 110:120] = 1, 3
    depth[20:80, 50:110], labels[20:80, 50:110] = 1100.0, 2
    assert np.array_equal(
        join_hidden(labels, depth, FX, dataclasses.replace(P, hidden_min_px=50)), labels
    )
    loose = dataclasses.replace(P, hidden_min_px=50, hidden_max_gap_ratio=5.0)
    assert (
        join_hidden(labels, depth, FX, loose)[50, 45]
        == join_hidden(labels, depth, FX, loose)[50, 115]
    )


def test_hidden_joins_switch_and_sizes() -> None:
    labels, depth = _brick_under_stone()
    assert np.array_equal(
        join_hidden(labels, depth, FX, dataclasses.replace(P, hidden_max_gap_ratio=0.0)), labels
    )
    assert np.array_equal(
        join_hidden(labels, depth, FX, dataclasses.replace(P, hidden_min_px=1001)), labels
    )
    with pytest.raises(ValueError, match="`depth_mm`.*shape"):
        join_hidden(labels, depth[:, :-1], FX, P)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**16), n_labels=st.integers(1, 8), spread=st.floats(0.0, 80.0))
def test_hidden_joins_coarsen_the_partition(seed: int, n_labels: int, spread: float) -> None:
    """Whatever the segments and depths: the background is kept, every input segment lies in
    one output segment, and labels are only ever replaced by smaller ones."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((H, W), np.int32)
    for j in range(1, n_labels + 1):
        y, x = rng.integers(0, H - 20), rng.integers(0, W - 30)
        labels[y : y + rng.integers(10, 20), x : x + rng.integers(10, 30)] = j
    depth = np.where(labels > 0, 1150.0 - spread * rng.random(labels.shape), BELT_MM)
    depth[rng.random(labels.shape) < 0.05] = 0.0
    out = join_hidden(labels, depth, FX, dataclasses.replace(P, hidden_min_px=50))
    assert_coarsens(labels, out)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**16), n_labels=st.integers(1, 8), h=st.integers(1, 40))
def test_the_scan_gives_the_boxes_and_counts_of_label_stats(seed, n_labels, h) -> None:
    """join_hidden takes boxes and pixel counts from its own pass (with the contacts, rows
    and plane sums) instead of a second one: they are label_stats' for every label."""
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, n_labels + 1, (h, 37)).astype(np.int32)
    labels[rng.random(labels.shape) < 0.5] = 0
    n = int(labels.max()) + 1
    depth = rng.uniform(900.0, 1300.0, labels.shape)
    depth[rng.random(labels.shape) < 0.2] = 0.0
    _, lo, hi, normal, inner, count = _scan(labels, depth, n, PLANE_INSET_PX)
    boxes, moments = label_stats(labels)
    assert np.array_equal(_boxes(lo, hi)[1:], boxes[1:n])
    assert np.array_equal(count[1:], moments[1:n, 0])
    # the plane sums, over all pixels with depth and over the inner ones
    r = PLANE_INSET_PX
    pad = np.pad(labels, r, constant_values=-1)
    same = np.ones(labels.shape, bool)
    for dy, dx in ((-r, 0), (r, 0), (0, -r), (0, r)):
        same &= pad[r + dy : r + dy + labels.shape[0], r + dx : r + dx + labels.shape[1]] == labels
    ys, xs = np.mgrid[0 : labels.shape[0], 0 : labels.shape[1]].astype(float)
    terms = np.stack(
        [np.ones_like(xs), xs, ys, depth, xs * xs, xs * ys, ys * ys, xs * depth, ys * depth]
    )
    for sums, where in ((normal, depth > 0), (inner, (depth > 0) & same)):
        for a in range(1, n):
            m = where & (labels == a)
            assert np.allclose(sums[a], terms[:, m].sum(axis=1))


def test_pipeline_joins_the_ends_of_a_brick_under_a_stone() -> None:
    """End to end on a rendered frame: a brick 50 mm high with a 100 mm stone across its
    middle is one object with hidden joins, two without."""
    h, w = 120, 200
    k = Intrinsics(575.0, 575.0, 100.0, 60.0, w, h)
    rng, rgb, model = flat_belt(k, 3)
    depth = np.full((h, w), 1.2, np.float32)
    depth[40:80, 50:150] = 1.15
    yy, xx = np.mgrid[0:h, 0:w]
    stone = (xx - 100) ** 2 / 20.0**2 + (yy - 60) ** 2 / 32.0**2 <= 1.0
    depth[stone] = 1.10
    depth += rng.normal(0, 5e-4, depth.shape).astype(np.float32)
    frame = Frame(rgb, depth, k, 0)
    on = np.asarray(pipeline.run(frame, model, Params()).layers["labels"])
    off_params = Params().replace("refine.hidden_max_gap_ratio", 0.0)
    off = np.asarray(pipeline.run(frame, model, off_params).layers["labels"])
    assert on[60, 60] == on[60, 140] != on[60, 100]
    assert off[60, 60] != off[60, 140]
