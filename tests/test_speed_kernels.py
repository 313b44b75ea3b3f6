"""The compiled kernels that replaced OpenCV/scipy/numpy calls give those calls' answers exactly."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import scipy.sparse as sparse

from wastseg import necks, occlusion, surfaces, walls
from wastseg.background._boundary import _rim_points, _rim_votes, _sobel_at
from wastseg.background._depthless import _holes as _depthless_holes
from wastseg.background._foreground import (
    _hysteresis,
    _hysteresis_state,
    _label,
    _rehysteresis,
    _zones,
)
from wastseg.labels import apply_lut, label_stats
from wastseg.superpixels import LAB8_TO_LAB, _feature_crop, _seeds, _symmetric_csr, _unique_codes


@pytest.mark.parametrize("shape", [(2, 2), (3, 7), (9, 5), (31, 40)])
def test_sobel_at_matches_cv2_everywhere_including_the_border(shape) -> None:
    img = np.random.default_rng(sum(shape)).integers(0, 256, shape, dtype=np.uint8)
    rr, cc = (a.ravel().astype(np.int32) for a in np.indices(shape))
    gx, gy = _sobel_at(img, rr, cc)
    np.testing.assert_array_equal(gx, cv2.Sobel(img, cv2.CV_16S, 1, 0, ksize=3)[rr, cc])
    np.testing.assert_array_equal(gy, cv2.Sobel(img, cv2.CV_16S, 0, 1, ksize=3)[rr, cc])


@pytest.mark.parametrize("blocky", [False, True])
def test_rim_votes_match_box_filters_and_dilations(blocky) -> None:
    rng = np.random.default_rng(3)
    lab = rng.integers(0, 4, (23, 29)).astype(np.int32) * (rng.random((23, 29)) < 0.4)
    if blocky:  # a blob per 12 x 12 block, so that many pixels see a single one
        lab = np.kron(rng.integers(1, 4, (2, 3)), np.ones((12, 12), np.int32))[:23, :29]
        lab = (lab * (rng.random(lab.shape) < 0.5)).astype(np.int32)
    obj = lab > 0
    belt = ~obj & (rng.random(lab.shape) < 0.5)
    hgt = np.where(obj | belt, np.float32(3.0), np.float32(np.nan))  # no height: neither
    hgt[obj & (rng.random(lab.shape) < 0.2)] = np.nan  # blob pixels without a height
    obj &= np.isfinite(hgt)
    ys, xs = (a.ravel().astype(np.int32) for a in np.indices(lab.shape))
    only = _rim_votes(ys, xs, lab, hgt, 2, 3)

    def box(m):
        k = cv2.boxFilter(
            m.view(np.uint8), cv2.CV_32F, (5, 5), normalize=False, borderType=cv2.BORDER_CONSTANT
        )
        return k[ys, xs]

    n_obj, n_belt = box(obj), box(belt)
    win = np.ones((7, 7), np.uint8)
    hi = cv2.dilate(lab.astype(np.uint16), win)[ys, xs].astype(np.int32)
    rev = np.where(lab > 0, 4 - lab, 0).astype(np.uint16)
    lo = 4 - cv2.dilate(rev, win)[ys, xs].astype(np.int32)
    takes = (n_obj >= n_belt) & (n_obj > 0) & (hi > 0) & (hi == lo)
    assert (takes.any() or not blocky) and not takes.all()
    np.testing.assert_array_equal(only, np.where(takes, hi, 0))


def test_depthless_holes_are_invalid_depth_where_observed() -> None:
    rng = np.random.default_rng(8)
    depth = rng.choice(np.array([0.0, -1.0, np.nan, 1.2, 1e-9], np.float32), (13, 17))
    observed = rng.random(depth.shape) < 0.6
    out = _depthless_holes(depth, observed)
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, ((depth <= 0) & observed).view(np.uint8))


def test_label_drops_small_components_and_numbers_in_raster_order() -> None:
    m = np.zeros((10, 12), bool)
    m[0, 9:12] = True  # 3 px: dropped
    m[2:4, 0:5] = True  # 10 px
    m[6:10, 6:11] = True  # 20 px
    lab, n, box = _label(m, 5)
    assert box == (2, 10, 0, 11)
    assert n == 2
    assert lab[2, 0] == 1 and lab[6, 6] == 2 and lab[0, 10] == 0
    assert (lab > 0).sum() == 30


def test_hysteresis_numbers_blobs_by_their_first_strong_pixel() -> None:
    height = np.zeros((5, 8), np.float32)
    height[0, 5:8] = 5.0  # weak only: not a blob
    height[2, 0:3] = [5.0, 5.0, 20.0]  # strong at (2, 2): blob 1
    height[3, 3] = 5.0  # weak, 8-connected to it
    height[4, 6] = 20.0  # strong: blob 2
    height[1, 7] = np.nan
    hi = np.full(height.shape, 10.0, np.float32)
    lo = np.full(height.shape, 4.0, np.float32)
    cand, lab, n = _hysteresis(height, hi, lo)
    assert n == 3
    assert cand.sum() == 5 and not cand[0].any()
    assert lab[2, 0] == lab[3, 3] == 1 and lab[4, 6] == 2


def _cv2_hysteresis(height, hi, lo):
    """Reference: 8-connected components of the weak-or-strong pixels that hold a strong one,
    numbered in raster order of their first strong pixel."""
    with np.errstate(invalid="ignore"):
        strong = height > hi
        weak = strong | (height > lo)
    _, comp = cv2.connectedComponents(weak.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    order = comp[strong]  # raster order
    _, first = np.unique(order, return_index=True)
    keep = np.unique(order)[np.argsort(first)]
    lut = np.zeros(comp.max() + 1, np.int32)
    lut[keep] = np.arange(1, keep.size + 1, dtype=np.int32)
    return lut[comp] > 0, lut[comp], keep.size + 1


def _box(m):
    ys, xs = np.nonzero(m)
    return None if ys.size == 0 else (ys.min(), ys.max() + 1, xs.min(), xs.max() + 1)


@pytest.mark.parametrize("seed", range(12))
def test_hysteresis_flood_matches_connected_components(seed) -> None:
    """The run-at-a-time flood gives cv2's components (spirals, combs, single pixels, the
    frame's edges); after a change of heights within a box holding the candidates, the
    re-flood from the left state gives what a fresh hysteresis gives."""
    rng = np.random.default_rng(seed)
    shape = [(1, 1), (1, 9), (7, 1), (17, 23), (40, 64), (64, 40)][seed % 6]
    smooth = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 1 + seed % 3)
    height = (smooth - smooth.mean()) * np.float32(40) + rng.normal(0, 2, shape).astype(np.float32)
    height[rng.random(shape) < 0.05] = np.nan
    hi = np.full(shape, 6.0, np.float32)
    hi[rng.random(shape) < 0.02] = np.nan
    lo = np.full(shape, 1.0 + seed % 3, np.float32)
    cand, lab, n, state, box = _hysteresis_state(height, hi, lo)
    ref_cand, ref_lab, ref_n = _cv2_hysteresis(height, hi, lo)
    np.testing.assert_array_equal(cand, ref_cand)
    np.testing.assert_array_equal(lab, ref_lab)
    assert n == ref_n and box == _box(ref_cand)
    np.testing.assert_array_equal(_hysteresis(height, hi, lo)[1], ref_lab)
    if box is None:
        return
    y0, y1 = max(box[0] - 2, 0), min(box[1] + 1, shape[0])
    x0, x1 = max(box[2] - 3, 0), min(box[3] + 2, shape[1])
    height[y0:y1, x0:x1] += rng.normal(0, 3, (y1 - y0, x1 - x0)).astype(np.float32)
    again, again_box = _rehysteresis(height, hi, lo, state, (y0, y1, x0, x1))
    fresh = _cv2_hysteresis(height, hi, lo)[0]
    np.testing.assert_array_equal(again, fresh)
    assert again_box == _box(fresh)


@pytest.mark.parametrize("seed", range(40))
def test_zones_match_cv2_distance_transform_with_component_labels(seed) -> None:
    """Within the band: cv2's DIST_L2 / mask 5 distances of the strided crop's non-candidates
    and, per pixel, the lab of the last candidate of its nearest candidates' 8-connected
    component (ties included); beyond it, a distance beyond it."""
    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(1, 70, 2))
    s = 1 + seed % 2
    cand = rng.random((h, w)) < rng.uniform(0.0, 0.5)
    if seed % 4 == 3:  # sparse and blob-like
        cand = cv2.dilate((rng.random((h, w)) < 0.01).view(np.uint8), np.ones((5, 5), np.uint8))
        cand = cand.view(bool)
    lab = rng.integers(1 if seed % 3 else 0, 6, (h, w)).astype(np.int32)
    hs, ws = (h + s - 1) // s, (w + s - 1) // s
    ys0, xs0 = int(rng.integers(0, hs)), int(rng.integers(0, ws))
    ys1, xs1 = int(rng.integers(ys0 + 1, hs + 1)), int(rng.integers(xs0 + 1, ws + 1))
    band = int(rng.integers(0, 12))
    dist, zone, n_src = _zones(cand, lab, s, ys0, ys1, xs0, xs1, band)
    crop = (slice(ys0, ys1), slice(xs0, xs1))
    src = np.ascontiguousarray(~cand[::s, ::s][crop]).view(np.uint8)
    assert n_src == int((src == 0).sum())
    if n_src == 0:
        return
    ref, dtl = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_CCOMP)
    last = np.zeros(dtl.max() + 1, np.int32)
    ys, xs = np.nonzero(src == 0)
    last[dtl[ys, xs]] = lab[::s, ::s][crop][ys, xs]  # raster order: the last one stays
    near = ref <= band
    np.testing.assert_array_equal(dist <= band, near)
    np.testing.assert_array_equal(dist[near], ref[near])
    np.testing.assert_array_equal(zone[near], last[dtl][near])


def test_symmetric_csr_is_scipys_canonical_csr() -> None:
    rng = np.random.default_rng(5)
    n = 40
    a = rng.integers(1, n + 1, 200)
    b = rng.integers(1, n + 1, 200)
    keep = a < b
    codes = np.unique(a[keep] * (n + 1) + b[keep])
    i, j = codes // (n + 1) - 1, codes % (n + 1) - 1
    ref = sparse.csr_matrix(
        (np.ones(2 * len(i), bool), (np.concatenate([i, j]), np.concatenate([j, i]))),
        shape=(n, n),
    )
    indptr, indices = _symmetric_csr(codes, n)
    np.testing.assert_array_equal(indptr, ref.indptr)
    np.testing.assert_array_equal(indices, ref.indices)


@pytest.mark.parametrize("n", [2, 3, 17, 60])
def test_unique_codes_is_numpys_unique(n: int) -> None:
    rng = np.random.default_rng(n)
    for m in (0, 1, 5, 400):
        a = rng.integers(1, n, m)
        b = a + rng.integers(1, n + 1 - a)  # a < b <= n, repeats and any order
        codes = (a * (n + 1) + b).astype(np.int64)
        np.testing.assert_array_equal(_unique_codes(codes, n), np.unique(codes))


@pytest.mark.parametrize("sigma", [0.0, 1.0])
def test_feature_crop_matches_the_opencv_expressions(sigma) -> None:
    rng = np.random.default_rng(7)
    rgb = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    depth = rng.uniform(1.0, 1.3, (30, 40)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = 0
    depth[5:15, 5:15] = 0  # a hole the depth kernel cannot reach at sigma 0.8
    mask = np.zeros(depth.shape, bool)
    mask[2:28, 3:37] = True
    lab, dmm = _feature_crop(rgb, depth, mask, sigma, _seeds(mask.astype(np.int32), 20)[4])
    # the reference: the OpenCV/numpy expressions the kernels replaced
    mu8 = mask.view(np.uint8)
    src = cv2.GaussianBlur(rgb, (0, 0), sigma) if sigma > 0 else rgb
    ref_lab = cv2.transform(cv2.cvtColor(src, cv2.COLOR_RGB2LAB).astype(np.float32), LAB8_TO_LAB)
    vu8 = cv2.bitwise_and((depth > 0).view(np.uint8), mu8)
    vf = vu8.astype(np.float32)
    ref_dmm = cv2.multiply(depth, vf, scale=1000.0)
    s = sigma if sigma > 0 else 0.8
    dnum, dden = cv2.GaussianBlur(ref_dmm, (0, 0), s), cv2.GaussianBlur(vf, (0, 0), s)
    filled = cv2.divide(dnum, np.maximum(dden, np.float32(1e-3)))
    if sigma <= 0:
        np.copyto(filled, ref_dmm, where=vu8.view(bool))
    holes = mask & ~(dden > 1e-3)
    filled[holes] = np.median(ref_dmm[vu8.view(bool)])
    np.testing.assert_array_equal(lab, cv2.bitwise_and(ref_lab, ref_lab, mask=mu8))
    np.testing.assert_array_equal(dmm, cv2.bitwise_and(filled, filled, mask=mu8))


def test_dropout_kernels_match_dilate_median_and_norm() -> None:
    from wastseg.background._dropouts import _median_colour, _nearer, _ring_samples

    rng = np.random.default_rng(11)
    h, w, r = 41, 37, 6
    region = np.zeros((h, w), bool)
    region[18:23, 15:19] = True
    region[22, 19:21] = True
    sub = np.where(rng.random((h, w)) < 0.5, 2, 0).astype(np.int32)
    sub[rng.random((h, w)) < 0.1] = 5  # another blob: neither sample
    sub[region] = 0
    known = rng.random((h, w)) < 0.8
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    half = ((disc.sum(axis=1) - 1) // 2).astype(np.int64)
    on_blob, on_belt = _ring_samples(region, sub, known, 2, half)
    ring = cv2.dilate(region.view(np.uint8), disc).view(bool)
    np.testing.assert_array_equal(on_blob, np.flatnonzero(ring & (sub == 2) & known))
    np.testing.assert_array_equal(on_belt, np.flatnonzero(ring & (sub == 0) & known))
    lab = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    for idx in (on_blob, on_blob[:-1]):  # odd and even counts
        ref = np.median(lab.astype(np.float32).reshape(-1, 3)[idx], axis=0)
        np.testing.assert_array_equal(_median_colour(lab, idx), ref)
    m1, m2 = np.float32([120.5, 130.25, 127.0]), np.float32([60.0, 140.5, 110.75])
    lab32 = lab.astype(np.float32)
    ref = region & (np.linalg.norm(lab32 - m1, axis=2) < np.linalg.norm(lab32 - m2, axis=2))
    np.testing.assert_array_equal(_nearer(lab, region, m1, m2), ref)


def test_refit_centring_and_trim_match_the_numpy_expressions() -> None:
    from wastseg.background._foreground import _centred, _trim

    rng = np.random.default_rng(11)
    n, m = 6, 500
    blob = rng.integers(1, n - 1, m)  # blob 0 and n - 1 have no sample
    rr, rc = rng.integers(0, 200, m), rng.integers(0, 300, m)
    sample = rng.normal(0.0, 3.0, m)
    lo_r = rng.uniform(1, 4, m).astype(np.float32)
    hi_r = rng.uniform(1, 4, m).astype(np.float32)
    coef = rng.normal(0.0, 1.0, (n, 3))
    scale = 2 / 100.0
    cu, cv, du, dv = _centred(blob, rr, rc, 7, 3, scale, n)
    u, v = (rc + 3) * scale, (rr + 7) * scale
    safe = np.maximum(np.bincount(blob, minlength=n), 1)
    ref_cu = np.bincount(blob, u, minlength=n) / safe
    ref_cv = np.bincount(blob, v, minlength=n) / safe
    np.testing.assert_array_equal(cu, ref_cu)
    np.testing.assert_array_equal(cv, ref_cv)
    np.testing.assert_array_equal(du, u - ref_cu[blob])
    np.testing.assert_array_equal(dv, v - ref_cv[blob])
    keep = np.ones(m)
    _trim(blob, coef, du, dv, sample, lo_r, hi_r, keep)
    c, a, b = (coef[blob, i] for i in range(3))
    resid = sample - (c + a * du + b * dv)
    np.testing.assert_array_equal(keep, ((resid >= -lo_r) & (resid <= hi_r)).astype(np.float64))
    assert 0 < keep.sum() < m


@pytest.mark.parametrize("r", [1, 3, 5])
def test_rim_points_are_the_open_pixels_under_the_dilated_objects(r: int) -> None:
    rng = np.random.default_rng(r)
    lab = (rng.integers(1, 4, (31, 37)) * (rng.random((31, 37)) < 0.1)).astype(np.int32)
    hgt = np.where(rng.random(lab.shape) < 0.7, np.float32(2.0), np.float32(np.nan))
    z = np.where(rng.random(lab.shape) < 0.4, np.float32(0.0), np.float32(1.2))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    dy, dx = (a.astype(np.int64) - r for a in np.nonzero(disc))
    ys, xs = _rim_points(lab, hgt, z, dy, dx)
    obj = ((lab > 0) & np.isfinite(hgt)).view(np.uint8)
    want = (cv2.dilate(obj, disc) > 0) & (z <= 0) & (lab == 0)
    assert ys.dtype == xs.dtype == np.int32 and len(ys) > 16
    wy, wx = np.nonzero(want)  # raster order
    np.testing.assert_array_equal(ys, wy)
    np.testing.assert_array_equal(xs, wx)


def _pair_planes_per_pair(normal, first, second, focal_px):
    """join_hidden's plane tests as they were: every plane solved per pair, by pair."""

    def solve(s):
        lhs = np.stack(
            [
                np.stack([s[:, 4], s[:, 5], s[:, 1]], 1),
                np.stack([s[:, 5], s[:, 6], s[:, 2]], 1),
                np.stack([s[:, 1], s[:, 2], s[:, 0]], 1),
            ],
            1,
        )
        regular = np.linalg.det(lhs) != 0
        lhs[~regular] = np.eye(3)
        return np.linalg.solve(lhs, s[:, [7, 8, 3], None])[..., 0], regular

    def unit(planes, z_mm):
        scale = focal_px / z_mm
        g = np.stack([-planes[:, 0] * scale, -planes[:, 1] * scale, np.ones(len(planes))], 1)
        return g / np.linalg.norm(g, axis=1, keepdims=True)

    sa, sb = normal[first], normal[second]
    own_a, ok_a = solve(sa)
    own_b, ok_b = solve(sb)
    joint, ok = solve(sa + sb)
    ok &= ok_a & ok_b & (np.minimum(sa[:, 0], sb[:, 0]) >= occlusion.MIN_PLANE_PX)
    npx = sa[:, 0] + sb[:, 0]
    z_mm = np.where(npx > 0, sa[:, 3] + sb[:, 3], 1.0) / np.maximum(npx, 1.0)
    up = unit(joint, z_mm)
    for own in (own_a, own_b):
        ok &= np.einsum("ij,ij->i", unit(own, z_mm), up) >= np.cos(np.radians(15.0))
    return ok, joint, own_a, own_b


