"""Join a side face to the top it hangs from (beyond the paper; docs/algorithm.md, "Side faces").

A camera above the belt sees the sides of an object that face its optical axis. Such a side is
steep, so the depth edge map runs along the crease between it and the object's top, and the
side often comes out as a segment of its own: a strip of 5-15 px along a brick's long edge.
What sets it apart from another object beside the top is where its points lie: a side is a
near-vertical surface below the top's edge, so seen from above, on the belt, every one of its
points lies on that edge. A stone beside a brick, or the visible part of one under a plank,
extends away from the edge by its own width.

A segment ``s`` of at most ``wall_max_px`` px is joined to the neighbour ``n`` it shares the
longest boundary with (4-adjacent pairs, at least :data:`MIN_CONTACT_PX`) when ``n`` is at least
as large and at least :data:`SHARE` of ``s``'s pixels with depth lie, seen from above (camera
x, y in mm: the camera looks down at the belt), within ``wall_max_offset_mm`` of the nearest
pixel of ``n`` within :data:`BAND_PX` px of ``s``. A segment with depth on fewer than
:data:`MIN_DEPTH_SHARE` of its pixels is not judged (its points would be its rim's alone, which
read the top's blurred edge). Joins are transitive; the decisions use the segments as they are.

With heights above the belt (``height_mm``) and ``wall_lean > 0``, a segment that fails that
test is still a side when it hangs from the edge down towards the belt: its points' heights
reach the lower part of the drop (the lowest tenth at most :data:`LOW_REACH` of the edge's
height ``H``), spread over it (interquartile range at least :data:`MIN_SPREAD` ``H``: a flat
neighbour's heights bunch at its own top), and each point lies within ``wall_max_offset_mm +
wall_lean * (H - h)`` of the edge, ``h`` its own height. The sensor's blur mixes the belt into
a side's lower pixels, which back-project outwards in proportion to their drop below the edge.
Only tops at most ``wall_lean_max_mm`` above the belt lean: higher, a top lies on a pile, and
the heights below its edge spread down to the belt over the objects it rests on, as a side's
would.


Examples
--------
>>> import numpy as np
>>> from wastseg.params import RefineParams
>>> camera = (575.0, 575.0, 0.0, 20.0)  # fx, fy, cx, cy: the optical axis at x = 0
>>> depth = np.full((40, 160), 1200.0)  # the belt, 1.2 m away
>>> labels = np.zeros((40, 160), np.int32)
>>> labels[10:30, 100:140] = 1; depth[10:30, 100:140] = 1140.0  # a 60 mm high top
>>> labels[10:30, 95:100] = 2  # its side, facing the axis
>>> x_edge = 100 * 1140.0 / 575.0  # camera x (mm) of the top's edge
>>> depth[10:30, 95:100] = 575.0 * x_edge / np.arange(95, 100)  # straight down to the belt
>>> sorted(np.unique(merge_walls(labels, depth, camera, RefineParams())).tolist())
[0, 1]
>>> depth[10:30, 95:100] = 1160.0  # a flat neighbour: it reaches 8 mm beyond the edge
>>> sorted(np.unique(merge_walls(labels, depth, camera, RefineParams())).tolist())
[0, 1, 2]
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numba import njit

from wastseg.labels import Joins, check_shapes, label_stats
from wastseg.params import RefineParams

#: Shortest common boundary (4-adjacent pixel pairs) between a side and its top.
MIN_CONTACT_PX: Final = 4
#: Width (px, Chebyshev) of the top's band next to the side whose points the side must lie on.
BAND_PX: Final = 2
#: Share of the side's points that must lie within ``wall_max_offset_mm`` of the top's edge.
SHARE: Final = 0.9
#: Fewest side pixels with depth, and fewest band pixels with depth, for a decision.
MIN_POINTS: Final = 3
#: Least share of a side's pixels with depth for a decision: the points of a segment mostly
#: without depth (a dark or wet stone beside a brick) are its rim's, which lie on the edge.
MIN_DEPTH_SHARE: Final = 0.5
#: Leaning sides: the lowest tenth of a side's heights lies below this share of its edge's.
LOW_REACH: Final = 0.35
#: Leaning sides: the interquartile range of a side's heights, as a share of its edge's.
MIN_SPREAD: Final = 0.28


def merge_walls(
    labels: np.ndarray,
    depth_mm: np.ndarray,
    camera: tuple[float, float, float, float],
    p: RefineParams,
    height_mm: np.ndarray | None = None,
) -> np.ndarray:
    """Join each segment that is a side face below its neighbour's edge to that neighbour.

    Parameters
    ----------
    labels : (H, W) integer ndarray
        0 = background.
    depth_mm : (H, W) float ndarray
        Depth in mm, 0 = unknown.
    camera : (fx, fy, cx, cy)
        Pinhole intrinsics in the arrays' pixel coordinates (a crop shifts ``cx``, ``cy``).
    p : RefineParams
        ``wall_max_offset_mm`` (0 = off), ``wall_max_px``, ``wall_lean`` and
        ``wall_lean_max_mm``.
    height_mm : (H, W) float ndarray, optional
        Height above the belt in mm, NaN = unknown; without it only the fixed offset is used.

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
    check_shapes(labels=labels, depth_mm=depth_mm)
    if height_mm is not None:
        check_shapes(labels=labels, height_mm=height_mm)
    lean = p.wall_lean if height_mm is not None else 0.0
    out = labels.astype(np.int32, copy=True)
    if p.wall_max_offset_mm <= 0 or p.wall_max_px <= 0:
        return out
    z = np.asarray(depth_mm)
    boxes, moments = label_stats(out)
    n = len(boxes)  # the largest label + 1
    if n < 3:
        return out
    area = moments[:, 0]
    small = (area > 0) & (area <= p.wall_max_px)
    small[0] = False
    if not small.any():
        return out
    sides = np.flatnonzero(small)
    contacts = _contact_counts(out, sides, boxes, n)
    # each side's top: the neighbour with the most contacts (argmax: the smaller label on a tie)
    tops = contacts.argmax(axis=1)
    most = contacts[np.arange(sides.size), tops]
    keep = (most >= MIN_CONTACT_PX) & (area[tops] >= area[sides])
    fx, fy, cx, cy = (float(v) for v in camera)
    joins = Joins(n)
    h, w = out.shape
    for s, t in zip(sides[keep].tolist(), tops[keep].tolist(), strict=True):
        y0, y1, x0, x1 = boxes[s].tolist()
        y0, y1 = max(y0 - BAND_PX, 0), min(y1 + BAND_PX, h)
        x0, x1 = max(x0 - BAND_PX, 0), min(x1 + BAND_PX, w)
        own, band, points, edge = _side_and_band(
            out[y0:y1, x0:x1], z[y0:y1, x0:x1], s, t, BAND_PX, fx, fy, cx - x0, cy - y0
        )
        if len(points) < max(MIN_POINTS, MIN_DEPTH_SHARE * area[s]) or len(edge) < MIN_POINTS:
            continue
        if _far_count(points, edge, p.wall_max_offset_mm) > (1.0 - SHARE) * len(points):
            if lean <= 0 or not _leans(own, band, height_mm[y0:y1, x0:x1], points, edge, p):
                continue
        joins.join(s, t)
    for s in joins.joined().tolist():
        y0, y1, x0, x1 = boxes[s].tolist()
        crop = out[y0:y1, x0:x1]
        crop[crop == s] = joins.root(s)
    return out


