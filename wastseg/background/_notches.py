"""Depth-less notches in a blob's outline: the outline decides what depth cannot (beyond the
paper).

A dark, glossy or steep patch of an object returns no depth. Inside the blob it is a hole and
is filled (``max_hole_px``); where it reaches the blob's outline (the lower half of a stone,
a bite out of a brick's edge) it is open to the belt, so it is neither a hole nor a rim
(``rim_px``), and the blob keeps a notch that costs a small object a tenth of its area or more.
Two things tell such a patch from belt without depth, with no colour:

- **Its outline is mostly the blob's.** A patch of the object is surrounded by the object
  wherever it is not at the object's edge; a depth-less strip along a blob (a projector shadow,
  the blurred foot of a step) is bounded by the blob on one side and the belt on the other,
  about half and half. A region more than ``notch_min_share`` of whose outline pixels (its
  8-neighbours outside it) are its blob's, not the belt's, qualifies.
- **It is not the blob's projector shadow.** With the projector on the camera's right, a row's
  run of invalid pixels with the belt on its left end and the object on its right end starts
  with ``w = fx * baseline_m * (1 / Z_object - 1 / Z_belt)`` shadow pixels (the rim fill's
  shadow model, :func:`wastseg.background._boundary.fill_rim`). On a belt 1.2 m away that is
  2-5 px, but on a table 0.8 m away under a tall box it is 15-20 px and its outline is mostly
  the box. Those pixels are taken out first; at least :data:`THICK_SHARE` of the region must
  remain after an opening with the depth-less objects' disc
  (:data:`wastseg.background._depthless.OPEN_PX`, 2 px: thicker than a speck or a dropout
  line along a step).

Such a region of :data:`MIN_PX` to ``notch_max_px`` pixels that touches exactly one blob,
lies on pixels the belt model observed (GMM mode: the belt was measurable there) and within
:data:`REACH_PX` of the blobs' bounding box, joins the blob: its non-shadow pixels that are
8-connected to the blob. Regions are 8-connected components of the depth-less non-blob pixels,
so no two touch and the decisions do not depend on their order; no two blobs are joined and
the number of blobs stays the same. See docs/algorithm.md, "Notch fill".
"""

from __future__ import annotations

from typing import Final

import cv2
import numpy as np
from numba import njit

from wastseg.background._boundary import _OCCLUDER_PX, SHADOW_SEARCH_PX, _in_shadow
from wastseg.background._depthless import _DISC, _K3  # its opening: body against specks
from wastseg.labels import grow_box, nonzero_box

#: Fewest pixels of a notch.
MIN_PX: Final = 30
#: Share of a region's pixels that must survive the shadow test and the opening.
THICK_SHARE: Final = 0.6
#: Farthest (px) a notch reaches beyond the blobs' bounding box.
REACH_PX: Final = 32
#: Margin of a region's crop: the ring, the shadow runs and the occluder search.
_PAD: Final = SHADOW_SEARCH_PX + _OCCLUDER_PX + 1