@pytest.mark.parametrize("seed", range(6))
def test_pair_planes_batched_solve_equals_the_per_pair_solves(seed) -> None:
    """Each label's own plane solved once, in one batch with the pairs' planes: the same bits
    as the per-pair solves, degenerate (collinear, empty, one-pixel) sets failing as before."""
    rng = np.random.default_rng(seed)
    n = 14
    normal = np.zeros((n, 9))
    for a in range(1, n):
        kind = a % 5
        k = int(rng.integers(1, 400))
        x, y = rng.uniform(0, 300, k), rng.uniform(0, 200, k)
        if kind == 1:  # collinear: along a row, a column or a diagonal
            y = np.full(k, float(rng.integers(0, 200))) if seed % 2 else 0.5 * x + 3.0
        elif kind == 2:  # few pixels, integer coordinates
            k = int(rng.integers(1, 4))
            x, y = rng.integers(0, 50, k).astype(float), rng.integers(0, 50, k).astype(float)
        if kind == 3 and seed % 3 == 0:
            continue  # no pixels with depth at all
        z = 1100.0 + rng.uniform(-0.3, 0.3) * x + rng.uniform(-0.3, 0.3) * y
        z += rng.normal(0, 2.0, k)
        normal[a, :6] = [k, x.sum(), y.sum(), z.sum(), (x * x).sum(), (x * y).sum()]
        normal[a, 6:] = [(y * y).sum(), (x * z).sum(), (y * z).sum()]
    first, second = np.triu_indices(n, 1)
    first, second = first[first > 0], second[first > 0]
    for pick in (slice(0, 1), slice(3, 5), slice(None)):
        got = occlusion._pair_planes(normal, first[pick], second[pick], 575.0)
        want = _pair_planes_per_pair(normal, first[pick], second[pick], 575.0)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
    assert want[0].any() and not want[0].all()  # both outcomes are tested


