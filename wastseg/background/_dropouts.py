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
from numba import njit

from wastseg.labels import consecutive

#: Gaussian smoothing of the colour image before the per-pixel comparison (px).
SMOOTH_SIGMA_PX: Final = 1.5
#: Margin (px) of the crop that is smoothed round a region: more than the radius of OpenCV's
#: 8-bit Gaussian kernel for SMOOTH_SIGMA_PX (round(6 sigma + 1) | 1 taps).
_BLUR_PAD_PX: Final = int(np.ceil(3 * SMOOTH_SIGMA_PX)) + 2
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
    known = np.asarray(known, bool)
    holes = _holes(known, out)
    if holes is None:
        return out
    n, comp = cv2.connectedComponents(holes, connectivity=8, ltype=cv2.CV_32S)
    # Regions are 8-connected, so no two are 8-adjacent: what one region adds never borders
    # another, and the pixels it adds have no height, so they are nobody's colour sample.
    # Each region's test depends on the input labels only: the blobs a region touches (its
    # 8-neighbours' labels) are found for all regions in one pass, only regions of at most
    # max_px pixels that touch exactly one blob are looked at, and their samples are taken
    # before any region is filled.
    area, box, touch_lo, touch_hi = _region_stats(comp, n, out)
    h, w = out.shape
    r = int(radius_px)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    half = ((disc.sum(axis=1) - 1) // 2).astype(np.int64)  # the disc's half width per row
    todo = (area <= max_px) & (touch_hi > 0) & (touch_lo == touch_hi)
    todo[0] = False
    looked = []
    for c in np.flatnonzero(todo):
        x, y, bw, bh = (int(v) for v in box[c])
        y0, y1, x0, x1 = max(y - r, 0), min(y + bh + r, h), max(x - r, 0), min(x + bw + r, w)
        region = comp[y0:y1, x0:x1] == c
        # valid blob and belt pixels within the disc round the region (a dilation by it)
        on_blob, on_belt = _ring_samples(
            region, out[y0:y1, x0:x1], known[y0:y1, x0:x1], touch_hi[c], half
        )
        if len(on_blob) >= MIN_SAMPLES and len(on_belt) >= MIN_SAMPLES:
            looked.append((touch_hi[c], (y0, y1, x0, x1), region, on_blob, on_belt))
    if not looked:
        return consecutive(out)
    # The smoothed colour of the regions' crops only: blurred with a margin wider than the
    # kernel's radius, so every crop pixel has its whole-image value (LAB is per pixel);
    # uint8 LAB, which the kernels read as float32.
    crops = np.array([q[1] for q in looked])
    b0, b1 = max(crops[:, 0].min() - _BLUR_PAD_PX, 0), min(crops[:, 1].max() + _BLUR_PAD_PX, h)
    a0, a1 = max(crops[:, 2].min() - _BLUR_PAD_PX, 0), min(crops[:, 3].max() + _BLUR_PAD_PX, w)
    smooth = cv2.GaussianBlur(np.ascontiguousarray(rgb[b0:b1, a0:a1]), (0, 0), SMOOTH_SIGMA_PX)
    lab_img = cv2.cvtColor(smooth, cv2.COLOR_RGB2LAB)
    for blob_id, (y0, y1, x0, x1), region, on_blob, on_belt in looked:
        lab = lab_img[y0 - b0 : y1 - b0, x0 - a0 : x1 - a0]
        m_blob = _median_colour(lab, on_blob)  # = np.median(lab[mask], axis=0)
        m_belt = _median_colour(lab, on_belt)
        if float(np.linalg.norm(m_blob - m_belt)) < min_contrast:
            continue
        take = _nearer(lab, region, m_blob, m_belt)  # region & (|lab - m_blob| < |lab - m_belt|)
        if not take.any():
            continue
        sub = out[y0:y1, x0:x1]
        blob = sub == blob_id
        k, pieces = cv2.connectedComponents((take | blob).view(np.uint8), connectivity=4)
        attached = np.zeros(k, bool)
        attached[pieces[blob]] = True
        take &= attached[pieces]
        sub[take] = blob_id
    return consecutive(out)


@njit(cache=True, nogil=True)
def _ring_samples(region, sub, known, blob_id, half):
    """Flat indices (raster order) of the valid pixels of blob ``blob_id`` and of the belt
    (label 0) that a dilation of ``region`` by the disc with row half widths ``half`` covers
    (``cv2.dilate``: the disc centred, nothing beyond the crop)."""
    h, w = region.shape
    r = (half.shape[0] - 1) // 2
    rows = np.zeros(h, np.bool_)
    for y in range(h):
        for x in range(w):
            if region[y, x]:
                rows[y] = True
                break
    ry0, ry1 = h, 0  # the region's rows
    for y in range(h):
        if rows[y]:
            ry0 = min(ry0, y)
            ry1 = y + 1
    # per region row, the distance from each pixel to the row's nearest region pixel
    big = h + w + r + 1
    near = np.full((h, w), big, np.int64)
    for y in range(ry0, ry1):
        if not rows[y]:
            continue
        last = -big
        for x in range(w):
            if region[y, x]:
                last = x
            near[y, x] = x - last
        last = 2 * big
        for x in range(w - 1, -1, -1):
            if region[y, x]:
                last = x
            near[y, x] = min(near[y, x], last - x)
    blob = np.empty(h * w, np.int64)
    belt = np.empty(h * w, np.int64)
    nb = 0
    ne = 0
    for y in range(max(ry0 - r, 0), min(ry1 + r, h)):
        for x in range(w):
            v = sub[y, x]
            if not known[y, x] or (v != blob_id and v != 0):
                continue
            hit = False
            for yy in range(max(y - r, ry0), min(y + r + 1, ry1)):
                if rows[yy] and near[yy, x] <= half[yy - y + r]:
                    hit = True
                    break
            if not hit:
                continue
            if v == blob_id:
                blob[nb] = y * w + x
                nb += 1
            else:
                belt[ne] = y * w + x
                ne += 1
    return blob[:nb], belt[:ne]


@njit(cache=True, nogil=True)
def _median_colour(lab, idx):
    """Per channel, the median of uint8 ``lab`` at flat pixel indices ``idx`` (float32; the
    mean of the two middle values for an even count, as ``np.median``), from a histogram."""
    w = lab.shape[1]
    n = idx.shape[0]
    out = np.empty(3, np.float32)
    for ch in range(3):
        hist = np.zeros(256, np.int64)
        for i in range(n):
            hist[lab[idx[i] // w, idx[i] % w, ch]] += 1
        out[ch] = _middle(hist, n)
    return out


@njit(cache=True, nogil=True, inline="always")
def _middle(hist, n):
    """Median (float32) of the n values counted in ``hist``."""
    lo_rank, hi_rank = (n - 1) // 2, n // 2  # 0-based ranks of the middle value(s)
    seen = 0
    lo = -1
    for v in range(hist.shape[0]):
        seen += hist[v]
        if lo < 0 and seen > lo_rank:
            lo = v
        if seen > hi_rank:
            return (np.float32(lo) + np.float32(v)) / np.float32(2.0)
    return np.float32(np.nan)


@njit(cache=True, nogil=True)
def _nearer(lab, region, m_blob, m_belt):
    """``region`` pixels whose colour is nearer ``m_blob`` than ``m_belt`` (float32 Euclidean
    distances summed in channel order, as ``np.linalg.norm(lab - m, axis=2)``)."""
    h, w = region.shape
    out = np.zeros((h, w), np.bool_)
    for y in range(h):
        for x in range(w):
            if not region[y, x]:
                continue
            a0 = np.float32(lab[y, x, 0]) - m_blob[0]
            a1 = np.float32(lab[y, x, 1]) - m_blob[1]
            a2 = np.float32(lab[y, x, 2]) - m_blob[2]
            b0 = np.float32(lab[y, x, 0]) - m_belt[0]
            b1 = np.float32(lab[y, x, 1]) - m_belt[1]
            b2 = np.float32(lab[y, x, 2]) - m_belt[2]
            da = np.sqrt((a0 * a0 + a1 * a1) + a2 * a2)
            db = np.sqrt((b0 * b0 + b1 * b1) + b2 * b2)
            out[y, x] = da < db
    return out


@njit(cache=True, nogil=True)
def _holes(known, labels):
    """uint8 1 where there is no height and no blob; None when there is no such pixel or no
    blob at all."""
    h, w = labels.shape
    holes = np.zeros((h, w), np.uint8)
    any_hole = False
    any_blob = False
    for y in range(h):
        for x in range(w):
            if labels[y, x] > 0:
                any_blob = True
            elif not known[y, x]:
                holes[y, x] = 1
                any_hole = True
    if not (any_hole and any_blob):
        return None
    return holes


@njit(cache=True, nogil=True)
def _region_stats(comp, n, labels):
    """Per region 0..n-1 of ``comp``: pixels, bounding box ``(x, y, width, height)`` (as
    ``cv2.connectedComponentsWithStats``), and the smallest and largest blob label among its
    pixels' 8-neighbours (``touch_lo`` > ``touch_hi`` = 0 when it touches none)."""
    h, w = comp.shape
    area = np.zeros(n, np.int64)
    x0 = np.full(n, w, np.int64)
    y0 = np.full(n, h, np.int64)
    x1 = np.full(n, -1, np.int64)
    y1 = np.full(n, -1, np.int64)
    lo = np.full(n, np.iinfo(np.int32).max, np.int32)
    hi = np.zeros(n, np.int32)
    for y in range(h):
        for x in range(w):
            c = comp[y, x]
            if c == 0:
                continue
            area[c] += 1
            x0[c] = min(x0[c], x)
            y0[c] = min(y0[c], y)
            x1[c] = max(x1[c], x)
            y1[c] = max(y1[c], y)
            for yy in range(max(y - 1, 0), min(y + 2, h)):
                for xx in range(max(x - 1, 0), min(x + 2, w)):
                    v = labels[yy, xx]
                    if v > 0:
                        lo[c] = min(lo[c], v)
                        hi[c] = max(hi[c], v)
    box = np.empty((n, 4), np.int64)
    for c in range(n):
        box[c, 0] = x0[c]
        box[c, 1] = y0[c]
        box[c, 2] = x1[c] - x0[c] + 1
        box[c, 3] = y1[c] - y0[c] + 1
    return area, box, lo, hi
