"""Two visible parts of a plank that a brick lies across become one object; look-alikes don't."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wastseg.occlusion import join_occluded
from wastseg.params import RefineParams

H, W = 100, 200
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
    assert refine(labels, dataclasses.replace(P, join_occluded=False), depth_mm=depth).max() == 3