@pytest.mark.parametrize("seed", range(4))
def test_row_ends_are_the_scans_firsts_then_lasts_per_row(seed) -> None:
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 5, (41, 33)).astype(np.int32)
    labels[rng.random(labels.shape) < 0.6] = 0
    labels[:, :] *= rng.random(41)[:, None] < 0.7  # rows without any label
    _, lo, hi, *_ = occlusion._scan(labels, np.zeros(labels.shape), 6, 3)
    for lab in range(6):
        rows = np.flatnonzero(hi[lab] >= 0)
        ends = np.concatenate([lo[lab, rows], hi[lab, rows]])
        want = np.stack([ends, np.tile(rows, 2)], 1).astype(np.int32)
        got = occlusion._row_ends(lo, hi, lab)
        assert got.dtype == np.int32 and got.flags.c_contiguous
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("shape", [(1, 1), (3, 2), (17, 23), (40, 9)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_side_and_band_match_the_dilation_and_back_projection(shape, dtype) -> None:
    """merge_walls' side and band pixels (a 5x5 dilation by cv2, inside the crop) and their
    camera x, y: the numpy/cv2 expressions' answers, bit for bit."""
    rng = np.random.default_rng(shape[0] * 100 + shape[1])
    for _ in range(5):
        lab = rng.integers(0, 4, shape).astype(np.int32)
        z = rng.uniform(900.0, 1300.0, shape).astype(dtype)
        z[rng.random(shape) < 0.2] = 0.0
        z[rng.random(shape) < 0.1] = np.nan
        fx, fy, cx, cy = 575.3, 574.1, rng.uniform(-50, 50), rng.uniform(-50, 50)
        own = lab == 1
        k = np.ones((2 * walls.BAND_PX + 1,) * 2, np.uint8)
        band = (cv2.dilate(own.view(np.uint8), k) > 0) & (lab == 2) & (z > 0)
        own &= z > 0

        want = [own, band]
        for mask in (own, band):
            py, px = np.nonzero(mask)
            d = z[py, px].astype(np.float64)
            want.append(np.column_stack([(px - cx) * d / fx, (py - cy) * d / fy]))
        got = walls._side_and_band(lab, z, 1, 2, walls.BAND_PX, fx, fy, cx, cy)
        for g, w in zip(got, want, strict=True):
            assert g.dtype == w.dtype and g.shape == w.shape
            np.testing.assert_array_equal(g, w)


def _scan_per_pixel(labels, depth, n, inset):
    """join_hidden's scan as it was: every pixel's terms added straight into the arrays."""
    h, w = labels.shape
    contact = np.zeros((n, n), np.int32)
    lo, hi = np.full((n, h), -1, np.int32), np.full((n, h), -1, np.int32)
    normal, inner = np.zeros((n, 9)), np.zeros((n, 9))
    count = np.zeros(n, np.int64)
    for y in range(h):
        for x in range(w):
            a = labels[y, x]
            if a == 0:
                continue
            count[a] += 1
            if hi[a, y] < 0:
                lo[a, y] = x
            hi[a, y] = x
            for yy, xx in [(y, x + 1)] + [(y + 1, c) for c in range(x - 1, x + 2)]:
                if 0 <= xx < w and yy < h and labels[yy, xx] not in (0, a):
                    contact[a, labels[yy, xx]] += 1
                    contact[labels[yy, xx], a] += 1
            d = np.float64(depth[y, x])
            if not d > 0:
                continue
            terms = (1.0, x, y, d, x * x, x * y, y * y, x * d, y * d)
            inside = inset <= y < h - inset and inset <= x < w - inset
            same = inside and all(
                labels[y + dy, x + dx] == a
                for dy, dx in ((-inset, 0), (inset, 0), (0, -inset), (0, inset))
            )
            for sums in (normal, inner) if same else (normal,):
                for k in range(9):
                    sums[a, k] += terms[k]
    return contact, lo, hi, normal, inner, count


@pytest.mark.parametrize("seed", range(6))
def test_scan_sums_runs_in_locals_to_the_per_pixel_sums_bit_for_bit(seed) -> None:
    rng = np.random.default_rng(seed)
    low = 1 if seed % 2 == 0 else 20
    shape = (int(rng.integers(low, 40)), int(rng.integers(low, 50)))
    labels = rng.integers(0, 5, shape).astype(np.int32)
    if seed % 2:  # long runs: blocks of one label
        labels = np.repeat(np.repeat(labels[::8, ::9], 8, 0), 9, 1)[: shape[0], : shape[1]]
        labels = np.ascontiguousarray(labels)
    depth = rng.uniform(900.0, 1300.0, labels.shape).astype(np.float32 if seed < 3 else float)
    depth[rng.random(labels.shape) < 0.2] = 0.0
    depth[rng.random(labels.shape) < 0.1] = np.nan
    n = int(labels.max()) + 1
    got = occlusion._scan(labels, depth, n, occlusion.PLANE_INSET_PX)
    want = _scan_per_pixel(labels, depth, n, occlusion.PLANE_INSET_PX)
    assert want[4].any() or seed % 2 == 0  # the blocks have inner pixels
    for g, w in zip(got, want, strict=True):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("seed", range(3))
def test_parts_batched_eigh_equals_one_eigh_per_segment(seed) -> None:
    """join_occluded's axes and widths from one batched eigh: each segment's own answer."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((80, 90), np.int32)
    for j in range(1, 12):
        y, x = rng.integers(0, 70), rng.integers(0, 80)
        labels[y : y + rng.integers(1, 12), x : x + rng.integers(1, 12)] = j
    labels[5, 5:40] = 12  # a line: one zero eigenvalue
    boxes, m = label_stats(labels)
    parts = occlusion._parts(labels, np.zeros(labels.shape), 1)
    assert [q.label for q in parts] == [j for j in range(1, len(m)) if m[j, 0] >= 1]
    for q in parts:
        n, sx, sy, sxx, sxy, syy = m[q.label]
        cx, cy = sx / n, sy / n
        cov = np.array(
            [[sxx / n - cx * cx, sxy / n - cx * cy], [sxy / n - cx * cy, syy / n - cy * cy]]
        )
        w, v = np.linalg.eigh(cov)
        assert q.n == int(n) and q.width == float(np.sqrt(12.0 * max(w[0], 0.0)))
        np.testing.assert_array_equal(q.centre, [cx, cy])
        np.testing.assert_array_equal(q.axis, v[:, 1])
        np.testing.assert_array_equal(q.box, boxes[q.label])


@pytest.mark.parametrize("seed", range(5))
def test_boundary_pairs_in_one_pass_are_the_horizontal_then_the_vertical_ones(seed) -> None:
    """merge_surfaces' pairs, filled in one raster pass: numpy's horizontal pairs in raster
    order, then the vertical ones, with their codes, edge and junction flags and depths."""
    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(1, 30)), int(rng.integers(1, 30)))
    labels = rng.integers(0, 6, shape).astype(np.int32)
    if seed % 2:
        labels = np.ascontiguousarray(np.repeat(np.repeat(labels, 3, 0), 4, 1)[:30, :30])
    edges = rng.random(labels.shape) < 0.05
    z = rng.uniform(900.0, 1300.0, labels.shape).astype(np.float32)
    got = surfaces._boundary_pairs(labels, edges, z, int(labels.max()) + 1)
    n = int(labels.max()) + 1
    h, w = labels.shape
    near_edge = cv2.dilate(edges.view(np.uint8), np.ones((3, 3), np.uint8)) > 0
    want = [[] for _ in range(7)]
    for dy, dx in ((0, 1), (1, 0)):
        a, b = labels[: h - dy, : w - dx], labels[dy:, dx:]
        ys, xs = np.nonzero((a != 0) & (b != 0) & (a != b))
        for y, x in zip(ys.tolist(), xs.tolist(), strict=True):
            u, v = labels[y, x], labels[y + dy, x + dx]
            r = surfaces.JUNCTION_PX
            window = labels[max(y - r, 0) : y + r + 1, max(x - r, 0) : x + r + 1]
            row = (
                min(u, v) * n + max(u, v),
                near_edge[y, x] or near_edge[y + dy, x + dx],
                bool(((window != u) & (window != v)).any()),
                z[y, x],
                z[y + dy, x + dx],
                y,
                x,
            )
            for column, value in zip(want, row, strict=True):
                column.append(value)
    if not want[0]:
        assert got is None
        return
    for g, column in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, np.array(column, g.dtype))


@pytest.mark.parametrize("seed", range(4))
def test_neck_support_on_the_lines_box_is_the_full_masks_mean(seed) -> None:
    """split_necks' support share, drawn on the box of the line's ends: the full mask's
    ``sup[line].mean()``, bit for bit, and None where the line misses the segment."""
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(1, 60)), int(rng.integers(1, 60))
    inside = rng.random((h, w)) < 0.7
    if seed == 3:
        inside[:] = False
    sup = rng.random((h, w)) < 0.5
    mask = inside.view(np.uint8)
    for _ in range(300):
        pa = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        pb = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        line = cv2.line(np.zeros_like(mask), pa, pb, 1, 1).view(bool) & inside
        want = sup[line].mean() if line.any() else None
        got = necks._support(inside, sup, pa, pb)
        assert got == want and (got is None or isinstance(got, float))


@pytest.mark.parametrize("seed", range(4))
def test_hidden_boxes_loop_equals_the_numpy_reductions(seed) -> None:
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 9, (int(rng.integers(1, 30)), 23)).astype(np.int32)
    labels[rng.random(labels.shape) < 0.7] = 0
    labels[labels == 4] = 0  # an absent label
    _, lo, hi, *_ = occlusion._scan(labels, np.zeros(labels.shape), 10, 3)
    rows = hi >= 0
    h = rows.shape[1]
    want = np.stack(
        [
            rows.argmax(axis=1),
            h - rows[:, ::-1].argmax(axis=1),
            np.where(rows, lo, np.iinfo(np.int32).max).min(axis=1),
            hi.max(axis=1) + 1,
        ],
        axis=1,
    ).astype(np.int64)
    want[~rows.any(axis=1)] = 0
    got = occlusion._boxes(lo, hi)
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("shape", [(1, 1), (4, 9), (33, 27)])
def test_gap_pixels_are_nonzeros_answer(shape) -> None:
    rng = np.random.default_rng(shape[0])
    for _ in range(5):
        shaved = (rng.random(shape) < 0.6).astype(np.uint8)
        crop = rng.integers(0, 5, shape).astype(np.int32)
        want = np.nonzero(shaved.view(bool) & (crop != 1) & (crop != 3))
        got = tuple(occlusion._gap_pixels(shaved, crop, 1, 3).T)
        for g, w in zip(got, want, strict=True):
            assert g.dtype == w.dtype and g.strides == w.strides
            np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("seed", range(5))
def test_surface_groups_are_uniques_bincounts_and_stable_argsorts(seed) -> None:
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 400))
    code = rng.integers(0, int(rng.integers(1, 60)), m) * 97 + 5
    on_edge, junction = rng.random(m) < 0.3, rng.random(m) < rng.random()
    groups, inverse, counts = np.unique(code, return_inverse=True, return_counts=True)
    inner = ~junction
    n_inner = np.bincount(inverse, inner, len(groups))
    share = np.where(
        n_inner >= surfaces.MIN_STEP_PAIRS,
        np.bincount(inverse, on_edge & inner, len(groups)) / np.maximum(n_inner, 1),
        np.bincount(inverse, on_edge, len(groups)) / counts,
    )
    order = np.argsort(inverse, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)])
    got = surfaces._groups(code, on_edge, junction, surfaces.MIN_STEP_PAIRS)
    for g, w in zip(got, (groups, counts, share, order, starts), strict=True):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("seed", range(4))
def test_near_pairs_and_may_meet_equal_the_numpy_expressions(seed) -> None:
    """join_hidden's candidate pairs (boxes near) and its corner test of the own planes."""
    rng = np.random.default_rng(seed)
    n = 30
    y0, x0 = rng.integers(0, 400, n), rng.integers(0, 600, n)
    boxes = np.stack([y0, y0 + rng.integers(1, 80, n), x0, x0 + rng.integers(1, 80, n)], 1)
    ids = np.flatnonzero(rng.random(n) < 0.7).astype(np.int64)
    bx = boxes[ids]
    apart = np.maximum.reduce(
        [
            bx[:, None, 0] - bx[None, :, 1],
            bx[None, :, 0] - bx[:, None, 1],
            bx[:, None, 2] - bx[None, :, 3],
            bx[None, :, 2] - bx[:, None, 3],
        ]
    )
    want = [ids[k] for k in np.nonzero(np.triu(apart <= occlusion.MAX_GAP_PX, 1))]
    first, second = occlusion._near_pairs(boxes, ids, occlusion.MAX_GAP_PX)
    for g, w in zip((first, second), want, strict=True):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)
    diff = rng.normal(0, 1, (first.size, 3)) * [0.05, 0.05, 20.0]
    diff[::7] = np.nan
    diff[1::7, 0] = np.inf
    y0s = np.minimum(boxes[first, 0], boxes[second, 0])
    y1s = np.maximum(boxes[first, 1], boxes[second, 1]) - 1
    x0s = np.minimum(boxes[first, 2], boxes[second, 2])
    x1s = np.maximum(boxes[first, 3], boxes[second, 3]) - 1
    with np.errstate(invalid="ignore"):
        corners = np.stack(
            [diff[:, 0] * x + diff[:, 1] * y + diff[:, 2] for x in (x0s, x1s) for y in (y0s, y1s)]
        )
        want = (corners.min(axis=0) <= 12.0) & (corners.max(axis=0) >= -12.0)
    got = occlusion._may_meet(diff, boxes, first, second, 12.0)
    assert want.any() and not want.all()
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("seed", range(5))
def test_wall_contacts_from_the_sides_boxes_equal_the_full_image_count(seed) -> None:
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 7, (int(rng.integers(1, 40)), int(rng.integers(1, 40))))
    labels = labels.astype(np.int32)
    n = int(labels.max()) + 1
    boxes, moments = label_stats(labels)
    sides = np.flatnonzero((moments[:, 0] > 0) & (rng.random(n) < 0.6))
    sides = sides[sides > 0]
    row = np.full(n, -1)
    row[sides] = np.arange(sides.size)
    want = np.zeros((sides.size, n), np.int32)
    for a, b in (
        (labels[:, :-1], labels[:, 1:]),
        (labels[:-1], labels[1:]),
    ):
        pair = (a != 0) & (b != 0) & (a != b)
        for u, v in ((a[pair], b[pair]), (b[pair], a[pair])):
            side = row[u] >= 0
            np.add.at(want, (row[u][side], v[side]), 1)
    got = walls._contact_counts(labels, sides, boxes, n)
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("seed", range(4))
def test_deep_points_are_the_fancy_indexed_far_points(seed) -> None:
    rng = np.random.default_rng(seed)
    mask = np.zeros((60, 70), np.uint8)
    for _ in range(6):  # overlapping boxes: an outline with notches
        y, x = rng.integers(5, 45), rng.integers(5, 55)
        mask[y : y + rng.integers(3, 15), x : x + rng.integers(3, 15)] = 1
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(contours, key=len)
    defects = cv2.convexityDefects(c, cv2.convexHull(c, returnPoints=False))
    if defects is None:
        defects = np.zeros((0, 1, 4), np.int32)
    d = defects.reshape(-1, 4)
    for min_depth in (0, 256, 2.5 * 256, 10**9):
        want = c[d[d[:, 3] >= min_depth, 2], 0]
        got = necks._deep_points(c, d, min_depth)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)


