"""Work restricted to crops gives the answers of the same work on the whole frame."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wastseg.background import fit_gmm, foreground
from wastseg.background._foreground import _gmm_levels, _hysteresis, _segment_crop
from wastseg.edges import depth_edges, inner_edges
from wastseg.labels import nonzero_box
from wastseg.params import BackgroundParams, EdgeParams, SlicParams
from wastseg.superpixels import superpixels
from wastseg.types import MM_PER_M, Frame, Intrinsics

H, W = 120, 160
K = Intrinsics(570.3, 570.3, (W - 1) / 2, (H - 1) / 2, W, H)
BELT_M = 1.2


def _frame(depth: np.ndarray, i: int) -> Frame:
    return Frame(np.zeros((H, W, 3), np.uint8), depth.astype(np.float32), K, i, f"crop-{i}")


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    belt = [BELT_M + rng.normal(0, 0.3 / MM_PER_M, (H, W)) for _ in range(20)]
    return fit_gmm([_frame(d, i) for i, d in enumerate(belt)], BackgroundParams())


def _scene(y: int, x: int) -> np.ndarray:
    """Three boxes with rim dropouts, a projector shadow, a depth-less hole and a 1-px belt
    gap, the group's top-left corner at (y, x): odd and even offsets, near and far from the
    border."""
    rng = np.random.default_rng(y * 1000 + x)
    depth = BELT_M + rng.normal(0, 0.3 / MM_PER_M, (H, W))
    depth[y : y + 20, x : x + 18] = 1.04  # casts a 5.5 px shadow: 4 px of it lie
    depth[y : y + 20, max(x - 4, 0) : x] = 0  # beyond the shadow search of a 3 px crop
    depth[y + 3 : y + 23, x + 19 : x + 30] = 1.16  # 1 px of belt between the first two
    depth[y + 26 : y + 30, x + 4 : x + 12] = 1.185  # a low plank
    depth[y + 5 : y + 9, x + 5 : x + 9] = 0  # a hole
    depth[y : y + 20, x] = 0  # a rim dropout on the left edge
    depth[y + 3 : y + 23, x + 29] = 0  # and one on the right
    return depth.astype(np.float32)


@pytest.mark.parametrize("corner", [(1, 1), (2, 3), (5, 5), (40, 61), (87, 127), (90, 128)])
@pytest.mark.parametrize(
    "change", [{}, {"projector_side": "left", "rim_px": 6}, {"edge_refine": False, "open_px": 3}]
)
def test_steps_3_to_6_on_the_candidates_crop_equal_them_on_the_whole_frame(
    model, corner, change
) -> None:
    p = dataclasses.replace(BackgroundParams(local_refit=False), **change)
    f = _frame(_scene(*corner), 0)
    fg = foreground(f, model, p)
    assert fg.n_local >= 2
    surface, hi, lo, seen = _gmm_levels(model, p)
    np.testing.assert_array_equal(seen, np.isfinite(surface))
    height = surface - f.depth * np.float32(MM_PER_M)
    height[f.depth <= 0] = np.nan
    cand, _, _ = _hysteresis(height, hi, lo)
    whole, n, box = _segment_crop(cand, height, f.depth, K.fx, p)
    assert box == nonzero_box(whole, 0)
    assert n == fg.n_local
    np.testing.assert_array_equal(fg.local_masks, whole)
    np.testing.assert_array_equal(fg.height_mm, height)


@pytest.mark.parametrize("corner", [(1, 1), (40, 61), (90, 128)])
def test_the_local_masks_box_given_or_found_gives_the_same_layers(model, corner) -> None:
    """The pipeline finds the local masks' box once and hands it to the three stages that
    crop to it; each finds the very box itself without it."""
    f = _frame(_scene(*corner), 0)
    local = np.asarray(foreground(f, model, BackgroundParams()).local_masks)
    box = nonzero_box(local, 0)
    assert box is not None and box != (0, H, 0, W)
    rgb = np.random.default_rng(1).integers(0, 255, (H, W, 3), dtype=np.uint8)
    a, b = (
        superpixels(rgb, f.depth, local, SlicParams()),
        superpixels(rgb, f.depth, local, SlicParams(), box=box),
    )
    np.testing.assert_array_equal(a.labels, b.labels)
    e = depth_edges(f.depth, local, K, EdgeParams())
    np.testing.assert_array_equal(e, depth_edges(f.depth, local, K, EdgeParams(), box=box))
    np.testing.assert_array_equal(
        inner_edges(e, local, EdgeParams()), inner_edges(e, local, EdgeParams(), box=box)
    )


@pytest.mark.parametrize("seed", range(40))
def test_nonzero_box_within_a_box_holding_the_nonzeros_equals_the_full_scan(seed) -> None:
    rng = np.random.default_rng(seed)
    h, w = rng.integers(1, 30, 2)
    img = np.zeros((h, w), np.int32 if seed % 2 else bool)
    y0, x0 = rng.integers(0, h), rng.integers(0, w)
    y1, x1 = rng.integers(y0, h + 1), rng.integers(x0, w + 1)
    if seed % 5:  # sparse nonzeros inside the box (some boxes stay empty)
        k = rng.integers(0, 4)
        ys, xs = rng.integers(y0, max(y1, y0 + 1), k), rng.integers(x0, max(x1, x0 + 1), k)
        keep = (ys < y1) & (xs < x1)
        img[ys[keep], xs[keep]] = 7 if img.dtype != bool else True
    for pad in (0, 2):
        assert nonzero_box(img, pad, within=(y0, y1, x0, x1)) == nonzero_box(img, pad)
