"""Join touching segments that are one surface (beyond the paper; docs/algorithm.md, "One
surface").

An accepted ambiguous region can cover most of an object: a plank tilted across stones, whose
inner edges at both ends start regions that the joint evaluation accepts. The relabeling then
shares the plank out among the bodies left inside it, in bands of depth, and the plank comes
out as three or four segments whose common boundaries cross no depth edge. Two objects that
touch meet at a depth step or a crease, and the depth edge map E_m runs along it.

Two segments are joined when their common boundary (pairs of 4-adjacent pixels, one of each)
is at least :data:`MIN_BOUNDARY_PX` long and

- at most ``merge_max_edge_share`` of its pairs touch E_m (dilated by one pixel), counting
  only the pairs farther than :data:`JUNCTION_PX` from the background and from every third
  segment when there are :data:`MIN_STEP_PAIRS` of them (where the boundary meets the object's
  outline or another object, the edges there are theirs),
- the median depth step across it, over the pairs with depth on both sides, is at most
  ``merge_max_step_mm``, and
- the least-squares planes of the two segments' pixels within :data:`BAND_PX` of it (in
  metric units: the slopes are scaled by the focal length and the boundary's depth) meet at an
  angle of at most ``merge_max_angle_deg``: one surface bends little across a boundary, while
  a box's top and the side of the box on it meet at a crease that the edge map may have missed.

The decisions use the segments as they are; joins are transitive. The new labels are not
consecutive.

Examples
--------
>>> import numpy as np
>>> from wastseg.params import RefineParams
>>> labels = np.zeros((20, 30), np.int32); labels[4:16, 3:15] = 1; labels[4:16, 15:27] = 2
>>> depth = np.full(labels.shape, 1200.0); depth[4:16, 3:27] = 1150.0  # one flat top
>>> edges = np.zeros(labels.shape, bool)
>>> out = merge_surfaces(labels, edges, depth, 575.0, RefineParams())
>>> sorted(np.unique(out).tolist())
[0, 1]
>>> edges[4:16, 15] = True  # a depth edge along the boundary: two objects
>>> sorted(np.unique(merge_surfaces(labels, edges, depth, 575.0, RefineParams())).tolist())
[0, 1, 2]
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from wastseg.labels import Joins, apply_lut, check_shapes
from wastseg.params import RefineParams

#: Shortest common boundary (4-adjacent pixel pairs) that is looked at.
MIN_BOUNDARY_PX = 8
#: Fewest pairs with depth on both sides for the step test.
MIN_STEP_PAIRS = 4
#: Width (px, Chebyshev) of the band on each side of the boundary whose planes are compared.
BAND_PX = 5
#: Fewest pixels with depth on each side for a plane.
MIN_PLANE_PX = 10
#: Pairs within this many px (Chebyshev) of the background or a third segment are junction
#: pairs, left out of the edge share.
JUNCTION_PX = 2


def merge_surfaces(
    labels: np.ndarray,
    edges: np.ndarray,
    depth_mm: np.ndarray,
    focal_px: float,
    p: RefineParams,
) -> np.ndarray:
    """Join touching segments whose common boundary crosses no depth edge, step or crease.

    Parameters
    ----------
    labels : (H, W) integer ndarray
        0 = background.
    edges : (H, W) bool ndarray
        The depth edge map E_m.
    depth_mm : (H, W) float ndarray
        Depth in mm, 0 = unknown.
    focal_px : float
        Focal length in pixels (turns a plane's slope per pixel into a metric slope).
    p : RefineParams
        ``merge_surfaces``, ``merge_max_edge_share``, ``merge_max_step_mm`` and
        ``merge_max_angle_deg``.

    Returns
    -------
    (H, W) int32 ndarray
        Each joined group takes its smallest label; other labels are unchanged.

    Raises
    ------
    ValueError
        If the shapes differ.
    """
    labels = np.asarray(labels)
    check_shapes(labels=labels, edges=edges, depth_mm=depth_mm)
    out = labels.astype(np.int32, copy=True)
    if not p.merge_surfaces:
        return out
    n = int(out.max()) + 1
    if n < 3:
        return out
    z = np.ascontiguousarray(depth_mm)
    if z.dtype not in (np.float32, np.float64):
        z = z.astype(np.float64)
    pairs = _boundary_pairs(out, np.ascontiguousarray(edges, bool), z, n)
    if pairs is None:
        return out
    code, on_edge, junction, za, zb, ys, xs = pairs
    groups, counts, share, order, starts = _groups(code, on_edge, junction, MIN_STEP_PAIRS)
    joins = Joins(n)
    for g in np.flatnonzero((counts >= MIN_BOUNDARY_PX) & (share <= p.merge_max_edge_share)):
        idx = order[starts[g] : starts[g + 1]]
        a, b = za[idx], zb[idx]
        ok = (a > 0) & (b > 0)
        if np.count_nonzero(ok) < MIN_STEP_PAIRS:
            continue
        if np.median(np.abs(a[ok] - b[ok])) > p.merge_max_step_mm:
            continue
        u, v = divmod(int(groups[g]), n)
        angle = _crease_deg(out, z, ys[idx], xs[idx], u, v, focal_px / np.median(a[ok]))
        if angle is None or angle > p.merge_max_angle_deg:
            continue
        joins.join(u, v)
    if joins.joined().size == 0:
        return out
    return apply_lut(out, joins.lut())


def _boundary_pairs(
    labels: np.ndarray, edges: np.ndarray, z: np.ndarray, n: int
) -> tuple[np.ndarray, ...] | None:
    """Every pair of 4-adjacent pixels of two different segments: the pair's code
    ``min * n + max`` (``n``: the largest label + 1), whether it touches an edge (3x3 round
    either pixel), whether it is a junction pair (a label other than the two within
    JUNCTION_PX of its first pixel), both depths and the first pixel's y, x (horizontal pairs
    first, then vertical, each in raster order)."""
    m_h, m_v = _count_pairs(labels)
    m = m_h + m_v
    if m == 0:
        return None
    code = np.empty(m, np.int64)
    on_edge = np.empty(m, np.bool_)
    junction = np.empty(m, np.bool_)
    za, zb = np.empty(m, z.dtype), np.empty(m, z.dtype)
    ys, xs = np.empty(m, np.int64), np.empty(m, np.int64)
    n = np.int64(n)
    _fill_pairs(labels, edges, z, n, m_h, code, on_edge, junction, za, zb, ys, xs, JUNCTION_PX)
    return code, on_edge, junction, za, zb, ys, xs


@njit(cache=True, nogil=True)
def _count_pairs(labels):
    """How many horizontal and how many vertical pairs of 4-adjacent pixels of two different
    segments there are."""
    h, w = labels.shape
    m_h = 0
    m_v = 0
    for y in range(h):
        for x in range(w):
            a = labels[y, x]
            if a == 0:
                continue
            if x + 1 < w and labels[y, x + 1] != a and labels[y, x + 1] != 0:
                m_h += 1
            if y + 1 < h and labels[y + 1, x] != a and labels[y + 1, x] != 0:
                m_v += 1
    return m_h, m_v


@njit(cache=True, nogil=True)
def _groups(code, on_edge, junction, min_step_pairs):
    """The boundaries: the pairs' distinct codes (ascending), how many pairs each has, its edge
    share (of the pairs that are not junction pairs when there are ``min_step_pairs`` of
    them, else of all), the pairs' indices grouped by boundary (ascending within each) and
    where each boundary's run of them starts ((k + 1,), the last entry: all pairs)."""
    m = code.size
    srt = np.sort(code)
    k = 1
    for i in range(1, m):
        k += srt[i] != srt[i - 1]
    groups = np.empty(k, np.int64)
    groups[0] = srt[0]
    j = 0
    for i in range(1, m):
        if srt[i] != srt[i - 1]:
            j += 1
            groups[j] = srt[i]
    where = np.searchsorted(groups, code)
    counts = np.zeros(k, np.int64)
    n_edge = np.zeros(k, np.int64)
    n_inner = np.zeros(k, np.int64)
    n_edge_inner = np.zeros(k, np.int64)
    for i in range(m):
        g = where[i]
        counts[g] += 1
        n_edge[g] += on_edge[i]
        if not junction[i]:
            n_inner[g] += 1
            n_edge_inner[g] += on_edge[i]
    share = np.empty(k, np.float64)
    for g in range(k):
        if n_inner[g] >= min_step_pairs:
            share[g] = np.float64(n_edge_inner[g]) / np.float64(max(n_inner[g], 1))
        else:
            share[g] = np.float64(n_edge[g]) / np.float64(counts[g])
    starts = np.zeros(k + 1, np.int64)
    for g in range(k):
        starts[g + 1] = starts[g] + counts[g]
    fill = starts[:-1].copy()
    order = np.empty(m, np.int64)
    for i in range(m):
        order[fill[where[i]]] = i
        fill[where[i]] += 1
    return groups, counts, share, order, starts


