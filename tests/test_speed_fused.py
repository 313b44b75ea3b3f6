"""Compiled passes that fused numpy/OpenCV expressions give those expressions' answers exactly."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from wastseg.edges import _smooth, contour_mask, fill_depth_mm, inner_edges
from wastseg.labels import nonzero_box, padded_box
from wastseg.params import EdgeParams


def _depth_and_mask(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    depth = rng.uniform(1.0, 1.3, (40, 50)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.15] = 0
    depth[10:22, 10:24] = 0  # a hole the blur cannot reach: the dilation fills it
    mask = np.zeros(depth.shape, bool)
    mask[3:37, 4:46] = True
    return depth, mask


def _fill_reference(depth: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The numpy/OpenCV expressions :func:`fill_depth_mm` was written as."""
    d = np.ascontiguousarray(depth, np.float32) * np.float32(1000.0)
    valid = d > 0
    holes = mask & ~valid
    if not holes.any():
        return d, valid
    num = cv2.GaussianBlur(d, (0, 0), 2.0)
    den = cv2.GaussianBlur(valid.astype(np.float32), (0, 0), 2.0)
    ok = holes & (den > 1e-3)
    d[ok] = num[ok] / den[ok]
    valid = valid | ok
    remaining = mask & ~valid
    for _ in range(32):
        if not remaining.any():
            break
        grown = cv2.dilate(np.where(valid, d, 0).astype(np.float32), np.ones((3, 3), np.uint8))
        take = remaining & (grown > 0)
        if not take.any():
            break
        d[take] = grown[take]
        valid = valid | take
        remaining = remaining & ~take
    return d, valid


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fill_depth_mm_equals_its_numpy_expressions(seed: int) -> None:
    depth, mask = _depth_and_mask(seed)
    for dep, m in (
        (depth, mask),
        (depth[2:, 3:], mask[2:, 3:]),
        (np.where(mask, 1.1, depth), mask),
    ):
        d, valid = fill_depth_mm(dep, m)
        ref_d, ref_valid = _fill_reference(dep, m)
        np.testing.assert_array_equal(d.view(np.uint32), ref_d.view(np.uint32))
        np.testing.assert_array_equal(valid, ref_valid)
    d, valid = fill_depth_mm(depth, mask)
    assert valid[mask].all() and (d[10:22, 10:24] > 0).all()


def test_normalised_smoothing_equals_its_numpy_expression() -> None:
    depth, mask = _depth_and_mask(3)
    dmm, _ = fill_depth_mm(depth, mask)
    m = mask.astype(np.float32)
    num = cv2.GaussianBlur(dmm * m, (0, 0), 1.0)
    den = cv2.GaussianBlur(m, (0, 0), 1.0)
    ref = np.where(mask, num / np.maximum(den, 1e-6), dmm).astype(np.float32)
    np.testing.assert_array_equal(_smooth(dmm, mask, 1.0).view(np.uint32), ref.view(np.uint32))
    assert _smooth(dmm, mask, 0.0) is dmm


@pytest.mark.parametrize("pad", [0, 1, 5])
def test_nonzero_box_is_padded_box_of_the_nonzero_pixels(pad: int) -> None:
    rng = np.random.default_rng(pad)
    for shape in ((1, 1), (7, 9), (30, 40)):
        for density in (0.0, 0.01, 0.5):
            a = (rng.random(shape) < density) * rng.integers(-3, 4, shape)
            assert nonzero_box(a.astype(np.int32), pad) == padded_box(a != 0, pad)
            assert nonzero_box(a != 0, pad) == padded_box(a != 0, pad)


@pytest.mark.parametrize("k", [0, 2])
def test_inner_edges_equal_the_whole_frame_expression(k: int) -> None:
    rng = np.random.default_rng(k)
    local = np.zeros((40, 50), np.int32)
    local[0:15, 0:20] = 1  # on the image's corner: its border is contour
    local[20:35, 25:40] = 2
    local[20:35, 40:50] = 3  # touches 2 and the right border
    edges = rng.random(local.shape) < 0.5
    p = EdgeParams(contour_k=k)
    near = cv2.dilate(
        contour_mask(local).view(np.uint8), np.ones((2 * k + 1, 2 * k + 1), np.uint8)
    ).view(bool)
    ref = edges & ~near & (local > 0)
    np.testing.assert_array_equal(inner_edges(edges, local, p), ref)
    assert not inner_edges(edges, np.zeros_like(local), p).any()


@pytest.mark.parametrize("n", [0, 1, 2, 7, 10, 1001])
def test_median_where_is_numpys_median_of_the_selected_values(n: int) -> None:
    from wastseg.superpixels import _median_where

    rng = np.random.default_rng(n)
    values = np.round(rng.uniform(900, 1300, (30, 40)), 1).astype(np.float32)
    where = np.zeros(values.shape, np.float32)
    where.ravel()[rng.choice(values.size, n, replace=False)] = 1
    got = _median_where(values, where)
    ref = np.median(values[where != 0]) if n else np.float32(0.0)
    assert np.float32(got).view(np.uint32) == np.float32(ref).view(np.uint32)


@pytest.mark.parametrize("n", [1, 2, 3, 8, 1001, 20000])
def test_mad_is_numpys_median_absolute_deviation(n: int) -> None:
    from wastseg.edges import _mad

    rng = np.random.default_rng(n)
    for kind in ("normal", "rounded", "half-zero", "negative", "tiny"):
        x = (3 * rng.standard_normal(n)).astype(np.float32)
        if kind == "rounded":  # many ties
            x = np.round(x, 1).astype(np.float32)
        elif kind == "half-zero":
            x[: n // 2] = 0.0
        elif kind == "negative":
            x = -np.abs(x)
        elif kind == "tiny":  # subnormal magnitudes
            x = (x * np.float32(1e-40)).astype(np.float32)
        before = x.copy()
        ref = np.median(np.abs(x - np.median(x)))
        got = np.float32(_mad(x))
        assert ref.dtype == np.float32 and got.view(np.uint32) == ref.view(np.uint32), kind
        np.testing.assert_array_equal(x, before)  # the input is left as it was


def test_sample_key_is_the_where_expression() -> None:
    from wastseg.edges import _sample_key

    rng = np.random.default_rng(4)
    loc = rng.integers(0, 5, (17, 23)).astype(np.int32)
    valid = rng.random(loc.shape) < 0.7
    got = _sample_key(valid, loc)
    assert got.dtype == np.int32
    np.testing.assert_array_equal(got, np.where(valid, loc, -1))
