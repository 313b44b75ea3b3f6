"""Join the two visible parts of an object that another lies across (beyond the paper).

A brick dropped across the middle of a plank leaves two plank segments, one each side; the
ground truth (and the robot, which must not take each half for a piece of its own) has one
object. Two segments ``A`` and ``B`` are joined when all of these hold:

- both have at least ``join_min_px`` pixels;
- their principal axes agree within ``join_max_angle_deg`` and each one's centroid lies within
  half the wider part's width of the other's axis line (collinear);
- their widths across that axis agree within :data:`WIDTH_RATIO`;
- along the axis they do not overlap, and the gap between their facing ends is at most
  :data:`MAX_GAP_WIDTHS` widths;
- at least :data:`COVERED` of the gap (sampled across the parts' width) is foreground of other
  segments that lie at least ``join_min_above_mm`` above the surface the two parts' facing
  ends span (the occluder is on top: two stones beside a lower plank are not joined);
- one surface: each part's depth fitted linearly along the axis (a plank may be tilted) meets
  the other's within ``join_max_step_mm`` in the middle of the gap.

Joined segments share a label (it may be disconnected); each segment joins at most one
partner (the closest), and a chain A-B-C may form through the ends.

:func:`join_hidden` is the shape-free form of the same physics, for parts that are not
elongated (a brick's two ends, a plank stub whose axis the moments get wrong). Stones, bricks
and planks are convex seen from above, so the middle an occluder hides is the part of the two
pieces' convex hull that neither covers. Two segments ``A`` and ``B`` are joined when all of
these hold:

- both have at least ``hidden_min_px`` pixels, their boxes lie at most :data:`MAX_GAP_PX`
  apart, and they touch along at most :data:`MAX_CONTACT_SHARE` of the smaller hull perimeter
  of the two (8-neighbour pixel pairs; a plank's two ends may meet in a corner beside the
  occluder, while segments that share a long boundary are the one-surface joins' to decide);
- the gap, the pieces' convex hull shaved by :data:`HULL_SHAVE_PX` less the pieces, is not
  empty and holds at most ``hidden_max_gap_ratio`` times the pieces' pixels (the hidden
  middle is smaller than what shows);
- one plane: a plane fitted to both pieces' depth (over pixel coordinates) lies within
  :data:`MAX_TILT_DEG` of each piece's own plane and leaves each piece's median absolute
  residual within ``join_max_step_mm``, and the pieces' own planes meet within
  ``join_max_step_mm`` at the gap's centroid; the planes are fitted to the pieces' inner
  pixels (:data:`PLANE_INSET_PX` from their outlines along rows and columns), where the blur
  of the outline and a side face seen in perspective do not tilt them (all pixels when fewer
  than :data:`MIN_PLANE_PX` are inner);
- hidden, not absent: at most :data:`MAX_CONTRADICTING` of the gap has depth that contradicts
  the plane (belt, or a segment neither on the plane within ``join_max_step_mm`` nor at least
  ``join_min_above_mm`` above it), counted after an opening by the shave's square (belt seen
  in the hidden middle is a region; a strip narrower than the shave along the pieces' outline,
  where the hull's straight edge spans a slightly bent or ragged one, is not), and at least
  :data:`MIN_COVERED` of it lies on segments at least ``join_min_above_mm`` above the plane,
  or at least :data:`MIN_DEPTHLESS` of it has no depth (a dropout strip across a plank).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np
from numba import njit

from wastseg.labels import Joins, apply_lut, check_shapes, label_stats
from wastseg.params import RefineParams

#: Narrower part's width at least this share of the wider one's.
WIDTH_RATIO: Final = 0.6
#: Longest gap: this many widths of the wider part, or MAX_GAP_PX if that is more.
MAX_GAP_WIDTHS: Final = 3.0
#: A brick's length at 1.2 m is ~100 px; the gap under a thin plank's occluder can be that long.
MAX_GAP_PX: Final = 120.0
#: Share of the gap samples that must lie on a higher segment.
COVERED: Final = 0.9
#: The facing end of a part: its pixels within this many px (along the axis) of its end.
END_PX: Final = 8.0
#: Collinear: each centroid within this many widths of the other part's axis line.
MAX_OFFSET_WIDTHS: Final = 0.75
#: join_hidden: the hull is eroded by this many px (a 5x5 square) before the pieces are taken
#: out, so that the 1-2 px their outlines are off does not count as gap.
HULL_SHAVE_PX: Final = 2
#: join_hidden: longest contact (8-neighbour pixel pairs) between the two segments, as a share
#: of the smaller of their hulls' perimeters.
MAX_CONTACT_SHARE: Final = 0.3
#: join_hidden: largest share of the gap whose depth says the object is not there.
MAX_CONTRADICTING: Final = 0.05
#: join_hidden: smallest share of the gap on higher segments ...
MIN_COVERED: Final = 0.5
#: ... or without depth.
MIN_DEPTHLESS: Final = 0.8
#: join_hidden: fewest pixels with depth a piece needs for the plane test.
MIN_PLANE_PX: Final = 20
#: join_hidden: a piece's plane is fitted to the pixels whose neighbours this many px away
#: along the row and the column (all four) carry the same label.
PLANE_INSET_PX: Final = 3
#: join_hidden: largest angle between a piece's own plane and the two pieces' plane.
MAX_TILT_DEG: Final = 15.0


@dataclass(frozen=True)
class _Part:
    label: int
    n: int
    centre: np.ndarray  # (2,) x, y
    axis: np.ndarray  # (2,) unit
    width: float
    box: np.ndarray  # (4,) y0, y1, x0, x1


def join_occluded(labels: np.ndarray, depth_mm: np.ndarray, p: RefineParams) -> np.ndarray:
    """Give the two visible parts of an object split by an object lying across it one label.

    Parameters
    ----------
    labels : (H, W) integer ndarray
        0 = background.
    depth_mm : (H, W) float ndarray
        Depth in mm, 0 or NaN = unknown.
    p : RefineParams
        ``join_*`` fields.

    Returns
    -------
    (H, W) int32 ndarray
        ``labels`` with joined segments under the smaller of their labels (not consecutive).

    Raises
    ------
    ValueError
        If ``depth_mm`` has another shape than ``labels``.
    """
    out = np.asarray(labels).astype(np.int32, copy=True)
    depth_mm = np.asarray(depth_mm)  # read as float64 where sampled (no full-size copy)
    check_shapes(labels=out, depth_mm=depth_mm)
    parts = _parts(out, depth_mm, p.join_min_px)
    if len(parts) < 2:
        return out
    pixels: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def pix(part: _Part) -> tuple[np.ndarray, np.ndarray]:
        if part.label not in pixels:
            pixels[part.label] = _pixels(part, out, depth_mm)
        return pixels[part.label]

    best: dict[int, tuple[float, int]] = {}
    aligned = _aligned(parts, np.cos(np.radians(p.join_max_angle_deg)))
    for i, j in zip(*np.nonzero(np.triu(aligned, 1)), strict=True):  # row by row, as nested
        a, b = parts[i], parts[j]
        gap = _gap(a, b, pix(a), pix(b), out, depth_mm, p)
        if gap is None:
            continue
        for u, v in ((a.label, b.label), (b.label, a.label)):
            if u not in best or gap < best[u][0]:
                best[u] = (gap, v)
    if not best:
        return out
    joins = Joins(int(out.max()) + 1)
    for u, (_, v) in best.items():
        if best.get(v, (0.0, -1))[1] == u:  # mutual closest partners
            joins.join(u, v)
    return apply_lut(out, joins.lut())  # in place: ``out`` is this call's own copy


def _parts(labels: np.ndarray, depth_mm: np.ndarray, min_px: int) -> list[_Part]:
    """Segments of at least ``min_px`` pixels with their axis and width from their moments;
    pixel lists are filled in later, only for segments in a candidate pair."""
    boxes, m = label_stats(labels)
    big = np.flatnonzero(m[:, 0] >= min_px)
    big = big[big > 0]
    # the covariances of all of them, eigen-decomposed in one batch (each matrix on its own)
    n, sx, sy, sxx, sxy, syy = m[big].T
    cx, cy = sx / n, sy / n
    cov = np.empty((big.size, 2, 2))
    cov[:, 0, 0] = sxx / n - cx * cx
    cov[:, 0, 1] = cov[:, 1, 0] = sxy / n - cx * cy
    cov[:, 1, 1] = syy / n - cy * cy
    w, v = np.linalg.eigh(cov)
    out = []
    for i, lab in enumerate(big.tolist()):
        # a uniform band of width b has variance b^2 / 12 across
        width = float(np.sqrt(12.0 * max(w[i, 0], 0.0)))
        centre = np.array([cx[i], cy[i]])
        out.append(_Part(lab, int(n[i]), centre, v[i, :, 1], width, boxes[lab]))
    return out


def _pixels(part: _Part, labels: np.ndarray, depth_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(xy (n, 2) float64, z (n,) mm with NaN unknown) of a part's pixels."""
    y0, y1, x0, x1 = (int(v) for v in part.box)
    ys, xs = np.nonzero(labels[y0:y1, x0:x1] == part.label)
    z = depth_mm[ys + y0, xs + x0].astype(np.float64)
    xy = np.stack([xs + x0, ys + y0], axis=1).astype(np.float64)
    return xy, np.where(z > 0, z, np.nan)


