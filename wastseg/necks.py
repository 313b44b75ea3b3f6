"""Split segments where their outline pinches (beyond the paper; docs/algorithm.md, "Necks").

A small object that touches a big one and was relabeled into it (a stone peeking out beside a
plank) leaves a trace in the merged segment's outline: the outline is pinched on both sides of
the contact, two concave points close together compared with the size of the piece they cut
off. A single convex stone, brick or plank has no such pair. The cut is only made where the
pipeline itself was unsure: most of the cut line must run through inner edges or ambiguous
pixels (``support``), so a mug's handle or an L-shaped visible part of an occluded brick,
whose neck the depth and superpixel stages found nothing at, stays whole.

For every segment, the convexity defects of its outer contour that are at least
``neck_min_depth_px`` deep are paired; a pair is a candidate cut when the straight line between
the two points cuts the segment into pieces whose second largest holds between
``neck_min_piece_px`` and ``neck_max_piece_px`` pixels and at most :data:`MAX_PIECE_FRAC` of
the segment, the line is at most ``neck_max_ratio`` times the square root of that piece's area
long, and at least ``neck_min_support`` of the line's pixels inside the segment are supported.
The shortest candidate (relative to its piece) is cut; the piece gets a new label and both
sides are tried again, up to :data:`MAX_ROUNDS` times.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from wastseg.labels import label_stats
from wastseg.params import RefineParams

#: The piece cut off holds at most this share of the segment (the rest is the body).
MAX_PIECE_FRAC = 0.45
#: Rounds of cutting (a segment with three merged stones needs two or three).
MAX_ROUNDS = 3
#: Supporting pixels: inner edges are dilated by this (px) on each side.
SUPPORT_RADIUS_PX = 2
#: The cut line drawn into the segment is this thick (px): 4-connected pieces stay apart.
CUT_PX = 2


def neck_support(inner_edges: np.ndarray, ambiguous: np.ndarray) -> np.ndarray:
    """Pixels where the pipeline was unsure: inner edges (dilated) or ambiguous pixels.

    Parameters
    ----------
    inner_edges, ambiguous : (H, W) bool ndarray

    Returns
    -------
    (H, W) bool ndarray
    """
    k = 2 * SUPPORT_RADIUS_PX + 1
    edges = np.ascontiguousarray(inner_edges, bool).view(np.uint8)  # 0/1: no copy
    dil = cv2.dilate(edges, np.ones((k, k), np.uint8)).view(bool)  # a dilated 0/1 is 0/1
    return dil | np.asarray(ambiguous, bool)


def split_necks(labels: np.ndarray, support: np.ndarray, p: RefineParams) -> np.ndarray:
    """Cut pieces off segments at necks of their outline.

    Parameters
    ----------
    labels : (H, W) integer ndarray
        0 = background.
    support : (H, W) bool ndarray
        Where a cut may run (:func:`neck_support`).
    p : RefineParams
        ``neck_*`` fields.

    Returns
    -------
    (H, W) int32 ndarray
        ``labels`` with every piece cut off under a new label (max + 1, ...), not consecutive.

    Raises
    ------
    ValueError
        If ``support`` has another shape than ``labels``.
    """
    out = np.asarray(labels).astype(np.int32, copy=True)
    support = np.asarray(support, bool)
    if support.shape != out.shape:
        raise ValueError(
            f"`support` (shape {support.shape}) must have the shape of `labels` (shape {out.shape})"
        )
    boxes, moments = label_stats(out)
    big = moments[:, 0] >= 2 * p.neck_min_piece_px
    big[0] = False
    todo = [int(v) for v in np.flatnonzero(big)]
    nxt = len(boxes)
    for _ in range(MAX_ROUNDS):
        if not todo:
            break
        again = []
        for lab in todo:
            y0, y1, x0, x1 = (int(v) for v in boxes[lab])
            piece = _best_cut(out, support, lab, (slice(y0, y1), slice(x0, x1)), p)
            if piece is None:
                continue
            ys, xs = piece
            out[ys, xs] = nxt
            again += [lab, nxt]
            nxt += 1
        if again:
            boxes, _ = label_stats(out)
        todo = again
    return out


def _best_cut(
    out: np.ndarray, support: np.ndarray, lab: int, box: tuple[slice, slice], p: RefineParams
) -> tuple[np.ndarray, np.ndarray] | None:
    """Pixel coordinates (ys, xs) of the piece the best neck cut takes off ``lab``, or None."""
    y0, x0 = max(box[0].start - 1, 0), max(box[1].start - 1, 0)
    y1, x1 = box[0].stop + 1, box[1].stop + 1
    inside = out[y0:y1, x0:x1] == lab
    mask = inside.view(np.uint8)  # 0/1: no copy
    area = int(np.count_nonzero(inside))
    if area < 2 * p.neck_min_piece_px:
        return None
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(contours, key=len)
    if len(c) < 8:
        return None
    try:
        defects = cv2.convexityDefects(c, cv2.convexHull(c, returnPoints=False))
    except cv2.error:  # self-intersecting outlines (1 px wide parts) have no defects to use
        return None
    if defects is None:
        return None
    far = _deep_points(c, defects.reshape(-1, 4), p.neck_min_depth_px * 256)
    if len(far) < 2:
        return None  # no pair to cut between
    sup = support[y0:y1, x0:x1]
    best, best_ratio = None, np.inf
    # a cut can only be taken if length <= ratio * sqrt(piece) for a piece no larger than this
    root_max = np.sqrt(min(p.neck_max_piece_px, MAX_PIECE_FRAC * area))
    for a in range(len(far)):
        for b in range(a + 1, len(far)):
            pa, pb = (int(far[a, 0]), int(far[a, 1])), (int(far[b, 0]), int(far[b, 1]))
            length = float(np.hypot(pa[0] - pb[0], pa[1] - pb[1]))
            if length < 2 or length > min(p.neck_max_ratio, best_ratio) * root_max:
                continue  # too long for any piece it could cut off (before drawing anything)
            share = _support(inside, sup, pa, pb)
            if share is None or share < p.neck_min_support:
                continue
            cut = cv2.line(mask.copy(), pa, pb, 0, CUT_PX)
            n, pieces, stats, _ = cv2.connectedComponentsWithStats(cut, connectivity=4)
            if n < 3:
                continue
            sizes = stats[1:, cv2.CC_STAT_AREA]
            second = int(np.argsort(sizes)[-2]) + 1
            a_piece = int(stats[second, cv2.CC_STAT_AREA])
            if not p.neck_min_piece_px <= a_piece <= p.neck_max_piece_px:
                continue
            if a_piece > MAX_PIECE_FRAC * area:
                continue
            ratio = length / np.sqrt(a_piece)
            if ratio <= p.neck_max_ratio and ratio < best_ratio:
                best, best_ratio = pieces == second, ratio
    if best is None:
        return None
    ys, xs = np.nonzero(best)
    return ys + y0, xs + x0


def _support(
    inside: np.ndarray, sup: np.ndarray, pa: tuple[int, int], pb: tuple[int, int]
) -> float | None:
    """Share of the pixels of the 1 px line from ``pa`` to ``pb`` (x, y) inside the segment
    that are supported; None if none is inside. The line is drawn on the box of its two ends
    only (its pixels do not depend on where the box lies)."""
    x0, x1 = min(pa[0], pb[0]), max(pa[0], pb[0]) + 1
    y0, y1 = min(pa[1], pb[1]), max(pa[1], pb[1]) + 1
    line = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.line(line, (pa[0] - x0, pa[1] - y0), (pb[0] - x0, pb[1] - y0), 1, 1)
    on = line.view(bool) & inside[y0:y1, x0:x1]
    n = np.count_nonzero(on)
    return np.count_nonzero(on & sup[y0:y1, x0:x1]) / n if n else None


@njit(cache=True, nogil=True)
def _deep_points(contour, defects, min_depth):
    """The far points ((k, 2) x, y of ``contour``, (n, 1, 2)) of the convexity ``defects``
    ((m, 4): start, end, far point index, depth * 256) at least ``min_depth`` deep."""
    k = 0
    for i in range(defects.shape[0]):
        if defects[i, 3] >= min_depth:
            k += 1
    out = np.empty((k, 2), contour.dtype)
    k = 0
    for i in range(defects.shape[0]):
        if defects[i, 3] >= min_depth:
            out[k] = contour[defects[i, 2], 0]
            k += 1
    return out