def test_apply_lut_is_fancy_indexing_in_place() -> None:
    rng = np.random.default_rng(5)
    labels = rng.integers(0, 40, (37, 53)).astype(np.int32)
    lut = rng.integers(0, 40, 40).astype(np.int32)
    want = lut[labels]
    got = apply_lut(labels, lut)
    assert got is labels and got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("shape", [(1, 1), (1, 6), (2, 2), (7, 9), (30, 41)])
def test_edges_and_rim_match_bincount_and_contour_mask(shape) -> None:
    from wastseg.ambiguous import _edges_and_rim
    from wastseg.edges import contour_mask

    rng = np.random.default_rng(shape[0] * 100 + shape[1])
    n = 9
    spl = rng.integers(1, n + 1, shape).astype(np.int32)
    spl[rng.random(shape) < 0.2] = 0
    big = np.zeros((shape[0] + 4, shape[1] + 6), bool)  # a strided view, as in the pipeline
    big[2:-2, 3:-3] = rng.random(shape) < 0.3
    edges = big[2:-2, 3:-3]
    count, rim = _edges_and_rim(spl, edges, n)
    np.testing.assert_array_equal(count, np.bincount(spl[edges], minlength=n + 1))
    want = np.zeros(n + 1, bool)
    want[spl[contour_mask((spl > 0).astype(np.int32))]] = True
    np.testing.assert_array_equal(rim, want)