def _line_fit(t: np.ndarray, z: np.ndarray) -> np.ndarray | None:
    """(slope, intercept) of the least-squares line of depth along the axis (``np.polyfit``'s
    answer, in closed form), or None with fewer than 10 depths or a span under 1 px."""
    ok, slope, intercept = _line_sums(t, z)
    return np.array([slope, intercept]) if ok else None


@njit(cache=True, nogil=True)
def _line_sums(t, z):
    """Whether ``z``'s finite entries are 10 or more over a span of ``t`` of 1 px or more,
    and the slope and intercept of their least-squares line (centred sums, float64)."""
    n = 0
    st = 0.0
    sz = 0.0
    lo, hi = np.inf, -np.inf
    for i in range(t.shape[0]):
        if np.isfinite(z[i]):
            n += 1
            st += t[i]
            sz += z[i]
            lo = min(lo, t[i])
            hi = max(hi, t[i])
    if n < 10 or hi - lo < 1.0:
        return False, 0.0, 0.0
    mt, mz = st / n, sz / n
    stt = 0.0
    stz = 0.0
    for i in range(t.shape[0]):
        if np.isfinite(z[i]):
            dt = t[i] - mt
            stt += dt * dt
            stz += dt * (z[i] - mz)
    slope = stz / stt
    return True, slope, mz - slope * mt


