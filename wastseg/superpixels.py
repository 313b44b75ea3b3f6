"""SLIC superpixels per local mask (paper §3.3, DESIGN §5.4), their features and adjacency.

Every local mask gets its own SLIC run: centres are seeded on a regular grid of step
``S = sqrt(area / n)`` inside the mask, with ``n = area / px_per_superpixel`` (so "an effective
part has 7 superpixels" means the same area in every blob), and a pixel may only join a centre
of its own local mask, which is SLIC on the masked crop. The feature image is CIE-LAB plus a
weighted depth channel (1 LAB unit per mm at ``depth_weight = 1``). Colour is smoothed with a
Gaussian of ``sigma`` on the 8-bit RGB before the LAB conversion (the belt's colour reaches ~2
sigma px into a rim; a foreground-normalised LAB blur cost 2 ms more a frame and measured no
better); depth is smoothed by a Gaussian normalised over the valid foreground pixels, which
also fills holes without letting the belt's depth in. SLIC itself is a compact numba kernel
(the cost driver of the pipeline: skimage's ``slic`` on masked crops takes 60-200 ms a frame,
this a few ms) followed by Achanta's connectivity enforcement, so every superpixel is one
4-connected piece inside one local mask.

Examples
--------
>>> import numpy as np
>>> from wastseg.params import SlicParams
>>> rgb = np.full((40, 60, 3), 120, np.uint8)
>>> depth = np.full((40, 60), 1.2, np.float32)
>>> local = np.zeros((40, 60), np.int32); local[5:35, 5:55] = 1
>>> sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=100))
>>> int(sp.labels[local == 0].max()), sp.n > 10
(0, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import scipy.sparse as sparse
from numba import njit

from wastseg.edges import _float_keys, _median32
from wastseg.labels import grow_box, nonzero_box
from wastseg.params import SlicParams
from wastseg.types import MM_PER_M, invalid_as_zero

#: A connectivity fragment smaller than this share of S^2 joins its neighbour (skimage: 0.5).
MIN_SIZE_FACTOR = 0.3
#: SLIC windows at most this wide (px; ~2 S + 1, S ~ 4.5 px at 20 px a superpixel) are
#: scanned as one fixed-width span of this many columns: whole vectors, no remainder loop.
SLIC_SPAN = 12
#: OpenCV's 8-bit LAB stores L * 255 / 100, a + 128, b + 128.
LAB8_TO_LAB = np.array(
    [[100.0 / 255.0, 0, 0, 0], [0, 1.0, 0, -128.0], [0, 0, 1.0, -128.0]], np.float32
)


@dataclass(frozen=True, eq=False)
class Superpixels:
    """Superpixels of all local masks of one frame, with per-superpixel features.

    Superpixel ``i`` (1-based id in :attr:`labels`) is row ``i - 1`` of every feature array.

    Attributes
    ----------
    labels : (H, W) int32 ndarray
        Superpixel id 1..n, globally unique; 0 outside the foreground.
    n : int
        Number of superpixels.
    lab : (n, 3) float32 ndarray
        Mean smoothed CIE-LAB colour.
    depth_mm : (n,) float32 ndarray
        Mean hole-filled, smoothed depth, millimetres.
    xy : (n, 2) float32 ndarray
        Mean pixel position ``(x, y)``.
    area : (n,) int64 ndarray
        Pixels.
    local : (n,) int32 ndarray
        Local-mask id the superpixel belongs to.
    step_px : (n,) float32 ndarray
        SLIC grid step ``S`` of its local mask, pixels.
    adjacency : (n, n) scipy.sparse.csr_matrix of bool
        Symmetric: superpixels sharing a 4-neighbour pixel edge.
    box : tuple of int
        ``(y0, y1, x0, x1)``: the foreground's bounding box (grown by the smoothing margin),
        the frame region the pixel images below cover.
    pixel_lab : (h, w, 3) float32 ndarray
        The smoothed LAB image of the box the features were computed from (0 off the
        foreground). See :meth:`crop`.
    pixel_depth_mm : (h, w) float32 ndarray
        The hole-filled smoothed depth of the box, millimetres (0 off the foreground).
    """

    labels: np.ndarray
    n: int
    lab: np.ndarray
    depth_mm: np.ndarray
    xy: np.ndarray
    area: np.ndarray
    local: np.ndarray
    step_px: np.ndarray
    adjacency: sparse.csr_matrix
    box: tuple[int, int, int, int]
    pixel_lab: np.ndarray
    pixel_depth_mm: np.ndarray

    def __post_init__(self) -> None:  # cached by the pipeline: a stray write must fail
        for name in ("labels", "lab", "depth_mm", "xy", "area", "local", "step_px"):
            _freeze(getattr(self, name))
        _freeze(self.pixel_lab)
        _freeze(self.pixel_depth_mm)

    def crop(self) -> tuple[slice, slice]:
        """Slices of the frame that :attr:`pixel_lab` and :attr:`pixel_depth_mm` cover."""
        y0, y1, x0, x1 = self.box
        return slice(y0, y1), slice(x0, x1)


def superpixels(
    rgb: np.ndarray,
    depth: np.ndarray,
    local_masks: np.ndarray,
    p: SlicParams,
    box: tuple[int, int, int, int] | None = None,
) -> Superpixels:
    """SLIC superpixels of every local mask, masked to it, with features and adjacency.

    Parameters
    ----------
    rgb : (H, W, 3) uint8 ndarray
        Colour, RGB order.
    depth : (H, W) float32 ndarray
        Depth in metres; 0 marks invalid pixels (filled from valid neighbours for SLIC).
    local_masks : (H, W) integer ndarray
        Local-mask ids 1..N (connected foreground blobs); 0 = background.
    p : SlicParams
        ``px_per_superpixel``, ``compactness``, ``sigma``, ``depth_weight``, ``max_iter``.
    box : (y0, y1, x0, x1), optional
        ``nonzero_box(local_masks, 0)`` when the caller has it (the pipeline finds it once for
        three stages); found here otherwise.

    Returns
    -------
    Superpixels
        Globally unique ids 1..n (0 outside the foreground) and per-superpixel features.

    Raises
    ------
    ValueError
        If the shapes or dtypes of the inputs disagree, or ``local_masks`` has negative ids.
    """
    rgb, depth, local = _validate(rgb, depth, local_masks)
    h, w = local.shape
    pad = int(np.ceil(3 * max(p.sigma, 0.8))) + 1
    box = nonzero_box(local, pad) if box is None else grow_box(box, pad, local.shape)
    if box is None:
        return _empty(local.shape)
    y0, y1, x0, x1 = box
    crop = (slice(y0, y1), slice(x0, x1))
    loc = np.ascontiguousarray(local[crop])
    seeds_y, seeds_x, seed_region, step_of_region, runs = _seeds(loc, p.px_per_superpixel)
    lab, depth_mm = _feature_crop(rgb[crop], depth[crop], loc > 0, p.sigma, runs)
    raw = _slic(
        lab,
        depth_mm,
        np.float32(p.depth_weight),
        loc,
        seeds_y,
        seeds_x,
        seed_region,
        step_of_region[seed_region].astype(np.float32),
        np.float32(p.compactness),
        int(p.max_iter),
        *runs,
    )
    min_size = np.maximum(1, (MIN_SIZE_FACTOR * step_of_region**2)).astype(np.int64)
    sp = np.zeros(loc.shape, np.int32)
    n = int(_enforce_connectivity(raw, loc, min_size, sp, *runs))
    labels = np.zeros((h, w), np.int32)
    labels[crop] = sp
    return _features(labels, sp, n, loc, lab, depth_mm, step_of_region, box, runs)


def _feature_crop(
    rgb: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray,
    sigma: float,
    runs: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    # OpenCV for the filters, one numba pass before and one after them for the per-pixel
    # arithmetic (numpy broadcasting, boolean indexing and single-op cv2 calls cost several
    # ms a frame here); the values are those of the OpenCV expressions they replace. `runs`
    # are the runs of `mask` along the rows in raster order (:func:`_seeds`): the passes
    # that only act on the mask visit them alone.
    rgb = np.ascontiguousarray(rgb)
    if sigma > 0:  # smoothing the 8-bit colour before LAB: a third of the cost of masked LAB
        rgb = cv2.GaussianBlur(rgb, (0, 0), sigma)
    valid, dmm, px = _valid_depth_mm(
        np.ascontiguousarray(depth, np.float32), mask, MM_PER_M, rgb, *runs
    )
    # OpenCV's 8-bit LAB is a function of each pixel alone (the same values in any layout):
    # only the mask's pixels, gathered in raster order, are converted
    lab8 = cv2.cvtColor(px[None], cv2.COLOR_RGB2LAB)[0] if len(px) else px  # one long row
    s = sigma if sigma > 0 else 0.8  # depth holes need a kernel even when colour is unsmoothed
    dnum = cv2.GaussianBlur(dmm, (0, 0), s)
    dden = cv2.GaussianBlur(valid, (0, 0), s)
    lab, filled, n_holes = _finish_features(
        lab8, LAB8_TO_LAB, mask, dnum, dden, dmm, valid, sigma <= 0, *runs
    )
    if n_holes:
        holes = mask & ~(dden > 1e-3)
        filled[holes] = _median_where(dmm, valid)
    return lab, filled


@njit(cache=True, nogil=True)
def _median_where(values, where):
    """``np.median(values[where != 0])`` (float32; 0.0 when ``where`` is all 0; no NaN, and
    the sign of a zero median aside) by the radix selection of
    :func:`wastseg.edges._median32`: the middle order statistic(s), and for an even count
    their float32 sum halved, as numpy's mean of the two computes it."""
    h, w = values.shape
    v = np.empty(h * w + 1, np.float32)  # one gathering pass, without a branch
    n = 0
    for y in range(h):
        for x in range(w):
            v[n] = values[y, x]
            n += where[y, x] != 0
    if n == 0:
        return np.float32(0.0)
    return _median32(_float_keys(v[:n]))


