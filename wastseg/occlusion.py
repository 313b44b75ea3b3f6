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
#: Width = this percentile range of the pixels' offsets across the axis.
WIDTH_PCT: Final = (5.0, 95.0)


@dataclass(frozen=True)
class _Part:
    label: int
    n: int
    centre: np.ndarray  # (2,) x, y
    axis: np.ndarray  # (2,) unit
    width: float
    xy: np.ndarray  # (n, 2) float64
    z: np.ndarray  # (n,) mm, NaN unknown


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
    depth_mm = np.asarray(depth_mm, np.float64)
    if depth_mm.shape != out.shape:
        raise ValueError(
            f"`depth_mm` (shape {depth_mm.shape}) must have the shape of `labels` "
            f"(shape {out.shape})"
        )
    parts = _parts(out, depth_mm, p.join_min_px)
    if len(parts) < 2:
        return out
    z = np.where(depth_mm > 0, depth_mm, np.nan)
    best: dict[int, tuple[float, int]] = {}
    for i, a in enumerate(parts):
        for b in parts[i + 1 :]:
            gap = _gap(a, b, out, z, p)
            if gap is None:
                continue
            for u, v in ((a.label, b.label), (b.label, a.label)):
                if u not in best or gap < best[u][0]:
                    best[u] = (gap, v)
    parent = {pt.label: pt.label for pt in parts}

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for u, (_, v) in best.items():
        if best.get(v, (0.0, -1))[1] == u:  # mutual closest partners
            ru, rv = find(u), find(v)
            if ru != rv:
                parent[max(ru, rv)] = min(ru, rv)
    lut = np.arange(int(out.max()) + 1, dtype=np.int32)
    for lab in parent:
        lut[lab] = find(lab)
    return lut[out]


def _parts(labels: np.ndarray, depth_mm: np.ndarray, min_px: int) -> list[_Part]:
    flat = labels.ravel()
    counts = np.bincount(flat)
    big = np.flatnonzero(counts >= min_px)
    big = big[big > 0]
    if big.size < 2:
        return []
    ys, xs = np.nonzero(np.isin(labels, big))
    labs = labels[ys, xs]
    order = np.argsort(labs, kind="stable")
    ys, xs, labs = ys[order], xs[order], labs[order]
    starts = np.searchsorted(labs, big)
    ends = np.searchsorted(labs, big, side="right")
    out = []
    for lab, s, e in zip(big, starts, ends, strict=True):
        xy = np.stack([xs[s:e], ys[s:e]], axis=1).astype(np.float64)
        centre = xy.mean(axis=0)
        d = xy - centre
        cov = d.T @ d / len(d)
        w, v = np.linalg.eigh(cov)
        axis = v[:, 1]
        across = d @ np.array([-axis[1], axis[0]])
        lo, hi = np.percentile(across, WIDTH_PCT)
        zz = depth_mm[ys[s:e], xs[s:e]]
        zz = np.where(zz > 0, zz, np.nan)
        out.append(_Part(int(lab), e - s, centre, axis, float(hi - lo), xy, zz))
    return out


def _line_fit(t: np.ndarray, z: np.ndarray) -> np.ndarray | None:
    """(slope, intercept) of depth along the axis, or None without enough depth."""
    ok = np.isfinite(z)
    if ok.sum() < 10 or np.ptp(t[ok]) < 1.0:
        return None
    return np.polyfit(t[ok], z[ok], 1)


def _gap(a: _Part, b: _Part, labels: np.ndarray, z: np.ndarray, p: RefineParams) -> float | None:
    """Length of the occluded gap between ``a`` and ``b`` if they are one object, else None."""
    cos = abs(float(a.axis @ b.axis))
    if cos < np.cos(np.radians(p.join_max_angle_deg)):
        return None
    wide = max(a.width, b.width)
    if min(a.width, b.width) < WIDTH_RATIO * wide or wide <= 0:
        return None
    for s, t in ((a, b), (b, a)):
        normal = np.array([-s.axis[1], s.axis[0]])
        if abs(float((t.centre - s.centre) @ normal)) > MAX_OFFSET_WIDTHS * wide:
            return None
    u = a.axis if float((b.centre - a.centre) @ a.axis) >= 0 else -a.axis
    ta = (a.xy - a.centre) @ u
    tb = (b.xy - a.centre) @ u
    a_end, b_start = float(ta.max()), float(tb.min())
    gap = b_start - a_end
    if gap < 1.0 or gap > max(MAX_GAP_WIDTHS * wide, MAX_GAP_PX):
        return None
    # one surface: each part's depth, fitted linearly along the axis (a tilted plank), meets
    # the other's in the middle of the gap
    fa, fb = _line_fit(ta, a.z), _line_fit(tb, b.z)
    if fa is None or fb is None:
        return None
    mid = 0.5 * (a_end + b_start)
    if abs(np.polyval(fa, mid) - np.polyval(fb, mid)) > p.join_max_step_mm:
        return None
    za, zb = float(np.polyval(fa, a_end)), float(np.polyval(fb, b_start))
    # sample the gap: along the axis from a's end to b's start, across half the width
    normal = np.array([-u[1], u[0]])
    off = float(((a.xy[ta >= a_end - END_PX] - a.centre) @ normal).mean())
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
    above = other & (z[yi, xi] <= surface - p.join_min_above_mm)
    if above.mean() < COVERED:
        return None
    return gap
