"""A depth-less patch that bites into a blob's outline joins the blob; belt without depth beside
a blob (a strip along it, its projector shadow) does not."""

from __future__ import annotations

import cv2
import numpy as np
from flat_belt import BELT_M, flat_belt
from hypothesis import given, settings
from hypothesis import strategies as st

from wastseg.background import foreground
from wastseg.background._notches import MIN_PX, REACH_PX, fill_notches
from wastseg.params import BackgroundParams
from wastseg.types import Frame, Intrinsics

H, W = 60, 80
K8 = np.ones((3, 3), np.uint8)


def _brick(patch=(slice(28, 40), slice(25, 40))):
    """A 50 mm brick (rows 10-39, x 15-59) on the belt at 1.2 m whose patch reaching its lower
    edge has no depth: heights (NaN = none), labels, depth (m) and the patch."""
    height = np.zeros((H, W), np.float32)
    brick = np.zeros((H, W), bool)
    brick[10:40, 15:60] = True
    height[brick] = 50.0
    dark = np.zeros((H, W), bool)
    dark[patch] = True
    height[dark] = np.nan
    depth = np.where(np.isnan(height), 0.0, BELT_M - np.nan_to_num(height) / 1000.0)
    labels = (brick & ~dark).astype(np.int32)
    return height, labels, depth.astype(np.float32), dark


def _fill(height, labels, depth, fb=0.0, side="none", share=0.5, max_px=1500, belt=None):
    level = np.zeros(labels.shape) if belt is None else belt  # NaN: the belt never seen
    return fill_notches(labels, height, level, depth, fb, side, share, max_px)


def test_a_dark_patch_on_a_bricks_edge_joins_the_brick() -> None:
    height, labels, depth, dark = _brick()
    # outline: 41 px of brick (top row and both sides) against 17 px of belt (below)
    out = _fill(height, labels, depth, fb=570.0 * 0.075, side="right")
    assert (out == 1).sum() == 30 * 45 and out[dark].min() == 1
    assert np.array_equal(out[labels > 0], labels[labels > 0])
    off = foreground(*_scene(), BackgroundParams(notch_fill=False))
    on = foreground(*_scene(), BackgroundParams())
    assert on.n_local == off.n_local == 1
    assert on.mask[dark].all() and not off.mask[dark].all()
    assert (on.mask & ~off.mask).sum() >= 0.5 * dark.sum()


def _scene():
    """The brick of :func:`_brick` in a frame, with the flat belt's model."""
    k = Intrinsics(570.0, 570.0, (W - 1) / 2, (H - 1) / 2, W, H)
    rng, rgb, model = flat_belt(k, seed=5)
    height, _, _, dark = _brick()
    depth = (BELT_M - np.nan_to_num(height) / 1000.0 + rng.normal(0, 3e-4, (H, W))).astype(
        np.float32
    )
    depth[dark] = 0.0
    return Frame(rgb, depth, k, 0, "brick"), model


def test_a_strip_along_a_blob_and_small_or_shallow_bites_stay_belt() -> None:
    # a 2 px strip beside the brick: half its outline is belt, and it is thin
    height, labels, depth, _ = _brick(patch=(slice(0, 0), slice(0, 0)))
    height[10:40, 13:15] = np.nan
    assert np.array_equal(_fill(height, labels, depth), labels)
    # a bite of fewer than MIN_PX pixels is left to the rim fill
    height, labels, depth, _ = _brick(patch=(slice(35, 40), slice(25, 30)))
    assert 25 < MIN_PX and np.array_equal(_fill(height, labels, depth), labels)
    # a shallow bite whose outline is mostly belt: two rows into the brick, 15 px wide
    height, labels, depth, _ = _brick(patch=(slice(38, 46), slice(25, 40)))
    assert np.array_equal(_fill(height, labels, depth), labels)
    # ... and the same bite passes when the share asked for is low enough
    assert (_fill(height, labels, depth, share=0.2) == 1).sum() > (labels == 1).sum()


def _shadowed_u(mirror: bool = False):
    """Kinect geometry: a box 0.55 m from the camera on a table 0.78 m away, between two low
    arms of the same object; the projector (7.5 cm to the right) leaves a 21 px shadow to the
    box's left, outlined by the box and the arms (87 px) more than by the table (41 px)."""
    fb = 525.0 * 0.075
    depth = np.full((H, W), 0.78, np.float32)
    labels = np.zeros((H, W), np.int32)
    labels[10:51, 40:61] = 1
    depth[10:51, 40:61] = 0.55
    for rows in (slice(5, 10), slice(51, 56)):
        labels[rows, 15:61] = 1
        depth[rows, 15:61] = 0.74
    width = fb * (1 / 0.55 - 1 / 0.78)
    depth[10:51, 19:40] = 0.0  # the shadow: 21 columns
    height = np.where(depth > 0, (0.78 - depth) * 1000.0, np.nan).astype(np.float32)
    if mirror:
        depth, labels, height = (np.ascontiguousarray(a[:, ::-1]) for a in (depth, labels, height))
    return height, labels, depth, fb, width