@njit(cache=True, nogil=True)
def _valid_depth_mm(depth, mask, scale, rgb, run_y, run_a, run_b):
    """``valid`` = float32 1/0 (depth > 0 inside ``mask``), ``depth * scale * valid``, and
    the ``rgb`` of the ``mask`` pixels in raster order ((n, 3) uint8), gathered along the
    runs ``run_y``, ``run_a``, ``run_b`` of ``mask`` (raster order)."""
    h, w = depth.shape
    valid = np.empty((h, w), np.float32)
    dmm = np.empty((h, w), np.float32)
    s = np.float32(scale)
    n = 0
    for y in range(h):
        for x in range(w):
            z = depth[y, x]
            m = mask[y, x]
            n += m
            v = np.float32(1.0) if (z > 0 and m) else np.float32(0.0)
            valid[y, x] = v
            dmm[y, x] = (s * z) * v
    px = np.empty((n, 3), np.uint8)
    k = 0
    for e in range(run_y.shape[0]):
        y = run_y[e]
        for x in range(run_a[e], run_b[e]):
            px[k, 0] = rgb[y, x, 0]
            px[k, 1] = rgb[y, x, 1]
            px[k, 2] = rgb[y, x, 2]
            k += 1
    return valid, dmm, px


@njit(cache=True, nogil=True)
def _finish_features(lab8, m, mask, dnum, dden, dmm, valid, keep_valid, run_y, run_a, run_b):
    """LAB in its units from OpenCV's 8-bit LAB of the ``mask`` pixels in raster order
    (``lab8``, (n, 3); ``m``: diagonal scale and offset) and the normalised depth
    ``dnum / max(dden, 1e-3)`` (``dmm`` itself at valid pixels when ``keep_valid``), both 0
    off ``mask``; also the number of mask pixels the depth kernel did not reach (holes).
    Only the runs ``run_y``, ``run_a``, ``run_b`` of ``mask`` (raster order) are visited."""
    h, w = mask.shape
    lab = np.zeros((h, w, 3), np.float32)
    filled = np.zeros((h, w), np.float32)
    m00, m03 = m[0, 0], m[0, 3]
    m11, m13 = m[1, 1], m[1, 3]
    m22, m23 = m[2, 2], m[2, 3]
    eps = np.float32(1e-3)
    holes = 0
    k = 0
    for e in range(run_y.shape[0]):
        y = run_y[e]
        for x in range(run_a[e], run_b[e]):
            lab[y, x, 0] = m00 * np.float32(lab8[k, 0]) + m03
            lab[y, x, 1] = m11 * np.float32(lab8[k, 1]) + m13
            lab[y, x, 2] = m22 * np.float32(lab8[k, 2]) + m23
            k += 1
            d = dden[y, x]
            if keep_valid and valid[y, x] != 0:
                filled[y, x] = dmm[y, x]
            else:
                filled[y, x] = dnum[y, x] / max(d, eps)
            if not d > eps:
                holes += 1
    return lab, filled, holes


