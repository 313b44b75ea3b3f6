"""Depth dropouts on a blob's edge are given to the blob by colour, shadows are not."""

from __future__ import annotations

import cv2
import numpy as np

from wastseg.background._dropouts import fill_dropouts

H, W = 80, 100
BELT = (150, 140, 125)
STONE = (95, 95, 100)
KW = dict(radius_px=16, max_px=1500, min_contrast=5.0)


def _stone(colour=STONE):
    """A disc (r = 15) on the belt whose lower half has no depth; the blob is the upper half."""
    rng = np.random.default_rng(3)
    rgb = np.empty((H, W, 3), np.float64)
    rgb[:] = BELT
    disc = np.zeros((H, W), np.uint8)
    cv2.circle(disc, (50, 40), 15, 1, -1)
    disc = disc.view(bool)
    rgb[disc] = colour
    rgb = np.clip(rgb + rng.normal(0, 4, rgb.shape), 0, 255).astype(np.uint8)
    known = np.ones((H, W), bool)
    known[42:58, 30:70] = False  # the dropout: lower half of the stone and some belt below
    labels = np.where(disc & known, 1, 0).astype(np.int32)
    return rgb, known, labels, disc


def test_a_dropout_over_the_lower_half_of_a_stone_goes_to_the_stone() -> None:
    rgb, known, labels, disc = _stone()
    out = fill_dropouts(labels, known, rgb, **KW)
    got = out == 1
    assert (got & disc).sum() >= 0.95 * disc.sum()  # was ~55 % before
    ring = cv2.dilate(disc.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    assert not (got & ~ring).any()  # nothing of the belt beyond a pixel of the outline
    assert np.array_equal(out[known], labels[known])  # depth-backed pixels untouched


def test_same_colour_decides_nothing() -> None:
    rgb, known, labels, _ = _stone(colour=BELT)
    assert np.array_equal(fill_dropouts(labels, known, rgb, **KW), labels)


def test_a_projector_shadow_on_the_belt_stays_belt() -> None:
    rgb, _, _, disc = _stone()
    known = np.ones((H, W), bool)
    known[25:56, 28:35] = False  # shadow strip left of the stone, on the belt only
    known[disc] = True
    labels = disc.astype(np.int32)
    out = fill_dropouts(labels, known, rgb, **KW)
    assert np.array_equal(out, labels)


def test_regions_touching_two_blobs_or_too_large_are_left_alone() -> None:
    rgb, known, labels, _ = _stone()
    two = labels.copy()
    two[58:62, 30:70] = 2  # a second blob under the dropout
    assert np.array_equal(fill_dropouts(two, known, rgb, **KW), two)
    small = dict(KW, max_px=100)
    assert np.array_equal(fill_dropouts(labels, known, rgb, **small), labels)


def test_blobs_are_renumbered_in_raster_order() -> None:
    rgb, known, labels, _ = _stone()
    lab = labels * 2  # the stone is blob 2 ...
    lab[5:8, 5:8] = 1  # ... after blob 1 up here; both keep their raster order
    out = fill_dropouts(lab, known, rgb, **KW)
    assert set(np.unique(out)) == {0, 1, 2} and out[6, 6] == 1 and out[40, 50] == 2
