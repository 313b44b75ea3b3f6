from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage as ndi

from wastseg.params import SlicParams
from wastseg.superpixels import adjacency_pairs, superpixels


def _flat(h: int = 60, w: int = 80, depth: float = 1.2) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    rgb = np.clip(110 + rng.normal(0, 4, (h, w, 3)), 0, 255).astype(np.uint8)
    return rgb, np.full((h, w), depth, np.float32)


def _assert_valid(sp, local: np.ndarray) -> None:
    assert sp.labels.dtype == np.int32
    assert np.array_equal(sp.labels > 0, local > 0)
    assert set(np.unique(sp.labels[sp.labels > 0])) == set(range(1, sp.n + 1))
    for i in range(1, sp.n + 1):
        m = sp.labels == i
        assert ndi.label(m)[1] == 1, f"superpixel {i} is not one 4-connected piece"
        assert len(np.unique(local[m])) == 1, f"superpixel {i} crosses local masks"


def test_count_follows_area_and_superpixels_tile_the_mask() -> None:
    rgb, depth = _flat()
    local = np.zeros((60, 80), np.int32)
    local[5:55, 5:75] = 1  # 3500 px
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=100))
    _assert_valid(sp, local)
    assert 25 <= sp.n <= 40  # ~35 = 3500 / 100
    assert sp.area.sum() == 3500
    assert np.allclose(sp.depth_mm, 1200.0, atol=0.01)
    assert np.all(sp.local == 1) and np.allclose(sp.step_px, np.sqrt(100), atol=0.5)


def test_superpixels_never_cross_local_masks_and_ids_are_global() -> None:
    rgb, depth = _flat()
    local = np.zeros((60, 80), np.int32)
    local[5:30, 5:75] = 1
    local[31:55, 5:75] = 2  # one empty row between
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=60))
    _assert_valid(sp, local)
    assert set(sp.local) == {1, 2}
    a, b = sp.adjacency.nonzero()
    assert np.all(sp.local[a] == sp.local[b])  # no adjacency across masks


def test_depth_channel_makes_superpixels_follow_a_step() -> None:
    rgb, depth = _flat()
    depth[:, 40:] = 1.16  # a 40 mm step, same colour
    local = np.zeros((60, 80), np.int32)
    local[5:55, 5:75] = 1
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=60, depth_weight=2.0))
    left = np.bincount(sp.labels[:, :40].ravel(), minlength=sp.n + 1)[1:]
    right = np.bincount(sp.labels[:, 40:].ravel(), minlength=sp.n + 1)[1:]
    straddling = (np.minimum(left, right) > 0.1 * sp.area).sum()
    assert straddling == 0
    sp0 = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=60, depth_weight=0.0))
    left0 = np.bincount(sp0.labels[:, :40].ravel(), minlength=sp0.n + 1)[1:]
    right0 = np.bincount(sp0.labels[:, 40:].ravel(), minlength=sp0.n + 1)[1:]
    assert (np.minimum(left0, right0) > 0.1 * sp0.area).sum() > 0  # colour alone cannot


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1.0])
def test_nan_inf_or_negative_depth_is_invalid_like_0(bad: float) -> None:
    rgb, depth = _flat()
    depth[:, 40:] = 1.16
    depth[20:30, 20:30] = 0.0  # a dropout, filled from its valid neighbours for SLIC
    odd = np.where(depth > 0, depth, np.float32(bad)).astype(np.float32)
    local = np.zeros((60, 80), np.int32)
    local[5:55, 5:75] = 1
    a = superpixels(rgb, depth, local, SlicParams())
    b = superpixels(rgb, odd, local, SlicParams())
    np.testing.assert_array_equal(b.labels, a.labels)
    np.testing.assert_array_equal(b.depth_mm, a.depth_mm)
    np.testing.assert_array_equal(b.pixel_depth_mm, a.pixel_depth_mm)