def _aligned(parts: list[_Part], cos_min: float) -> np.ndarray:
    """(n, n) bool, symmetric: the pairs of ``parts`` whose axes are parallel (the cosine of
    their angle at least ``cos_min``), whose centroids lie on each other's axis line and whose
    widths are alike (moments only)."""
    axis = np.array([q.axis for q in parts], np.float64).reshape(-1, 2)
    centre = np.array([q.centre for q in parts], np.float64).reshape(-1, 2)
    width = np.array([q.width for q in parts], np.float64)
    cos = np.abs(axis[:, None, 0] * axis[None, :, 0] + axis[:, None, 1] * axis[None, :, 1])
    wide = np.maximum(width[:, None], width[None, :])
    ok = (
        (cos >= cos_min)
        & (wide > 0)
        & (np.minimum(width[:, None], width[None, :]) >= WIDTH_RATIO * wide)
    )
    # off[s, t]: how far t's centroid lies from s's axis line
    dx = centre[None, :, 0] - centre[:, None, 0]
    dy = centre[None, :, 1] - centre[:, None, 1]
    off = np.abs(dx * -axis[:, None, 1] + dy * axis[:, None, 0])
    return ok & (off <= MAX_OFFSET_WIDTHS * wide) & (off.T <= MAX_OFFSET_WIDTHS * wide)