def adjacency_pairs(labels: np.ndarray) -> np.ndarray:
    """Unique pairs ``(a, b)``, ``a < b``, of nonzero labels that share a 4-neighbour edge.

    Parameters
    ----------
    labels : (H, W) integer ndarray

    Returns
    -------
    (m, 2) int64 ndarray
    """
    a = np.concatenate([labels[:, :-1].ravel(), labels[:-1, :].ravel()]).astype(np.int64)
    b = np.concatenate([labels[:, 1:].ravel(), labels[1:, :].ravel()]).astype(np.int64)
    keep = (a != b) & (a > 0) & (b > 0)
    lo, hi = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
    if lo.size == 0:
        return np.zeros((0, 2), np.int64)
    base = int(hi.max()) + 1
    code = np.unique(lo * base + hi)
    return np.stack([code // base, code % base], axis=1)


# -- internals ------------------------------------------------------------------------------


def _freeze(a: np.ndarray) -> None:
    a.flags.writeable = False


def _validate(
    rgb: np.ndarray, depth: np.ndarray, local_masks: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rgb, depth, local = np.asarray(rgb), np.asarray(depth), np.asarray(local_masks)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"`rgb` must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if depth.ndim != 2 or depth.shape != rgb.shape[:2]:
        raise ValueError(f"`depth` (shape {depth.shape}) must be (H, W) = {rgb.shape[:2]}")
    if local.shape != depth.shape or not np.issubdtype(local.dtype, np.integer):
        raise ValueError(
            f"`local_masks` (shape {local.shape}, {local.dtype}) must be an integer image "
            f"of shape {depth.shape}"
        )
    if local.size and local.min() < 0:
        raise ValueError("`local_masks` must not contain negative ids")
    depth = invalid_as_zero(depth.astype(np.float32, copy=False))  # NaN, inf, < 0: as 0
    return rgb, depth, np.ascontiguousarray(local, np.int32)


def _seeds(
    local: np.ndarray, px_per_sp: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """Grid seeds inside every local mask; ``step_of_region[r]`` is the grid step of mask r;
    also the runs ``(rows, starts, ends)`` of one nonzero mask id along the rows (raster
    order), found on the way."""
    ys, xs, rs, step, run_y, run_a, run_b = _seed_grid(
        local, int(local.max()) if local.size else 0, float(px_per_sp)
    )
    return ys, xs, rs, step, (run_y, run_a, run_b)


@njit(cache=True, nogil=True)
def _seed_grid(local, nreg, px_per_sp):
    """Per mask r: n = round(area / px_per_sp), S = sqrt(area / n); a grid of step S centred
    in the mask's bounding box, kept where it falls inside the mask; a mask that no grid point
    hits gets one seed at its pixel nearest its centroid. Also returns the runs of one
    nonzero id along the rows (rows, starts, ends; int64, raster order)."""
    h, w = local.shape
    run_y = np.empty(4 * h + 16, np.int64)  # grown by doubling
    run_a = np.empty(4 * h + 16, np.int64)
    run_b = np.empty(4 * h + 16, np.int64)
    nrun = 0
    area = np.zeros(nreg + 1, np.int64)
    y0 = np.full(nreg + 1, h, np.int64)
    x0 = np.full(nreg + 1, w, np.int64)
    y1 = np.zeros(nreg + 1, np.int64)
    x1 = np.zeros(nreg + 1, np.int64)
    sy = np.zeros(nreg + 1)
    sx = np.zeros(nreg + 1)
    for y in range(h):  # per run of one mask along the row: integer sums, exact in float64
        x = 0
        while x < w:
            r = local[y, x]
            a = x
            while x < w and local[y, x] == r:
                x += 1
            if r == 0:
                continue
            if nrun == run_y.shape[0]:
                run_y = _grown(run_y, nrun)
                run_a = _grown(run_a, nrun)
                run_b = _grown(run_b, nrun)
            run_y[nrun], run_a[nrun], run_b[nrun] = y, a, x
            nrun += 1
            k = x - a
            area[r] += k
            sy[r] += y * k
            sx[r] += (a + x - 1) * k // 2
            y0[r] = min(y0[r], y)
            x0[r] = min(x0[r], a)
            y1[r] = max(y1[r], y + 1)
            x1[r] = max(x1[r], x)
    step = np.ones(nreg + 1)
    cap = 0
    for r in range(1, nreg + 1):
        if area[r] > 0:
            n = max(1, int(np.round(area[r] / px_per_sp)))
            step[r] = np.sqrt(area[r] / n)
            cap += int((y1[r] - y0[r]) / step[r] + 2) * int((x1[r] - x0[r]) / step[r] + 2) + 1
    out_y = np.empty(cap, np.int64)
    out_x = np.empty(cap, np.int64)
    out_r = np.empty(cap, np.int32)
    m = 0
    for r in range(1, nreg + 1):
        if area[r] == 0:
            continue
        s = step[r]
        hh = y1[r] - y0[r]
        ww = x1[r] - x0[r]
        first = m
        oy = ((hh - 1) % s) / 2.0
        ox = ((ww - 1) % s) / 2.0
        i = 0
        while oy + i * s < hh:  # x-major order, as np.meshgrid(gy, gx) raveled
            i += 1
        j = 0
        while ox + j * s < ww:
            j += 1
        for b in range(j):
            xx = x0[r] + int(np.round(ox + b * s))
            for a in range(i):
                yy = y0[r] + int(np.round(oy + a * s))
                if yy < h and xx < w and local[yy, xx] == r:
                    out_y[m] = yy
                    out_x[m] = xx
                    out_r[m] = r
                    m += 1
        if m == first:  # thin or ring-shaped: the mask pixel nearest its centroid
            cy, cx = sy[r] / area[r], sx[r] / area[r]
            best = np.inf
            for y in range(y0[r], y1[r]):
                for x in range(x0[r], x1[r]):
                    if local[y, x] == r:
                        d = (y - cy) ** 2 + (x - cx) ** 2
                        if d < best:
                            best = d
                            out_y[m], out_x[m] = y, x
            out_r[m] = r
            m += 1
    return out_y[:m], out_x[:m], out_r[:m], step, run_y[:nrun], run_a[:nrun], run_b[:nrun]


@njit(cache=True, nogil=True)
def _grown(a, n):
    """``a`` (its first ``n`` entries) in an array twice as long."""
    b = np.empty(2 * a.shape[0], a.dtype)
    b[:n] = a[:n]
    return b


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _slic(
    lab, depth_mm, wd, region, seeds_y, seeds_x, seed_region, step, compactness, max_iter,
    run_y, run_a, run_b,
):  # fmt: skip
    """SLIC on features (L, a, b, wd * depth_mm); a pixel only joins centres of its region.

    Distance ``|f - f_k|^2 + (m / S)^2 |p - p_k|^2`` over a +-S window (Achanta et al.).
    Returns the raw centre index per pixel (-1 outside every region or never reached).

    The four features are first copied to four float64 planes (exact: the float32 values,
    ``wd * depth`` rounded to float32 as before), and every window row is one branch-free
    loop over contiguous planes (which the compiler vectorises): the distance, the same
    expression value for value, compared with the float32 best so far and selected, not
    branched on. A window at most :data:`SLIC_SPAN` columns wide (nearly all of them) is
    scanned as a span of exactly that many columns holding it (shifted left at the crop's
    right edge), the columns outside the window selected out like pixels of other regions:
    a loop of constant length, whole vectors without a remainder loop, the same distances
    and selections at the window's pixels. The centres' update after the last assignment is
    skipped (nothing reads it). Only the runs of region pixels (``run_y``, ``run_a``,
    ``run_b``: rows, starts, ends, in raster order, as :func:`_seeds` finds them) are
    labelled: the distances are reset and the centre sums taken there only.
    """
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
    dist = np.full((h, w), np.inf, np.float32)  # off the runs, only ever rewritten as is
    sums = np.zeros((k, 6), np.float64)
    counts = np.zeros(k, np.int64)
    # the runs of region pixels along the rows (``run_y``, ``run_a``, ``run_b``, raster
    # order, e.g. those of one region each): only they are ever labelled (a centre's window
    # compares and selects at its region's pixels only)
    for it in range(max_iter):
        if it > 0:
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
            if m <= SLIC_SPAN and w >= SLIC_SPAN:
                xs = min(xa, w - SLIC_SPAN)  # the span [xs, xs + SLIC_SPAN) holds the window
                xe = xs + SLIC_SPAN
                for y in range(ya, yb):
                    dy2 = (y - yi) ** 2
                    g0, g1, g2, g3 = f0[y, xs:xe], f1[y, xs:xe], f2[y, xs:xe], f3[y, xs:xe]
                    rr, dr, lr = region[y, xs:xe], dist[y, xs:xe], label[y, xs:xe]
                    for t in range(SLIC_SPAN):
                        x = t + xs
                        t0 = g0[t] - c0
                        t1 = g1[t] - c1
                        t2 = g2[t] - c2
                        t3 = g3[t] - c3
                        d = ((x - ci) ** 2 + dy2) * wsp + t0 * t0 + t1 * t1 + t2 * t2 + t3 * t3
                        o = dr[t]
                        better = (rr[t] == r) & (d < o) & (x >= xa) & (x < xb)
                        dr[t] = np.float32(d) if better else o
                        lr[t] = np.int32(i) if better else lr[t]
                continue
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
        if it == max_iter - 1:  # the centres' last update would be read by no assignment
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


@njit(cache=True, nogil=True)
def _centre_sums(label, f0, f1, f2, f3, sums, counts, run_y, run_a, run_b):
    """Add every labelled pixel's y, x and features (planes ``f0`` .. ``f3``) to its centre's
    ``sums`` and ``counts``, in raster order (strict IEEE arithmetic: no fast-math); only
    the runs ``run_y``, ``run_a``, ``run_b`` of region pixels can hold labels.

    Per run of one label along a row its sums are held in registers: the additions are the
    per-pixel ones in the same order (identical sums), without a store and reload of every
    running sum at every pixel."""
    for e in range(run_y.shape[0]):
        y = run_y[e]
        w = run_b[e]
        lr = label[y]
        r0, r1, r2, r3 = f0[y], f1[y], f2[y], f3[y]
        x = run_a[e]
        while x < w:
            i = lr[x]
            if i < 0:
                x += 1
                continue
            c = counts[i]
            s0, s1, s2 = sums[i, 0], sums[i, 1], sums[i, 2]
            s3, s4, s5 = sums[i, 3], sums[i, 4], sums[i, 5]
            while x < w and lr[x] == i:
                c += 1
                s0 += y
                s1 += x
                s2 += r0[x]
                s3 += r1[x]
                s4 += r2[x]
                s5 += r3[x]
                x += 1
            counts[i] = c
            sums[i, 0], sums[i, 1], sums[i, 2] = s0, s1, s2
            sums[i, 3], sums[i, 4], sums[i, 5] = s3, s4, s5


@njit(cache=True, nogil=True)
def _enforce_connectivity(raw, region, min_size, out, run_y, run_a, run_b):
    """4-connected pieces of equal raw label inside one region; small ones join a neighbour.

    Achanta's scan: a piece smaller than ``min_size[region]`` joins the piece met before it;
    a small piece met first in its region (no earlier neighbour) joins any neighbour in a
    second pass. Ids are then made consecutive 1..n; returns n. ``out`` must be 0; the scans
    visit only the runs ``run_y``, ``run_a``, ``run_b`` of region pixels (raster order, as
    :func:`_seeds` finds them): elsewhere ``out`` stays 0.
    """
    h, w = raw.shape
    y0, y1, x0, x1 = 0, h, 0, w
    stack_y = np.empty(h * w, np.int32)
    stack_x = np.empty(h * w, np.int32)
    dy = (-1, 1, 0, 0)
    dx = (0, 0, -1, 1)
    next_id = 1
    late_y = []
    late_x = []
    for e in range(run_y.shape[0]):  # the region pixels in raster order
        y = run_y[e]
        for x in range(run_a[e], run_b[e]):
            r = region[y, x]
            if r == 0 or out[y, x] != 0:
                continue
            orig = raw[y, x]
            adjacent = 0
            out[y, x] = next_id
            stack_y[0] = y
            stack_x[0] = x
            n = 1
            head = 0
            while head < n:
                py = stack_y[head]
                px = stack_x[head]
                head += 1
                for q in range(4):
                    ny = py + dy[q]
                    nx = px + dx[q]
                    if ny < y0 or ny >= y1 or nx < x0 or nx >= x1 or region[ny, nx] != r:
                        continue
                    o = out[ny, nx]
                    if o == 0 and raw[ny, nx] == orig:
                        out[ny, nx] = next_id
                        stack_y[n] = ny
                        stack_x[n] = nx
                        n += 1
                    elif o != 0 and o != next_id and adjacent == 0:
                        adjacent = o
            if n < min_size[r] and adjacent > 0:
                for t in range(n):
                    out[stack_y[t], stack_x[t]] = adjacent
            else:
                if n < min_size[r]:
                    late_y.append(y)
                    late_x.append(x)
                next_id += 1
    # second pass: small first-met pieces join any neighbouring piece of their region
    remap = np.arange(next_id, dtype=np.int32)
    for t in range(len(late_y)):
        y = late_y[t]
        x = late_x[t]
        own = out[y, x]
        r = region[y, x]
        stack_y[0] = y
        stack_x[0] = x
        n = 1
        head = 0
        target = 0
        mark = -own
        out[y, x] = mark
        while head < n:
            py = stack_y[head]
            px = stack_x[head]
            head += 1
            for q in range(4):
                ny = py + dy[q]
                nx = px + dx[q]
                if ny < y0 or ny >= y1 or nx < x0 or nx >= x1 or region[ny, nx] != r:
                    continue
                o = out[ny, nx]
                if o == own:
                    out[ny, nx] = mark
                    stack_y[n] = ny
                    stack_x[n] = nx
                    n += 1
                elif o > 0 and target == 0:
                    target = o
        for i in range(n):
            out[stack_y[i], stack_x[i]] = own
        if target > 0 and n < min_size[r]:
            while remap[target] != target:
                target = remap[target]
            remap[own] = target
    # resolve chains and make ids consecutive
    new_id = np.zeros(next_id, np.int32)
    count = 0
    for i in range(1, next_id):
        root = i
        while remap[root] != root:
            root = remap[root]
        if root == i:
            count += 1
            new_id[i] = count
    for i in range(1, next_id):
        root = i
        while remap[root] != root:
            root = remap[root]
        new_id[i] = new_id[root]
    for e in range(run_y.shape[0]):
        y = run_y[e]
        for x in range(run_a[e], run_b[e]):
            out[y, x] = new_id[out[y, x]]
    return count


@njit(cache=True, nogil=True)
def _accumulate(labels, n, local, lab, depth_mm, run_y, run_a, run_b):
    """Per-superpixel sums (area, L, a, b, depth, x, y), region, and adjacency codes; only
    the runs ``run_y``, ``run_a``, ``run_b`` of one local mask (raster order, as
    :func:`_seeds` finds them) hold superpixels."""
    h, w = labels.shape
    sums = np.zeros((n, 7), np.float64)
    region = np.zeros(n, np.int32)
    codes = np.empty(2 * h * w, np.int64)
    m = 0
    for e in range(run_y.shape[0]):
        y = run_y[e]
        x = run_a[e]
        end = run_b[e]  # a superpixel lies in one local mask: its runs end by this
        while x < end:
            v = labels[y, x]
            if v == 0:
                x += 1
                continue
            # a run of one superpixel along the row: its sums stay in registers (the same
            # additions in the same order as pixel by pixel)
            i = v - 1
            s0, s1, s2, s3 = sums[i, 0], sums[i, 1], sums[i, 2], sums[i, 3]
            s4, s5, s6 = sums[i, 4], sums[i, 5], sums[i, 6]
            region[i] = local[y, x]  # a run lies in one local mask
            below = y + 1 < h
            while x < end and labels[y, x] == v:
                s0 += 1.0
                s1 += lab[y, x, 0]
                s2 += lab[y, x, 1]
                s3 += lab[y, x, 2]
                s4 += depth_mm[y, x]
                s5 += x
                s6 += y
                if below:
                    u = labels[y + 1, x]
                    if u != 0 and u != v:
                        c = min(u, v) * (n + 1) + max(u, v)
                        if m == 0 or codes[m - 1] != c:  # runs along a boundary: sort less
                            codes[m] = c
                            m += 1
                x += 1
            sums[i, 0], sums[i, 1], sums[i, 2], sums[i, 3] = s0, s1, s2, s3
            sums[i, 4], sums[i, 5], sums[i, 6] = s4, s5, s6
            # the right neighbour differs only at the run's end (the codes are sorted and
            # deduplicated below, so their order does not matter)
            if x < w and labels[y, x] != 0:
                u = labels[y, x]
                codes[m] = min(u, v) * (n + 1) + max(u, v)
                m += 1
    return sums, region, _unique_codes(codes[:m], n)


@njit(cache=True, nogil=True)
def _unique_codes(codes, n):
    """``np.unique(codes)`` for codes ``a * (n + 1) + b``, 1 <= a < b <= n: a counting sort
    by ``a``, then each ``a``'s few ``b`` sorted and deduplicated in place (no sort of all
    the codes)."""
    m = codes.shape[0]
    start = np.zeros(n + 2, np.int64)
    for e in range(m):
        start[codes[e] // (n + 1) + 1] += 1
    for a in range(1, n + 2):
        start[a] += start[a - 1]
    fill = start[: n + 1].copy()
    b = np.empty(m, np.int64)
    for e in range(m):
        a = codes[e] // (n + 1)
        b[fill[a]] = codes[e] % (n + 1)
        fill[a] += 1
    out = np.empty(m, np.int64)
    k = 0
    for a in range(1, n + 1):
        lo, hi = start[a], start[a + 1]
        for i in range(lo + 1, hi):  # insertion sort: a superpixel has a handful of neighbours
            v = b[i]
            j = i - 1
            while j >= lo and b[j] > v:
                b[j + 1] = b[j]
                j -= 1
            b[j + 1] = v
        for i in range(lo, hi):
            if i == lo or b[i] != b[i - 1]:
                out[k] = a * (n + 1) + b[i]
                k += 1
    return out[:k]


@njit(cache=True, nogil=True)
def _symmetric_csr(codes, n):
    """Canonical CSR structure (int32 ``indptr``, ``indices``; columns sorted in every row) of
    the symmetric 0/1 matrix with an entry at (a, b) and (b, a) for every sorted unique code
    ``(a + 1) * (n + 1) + (b + 1)``, a < b -- what scipy's COO -> CSR conversion gives, without
    its sort. In code order, the entries below the diagonal reach every row by increasing
    column, then those above it."""
    m = codes.shape[0]
    indptr = np.zeros(n + 1, np.int32)
    for e in range(m):
        indptr[codes[e] // (n + 1)] += 1
        indptr[codes[e] % (n + 1)] += 1
    for i in range(1, n + 1):  # row r's count sits at r + 1 (ids are 1-based)
        indptr[i] += indptr[i - 1]
    fill = indptr[:n].copy()
    indices = np.empty(2 * m, np.int32)
    for e in range(m):  # (b, a): rows fill with their smaller neighbours first
        a = codes[e] // (n + 1) - 1
        b = codes[e] % (n + 1) - 1
        indices[fill[b]] = a
        fill[b] += 1
    for e in range(m):
        a = codes[e] // (n + 1) - 1
        b = codes[e] % (n + 1) - 1
        indices[fill[a]] = b
        fill[a] += 1
    return indptr, indices


def _features(
    labels: np.ndarray,
    sp: np.ndarray,
    n: int,
    local: np.ndarray,
    lab: np.ndarray,
    depth_mm: np.ndarray,
    step_of_region: np.ndarray,
    box: tuple[int, int, int, int],
    runs: tuple[np.ndarray, ...],
) -> Superpixels:
    sums, region, codes = _accumulate(sp, n, local, lab, depth_mm, *runs)
    area = sums[:, 0].astype(np.int64)
    mean = sums[:, 1:] / np.maximum(sums[:, :1], 1.0)
    mean[:, 4] += box[2]
    mean[:, 5] += box[0]
    mean = mean.astype(np.float32)
    indptr, indices = _symmetric_csr(codes, n)
    adj = sparse.csr_matrix((np.ones(len(indices), bool), indices, indptr), shape=(n, n))
    return Superpixels(
        labels=labels,
        n=n,
        lab=np.ascontiguousarray(mean[:, 0:3]),
        depth_mm=np.ascontiguousarray(mean[:, 3]),
        xy=np.ascontiguousarray(mean[:, 4:6]),
        area=area,
        local=region,
        step_px=step_of_region[region].astype(np.float32),
        adjacency=adj,
        box=box,
        pixel_lab=lab,
        pixel_depth_mm=depth_mm,
    )


def _empty(shape: tuple[int, int]) -> Superpixels:
    z = np.zeros(0, np.float32)
    return Superpixels(
        labels=np.zeros(shape, np.int32),
        n=0,
        lab=np.zeros((0, 3), np.float32),
        depth_mm=z,
        xy=np.zeros((0, 2), np.float32),
        area=np.zeros(0, np.int64),
        local=np.zeros(0, np.int32),
        step_px=z,
        adjacency=sparse.csr_matrix((0, 0), dtype=bool),
        box=(0, 0, 0, 0),
        pixel_lab=np.zeros((0, 0, 3), np.float32),
        pixel_depth_mm=np.zeros((0, 0), np.float32),
    )