def test_a_wide_projector_shadow_stays_belt() -> None:
    height, labels, depth, fb, width = _shadowed_u()
    assert 21.0 < width < 21.2
    assert np.array_equal(_fill(height, labels, depth, fb, "right"), labels)
    # without the shadow model the outline alone would give it to the box
    assert (_fill(height, labels, depth, fb, "none") == 1).sum() == (labels == 1).sum() + 41 * 21
    assert (_fill(height, labels, depth, 0.0, "right") == 1).sum() > (labels == 1).sum()
    # a projector on the left casts the mirrored shadow; on the right it could not cast it
    m = _shadowed_u(mirror=True)
    assert np.array_equal(_fill(m[0], m[1], m[2], fb, "left"), m[1])
    assert (_fill(m[0], m[1], m[2], fb, "right") == 1).sum() > (m[1] == 1).sum()


def test_regions_touching_two_blobs_too_large_unseen_or_far_are_left_alone() -> None:
    height, labels, depth, dark = _brick()
    two = labels.copy()
    two[40:44, 20:45] = 2  # a second blob under the patch
    assert np.array_equal(_fill(height, two, depth), two)
    assert np.array_equal(_fill(height, labels, depth, max_px=100), labels)
    unseen = np.zeros((H, W))
    unseen[39, 30] = np.nan  # one pixel the belt model never measured
    assert np.array_equal(_fill(height, labels, depth, belt=unseen), labels)
    # a patch that runs on into a depth-less channel on the belt: taken with a share low
    # enough while the channel ends within REACH_PX of the brick's box, not beyond
    for rows, taken in ((REACH_PX - 2, True), (REACH_PX + 2, False)):
        far = np.zeros((H + REACH_PX, W), np.float32)
        far[:H] = height
        far[39 : 40 + rows, 25:40] = np.nan
        lab = np.zeros(far.shape, np.int32)
        lab[:H] = labels
        out = _fill(far, lab, np.nan_to_num(far), share=0.05)
        assert (out == 1).sum() == (lab == 1).sum() + taken * 15 * (rows + 12)


@st.composite
def scenes(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    labels = np.zeros((H, W), np.int32)
    for i in range(1, draw(st.integers(1, 4)) + 1):
        r, c = rng.integers(0, H - 8), rng.integers(0, W - 8)
        labels[r : r + rng.integers(8, 30), c : c + rng.integers(8, 40)] = i
    height = np.where(labels > 0, rng.uniform(20, 80), 0.0).astype(np.float32)
    for _ in range(draw(st.integers(1, 6))):
        r, c = rng.integers(0, H - 4), rng.integers(0, W - 4)
        height[r : r + rng.integers(3, 20), c : c + rng.integers(3, 20)] = np.nan
    labels[np.isnan(height)] = 0
    n, comp = cv2.connectedComponents((labels > 0).view(np.uint8), connectivity=8)
    labels = comp.astype(np.int32)  # blobs are the connected components, as local masks are
    depth = np.where(np.isnan(height), 0.0, BELT_M - np.nan_to_num(height) / 1000.0)
    return height, labels, depth.astype(np.float32)


@settings(max_examples=60, deadline=None)
@given(scenes(), st.sampled_from(["right", "left", "none"]), st.sampled_from([0.3, 0.5, 0.8]))
def test_notches_only_add_depthless_pixels_to_one_blob_each(scene, side, share) -> None:
    height, labels, depth = scene
    out = _fill(height, labels, depth, 42.75, side, share)
    # a box known to hold the blobs (as the foreground's crop does) changes nothing
    ys, xs = np.nonzero(labels)
    if ys.size:
        within = (ys.min() // 2, (ys.max() + 1 + H) // 2, xs.min() // 2, (xs.max() + 1 + W) // 2)
        hinted = fill_notches(
            labels, height, np.zeros((H, W)), depth, 42.75, side, share, 1500, within
        )
        assert np.array_equal(hinted, out)
    assert np.array_equal(out[labels > 0], labels[labels > 0])
    added = out != labels
    assert np.isnan(height[added]).all() and (labels[added] == 0).all()
    for b in range(1, int(labels.max()) + 1):
        mine = (out == b).view(np.uint8)
        assert cv2.connectedComponents(mine, connectivity=8)[0] == 2  # still one piece
        others = ((out > 0) & (out != b)).view(np.uint8)
        assert not (cv2.dilate(others, K8).view(bool) & added & (out == b)).any()