def fill_notches(
    labels: np.ndarray,
    height: np.ndarray,
    belt: np.ndarray,
    depth: np.ndarray,
    fb: float,
    projector_side: str,
    min_share: float,
    max_px: int,
    within: tuple[int, int, int, int] | None = None,
    tight: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """Give each depth-less notch of the module docstring to its blob.

    Parameters
    ----------
    labels : (H, W) int32 ndarray
        Local masks 1..N, 0 elsewhere.
    height : (H, W) float32 ndarray
        Height above the belt (mm), NaN where unknown: the depth-less pixels.
    belt : (H, W) float ndarray
        Any per-pixel level of the belt model, NaN where it has no belt (never saw one there);
        a region with such a pixel is left alone.
    depth : (H, W) float ndarray
        Depth in metres, 0 = invalid (for the shadow widths).
    fb : float
        ``fx * baseline_m`` (px m); 0 skips the shadow test.
    projector_side : {"right", "left", "none"}
        ``"none"`` skips the shadow test.
    min_share : float
        A region's outline must be its blob's for more than this share.
    max_px : int
        Larger regions are left alone.
    within : (y0, y1, x0, x1), optional
        A box (half-open) outside which ``labels`` is 0, to find the blobs' box in; the whole
        image by default. The result is the same either way.
    tight : (y0, y1, x0, x1), optional
        The blobs' bounding box (half-open), if known; ``within`` is then not used.

    Returns
    -------
    (H, W) int32 ndarray
        ``labels`` with the added pixels, a new array (``labels`` itself when nothing joins);
        each blob is still one 8-connected piece and keeps its number.

    Examples
    --------
    >>> import numpy as np
    >>> h = np.zeros((40, 40), np.float32)
    >>> labels = np.zeros((40, 40), np.int32); labels[5:25, 5:35] = 1
    >>> h[5:25, 5:35] = 50.0
    >>> h[15:30, 12:28] = np.nan  # a dark patch on the blob's lower edge, and the belt below
    >>> labels[15:25, 12:28] = 0
    >>> out = fill_notches(labels, h, np.zeros((40, 40)), np.ones((40, 40)), 0.0, "none", 0.5, 1500)
    >>> int((out == 1).sum() - (labels == 1).sum())  # the notch: its outline is mostly blob
    240
    """
    labels = np.asarray(labels, np.int32)
    out = labels
    h, w = labels.shape
    if tight is None:
        tight = nonzero_box(labels, 0, within=within)
        if tight is None:
            return labels
    box = grow_box(tight, REACH_PX + 1, (h, w))
    # Regions are found in the blobs' box grown by REACH_PX + 1; one that reaches its edge
    # (where that is not the image's edge) reaches too far and is left alone.
    y0, y1, x0, x1 = box
    holes = _holes(height, labels, y0, y1, x0, x1)
    if holes is None:
        return labels
    # Only a region with a core that an erosion by the disc keeps can pass the thickness
    # test, so regions are grown from those cores alone (most depth-less pixels are specks).
    comp, boxes, areas = _regions_from(holes, cv2.erode(holes, _DISC), max_px)
    shadows = fb > 0 and projector_side != "none"
    for c in range(len(areas)):
        area = int(areas[c])
        if area < MIN_PX or area > max_px:
            continue
        by0, by1, bx0, bx1 = (int(v) for v in boxes[c])
        gy0, gy1, gx0, gx1 = by0 + y0, by1 + y0, bx0 + x0, bx1 + x0  # frame coordinates
        if (gy0 == y0 > 0) or (gx0 == x0 > 0) or (gy1 == y1 < h) or (gx1 == x1 < w):
            continue
        cy0, cy1 = max(gy0 - _PAD, 0), min(gy1 + _PAD, h)
        cx0, cx1 = max(gx0 - _PAD, 0), min(gx1 + _PAD, w)
        region = np.zeros((cy1 - cy0, cx1 - cx0), bool)  # the crop may reach past ``comp``
        region[gy0 - cy0 : gy1 - cy0, gx0 - cx0 : gx1 - cx0] = comp[by0:by1, bx0:bx1] == c + 1
        sub = out[cy0:cy1, cx0:cx1]
        ring = (cv2.dilate(region.view(np.uint8), _K3) > 0) & ~region
        touching = sub[ring]
        blob = int(touching.max())
        if blob == 0 or touching[touching > 0].min() != blob:  # no blob, or two
            continue
        if not np.isfinite(belt[cy0:cy1, cx0:cx1][region]).all():
            continue
        on_blob = int(np.count_nonzero(touching))
        on_belt = touching.size - on_blob  # valid: an invalid one would be in the region
        if on_blob <= min_share * (on_blob + on_belt):
            continue
        keep = region.copy()
        if shadows:
            keep &= ~_shadow_mask(
                region, sub, height[cy0:cy1, cx0:cx1], depth[cy0:cy1, cx0:cx1], fb, projector_side
            )
        opened = cv2.morphologyEx(keep.view(np.uint8), cv2.MORPH_OPEN, _DISC)
        if np.count_nonzero(opened) < THICK_SHARE * area:
            continue
        mine = sub == blob
        k, pieces = cv2.connectedComponents((keep | mine).view(np.uint8), connectivity=8)
        attached = np.zeros(k, bool)
        attached[pieces[mine]] = True
        if out is labels:  # the first join: from here on a copy is written
            out = np.array(labels, np.int32, copy=True)
            sub = out[cy0:cy1, cx0:cx1]
        sub[keep & attached[pieces]] = blob
    return out


def _shadow_mask(
    region: np.ndarray,
    lab: np.ndarray,
    height: np.ndarray,
    depth: np.ndarray,
    fb: float,
    projector_side: str,
) -> np.ndarray:
    """The region's pixels in the projector shadow its blob casts (the rim fill's model).

    The crop's margin holds every run end and occluder the test looks at; with the projector
    on the left, the crop is mirrored so that it is on the right."""
    flip = projector_side == "left"
    if flip:
        region, lab, height, depth = (
            np.ascontiguousarray(a[:, ::-1]) for a in (region, lab, height, depth)
        )
    ys, xs = np.nonzero(region)
    shadow = _in_shadow(
        ys.astype(np.int32),
        xs.astype(np.int32),
        np.ascontiguousarray(lab),
        np.ascontiguousarray(height),
        np.ascontiguousarray(depth, dtype=np.float32),
        fb,
    )
    out = np.zeros(region.shape, bool)
    out[ys[shadow], xs[shadow]] = True
    return out[:, ::-1] if flip else out


@njit(cache=True, nogil=True)
def _holes(height, labels, y0, y1, x0, x1):
    """uint8 1 where the box ``[y0:y1, x0:x1]`` has no height (NaN) and no blob; None when
    there is no such pixel. Branch-free on the whole arrays and the box's bounds: a branch
    per pixel on a frame of specks costs several times the pass."""
    holes = np.zeros((y1 - y0, x1 - x0), np.uint8)
    n = 0
    for y in range(y0, y1):
        for x in range(x0, x1):
            v = height[y, x]
            b = np.uint8((labels[y, x] == 0) & (v != v))
            holes[y - y0, x - x0] = b
            n += b
    if n == 0:
        return None
    return holes


@njit(cache=True, nogil=True)
def _regions_from(holes, seeds, max_px):
    """The 8-connected regions of ``holes`` that hold a ``seeds`` pixel: their labels 1..m
    (0 elsewhere), boxes ``(y0, y1, x0, x1)`` (half-open) and pixel counts. A region's count
    stops at ``max_px + 1``; its pixels are all labelled."""
    h, w = holes.shape
    n_holes = 0
    n_seeds = 0
    for y in range(h):
        for x in range(w):
            n_holes += holes[y, x] != 0
            n_seeds += seeds[y, x] != 0
    # sized up front: arrays grown inside the loops make numba's code several times slower
    comp = np.zeros((h, w), np.int32)
    boxes = np.zeros((n_seeds, 4), np.int64)
    areas = np.zeros(n_seeds, np.int64)
    stack_y = np.empty(n_holes, np.int32)
    stack_x = np.empty(n_holes, np.int32)
    m = 0
    for y in range(h):
        for x in range(w):
            if seeds[y, x] == 0 or comp[y, x] != 0:
                continue
            m += 1
            comp[y, x] = m
            stack_y[0] = y
            stack_x[0] = x
            top = 1
            ya, yb, xa, xb, n = y, y, x, x, 0
            while top > 0:
                top -= 1
                qy = stack_y[top]
                qx = stack_x[top]
                n += 1
                ya = min(ya, qy)
                yb = max(yb, qy)
                xa = min(xa, qx)
                xb = max(xb, qx)
                for yy in range(max(qy - 1, 0), min(qy + 2, h)):
                    for xx in range(max(qx - 1, 0), min(qx + 2, w)):
                        if holes[yy, xx] != 0 and comp[yy, xx] == 0:
                            comp[yy, xx] = m
                            stack_y[top] = yy
                            stack_x[top] = xx
                            top += 1
            boxes[m - 1, 0] = ya
            boxes[m - 1, 1] = yb + 1
            boxes[m - 1, 2] = xa
            boxes[m - 1, 3] = xb + 1
            areas[m - 1] = min(n, max_px + 1)
    return comp, boxes[:m].copy(), areas[:m].copy()