def _leans(
    own: np.ndarray,
    band: np.ndarray,
    height: np.ndarray,
    points: np.ndarray,
    edge: np.ndarray,
    p: RefineParams,
) -> bool:
    """Whether the side's points (``own``; ``points`` seen from above) hang from the edge
    (``band``; ``edge``) down towards the belt (the module docstring's leaning test)."""
    h_side, h_edge = height[own], height[band]
    top, q10, q25, q75 = _spread(h_side, h_edge, MIN_POINTS)
    if not top > 0 or q10 > LOW_REACH * top or q75 - q25 < MIN_SPREAD * top:
        return False  # NaN (too few heights) fails too
    if top > p.wall_lean_max_mm:
        return False  # a top on a pile: the drop below its edge passes what it rests on
    known = np.isfinite(h_side)
    drop = np.maximum(top - np.where(known, h_side, top), 0.0)  # unknown: no drop
    near = _nearest(points, edge) <= p.wall_max_offset_mm + p.wall_lean * drop
    return bool(near.sum() >= SHARE * len(points))


@njit(cache=True, nogil=True)
def _spread(h_side, h_edge, min_points):
    """The median of the finite ``h_edge`` and the 10th, 25th and 75th percentiles of the
    finite ``h_side`` (``np.percentile``'s linear interpolation); NaN when either has fewer than
    ``min_points`` finite values."""
    side = np.sort(h_side[np.isfinite(h_side)])
    edge = np.sort(h_edge[np.isfinite(h_edge)])
    if side.size < min_points or edge.size < min_points:
        return np.nan, np.nan, np.nan, np.nan
    return _quantile(edge, 0.5), _quantile(side, 0.1), _quantile(side, 0.25), _quantile(side, 0.75)


@njit(cache=True, nogil=True, inline="always")
def _quantile(v, q):
    """The q-quantile of sorted ``v``, interpolated linearly between order statistics."""
    x = q * (v.size - 1)
    i = int(np.floor(x))
    j = min(i + 1, v.size - 1)
    return v[i] + (x - i) * (v[j] - v[i])


@njit(cache=True, nogil=True)
def _nearest(points, edge):
    """(m,) distance from each row of ``points`` (m, 2) to the nearest row of ``edge``."""
    out = np.empty(points.shape[0])
    for j in range(points.shape[0]):
        best = np.inf
        for e in range(edge.shape[0]):
            dx, dy = edge[e, 0] - points[j, 0], edge[e, 1] - points[j, 1]
            best = min(best, dx * dx + dy * dy)
        out[j] = np.sqrt(best)
    return out


