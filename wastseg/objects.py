"""Per-object records: position, oriented box, contour and a grasp (DESIGN §4).

Sorting needs each object's position and contour (paper §1), and a robot needs a place to grasp
it. For every final label, in camera coordinates (metres, x right, y down, z forward):

- ``centroid_m``: mean of the object's visible surface points;
- ``obb``: the oriented bounding box of those points along their principal axes -- what
  open3d's ``OrientedBoundingBox.create_from_points`` computes, done in numpy because open3d's
  qhull prints warnings to stderr for the (common) flat point set of a box top seen from
  above; :meth:`OrientedBox.to_open3d` gives the open3d object;
- the *top region*: the object's visible points within ``TOP_BAND_MM`` of its highest point
  (the 98th percentile of height along ``up``, robust to flying pixels), largest 4-connected
  piece in the image;
- ``grasp_point_m``: the top-region point nearest the top region's 3-D centroid, so the point
  lies on the surface even when the region is curved or L-shaped (a suction cup or a gripper
  approaches along ``-top_normal`` there);
- ``top_normal``: the normal of a least-squares plane through the top-region points within
  ``GRASP_RADIUS_MM`` of the grasp point, pointing up (towards the camera for ``up = -z``);
- ``contour``: the outer contour of the label's largest piece, (x, y) pixels.

Objects without valid depth get NaN 3-D fields and an all-NaN box.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np
from numba import njit

from wastseg.labels import nonzero_box
from wastseg.types import MM_PER_M, Intrinsics, invalid_as_zero

#: Height band below the object's top that counts as its top surface, mm.
TOP_BAND_MM: Final = 10.0
#: Percentile of height taken as the object's top (robust to flying pixels).
TOP_PERCENTILE: Final = 98.0
#: Radius round the grasp point of the plane that gives the top normal, mm.
GRASP_RADIUS_MM: Final = 15.0
#: At most this many points per object go to the oriented-box fit.
MAX_BOX_POINTS: Final = 3000
#: Default "up": towards a camera that looks down at the belt.
CAMERA_UP: Final = (0.0, 0.0, -1.0)


@dataclass(frozen=True, eq=False)
class OrientedBox:
    """An oriented bounding box in camera coordinates.

    Attributes
    ----------
    center : (3,) float64 ndarray
        Metres.
    R : (3, 3) float64 ndarray
        Rotation; columns are the box axes.
    extent : (3,) float64 ndarray
        Full side lengths along the axes, metres.
    """

    center: np.ndarray
    R: np.ndarray
    extent: np.ndarray

    def to_open3d(self):  # -> open3d.geometry.OrientedBoundingBox
        """The box as an ``open3d.geometry.OrientedBoundingBox``."""
        import open3d as o3d

        return o3d.geometry.OrientedBoundingBox(self.center, self.R, self.extent)


@dataclass(frozen=True, eq=False)
class ObjectInstance:
    """One segmented object.

    Attributes
    ----------
    id : int
        Its label in the final label image.
    bbox : tuple of int
        ``(x0, y0, x1, y1)`` pixel bounding box, end-exclusive.
    area_px : int
        Pixels.
    centroid_m : (3,) float64 ndarray
        Mean visible surface point, metres (NaN without valid depth).
    obb : OrientedBox
        Oriented bounding box of the visible points.
    top_normal : (3,) float64 ndarray
        Unit normal of the top surface at the grasp point, pointing up.
    grasp_point_m : (3,) float64 ndarray
        Grasp point on the top surface, metres.
    grasp_px : tuple of int
        ``(x, y)`` pixel of the grasp point (-1, -1 without valid depth).
    contour : (K, 2) int32 ndarray
        Outer contour, ``(x, y)`` pixels.
    class_name : str
        One of :data:`wastseg.types.CLASSES`; ``"other"`` until a classifier sets it.
    """

    id: int
    bbox: tuple[int, int, int, int]
    area_px: int
    centroid_m: np.ndarray
    obb: OrientedBox
    top_normal: np.ndarray
    grasp_point_m: np.ndarray
    grasp_px: tuple[int, int]
    contour: np.ndarray
    class_name: str = "other"


def objects(
    labels: np.ndarray,
    depth: np.ndarray,
    intrinsics: Intrinsics,
    up: tuple[float, float, float] = CAMERA_UP,
    box: tuple[int, int, int, int] | None = None,
) -> tuple[ObjectInstance, ...]:
    """One :class:`ObjectInstance` per nonzero label, in label order.

    Parameters
    ----------
    labels : (H, W) integer ndarray
        Final instance labels, 0 = background.
    depth : (H, W) float32 ndarray
        Depth in metres, 0 = invalid (NaN and inf are invalid too).
    intrinsics : Intrinsics
        Of the depth image.
    up : tuple of 3 floats
        Direction from the support towards the camera side, camera coordinates; defines
        "top". Defaults to ``-z`` (camera looking down at the belt).
    box : (y0, y1, x0, x1), optional
        ``nonzero_box(labels, 0)`` (:func:`wastseg.labels.nonzero_box`) when the caller has it
        (the pipeline's refine stage finds it within its own box); found here when None.

    Returns
    -------
    tuple of ObjectInstance

    Raises
    ------
    ValueError
        If ``labels`` and ``depth`` differ in shape or do not match ``intrinsics``, or ``up``
        is not a nonzero 3-vector.
    """
    labels, depth = np.asarray(labels), np.asarray(depth, np.float32)
    if labels.shape != depth.shape or labels.ndim != 2:
        raise ValueError(
            f"`labels` (shape {labels.shape}) and `depth` (shape {depth.shape}) must be the "
            "same (H, W)"
        )
    if depth.shape != intrinsics.shape:
        raise ValueError(
            f"`depth` (shape {depth.shape}) does not match the intrinsics "
            f"({intrinsics.height}x{intrinsics.width})"
        )
    u = np.asarray(up, np.float64).ravel()
    if u.shape != (3,) or not np.linalg.norm(u) > 0:
        raise ValueError(f"`up` must be a nonzero 3-vector, got {up!r}")
    u = u / np.linalg.norm(u)
    lab = labels if labels.dtype in (np.int32, np.int64) else labels.astype(np.int64)
    box = nonzero_box(lab, 0) if box is None else box
    if box is None:
        return ()
    y0, x0 = box[0], box[2]
    crop = (slice(y0, box[1]), slice(x0, box[3]))
    lc = np.ascontiguousarray(lab[crop])
    n = int(lc.max())
    k = intrinsics
    dc = invalid_as_zero(np.ascontiguousarray(depth[crop], np.float32))
    st = _measure(
        lc,
        dc,
        n,
        float(x0),
        float(y0),
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        u,
        TOP_BAND_MM / MM_PER_M,
        TOP_PERCENTILE / 100.0,
        (GRASP_RADIUS_MM / MM_PER_M) ** 2,
    )
    area, count, sums, cov, grasp, grasp_px, near_sum, near_cov, near_n, box = st
    centre = sums / np.maximum(count, 1)[:, None]
    axes = np.zeros((n, 3, 3))
    seen = np.flatnonzero(count > 0)
    if seen.size:  # one batched eigh/det: LAPACK per matrix as before, no Python loop
        c = centre[seen]
        _, vecs = np.linalg.eigh(cov[seen] / count[seen, None, None] - c[:, :, None] * c[:, None])
        r = vecs[:, :, ::-1].copy()  # largest spread first
        r[np.linalg.det(r) < 0, :, -1] *= -1
        axes[seen] = r
    normals = _normals_from_moments(near_sum, near_cov, near_n, u)
    lo, hi = _extents(lc, dc, float(x0), float(y0), k.fx, k.fy, k.cx, k.cy, centre, axes)
    out = []
    nan3 = np.full(3, np.nan)
    for j in np.flatnonzero(area > 0):
        i = int(j) + 1
        bx0, by0, bx1, by1 = (int(v) for v in box[j])
        bbox = (bx0 + x0, by0 + y0, bx1 + x0, by1 + y0)
        contour = _contour(lc[by0:by1, bx0:bx1] == i, bbox[0], bbox[1])
        if count[j] == 0:
            obb = OrientedBox(nan3.copy(), np.full((3, 3), np.nan), nan3.copy())
            out.append(
                ObjectInstance(
                    i,
                    bbox,
                    int(area[j]),
                    nan3.copy(),
                    obb,
                    nan3.copy(),
                    nan3.copy(),
                    (-1, -1),
                    contour,
                )  # fmt: skip
            )
            continue
        r = axes[j]
        obb = OrientedBox(centre[j] + r @ ((lo[j] + hi[j]) / 2), r, hi[j] - lo[j])
        out.append(
            ObjectInstance(
                id=i,
                bbox=bbox,
                area_px=int(area[j]),
                centroid_m=centre[j].copy(),
                obb=obb,
                top_normal=normals[j],
                grasp_point_m=grasp[j].copy(),
                grasp_px=(int(grasp_px[j, 0]), int(grasp_px[j, 1])),
                contour=contour,
            )
        )
    return tuple(out)


@njit(cache=True, nogil=True, inline="always")
def _point(x, y, z, x0, y0, fx, fy, cx, cy):
    """Camera-frame point of crop pixel (x, y) at depth z (m): the one formula every pass
    uses, so a recomputed point is bit-identical to the first."""
    return (x + x0 - cx) * z / fx, (y + y0 - cy) * z / fy


@njit(cache=True, nogil=True)
def _extents(lab, depth, x0, y0, fx, fy, cx, cy, centre, axes):
    """Per label: min and max of its valid points' coordinates along its box axes."""
    n = centre.shape[0]
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    h, w = lab.shape
    for y in range(h):
        x = 0
        while x < w:
            v = lab[y, x]
            if v == 0:
                x += 1
                continue
            # a run of one label along the row: its extremes and axes stay in registers
            j = v - 1
            m0, m1, m2 = centre[j, 0], centre[j, 1], centre[j, 2]
            a00, a01, a02 = axes[j, 0, 0], axes[j, 0, 1], axes[j, 0, 2]
            a10, a11, a12 = axes[j, 1, 0], axes[j, 1, 1], axes[j, 1, 2]
            a20, a21, a22 = axes[j, 2, 0], axes[j, 2, 1], axes[j, 2, 2]
            l0, l1, l2 = lo[j, 0], lo[j, 1], lo[j, 2]
            h0, h1, h2 = hi[j, 0], hi[j, 1], hi[j, 2]
            while x < w and lab[y, x] == v:
                z = np.float64(depth[y, x])
                if z > 0:
                    q0, q1 = _point(x, y, z, x0, y0, fx, fy, cx, cy)
                    d0, d1, d2 = q0 - m0, q1 - m1, z - m2
                    # the coordinate along axis a: the sum over b in the order b = 0, 1, 2
                    t0 = 0.0 + d0 * a00 + d1 * a10 + d2 * a20
                    t1 = 0.0 + d0 * a01 + d1 * a11 + d2 * a21
                    t2 = 0.0 + d0 * a02 + d1 * a12 + d2 * a22
                    l0, h0 = min(l0, t0), max(h0, t0)
                    l1, h1 = min(l1, t1), max(h1, t1)
                    l2, h2 = min(l2, t2), max(h2, t2)
                x += 1
            lo[j, 0], lo[j, 1], lo[j, 2] = l0, l1, l2
            hi[j, 0], hi[j, 1], hi[j, 2] = h0, h1, h2
    return lo, hi


@njit(cache=True, nogil=True)
def _measure(lab, depth, n, x0, y0, fx, fy, cx, cy, up, band, pct, r2):
    """Per label 1..n: area, valid count, point sums and second moments, grasp point, and
    the moments of the top-region points within ``sqrt(r2)`` of the grasp point.

    Points and heights are recomputed from the depth in every pass instead of being kept
    in (h, w) images: on a 640x480 crop those cost ~10 MB of fresh pages a call."""
    h, w = lab.shape
    area = np.zeros(n, np.int64)
    count = np.zeros(n, np.int64)
    sums = np.zeros((n, 3))
    cov = np.zeros((n, 3, 3))
    box = np.empty((n, 4), np.int64)  # x0, y0, x1, y1 (end-exclusive), crop coordinates
    box[:, 0] = w
    box[:, 1] = h
    box[:, 2] = 0
    box[:, 3] = 0
    u0, u1, u2 = up[0], up[1], up[2]
    for y in range(h):
        x = 0
        while x < w:
            v = lab[y, x]
            if v == 0:
                x += 1
                continue
            # a run of one label along the row: its sums stay in registers (the additions
            # are the per-pixel ones, in the same order)
            j = v - 1
            x_start = x
            a, cnt = area[j], count[j]
            s0, s1, s2 = sums[j, 0], sums[j, 1], sums[j, 2]
            c00, c01, c02 = cov[j, 0, 0], cov[j, 0, 1], cov[j, 0, 2]
            c11, c12, c22 = cov[j, 1, 1], cov[j, 1, 2], cov[j, 2, 2]
            while x < w and lab[y, x] == v:
                a += 1
                z = np.float64(depth[y, x])  # float32 in, exact
                if z > 0:
                    p0, p1 = _point(x, y, z, x0, y0, fx, fy, cx, cy)
                    cnt += 1
                    s0 += p0
                    s1 += p1
                    s2 += z
                    c00 += p0 * p0
                    c01 += p0 * p1
                    c02 += p0 * z
                    c11 += p1 * p1
                    c12 += p1 * z
                    c22 += z * z
                x += 1
            area[j], count[j] = a, cnt
            box[j, 0] = min(box[j, 0], x_start)
            box[j, 1] = min(box[j, 1], y)
            box[j, 2] = max(box[j, 2], x)
            box[j, 3] = max(box[j, 3], y + 1)
            sums[j, 0], sums[j, 1], sums[j, 2] = s0, s1, s2
            # the matrix is symmetric: (1, 0) got the same additions as (0, 1) (p1 * p0 ==
            # p0 * p1 exactly), and so on
            cov[j, 0, 0], cov[j, 0, 1], cov[j, 0, 2] = c00, c01, c02
            cov[j, 1, 0], cov[j, 1, 1], cov[j, 1, 2] = c01, c11, c12
            cov[j, 2, 0], cov[j, 2, 1], cov[j, 2, 2] = c02, c12, c22
    # the top of each object: the pct-quantile of its heights
    start = np.zeros(n + 1, np.int64)
    for j in range(n):
        start[j + 1] = start[j] + count[j]
    hs = np.empty(start[n])
    fill = start[:n].copy()
    for y in range(h):
        for x in range(w):
            v = lab[y, x]
            if v == 0:
                continue
            z = np.float64(depth[y, x])
            if z <= 0:
                continue
            p0, p1 = _point(x, y, z, x0, y0, fx, fy, cx, cy)
            hs[fill[v - 1]] = p0 * u0 + p1 * u1 + z * u2
            fill[v - 1] += 1
    top = np.full(n, np.inf)
    for j in range(n):
        if count[j] > 0:
            q = min(count[j] - 1, int(round(count[j] * pct)))
            # the q-th smallest: a selection, not a sort (the same value, in linear time)
            top[j] = np.partition(hs[start[j] : start[j + 1]], q)[q] - band
    # top pixels, marked in the piece image itself (-1: valid depth, height >= the object's
    # top; -2: NaN depth, which may start a piece but not join one), then the largest
    # 4-connected piece of each object's top pixels (piece ids > 0 overwrite the marks)
    piece = np.zeros((h, w), np.int32)
    for y in range(h):
        for x in range(w):
            v = lab[y, x]
            if v == 0:
                continue
            z = np.float64(depth[y, x])
            if z <= 0:
                continue
            p0, p1 = _point(x, y, z, x0, y0, fx, fy, cx, cy)
            hgt = p0 * u0 + p1 * u1 + z * u2
            if hgt >= top[v - 1]:
                piece[y, x] = -1
            elif np.isnan(hgt):
                piece[y, x] = -2
    stack_y = np.empty(max(start[n], 1), np.int32)  # rows and columns apart: no divisions
    stack_x = np.empty(max(start[n], 1), np.int32)
    best_piece = np.zeros(n, np.int64)
    best_size = np.zeros(n, np.int64)
    best_box = np.zeros((n, 4), np.int64)  # y0, y1, x0, x1 of the largest piece (end-excl.)
    m = 0
    for y in range(h):
        for x in range(w):
            v = lab[y, x]
            if piece[y, x] >= 0:  # not a top pixel, or in a piece already
                continue
            m += 1
            piece[y, x] = m
            stack_y[0] = y
            stack_x[0] = x
            t = 1
            size = 0
            ry0, ry1, rx0, rx1 = y, y, x, x
            while t > 0:
                t -= 1
                py, px = stack_y[t], stack_x[t]
                size += 1
                ry1 = max(ry1, py)  # the seed is the piece's first pixel: no row above it
                rx0 = min(rx0, px)
                rx1 = max(rx1, px)
                for q in range(4):
                    ny = py + (q == 1) - (q == 0)
                    nx = px + (q == 3) - (q == 2)
                    if ny < 0 or ny >= h or nx < 0 or nx >= w or piece[ny, nx] != -1:
                        continue
                    if lab[ny, nx] == v:
                        piece[ny, nx] = m
                        stack_y[t] = ny
                        stack_x[t] = nx
                        t += 1
            if size > best_size[v - 1]:
                best_size[v - 1] = size
                best_piece[v - 1] = m
                best_box[v - 1, 0], best_box[v - 1, 1] = ry0, ry1 + 1
                best_box[v - 1, 2], best_box[v - 1, 3] = rx0, rx1 + 1
    # the pixels of every object's largest top piece, object by object and in raster order
    # within each (scanning only that piece's box); the passes below visit only them, and
    # every sum and first-minimum is per object, so they see each object's pixels in the
    # order a full raster scan would
    ns = 0
    for j in range(n):
        ns += best_size[j]
    sel_y = np.empty(ns, np.int32)  # row, column and object of each selected pixel
    sel_x = np.empty(ns, np.int32)
    sel_j = np.empty(ns, np.int64)
    sp = np.empty((ns, 3))
    e = 0
    for j in range(n):
        b = best_piece[j]
        if b == 0:
            continue
        for y in range(best_box[j, 0], best_box[j, 1]):
            for x in range(best_box[j, 2], best_box[j, 3]):
                if piece[y, x] == b:  # a piece holds one label's pixels only
                    sel_y[e], sel_x[e], sel_j[e] = y, x, j
                    z = np.float64(depth[y, x])
                    sp[e, 0], sp[e, 1] = _point(x, y, z, x0, y0, fx, fy, cx, cy)
                    sp[e, 2] = z
                    e += 1
    # grasp: the top-piece point nearest the top piece's centroid
    tsum = np.zeros((n, 3))
    for e in range(ns):
        for a in range(3):
            tsum[sel_j[e], a] += sp[e, a]
    grasp = np.full((n, 3), np.nan)
    grasp_px = np.full((n, 2), -1, np.int64)
    best_d = np.full(n, np.inf)
    for e in range(ns):
        y, x = sel_y[e], sel_x[e]
        j = sel_j[e]
        d = 0.0
        for a in range(3):
            d += (sp[e, a] - tsum[j, a] / best_size[j]) ** 2
        if d < best_d[j]:
            best_d[j] = d
            grasp_px[j, 0], grasp_px[j, 1] = x + int(x0), y + int(y0)
            for a in range(3):
                grasp[j, a] = sp[e, a]
    near_sum = np.zeros((n, 3))
    near_cov = np.zeros((n, 3, 3))
    near_n = np.zeros(n, np.int64)
    for e in range(ns):
        j = sel_j[e]
        d = 0.0
        for a in range(3):
            d += (sp[e, a] - grasp[j, a]) ** 2
        if d > r2:
            continue
        near_n[j] += 1
        for a in range(3):
            near_sum[j, a] += sp[e, a]
            for b in range(3):
                near_cov[j, a, b] += sp[e, a] * sp[e, b]
    return area, count, sums, cov, grasp, grasp_px, near_sum, near_cov, near_n, box


def _normals_from_moments(
    s: np.ndarray, c2: np.ndarray, n: np.ndarray, up: np.ndarray
) -> np.ndarray:
    """Per object j: unit normal of the least-squares plane of ``n[j]`` points with sum
    ``s[j]`` and second moments ``c2[j]``, oriented along ``up``; ``up`` itself when there are
    fewer than 3 points. (m, 3) float64."""
    out = np.tile(up, (len(n), 1))
    fit = np.flatnonzero(n >= 3)
    if fit.size:
        mean = s[fit] / n[fit, None]
        _, vecs = np.linalg.eigh(c2[fit] / n[fit, None, None] - mean[:, :, None] * mean[:, None])
        for j, nrm in zip(fit, vecs[:, :, 0], strict=True):
            out[j] = nrm if nrm @ up >= 0 else -nrm
    return out


def _contour(mask: np.ndarray, ox: int, oy: int) -> np.ndarray:
    """The outer contour of ``mask``'s largest piece, (x, y) pixels shifted by ``(ox, oy)``
    (OpenCV adds the offset; the integer areas that pick the piece do not change)."""
    found, _ = cv2.findContours(
        mask.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(ox, oy)
    )
    if not found:
        return np.zeros((0, 2), np.int32)
    best = max(found, key=lambda c: (cv2.contourArea(c), len(c)))
    return best.reshape(-1, 2).astype(np.int32)
