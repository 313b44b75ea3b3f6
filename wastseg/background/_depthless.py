"""Objects the sensor sees no depth on: large depth-less regions where the belt was measured.

A dark (IR-absorbing), glossy or wet object can return no depth at all. It is then a hole in
the depth map, not a raised blob, and no height test can find it. The empty belt, however, was
measured there: every training frame of a :class:`~wastseg.background.GmmModel` that saw the
pixel had depth at it, and the belt's own dropouts are specks, ragged lines along depth steps
and projector shadows beside raised objects. So a depth-less region that is

- on pixels the belt model observed,
- still at least ``depthless_min_px`` px after an opening with a disc of radius
  :data:`OPEN_PX` (specks and the 1-2 px dropout lines along steps do not survive it),
- at most ``depthless_max_px`` px, and
- farther than ``rim_px + 2`` px from every blob (a region beside a blob is that blob's rim or
  its projector shadow, decided by :func:`~wastseg.background._boundary.fill_rim`)

is an object: the opened core, grown back by :data:`OPEN_PX` px within the depth-less pixels,
becomes a local mask of its own. A single invalid pixel never becomes foreground; the evidence
is the region's size against a belt that is measurable there. Plane mode has no such record
(nothing says the table was measurable at a pixel) and never calls this. See docs/algorithm.md,
"Objects without depth".
"""

from __future__ import annotations

from typing import Final

import cv2
import numpy as np
from numba import njit

from wastseg.labels import consecutive, label_stats
from wastseg.params import BackgroundParams

#: Radius (px) of the opening that separates a region's body from dropout specks and lines.
OPEN_PX: Final = 2
_DISC: Final = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * OPEN_PX + 1, 2 * OPEN_PX + 1))
_K3: Final = np.ones((3, 3), np.uint8)


def add_depthless(
    labels: np.ndarray, n: int, depth: np.ndarray, observed: np.ndarray, p: BackgroundParams
) -> tuple[np.ndarray, int]:
    """Add the depth-less objects of the module docstring to a frame's local masks.

    Parameters
    ----------
    labels : (H, W) int32 ndarray
        Local masks 1..``n`` in raster order, 0 = belt.
    n : int
        Number of local masks.
    depth : (H, W) float ndarray
        The frame's depth in metres, 0 = invalid.
    observed : (H, W) bool ndarray
        Pixels where the belt model has a belt (it saw depth there while training).
    p : BackgroundParams
        ``depthless_min_px`` (0 = off), ``depthless_max_px`` and ``rim_px`` are read.

    Returns
    -------
    labels : (H, W) int32 ndarray
        The local masks with the new ones, renumbered 1..N in raster order (the input array
        when nothing was added).
    n : int
        Their number.
    """
    if p.depthless_min_px <= 0:
        return labels, n
    hole = _holes(depth, observed)
    core = cv2.morphologyEx(hole, cv2.MORPH_OPEN, _DISC)
    if cv2.countNonZero(core) < p.depthless_min_px:
        return labels, n
    reach = p.rim_px + 2
    m = OPEN_PX + reach + 1  # how far a region's tests look beyond its core
    h, w = labels.shape
    # labelled within the cores' box (grown by m); without stats OpenCV's labelling is ~7x
    # faster, and the cores' boxes and sizes come from one pass over runs instead
    bx, by, bw, bh = cv2.boundingRect(core)
    y0, y1, x0, x1 = max(by - m, 0), min(by + bh + m, h), max(bx - m, 0), min(bx + bw + m, w)
    nc, comp = cv2.connectedComponents(core[y0:y1, x0:x1], connectivity=8, ltype=cv2.CV_32S)
    boxes, moments = label_stats(comp)
    hole_b, labels_b = hole[y0:y1, x0:x1], labels[y0:y1, x0:x1]
    out = None
    for c in range(1, nc):
        if not p.depthless_min_px <= moments[c, 0] <= p.depthless_max_px:
            continue
        r0, r1, c0, c1 = boxes[c].tolist()
        box = (slice(max(r0 - m, 0), r1 + m), slice(max(c0 - m, 0), c1 + m))
        region = (comp[box] == c).view(np.uint8)
        for _ in range(OPEN_PX):
            region = cv2.dilate(region, _K3) & hole_b[box]
        near = cv2.dilate(region, np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)) > 0
        if (labels_b[box][near] != 0).any():
            continue
        if out is None:
            out = labels.copy()
        n += 1
        out[y0:y1, x0:x1][box][region > 0] = n
    if out is None:
        return labels, n
    return consecutive(out), n


@njit(cache=True, nogil=True)
def _holes(depth, observed):
    """uint8 0/1: ``(depth <= 0) & observed``, in one pass."""
    h, w = depth.shape
    out = np.empty((h, w), np.uint8)
    for y in range(h):
        for x in range(w):
            out[y, x] = np.uint8((depth[y, x] <= 0) & observed[y, x])
    return out