def _gap(
    a: _Part,
    b: _Part,
    pix_a: tuple[np.ndarray, np.ndarray],
    pix_b: tuple[np.ndarray, np.ndarray],
    labels: np.ndarray,
    depth_mm: np.ndarray,
    p: RefineParams,
) -> float | None:
    """Length of the occluded gap between aligned parts ``a`` and ``b`` if they are one
    object, else None."""
    (a_xy, a_z), (b_xy, b_z) = pix_a, pix_b
    wide = max(a.width, b.width)
    u = a.axis if float((b.centre - a.centre) @ a.axis) >= 0 else -a.axis
    ta = (a_xy - a.centre) @ u
    tb = (b_xy - a.centre) @ u
    a_end, b_start = float(ta.max()), float(tb.min())
    gap = b_start - a_end
    if gap < 1.0 or gap > max(MAX_GAP_WIDTHS * wide, MAX_GAP_PX):
        return None
    # one surface: each part's depth, fitted linearly along the axis (a tilted plank), meets
    # the other's in the middle of the gap
    fa, fb = _line_fit(ta, a_z), _line_fit(tb, b_z)
    if fa is None or fb is None:
        return None
    mid = 0.5 * (a_end + b_start)
    if abs(np.polyval(fa, mid) - np.polyval(fb, mid)) > p.join_max_step_mm:
        return None
    za, zb = float(np.polyval(fa, a_end)), float(np.polyval(fb, b_start))
    # sample the gap: along the axis from a's end to b's start, across half the width
    normal = np.array([-u[1], u[0]])
    off = float(((a_xy[ta >= a_end - END_PX] - a.centre) @ normal).mean())
    steps = np.arange(1.0, gap, 1.0)
    if steps.size == 0:
        return None
    across = np.linspace(-0.3 * wide, 0.3 * wide, 5)
    pts = a.centre + (a_end + steps)[:, None, None] * u + (off + across)[None, :, None] * normal
    pts = pts.reshape(-1, 2)
    h, w = labels.shape
    xi, yi = np.rint(pts[:, 0]).astype(int), np.rint(pts[:, 1]).astype(int)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    if not inside.all():
        return None
    lab = labels[yi, xi]
    frac = np.repeat(steps / gap, len(across))
    surface = za + (zb - za) * frac  # the occluded surface, interpolated
    other = (lab > 0) & (lab != a.label) & (lab != b.label)
    zg = depth_mm[yi, xi].astype(np.float64)
    above = other & (zg > 0) & (zg <= surface - p.join_min_above_mm)
    if above.mean() < COVERED:
        return None
    return gap