@pytest.mark.parametrize("seed", range(5))
def test_shrink_steps_match_the_numpy_masks(seed) -> None:
    from wastseg.ambiguous import _parts, _shrink_steps

    rng = np.random.default_rng(seed)
    n = 60
    a = sparse.random(n, n, density=0.03, random_state=seed, format="csr")
    a = ((a + a.T) > 0).tocsr()
    indptr, indices = a.indptr.astype(np.int64), a.indices.astype(np.int64)
    in_mask = rng.random(n) < 0.8
    nodes = np.flatnonzero(in_mask)
    initial = in_mask & (rng.random(n) < 0.4)
    density = rng.integers(0, 5, n) / 4.0  # coarse: ties at the thresholds
    if seed == 0:  # one density: every core is the whole region
        density[:] = 0.5
    area = rng.integers(1, 100, n)
    top = float(density[initial].max())
    for max_exp in (0, 1, 4):
        q, core_area = _shrink_steps(
            indptr, indices, nodes, initial, in_mask, density, area, top, max_exp, 3
        )
        for s in range(1, max(1, max_exp) + 1):
            core = initial & (density >= top * s / (max_exp + 1))
            if not core.any() or core.sum() == initial.sum():
                assert q[s] == -1
                continue
            assert q[s] == _parts(indptr, indices, nodes, core, in_mask, 3)
            assert core_area[s] == area[core].sum()