def test_features_are_means_of_the_pixels() -> None:
    rgb, depth = _flat()
    rgb[:] = 128
    local = np.zeros((60, 80), np.int32)
    local[10:50, 10:70] = 1
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=200, sigma=0.0))
    assert np.allclose(sp.lab[:, 0], 53.6, atol=0.5)  # L* of sRGB 128 grey
    assert np.allclose(sp.lab[:, 1:], 0.0, atol=1.0)
    for i in (1, sp.n):
        ys, xs = np.nonzero(sp.labels == i)
        assert np.allclose(sp.xy[i - 1], [xs.mean(), ys.mean()], atol=1e-3)


def test_adjacency_is_symmetric_and_means_touching() -> None:
    rgb, depth = _flat()
    local = np.zeros((60, 80), np.int32)
    local[5:55, 5:75] = 1
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=80))
    adj = sp.adjacency
    assert (adj != adj.T).nnz == 0
    pairs = adjacency_pairs(sp.labels)
    assert len(pairs) * 2 == adj.nnz
    i, j = pairs[0]
    grown = ndi.binary_dilation(sp.labels == i, structure=ndi.generate_binary_structure(2, 1))
    assert np.any(grown & (sp.labels == j))


def test_adjacency_pairs_known_answer() -> None:
    lab = np.array([[1, 1, 2], [3, 0, 2], [3, 3, 2]])
    assert adjacency_pairs(lab).tolist() == [[1, 2], [1, 3], [2, 3]]


def test_depth_holes_are_filled_not_zero() -> None:
    rgb, depth = _flat()
    depth[20:30, 20:30] = 0.0
    local = np.zeros((60, 80), np.int32)
    local[5:55, 5:75] = 1
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=60))
    assert np.all(np.isfinite(sp.depth_mm)) and np.allclose(sp.depth_mm, 1200.0, atol=0.5)


def test_empty_foreground_gives_no_superpixels() -> None:
    rgb, depth = _flat()
    sp = superpixels(rgb, depth, np.zeros((60, 80), np.int32), SlicParams())
    assert sp.n == 0 and not sp.labels.any() and sp.adjacency.shape == (0, 0)


def test_deterministic() -> None:
    rgb, depth = _flat()
    local = np.zeros((60, 80), np.int32)
    local[5:55, 5:75] = 1
    a = superpixels(rgb, depth, local, SlicParams())
    b = superpixels(rgb, depth, local, SlicParams())
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.lab, b.lab)


@settings(max_examples=15, deadline=None)
@given(
    boxes=st.lists(
        st.tuples(st.integers(0, 40), st.integers(0, 60), st.integers(2, 25), st.integers(2, 25)),
        min_size=1,
        max_size=4,
    ),
    px=st.integers(10, 200),
)
def test_invariants_on_random_masks(boxes, px) -> None:
    rgb, depth = _flat()
    fg = np.zeros((60, 80), bool)
    for y, x, h, w in boxes:
        fg[y : y + h, x : x + w] = True
    local, _ = ndi.label(fg)
    sp = superpixels(rgb, depth, local.astype(np.int32), SlicParams(px_per_superpixel=px))
    _assert_valid(sp, local)


def test_errors_name_the_inputs() -> None:
    rgb, depth = _flat()
    local = np.zeros((60, 80), np.int32)
    with pytest.raises(ValueError, match=r"`rgb` must be \(H, W, 3\) uint8"):
        superpixels(rgb.astype(np.float32), depth, local, SlicParams())
    with pytest.raises(ValueError, match=r"`depth` \(shape \(60, 79\)\)"):
        superpixels(rgb, depth[:, :-1], local, SlicParams())
    with pytest.raises(ValueError, match=r"`local_masks` \(shape \(60, 80\), float64\)"):
        superpixels(rgb, depth, local.astype(float), SlicParams())
    with pytest.raises(ValueError, match="negative ids"):
        superpixels(rgb, depth, local - 1, SlicParams())