def join_hidden(
    labels: np.ndarray, depth_mm: np.ndarray, focal_px: float, p: RefineParams
) -> np.ndarray:
    """Give the two apart pieces of one convex object whose middle others hide one label.

    See the module docstring for the tests.

    Parameters
    ----------
    labels : (H, W) integer ndarray
        0 = background.
    depth_mm : (H, W) float ndarray
        Depth in mm, 0 or NaN = unknown.
    focal_px : float
        Focal length in pixels (turns a plane's slope per pixel into a metric slope).
    p : RefineParams
        ``hidden_max_gap_ratio`` (0 = off), ``hidden_min_px``, ``join_max_step_mm`` and
        ``join_min_above_mm``.

    Returns
    -------
    (H, W) int32 ndarray
        ``labels`` with joined segments under the smallest of their labels (not consecutive).

    Raises
    ------
    ValueError
        If ``depth_mm`` has another shape than ``labels``.

    Examples
    --------
    A plank at 1000 mm with a brick 40 mm higher across its middle:

    >>> from wastseg.params import RefineParams
    >>> lab = np.zeros((20, 60), np.int32); z = np.zeros((20, 60))
    >>> lab[5:15, 5:25], lab[5:15, 35:55], lab[2:18, 25:35] = 1, 2, 3
    >>> z[5:15, 5:55], z[2:18, 25:35] = 1000.0, 960.0
    >>> np.unique(join_hidden(lab, z, 575.0, RefineParams(hidden_min_px=100))).tolist()
    [0, 1, 3]
    """
    out = np.asarray(labels).astype(np.int32, copy=True)
    z = np.asarray(depth_mm)
    check_shapes(labels=out, depth_mm=z)
    if p.hidden_max_gap_ratio <= 0:
        return out
    n = int(out.max()) + 1
    contact, lo, hi, normal, inner, count = _scan(out, z, n, PLANE_INSET_PX)
    normal = np.where(inner[:, :1] >= MIN_PLANE_PX, inner, normal)
    boxes = _boxes(lo, hi)
    big = [int(v) for v in np.flatnonzero(count >= p.hidden_min_px) if v > 0]
    if len(big) < 2:
        return out
    pieces: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def residuals(lab: int, plane: np.ndarray) -> np.ndarray:
        """|depth - plane| of a segment's pixels with depth."""
        if lab not in pieces:
            y0, y1, x0, x1 = (int(v) for v in boxes[lab])
            ys, xs = np.nonzero(out[y0:y1, x0:x1] == lab)
            zz = z[ys + y0, xs + x0].astype(np.float64)
            ok = zz > 0  # NaN compares false
            pieces[lab] = (np.stack([xs[ok] + x0, ys[ok] + y0, np.ones(ok.sum())], 1), zz[ok])
        design, zz = pieces[lab]
        return np.abs(zz - design @ plane)

    shave = np.ones((2 * HULL_SHAVE_PX + 1,) * 2, np.uint8)
    hulls: dict[int, np.ndarray] = {}
    perimeters: dict[int, float] = {}

    def solid(where: np.ndarray, gy: np.ndarray, gx: np.ndarray) -> int:
        """How many of the gap pixels ``where`` selects remain after an opening by the
        shave's square (on their own box, HULL_SHAVE_PX of empty border round them)."""
        if not where.any():
            return 0
        sy, sx = gy[where], gx[where]
        r = HULL_SHAVE_PX
        y0, x0 = int(sy.min()) - r, int(sx.min()) - r
        img = np.zeros((int(sy.max()) - y0 + r + 1, int(sx.max()) - x0 + r + 1), np.uint8)
        img[sy - y0, sx - x0] = 1
        return int(np.count_nonzero(cv2.morphologyEx(img, cv2.MORPH_OPEN, shave)))

    def hull_of(lab: int) -> np.ndarray:
        if lab not in hulls:
            hulls[lab] = cv2.convexHull(_row_ends(lo, hi, lab))
        return hulls[lab]

    def perimeter(lab: int) -> float:
        if lab not in perimeters:
            perimeters[lab] = cv2.arcLength(hull_of(lab), True)
        return perimeters[lab]

    # the pairs worth a look: boxes at most MAX_GAP_PX apart (the contact test comes later, it
    # needs the hulls)
    first, second = _near_pairs(boxes, np.asarray(big, np.int64), MAX_GAP_PX)
    # the plane tests that need no pixels, for every such pair at once
    coplanar, joints, owns_a, owns_b = _pair_planes(normal, first, second, focal_px)
    # the own planes must meet at the gap's centroid, which lies in the pair's box: where
    # their difference has one sign beyond join_max_step_mm at all four corners, they cannot
    coplanar &= _may_meet(owns_a - owns_b, boxes, first, second, p.join_max_step_mm)
    joins = Joins(n)
    for k in np.flatnonzero(coplanar):
        a, b = int(first[k]), int(second[k])
        plane, own_a, own_b = joints[k], owns_a[k], owns_b[k]
        ba, bb = boxes[a], boxes[b]
        if contact[a, b] > MAX_CONTACT_SHARE * min(perimeter(a), perimeter(b)):
            continue
        n_ab = count[a] + count[b]
        max_gap = p.hidden_max_gap_ratio * n_ab
        hull = cv2.convexHull(np.concatenate([hull_of(a), hull_of(b)]))
        # a lower bound of the shaved gap's pixels: the shave takes at most ~3 px of the
        # outline (Steiner: the 2 px square's half-diagonal, plus rasterisation)
        if cv2.contourArea(hull) - 3.0 * cv2.arcLength(hull, True) - n_ab > max_gap:
            continue
        y0, y1 = int(min(ba[0], bb[0])), int(max(ba[1], bb[1]))
        x0, x1 = int(min(ba[2], bb[2])), int(max(ba[3], bb[3]))
        crop = out[y0:y1, x0:x1]
        filled = np.zeros(crop.shape, np.uint8)
        cv2.fillConvexPoly(filled, hull - np.array([x0, y0], np.int32), 1)
        # outside the crop is outside the hull: the shave reaches the hull's sides on the box
        shaved = cv2.erode(filled, shave, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        gy, gx = _gap_pixels(shaved, crop, a, b).T
        n_gap = gy.size
        if n_gap == 0 or n_gap > max_gap:
            continue
        zg = z[gy + y0, gx + x0].astype(np.float64)
        has = zg > 0  # NaN compares false
        on_segment = crop[gy, gx] > 0
        # plane-free first: belt with depth in the gap contradicts whatever the plane
        n_segment = np.count_nonzero(has & on_segment)
        if solid(has & ~on_segment, gy, gx) > MAX_CONTRADICTING * n_gap:
            continue
        n_depthless = n_gap - np.count_nonzero(has)
        if n_segment < MIN_COVERED * n_gap and n_depthless < MIN_DEPTHLESS * n_gap:
            continue
        if (
            np.median(residuals(a, plane)) > p.join_max_step_mm
            or np.median(residuals(b, plane)) > p.join_max_step_mm
        ):
            continue
        # the pieces' own planes meet under the middle (two level boxes at different heights
        # fit one tilted plane, but each piece's own plane misses the other's)
        gxy = np.array([gx.mean() + x0, gy.mean() + y0, 1.0])
        if abs(float((own_a - own_b) @ gxy)) > p.join_max_step_mm:
            continue
        surface = plane[0] * (gx + x0) + plane[1] * (gy + y0) + plane[2]
        above = on_segment & has & (zg <= surface - p.join_min_above_mm)
        on_plane = on_segment & has & (np.abs(zg - surface) <= p.join_max_step_mm)
        if solid(has & ~above & ~on_plane, gy, gx) > MAX_CONTRADICTING * n_gap:
            continue
        n_above = np.count_nonzero(above)
        if n_above < MIN_COVERED * n_gap and n_depthless < MIN_DEPTHLESS * n_gap:
            continue
        joins.join(a, b)
    if joins.joined().size == 0:
        return out
    return apply_lut(out, joins.lut())  # in place: ``out`` is this call's own copy


@njit(cache=True, nogil=True)
def _scan(labels, depth, n, inset):
    """In one pass: how many 8-neighbour pixel pairs each two labels share ((n, n) int32,
    symmetric), each label's first and last column per row ((n, H) int32, -1 where the row
    has none), the normal equations of a plane z = cx x + cy y + c0 over its pixels with
    depth ((n, 9) float64: count, sums of x, y, z, xx, xy, yy, xz, yz), the same over its
    inner pixels with depth (the four pixels ``inset`` px away along the row and the column
    carry its label) and each label's pixel count ((n,) int64).

    The sums of a run of one label along a row are kept in locals from the run's first pixel
    to its last: the same additions in the same (raster) order as adding into the arrays."""
    h, w = labels.shape
    contact = np.zeros((n, n), np.int32)
    lo = np.full((n, h), -1, np.int32)
    hi = np.full((n, h), -1, np.int32)
    normal = np.zeros((n, 9), np.float64)
    inner = np.zeros((n, 9), np.float64)
    count = np.zeros(n, np.int64)
    for y in range(h):
        x = 0
        while x < w:
            a = labels[y, x]
            if a == 0:
                x += 1
                continue
            start = x
            if hi[a, y] < 0:
                lo[a, y] = x
            s0, s1, s2, s3, s4, s5, s6, s7, s8 = normal[a]
            t0, t1, t2, t3, t4, t5, t6, t7, t8 = inner[a]
            while x < w and labels[y, x] == a:
                # the 8-neighbourhood, each pair once: right, and the three below
                if x + 1 < w:
                    b = labels[y, x + 1]
                    if b != 0 and b != a:
                        contact[a, b] += 1
                        contact[b, a] += 1
                if y + 1 < h:
                    for xx in range(max(x - 1, 0), min(x + 2, w)):
                        b = labels[y + 1, xx]
                        if b != 0 and b != a:
                            contact[a, b] += 1
                            contact[b, a] += 1
                d = np.float64(depth[y, x])
                if d > 0:  # NaN compares false
                    s0 += 1.0
                    s1 += x
                    s2 += y
                    s3 += d
                    s4 += x * x
                    s5 += x * y
                    s6 += y * y
                    s7 += x * d
                    s8 += y * d
                    if (
                        inset <= y < h - inset and inset <= x < w - inset
                        and labels[y - inset, x] == a and labels[y + inset, x] == a
                        and labels[y, x - inset] == a and labels[y, x + inset] == a
                    ):  # fmt: skip
                        t0 += 1.0
                        t1 += x
                        t2 += y
                        t3 += d
                        t4 += x * x
                        t5 += x * y
                        t6 += y * y
                        t7 += x * d
                        t8 += y * d
                x += 1
            hi[a, y] = x - 1
            count[a] += x - start
            u, v = normal[a], inner[a]
            u[0], u[1], u[2], u[3], u[4] = s0, s1, s2, s3, s4
            u[5], u[6], u[7], u[8] = s5, s6, s7, s8
            v[0], v[1], v[2], v[3], v[4] = t0, t1, t2, t3, t4
            v[5], v[6], v[7], v[8] = t5, t6, t7, t8
    return contact, lo, hi, normal, inner, count


@njit(cache=True, nogil=True)
def _near_pairs(boxes, ids, max_gap):
    """The pairs ``(first[k], second[k])`` of labels ``ids`` (first earlier in ``ids``) whose
    boxes lie at most ``max_gap`` px apart along the rows or the columns, row-major in
    ``ids``' order."""
    k = ids.size
    near = np.zeros((k, k), np.bool_)
    m = 0
    for i in range(k):
        a = boxes[ids[i]]
        for j in range(i + 1, k):
            b = boxes[ids[j]]
            near[i, j] = max(a[0] - b[1], b[0] - a[1], a[2] - b[3], b[2] - a[3]) <= max_gap
            m += near[i, j]
    first = np.empty(m, np.int64)
    second = np.empty(m, np.int64)
    t = 0
    for i in range(k):
        for j in range(i + 1, k):
            if near[i, j]:
                first[t], second[t] = ids[i], ids[j]
                t += 1
    return first, second


@njit(cache=True, nogil=True)
def _may_meet(diff, boxes, first, second, step):
    """Whether plane differences ``diff`` ((m, 3): z = cx x + cy y + c0) do not lie beyond
    ``step`` with one sign at all four corner pixels of each pair's joint box (False where a
    difference is NaN there)."""
    out = np.empty(first.size, np.bool_)
    for k in range(first.size):
        a, b = boxes[first[k]], boxes[second[k]]
        y0, y1 = min(a[0], b[0]), max(a[1], b[1]) - 1
        x0, x1 = min(a[2], b[2]), max(a[3], b[3]) - 1
        lo, hi = np.inf, -np.inf
        nan = False
        for x in (x0, x1):
            for y in (y0, y1):
                c = diff[k, 0] * x + diff[k, 1] * y + diff[k, 2]
                lo, hi = min(lo, c), max(hi, c)
                nan |= np.isnan(c)
        out[k] = lo <= step and hi >= -step and not nan  # NaN fails, as numpy's min did
    return out


@njit(cache=True, nogil=True)
def _gap_pixels(shaved, crop, a, b):
    """(m, 2) int64 y, x in raster order of the pixels set in ``shaved`` that carry neither
    label ``a`` nor ``b`` in ``crop`` (its columns: ``np.nonzero``'s answer, and like it
    strided views)."""
    h, w = crop.shape
    m = 0
    for y in range(h):
        for x in range(w):
            if shaved[y, x] and crop[y, x] != a and crop[y, x] != b:
                m += 1
    out = np.empty((m, 2), np.int64)
    k = 0
    for y in range(h):
        for x in range(w):
            if shaved[y, x] and crop[y, x] != a and crop[y, x] != b:
                out[k, 0], out[k, 1] = y, x
                k += 1
    return out


@njit(cache=True, nogil=True)
def _row_ends(lo, hi, lab):
    """The first and last pixel of each row of label ``lab`` ((2 k, 2) int32 x, y: the firsts
    of its k rows top down, then the lasts) from :func:`_scan`'s ``lo`` and ``hi``."""
    h = hi.shape[1]
    k = 0
    for y in range(h):
        if hi[lab, y] >= 0:
            k += 1
    out = np.empty((2 * k, 2), np.int32)
    i = 0
    for y in range(h):
        if hi[lab, y] >= 0:
            out[i, 0], out[i, 1] = lo[lab, y], y
            out[k + i, 0], out[k + i, 1] = hi[lab, y], y
            i += 1
    return out


@njit(cache=True, nogil=True)
def _boxes(lo, hi):
    """Each label's box ((n, 4) int64, ``(y0, y1, x0, x1)`` half-open, zeros for absent
    labels) from its first and last column per row (:func:`_scan`)."""
    n, h = hi.shape
    boxes = np.zeros((n, 4), np.int64)
    for a in range(n):
        y0 = -1
        for y in range(h):
            if hi[a, y] < 0:
                continue
            if y0 < 0:
                y0 = y
                x0, x1 = lo[a, y], hi[a, y]
            boxes[a, 1] = y + 1
            x0, x1 = min(x0, lo[a, y]), max(x1, hi[a, y])
        if y0 >= 0:
            boxes[a, 0], boxes[a, 2], boxes[a, 3] = y0, x0, x1 + 1
    return boxes


def _pair_planes(
    normal: np.ndarray, first: np.ndarray, second: np.ndarray, focal_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For each pair ``(first[k], second[k])``: whether each has :data:`MIN_PLANE_PX` pixels
    with depth and its own plane lies within :data:`MAX_TILT_DEG` of the pair's plane, and the
    least-squares planes ``(cx, cy, c0)`` of z = cx x + cy y + c0 through both and through
    each, from the :func:`_scan` sums ``normal``. Degenerate (collinear) pixel sets fail.

    Each label's own plane is solved once, with the pairs' planes in the same batch (every
    system of the batch is solved on its own: the planes are those of one solve per pair)."""
    m = first.size
    labs, where = np.unique(np.concatenate([first, second]), return_inverse=True)
    sa, sb = normal[first], normal[second]
    planes, regular = _solve_planes(np.concatenate([normal[labs], sa + sb]))
    at_a, at_b = where[:m], where[m:]
    own_a, own_b, joint = planes[at_a], planes[at_b], planes[labs.size :]
    ok = regular[labs.size :] & regular[at_a] & regular[at_b]
    ok &= np.minimum(sa[:, 0], sb[:, 0]) >= MIN_PLANE_PX
    npx = sa[:, 0] + sb[:, 0]
    # a pair without depth fails above; its stand-in depth only keeps the division finite
    z_mm = np.where(npx > 0, sa[:, 3] + sb[:, 3], 1.0) / np.maximum(npx, 1.0)
    # the three normals of each pair in one batch: row by row the same arithmetic
    unit = _normal(np.concatenate([joint, own_a, own_b]), focal_px, np.tile(z_mm, 3))
    up = unit[:m]
    cos_min = np.cos(np.radians(MAX_TILT_DEG))
    for own in (unit[m : 2 * m], unit[2 * m :]):
        ok &= np.einsum("ij,ij->i", own, up) >= cos_min
    return ok, joint, own_a, own_b


def _solve_planes(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares planes from rows of :func:`_scan` sums ((m, 9)): ``(m, 3)`` planes and
    whether each system was regular."""
    # rows (xx, xy, x), (xy, yy, y), (x, y, count)
    lhs = s[:, [4, 5, 1, 5, 6, 2, 1, 2, 0]].reshape(-1, 3, 3)
    regular = np.linalg.det(lhs) != 0
    lhs[~regular] = np.eye(3)
    return np.linalg.solve(lhs, s[:, [7, 8, 3], None])[..., 0], regular


def _normal(planes: np.ndarray, focal_px: float, z_mm: np.ndarray) -> np.ndarray:
    """Unit normals ((m, 3)) of planes of depth over pixels ((m, 3)), in metric units at
    depths ``z_mm`` ((m,))."""
    scale = focal_px / z_mm
    g = np.stack([-planes[:, 0] * scale, -planes[:, 1] * scale, np.ones(len(planes))], 1)
    return g / np.linalg.norm(g, axis=1, keepdims=True)
