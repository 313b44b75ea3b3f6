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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from wastseg.labels import Joins, label_stats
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
    if depth_mm.shape != out.shape:
        raise ValueError(
            f"`depth_mm` (shape {depth_mm.shape}) must have the shape of `labels` "
            f"(shape {out.shape})"
        )
    parts = _parts(out, depth_mm, p.join_min_px)
    if len(parts) < 2:
        return out
    pixels: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def pix(part: _Part) -> tuple[np.ndarray, np.ndarray]:
        if part.label not in pixels:
            pixels[part.label] = _pixels(part, out, depth_mm)
        return pixels[part.label]

    best: dict[int, tuple[float, int]] = {}
    for i, a in enumerate(parts):
        for b in parts[i + 1 :]:
            if not _aligned(a, b, p):
                continue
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
    return joins.lut()[out]


def _parts(labels: np.ndarray, depth_mm: np.ndarray, min_px: int) -> list[_Part]:
    """Segments of at least ``min_px`` pixels with their axis and width from their moments;
    pixel lists are filled in later, only for segments in a candidate pair."""
    boxes, m = label_stats(labels)
    big = np.flatnonzero(m[:, 0] >= min_px)
    big = big[big > 0]
    out = []
    for lab in big:
        n, sx, sy, sxx, sxy, syy = m[lab]
        cx, cy = sx / n, sy / n
        cov = np.array(
            [[sxx / n - cx * cx, sxy / n - cx * cy], [sxy / n - cx * cy, syy / n - cy * cy]]
        )
        w, v = np.linalg.eigh(cov)
        # a uniform band of width b has variance b^2 / 12 across
        width = float(np.sqrt(12.0 * max(w[0], 0.0)))
        out.append(_Part(int(lab), int(n), np.array([cx, cy]), v[:, 1], width, boxes[lab]))
    return out


def _pixels(part: _Part, labels: np.ndarray, depth_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(xy (n, 2) float64, z (n,) mm with NaN unknown) of a part's pixels."""
    y0, y1, x0, x1 = (int(v) for v in part.box)
    ys, xs = np.nonzero(labels[y0:y1, x0:x1] == part.label)
    z = depth_mm[ys + y0, xs + x0].astype(np.float64)
    xy = np.stack([xs + x0, ys + y0], axis=1).astype(np.float64)
    return xy, np.where(z > 0, z, np.nan)


def _line_fit(t: np.ndarray, z: np.ndarray) -> np.ndarray | None:
    """(slope, intercept) of depth along the axis, or None without enough depth."""
    ok = np.isfinite(z)
    if ok.sum() < 10 or np.ptp(t[ok]) < 1.0:
        return None
    return np.polyfit(t[ok], z[ok], 1)


def _aligned(a: _Part, b: _Part, p: RefineParams) -> bool:
    """Axes parallel, centroids on each other's axis line, widths alike (moments only)."""
    cos = abs(float(a.axis @ b.axis))
    if cos < np.cos(np.radians(p.join_max_angle_deg)):
        return False
    wide = max(a.width, b.width)
    if wide <= 0 or min(a.width, b.width) < WIDTH_RATIO * wide:
        return False
    for s, t in ((a, b), (b, a)):
        normal = np.array([-s.axis[1], s.axis[0]])
        if abs(float((t.centre - s.centre) @ normal)) > MAX_OFFSET_WIDTHS * wide:
            return False
    return True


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