@njit(cache=True, nogil=True)
def _near_edge(edges, y, x):
    h, w = edges.shape
    for yy in range(max(y - 1, 0), min(y + 2, h)):
        for xx in range(max(x - 1, 0), min(x + 2, w)):
            if edges[yy, xx]:
                return True
    return False


@njit(cache=True, nogil=True)
def _third_near(labels, y, x, a, b, r):
    """Whether a label other than ``a`` and ``b`` (the background included) lies within ``r``
    px (Chebyshev) of (y, x)."""
    h, w = labels.shape
    for yy in range(max(y - r, 0), min(y + r + 1, h)):
        for xx in range(max(x - r, 0), min(x + r + 1, w)):
            v = labels[yy, xx]
            if v != a and v != b:
                return True
    return False


@njit(cache=True, nogil=True)
def _fill_pairs(labels, edges, z, n, m_h, code, on_edge, junction, za, zb, ys, xs, r):
    """Fill the pairs in one raster pass: the horizontal ones from index 0, the vertical ones
    from ``m_h`` (how many horizontal pairs there are), each kind in raster order."""
    h, w = labels.shape
    nxt = np.array([0, m_h])  # the next entry of each kind
    for y in range(h):
        for x in range(w):
            a = labels[y, x]
            if a == 0:
                continue
            for dy, dx in ((0, 1), (1, 0)):
                if y + dy >= h or x + dx >= w:
                    continue
                b = labels[y + dy, x + dx]
                if b == 0 or b == a:
                    continue
                k = nxt[dy]
                nxt[dy] += 1
                code[k] = min(a, b) * n + max(a, b)
                on_edge[k] = _near_edge(edges, y, x) or _near_edge(edges, y + dy, x + dx)
                junction[k] = _third_near(labels, y, x, a, b, r)
                za[k] = z[y, x]
                zb[k] = z[y + dy, x + dx]
                ys[k] = y
                xs[k] = x