def test_shrink_steps_on_the_rings_union_find_match_the_searches() -> None:
    from wastseg.ambiguous import _rings, _shrink_steps, _shrink_steps_uf

    seen = set()
    for seed in range(6):
        rng = np.random.default_rng(seed)
        n = 80
        dens = [0.03, 0.06][seed % 2]
        a = sparse.random(n, n, density=dens, random_state=seed, format="csr")
        a = ((a + a.T) > 0).tocsr()
        g = (a.indptr.astype(np.int64), a.indices.astype(np.int64))
        in_mask = rng.random(n) < 0.85
        nodes = np.flatnonzero(in_mask)
        area = rng.integers(1, 100, n)
        for trial in range(10):
            initial = in_mask & (rng.random(n) < [0.1, 0.3, 0.6][trial % 3])
            if initial.sum() < 2:
                continue
            density = rng.integers(0, [3, 9][trial % 2], n) / 8.0  # ties at the thresholds
            top = float(density[initial].max())
            for max_exp in (0, 1, 4):
                for min_sp in (1, 3):
                    args = (nodes, initial, in_mask, density, area, top, max_exp, min_sp)
                    want = _shrink_steps(*g, *args)
                    _, _, _, parent, size, added, eff = _rings(
                        *g, nodes, initial, in_mask, max_exp, min_sp
                    )
                    got = _shrink_steps_uf(
                        *g, parent, size, added, eff, nodes, initial, density, area, top,
                        max_exp, min_sp,
                    )  # fmt: skip
                    np.testing.assert_array_equal(got[0], want[0])
                    np.testing.assert_array_equal(got[1], want[1])
                    seen.update(int(v) for v in want[0][1:])
    # steps skipped (empty or whole core), steps that leave one part and steps that split
    assert {-1, 1}.issubset(seen) and max(seen) >= 2


