"""The fast paths of the superpixel and depth-edge kernels give the plain computations' answers
exactly."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from wastseg.superpixels import _centre_sums, _seeds, _slic


@njit(cache=True, nogil=True)
def _region_runs(region):
    """Rows, starts and ends (int64) of the runs of ``region > 0`` along the rows, in
    raster order."""
    h, w = region.shape
    m = 0
    for y in range(h):
        for x in range(w):
            if region[y, x] > 0 and (x == 0 or region[y, x - 1] <= 0):
                m += 1
    run_y = np.empty(m, np.int64)
    run_a = np.empty(m, np.int64)
    run_b = np.empty(m, np.int64)
    e = 0
    for y in range(h):
        x = 0
        while x < w:
            if region[y, x] <= 0:
                x += 1
                continue
            run_y[e], run_a[e] = y, x
            while x < w and region[y, x] > 0:
                x += 1
            run_b[e] = x
            e += 1
    return run_y, run_a, run_b


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _slic_rows(lab, depth_mm, wd, region, seeds_y, seeds_x, seed_region, step, compactness, it):
    """``_slic`` as it was before its fixed-width window span and before it took the runs of
    one mask id from ``_seeds``: every window row one loop over exactly the window's
    columns, on the runs of ``region > 0`` (the reference)."""
    h, w = region.shape
    feat = np.empty((4, h, w), np.float64)
    for y in range(h):
        for x in range(w):
            feat[0, y, x] = lab[y, x, 0]
            feat[1, y, x] = lab[y, x, 1]
            feat[2, y, x] = lab[y, x, 2]
            feat[3, y, x] = wd * depth_mm[y, x]
    f0, f1, f2, f3 = feat[0], feat[1], feat[2], feat[3]
    k = seeds_y.shape[0]
    cy = seeds_y.astype(np.float64)
    cx = seeds_x.astype(np.float64)
    cf = np.empty((k, 4), np.float64)
    for i in range(k):
        for j in range(4):
            cf[i, j] = feat[j, seeds_y[i], seeds_x[i]]
    label = np.full((h, w), -1, np.int32)
    dist = np.full((h, w), np.inf, np.float32)
    sums = np.zeros((k, 6), np.float64)
    counts = np.zeros(k, np.int64)
    run_y, run_a, run_b = _region_runs(region)
    for n in range(it):
        if n > 0:
            for e in range(run_y.shape[0]):
                dist[run_y[e], run_a[e] : run_b[e]] = np.inf
        for i in range(k):
            s = step[i]
            r = seed_region[i]
            wsp = (compactness / s) ** 2
            ya = max(0, int(cy[i] - s))
            yb = min(h, int(cy[i] + s) + 1)
            xa = max(0, int(cx[i] - s))
            xb = min(w, int(cx[i] + s) + 1)
            c0, c1, c2, c3 = cf[i, 0], cf[i, 1], cf[i, 2], cf[i, 3]
            ci, yi = cx[i], cy[i]
            m = xb - xa
            for y in range(ya, yb):
                dy2 = (y - yi) ** 2
                g0, g1, g2, g3 = f0[y, xa:xb], f1[y, xa:xb], f2[y, xa:xb], f3[y, xa:xb]
                rr, dr, lr = region[y, xa:xb], dist[y, xa:xb], label[y, xa:xb]
                for t in range(m):
                    t0 = g0[t] - c0
                    t1 = g1[t] - c1
                    t2 = g2[t] - c2
                    t3 = g3[t] - c3
                    d = ((t + xa - ci) ** 2 + dy2) * wsp + t0 * t0 + t1 * t1 + t2 * t2 + t3 * t3
                    o = dr[t]
                    better = (rr[t] == r) & (d < o)
                    dr[t] = np.float32(d) if better else o
                    lr[t] = np.int32(i) if better else lr[t]
        if n == it - 1:
            break
        sums[:] = 0.0
        counts[:] = 0
        _centre_sums(label, f0, f1, f2, f3, sums, counts, run_y, run_a, run_b)
        for i in range(k):
            if counts[i] > 0:
                cy[i] = sums[i, 0] / counts[i]
                cx[i] = sums[i, 1] / counts[i]
                for j in range(4):
                    cf[i, j] = sums[i, 2 + j] / counts[i]
    return label


def _slic_inputs(rng, shape, px, quantised):
    h, w = shape
    region = np.zeros(shape, np.int32)
    for r in range(1, 4):  # a few overlapping boxes, later ids on top; some touch the border
        y0, x0 = rng.integers(0, h), rng.integers(0, w)
        region[y0 : y0 + rng.integers(1, h + 1), x0 : x0 + rng.integers(1, w + 1)] = r
    region[rng.random(shape) < 0.05] = 0  # pinholes
    lab = rng.random((h, w, 3)).astype(np.float32) * np.float32(60.0)
    depth = (rng.random(shape) * 40 + 1000).astype(np.float32)
    if quantised:  # ties: equal distances from neighbouring centres
        lab = np.round(lab / 10).astype(np.float32) * 10
        depth = np.round(depth / 10).astype(np.float32) * 10
    ys, xs, rs, step, runs = _seeds(region, px)
    return lab, depth, region, ys, xs, rs, step[rs].astype(np.float32), runs


@pytest.mark.parametrize(
    "shape, px",
    [((40, 60), 20), ((30, 11), 20), ((25, 12), 20), ((9, 40), 30), ((50, 70), 200), ((7, 5), 10)],
)
@pytest.mark.parametrize("quantised", [False, True])
def test_slic_span_matches_the_window_rows(shape, px, quantised) -> None:
    # narrow crops (no span), a crop of exactly one span, windows at the right edge (the
    # span shifted left) and wide windows (px 200: S ~ 14, the row loop) all answer alike
    rng = np.random.default_rng(shape[0] * shape[1] + px)
    for _ in range(5):
        lab, depth, region, ys, xs, rs, steps, runs = _slic_inputs(rng, shape, px, quantised)
        if len(ys) == 0:
            continue
        for it in (1, 5):
            args = (lab, depth, np.float32(1.0), region, ys, xs, rs, steps, np.float32(10.0), it)
            np.testing.assert_array_equal(_slic(*args, *runs), _slic_rows(*args))


@pytest.mark.parametrize("n", [1, 2, 3, 5, 64, 1000, 30001])
def test_rank_key_is_the_sorted_keys_entry(n) -> None:
    from wastseg.edges import _rank_key

    rng = np.random.default_rng(n)
    for kind in ("full", "close", "equal", "two", "top-bit", "low-bits"):
        if kind == "full":
            keys = rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32)
        elif kind == "close":  # one narrow bin: the depths of one frame
            keys = (0x44800000 + rng.integers(0, 3000, n)).astype(np.uint32)
        elif kind == "equal":
            keys = np.full(n, 0x3F800000, np.uint32)
        elif kind == "two":
            keys = rng.choice(np.array([7, 2**31 + 7], np.uint32), n)
        elif kind == "top-bit":  # smallest and largest differ in bit 31 only
            keys = np.where(rng.random(n) < 0.5, np.uint32(0), np.uint32(2**31))
        else:
            keys = rng.integers(0, 4, n).astype(np.uint32)
        ref = np.sort(keys)
        ranks = range(n) if n <= 64 else rng.integers(0, n, 40)
        for r in ranks:
            assert _rank_key(keys, int(r)) == ref[r], (kind, r)


def test_seeds_give_the_runs_of_one_mask_id() -> None:
    rng = np.random.default_rng(5)
    region = rng.integers(0, 3, (30, 50)).astype(np.int32)  # many short runs: arrays grow
    region[4:20, 5:40] = 1
    ref = []
    for y in range(region.shape[0]):
        x = 0
        while x < region.shape[1]:
            a = x
            while x < region.shape[1] and region[y, x] == region[y, a]:
                x += 1
            if region[y, a]:
                ref.append((y, a, x))
    runs = _seeds(region, 20)[4]
    assert all(r.dtype == np.int64 for r in runs)
    np.testing.assert_array_equal(np.stack(runs, axis=1), np.array(ref))