def _crease_deg(
    labels: np.ndarray,
    z: np.ndarray,
    ys: np.ndarray,
    xs: np.ndarray,
    u: int,
    v: int,
    per_mm: float,
) -> float | None:
    """Angle (deg) between the planes of segments u and v within BAND_PX of the boundary
    pixels (ys, xs); None if a side has too few pixels with depth. ``per_mm`` is pixels per
    mm at the boundary's depth (focal / depth)."""
    h, w = labels.shape
    y0, y1 = max(int(ys.min()) - BAND_PX, 0), min(int(ys.max()) + BAND_PX + 2, h)
    x0, x1 = max(int(xs.min()) - BAND_PX, 0), min(int(xs.max()) + BAND_PX + 2, w)
    seed = np.zeros((y1 - y0, x1 - x0), np.uint8)
    seed[ys - y0, xs - x0] = 1
    k = 2 * BAND_PX + 1
    band = cv2.dilate(seed, np.ones((k, k), np.uint8)) > 0
    lab, zz = labels[y0:y1, x0:x1], z[y0:y1, x0:x1]
    normals = []
    for label in (u, v):
        py, px = np.nonzero(band & (lab == label) & (zz > 0))
        if py.size < MIN_PLANE_PX:
            return None
        design = np.column_stack([px, py, np.ones(py.size)]).astype(np.float64)
        coef = np.linalg.lstsq(design, zz[py, px], rcond=None)[0]
        normals.append(np.array([-coef[0] * per_mm, -coef[1] * per_mm, 1.0]))
    cos = normals[0] @ normals[1] / (np.linalg.norm(normals[0]) * np.linalg.norm(normals[1]))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