@njit(cache=True, nogil=True)
def _side_and_band(lab, z, s, t, r, fx, fy, cx, cy):
    """The side's pixels with depth (``lab == s``), the band's (``lab == t`` with depth and a
    pixel of ``s`` within ``r`` px, Chebyshev, inside the crop) as masks, and both as (m, 2)
    camera x, y (mm) in raster order: ``(px - cx) * z / fx``, ``(py - cy) * z / fy``."""
    h, w = lab.shape
    own = np.zeros((h, w), np.bool_)
    band = np.zeros((h, w), np.bool_)
    n_own = 0
    n_band = 0
    for y in range(h):
        for x in range(w):
            if not z[y, x] > 0:  # NaN compares false
                continue
            v = lab[y, x]
            if v == s:
                own[y, x] = True
                n_own += 1
            elif v == t:
                near = False
                for yy in range(max(y - r, 0), min(y + r + 1, h)):
                    for xx in range(max(x - r, 0), min(x + r + 1, w)):
                        if lab[yy, xx] == s:
                            near = True
                            break
                    if near:
                        break
                if near:
                    band[y, x] = True
                    n_band += 1
    points = np.empty((n_own, 2), np.float64)
    edge = np.empty((n_band, 2), np.float64)
    i = 0
    j = 0
    for y in range(h):
        for x in range(w):
            if own[y, x] or band[y, x]:
                d = np.float64(z[y, x])
                gx = (x - cx) * d / fx
                gy = (y - cy) * d / fy
                if own[y, x]:
                    points[i, 0], points[i, 1] = gx, gy
                    i += 1
                else:
                    edge[j, 0], edge[j, 1] = gx, gy
                    j += 1
    return own, band, points, edge


@njit(cache=True, nogil=True)
def _far_count(points, edge, tol):
    """How many of ``points`` (m, 2) lie farther than ``tol`` from every row of ``edge``
    (k, 2): exact, by a grid of ``tol``-sized cells over ``edge`` (a point's neighbours within
    ``tol`` lie in its own cell and the 8 around it)."""
    x0, y0 = edge[:, 0].min(), edge[:, 1].min()
    gx = int((edge[:, 0].max() - x0) / tol) + 1
    gy = int((edge[:, 1].max() - y0) / tol) + 1
    cell = np.empty(edge.shape[0], np.int64)
    start = np.zeros(gx * gy + 1, np.int64)
    for i in range(edge.shape[0]):
        c = int((edge[i, 1] - y0) / tol) * gx + int((edge[i, 0] - x0) / tol)
        cell[i] = c
        start[c + 1] += 1
    for c in range(gx * gy):
        start[c + 1] += start[c]
    order = np.empty(edge.shape[0], np.int64)
    fill = start[:-1].copy()
    for i in range(edge.shape[0]):
        order[fill[cell[i]]] = i
        fill[cell[i]] += 1
    tol2 = tol * tol
    far = 0
    for j in range(points.shape[0]):
        px, py = points[j, 0], points[j, 1]
        cxf, cyf = (px - x0) / tol, (py - y0) / tol
        near = False
        if -1.0 <= cxf < gx + 1.0 and -1.0 <= cyf < gy + 1.0:
            ci, cj = int(np.floor(cxf)), int(np.floor(cyf))
            for yy in range(max(cj - 1, 0), min(cj + 2, gy)):
                for xx in range(max(ci - 1, 0), min(ci + 2, gx)):
                    c = yy * gx + xx
                    for k in range(start[c], start[c + 1]):
                        e = order[k]
                        dx, dy = edge[e, 0] - px, edge[e, 1] - py
                        if dx * dx + dy * dy <= tol2:
                            near = True
                            break
                    if near:
                        break
                if near:
                    break
        if not near:
            far += 1
    return far


@njit(cache=True, nogil=True)
def _contact_counts(labels, sides, boxes, n):
    """(k, n) counts of 4-adjacent pixel pairs between each candidate side ``sides[i]`` and
    every other segment (labels < n), from the side's own pixels (``boxes``: half-open
    ``(y0, y1, x0, x1)``): each pair is seen once, from its pixel on the side."""
    h, w = labels.shape
    out = np.zeros((sides.size, n), np.int32)
    for i in range(sides.size):
        s = sides[i]
        for y in range(boxes[s, 0], boxes[s, 1]):
            for x in range(boxes[s, 2], boxes[s, 3]):
                if labels[y, x] != s:
                    continue
                for dy, dx in ((0, 1), (1, 0), (0, -1), (-1, 0)):
                    yy, xx = y + dy, x + dx
                    if 0 <= yy < h and 0 <= xx < w:
                        b = labels[yy, xx]
                        if b != 0 and b != s:
                            out[i, b] += 1
    return out