@pytest.mark.parametrize("seed", range(4))
def test_pairs_match_numpy_unique_of_the_edge_codes(seed) -> None:
    from wastseg.relabel import _pairs

    rng = np.random.default_rng(seed)
    n = 50
    a = sparse.random(n, n, density=0.1, random_state=seed, format="csr")
    a = ((a + a.T) > 0).tocsr()
    indptr, indices = a.indptr.astype(np.int64), a.indices.astype(np.int64)
    comp = rng.integers(-1, 4, n).astype(np.int64)
    sp_body = np.where(rng.random(n) < 0.5, rng.integers(1, 5, n), 0).astype(np.int32)
    if seed == 0:
        sp_body[:] = 0  # no pair at all
    src = np.repeat(np.arange(n), np.diff(indptr))
    keep = (comp[src] >= 0) & (sp_body[indices] > 0)
    pairs = np.unique(comp[src[keep]] * (n + 1) + indices[keep])
    pc, pd = _pairs(indptr, indices, comp, sp_body)
    assert pc.dtype == pd.dtype == np.int64 and (pc.size > 0) == (seed != 0)
    np.testing.assert_array_equal(pc, pairs // (n + 1))
    np.testing.assert_array_equal(pd, pairs % (n + 1))


@pytest.mark.parametrize("shape", [(1, 1), (4, 7), (23, 31)])
def test_gather_matches_nonzero_and_fancy_indexing(shape) -> None:
    from wastseg.relabel import _gather

    rng = np.random.default_rng(shape[1])
    spl = rng.integers(1, 12, shape).astype(np.int32)
    big = np.zeros((shape[0] + 2, shape[1] + 5), bool)  # a strided view, as in the pipeline
    big[1:-1, 2:-3] = rng.random(shape) < 0.4
    amb = big[1:-1, 2:-3]
    comp = rng.integers(0, 5, 11).astype(np.int64)
    pixel_lab = rng.random(shape + (3,)).astype(np.float32)
    pixel_depth = rng.random(shape).astype(np.float32) * 1000
    got = _gather(amb, np.count_nonzero(amb), spl, comp, pixel_lab, pixel_depth, 30, 17)
    ys, xs = np.nonzero(amb)
    want = (
        ys,
        xs,
        comp[spl[ys, xs] - 1],
        pixel_lab[ys, xs],
        pixel_depth[ys, xs],
        np.stack([xs + 17, ys + 30], axis=1).astype(np.float32),
    )
    for g, w in zip(got, want, strict=True):
        assert g.dtype == w.dtype
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("seed", range(8))
def test_expand_rings_match_growing_and_searching_each_step(seed) -> None:
    from wastseg.ambiguous import _expand, _grow_in, _parts

    rng = np.random.default_rng(seed)
    n = 80
    a = sparse.random(n, n, density=[0.03, 0.06][seed % 2], random_state=seed, format="csr")
    a = ((a + a.T) > 0).tocsr()
    indptr, indices = a.indptr.astype(np.int64), a.indices.astype(np.int64)
    in_mask = rng.random(n) < 0.85
    nodes = np.flatnonzero(in_mask)
    rim = rng.random(n) < 0.3
    seen = set()
    for trial in range(12):
        initial = in_mask & (rng.random(n) < [0.02, 0.1, 0.3][trial % 3])
        for max_exp in (0, 1, 4):
            for min_sp in (1, 3):
                region = initial.copy()  # Eq. 4-5 step by step, as before the rings
                parts = _parts(indptr, indices, nodes, region, in_mask, min_sp)
                x = 0
                while parts < 2 and x < max_exp:
                    grown = _grow_in(indptr, indices, nodes, region, in_mask)
                    if grown.sum() == region.sum():
                        break
                    region, x = grown, x + 1
                    parts = _parts(indptr, indices, nodes, region, in_mask, min_sp)
                got = _expand(indptr, indices, nodes, initial, in_mask, rim, max_exp, min_sp, False)
                np.testing.assert_array_equal(got[0], region)
                assert (got[1], got[2]) == (parts, x)
                seen.add((min(parts, 2), x))
    assert len(seen) >= 3  # splits, no splits, several step counts


@pytest.mark.parametrize("seed", range(4))
def test_expand_and_shrink_match_its_parts_and_numpy(seed) -> None:
    from wastseg.ambiguous import _expand, _expand_and_shrink, _shrink_steps

    rng = np.random.default_rng(seed)
    n = 70
    a = sparse.random(n, n, density=0.05, random_state=seed, format="csr")
    a = ((a + a.T) > 0).tocsr()
    g = (a.indptr.astype(np.int64), a.indices.astype(np.int64))
    in_mask = rng.random(n) < 0.9
    nodes = np.flatnonzero(in_mask)
    rim = rng.random(n) < 0.3
    density = rng.integers(0, 5, n) / 4.0
    area = rng.integers(1, 100, n)
    for trial in range(10):
        initial = in_mask & (rng.random(n) < [0.03, 0.2][trial % 2])
        if not initial.any():
            continue
        for shrink, rim_close in ((True, False), (False, False), (True, True)):
            got = _expand_and_shrink(
                *g, nodes, initial, in_mask, rim, density, area, 4, 3, rim_close, shrink
            )
            region, parts, x = _expand(*g, nodes, initial, in_mask, rim, 4, 3, rim_close)
            np.testing.assert_array_equal(got[0], region)
            assert got[1:5] == (parts, x, initial.sum(), density[initial].max())
            if parts < 2 and shrink and initial.sum() > 1:
                want = _shrink_steps(*g, nodes, initial, in_mask, density, area, got[4], 4, 3)
            else:
                want = (np.full(5, -1), np.zeros(5))
            np.testing.assert_array_equal(got[5], want[0])
            np.testing.assert_array_equal(got[6], want[1])
            assert got[7] == area[region].sum()
            np.testing.assert_array_equal(got[8], np.flatnonzero(initial) + 1)
            np.testing.assert_array_equal(got[9], np.flatnonzero(region) + 1)


@pytest.mark.parametrize("seed", range(30))
def test_flood_pieces_equals_per_label_4_connected_labelling(seed) -> None:
    from scipy import ndimage

    from wastseg.labels import flood_pieces, largest_pieces

    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(1, 25, 2))
    labels = rng.integers(0, 1 + seed % 4, (h, w)).astype(np.int32)
    blocked = rng.random((h, w)) < 0.2 * (seed % 3)
    use = bool(seed % 2)
    piece, size, owner, firsts = flood_pieces(labels, blocked, use)
    want = np.zeros((h, w), np.int64)
    pieces = []  # (first flat index, mask, label)
    four = ndimage.generate_binary_structure(2, 1)
    for v in np.unique(labels[labels > 0]):
        comp, k = ndimage.label((labels == v) & ~(blocked & use), four)
        for c in range(1, k + 1):
            m = comp == c
            pieces.append((int(np.flatnonzero(m.ravel())[0]), m, int(v)))
    pieces.sort(key=lambda t: t[0])
    for i, (_, m, _) in enumerate(pieces, 1):
        want[m] = i
    np.testing.assert_array_equal(piece, want)
    assert size.tolist() == [0] + [int(m.sum()) for _, m, _ in pieces]
    assert owner.tolist() == [0] + [v for _, _, v in pieces]
    assert firsts.tolist() == [0] + [f for f, _, _ in pieces]
    if len(pieces):
        main = largest_pieces(size, owner)
        for v in range(1, owner.max() + 1):
            mine = [i for i, (_, _, u) in enumerate(pieces, 1) if u == v]
            best = max(mine, key=lambda i: (size[i], -i)) if mine else 0
            assert main[v] == best


