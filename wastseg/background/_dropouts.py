"""Depth dropouts on an object's edge: colour decides what depth cannot (beyond the paper).

Dark, specular or steep patches return no depth. A dropout inside a blob is a hole and is
filled (``max_hole_px``); a dropout that straddles the blob's outline (a black patch covering
the lower half of a stone) is open to the belt, so the blob keeps a notch, and on a small object
the notch costs a tenth of its area. Colour still sees the object there: the projector's shadow
and the depth dropout do not reach the colour camera. For every connected depth-less region of
at most ``dropout_max_px`` pixels that touches exactly one blob, the blob's and the belt's
colour are taken from their valid pixels within ``dropout_radius_px`` of the region (medians in
CIELAB of the image smoothed by :data:`SMOOTH_SIGMA_PX`); when the two differ by at least
``dropout_min_contrast`` (dust can make them equal, and then nothing is decided), the region's
pixels nearer the blob's colour than the belt's, 4-connected to the blob, join it.

A region touching two blobs is left alone (the pixels are between objects, where colour says
nothing about which), and nothing is added that is not connected to its blob, so the number of
blobs and which pixels are depth-backed stay as they were.
"""

from __future__ import annotations

from typing import Final

import cv2
import numpy as np

#: Gaussian smoothing of the colour image before the per-pixel comparison (px).
SMOOTH_SIGMA_PX: Final = 1.5
#: Fewest valid pixels of the blob and of the belt round a region to take their colour from.
MIN_SAMPLES: Final = 10


def fill_dropouts(
    labels: np.ndarray,
    known: np.ndarray,
    rgb: np.ndarray,
    radius_px: int,
    max_px: int,
    min_contrast: float,
) -> np.ndarray:
    """Give depth-less pixels on a blob's edge to the blob when their colour is the blob's.

    Parameters
    ----------
    labels : (H, W) int32 ndarray
        Local masks 1..N, 0 elsewhere.
    known : (H, W) bool ndarray
        Pixels with a height (valid depth the model saw).
    rgb : (H, W, 3) uint8 ndarray
    radius_px : int
        Ring round a region whose valid pixels give the blob's and the belt's colour.
    max_px : int
        Larger depth-less regions (a projector shadow along a rail) are not looked at.
    min_contrast : float
        Smallest CIELAB distance between the blob's and the belt's median colour.

    Returns
    -------
    (H, W) int32 ndarray
        ``labels`` with the added pixels (a copy), numbered 1..N in raster order; each blob
        is still one 8-connected piece.
    """
    out = np.array(labels, np.int32, copy=True)
    holes = (~np.asarray(known, bool)) & (out == 0)
    if not holes.any() or not (out > 0).any():
        return out
    n, comp, stats, _ = cv2.connectedComponentsWithStats(
        holes.view(np.uint8), connectivity=8, ltype=cv2.CV_32S
    )
    h, w = out.shape
    r = int(radius_px)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    lab_img = None
    for c in range(1, n):
        x, y, bw, bh, area = (int(v) for v in stats[c])
        if area > max_px:
            continue
        y0, y1, x0, x1 = max(y - r, 0), min(y + bh + r, h), max(x - r, 0), min(x + bw + r, w)
        region = comp[y0:y1, x0:x1] == c
        sub = out[y0:y1, x0:x1]
        touch = cv2.dilate(region.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
        blobs = np.unique(sub[touch & (sub > 0)])
        if blobs.size != 1:
            continue
        blob = sub == blobs[0]
        ring = cv2.dilate(region.view(np.uint8), disc).view(bool)
        valid = np.asarray(known[y0:y1, x0:x1], bool)
        on_blob, on_belt = ring & blob & valid, ring & (sub == 0) & valid
        if on_blob.sum() < MIN_SAMPLES or on_belt.sum() < MIN_SAMPLES:
            continue
        if lab_img is None:
            smooth = cv2.GaussianBlur(np.ascontiguousarray(rgb), (0, 0), SMOOTH_SIGMA_PX)
            lab_img = cv2.cvtColor(smooth, cv2.COLOR_RGB2LAB).astype(np.float32)
        lab = lab_img[y0:y1, x0:x1]
        m_blob = np.median(lab[on_blob], axis=0)
        m_belt = np.median(lab[on_belt], axis=0)
        if float(np.linalg.norm(m_blob - m_belt)) < min_contrast:
            continue
        d_blob = np.linalg.norm(lab - m_blob, axis=2)
        d_belt = np.linalg.norm(lab - m_belt, axis=2)
        take = region & (d_blob < d_belt)
        if not take.any():
            continue
        k, pieces = cv2.connectedComponents((take | blob).view(np.uint8), connectivity=4)
        attached = np.zeros(k, bool)
        attached[pieces[blob]] = True
        take &= attached[pieces]
        sub[take] = blobs[0]
    return _raster_order(out)


def _raster_order(labels: np.ndarray) -> np.ndarray:
    """Renumber 1..N in raster order of each label's first pixel (an added pixel can come
    before its blob's old first pixel)."""
    flat = labels.ravel()
    ids, first = np.unique(flat, return_index=True)
    keep = ids > 0
    ids, first = ids[keep], first[keep]
    lut = np.zeros(int(ids.max(initial=0)) + 1, np.int32)
    lut[ids[np.argsort(first, kind="stable")]] = np.arange(1, ids.size + 1, dtype=np.int32)
    return lut[labels]