@pytest.mark.parametrize("seed", range(5))
def test_line_fit_is_polyfits_line(seed) -> None:
    rng = np.random.default_rng(seed)
    t = rng.normal(0, 40, 500)
    z = 1150 + 0.3 * t + rng.normal(0, 2, 500)
    z[rng.random(500) < 0.3] = np.nan
    ok = np.isfinite(z)
    np.testing.assert_allclose(
        occlusion._line_fit(t, z), np.polyfit(t[ok], z[ok], 1), rtol=1e-9, atol=1e-9
    )
    assert occlusion._line_fit(t[:12], np.where(np.arange(12) < 3, z[:12], np.nan)) is None
    flat = np.full(20, 5.0) + rng.random(20) * 0.5  # a span under 1 px
    assert occlusion._line_fit(flat, np.full(20, 1100.0)) is None


def _aligned_pair(a, b, cos_min) -> bool:  # noqa: ANN001
    """The scalar test the batched :func:`occlusion._aligned` replaced."""
    if abs(float(a.axis @ b.axis)) < cos_min:
        return False
    wide = max(a.width, b.width)
    if wide <= 0 or min(a.width, b.width) < occlusion.WIDTH_RATIO * wide:
        return False
    for s, t in ((a, b), (b, a)):
        normal = np.array([-s.axis[1], s.axis[0]])
        if abs(float((t.centre - s.centre) @ normal)) > occlusion.MAX_OFFSET_WIDTHS * wide:
            return False
    return True


@pytest.mark.parametrize("seed", range(4))
def test_batched_alignment_is_the_pairwise_test(seed) -> None:
    rng = np.random.default_rng(seed)
    parts = []
    for k in range(30):
        ang = rng.choice([0.0, 0.05, 0.1, 1.2]) + rng.normal(0, 0.05)
        axis = np.array([np.cos(ang), np.sin(ang)])
        centre = rng.uniform(0, 300, 2) if k % 3 else np.array([150.0, 40.0 * k % 300])
        width = float(rng.choice([0.0, 10.0, 14.0, 30.0]))
        parts.append(occlusion._Part(k + 1, 600, centre, axis, width, np.zeros(4, int)))
    cos_min = np.cos(np.radians(12.0))
    got = occlusion._aligned(parts, cos_min)
    want = np.array([[_aligned_pair(a, b, cos_min) for b in parts] for a in parts])
    np.testing.assert_array_equal(got, want)
    assert 0 < want.sum() < want.size  # both answers occur
