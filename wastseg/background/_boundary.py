"""Foreground boundary: where a blob's outline lies on a blurred depth step, and which
depth-less pixels on its rim belong to it.

Two physical facts about an active depth sensor decide a blob's last pixel or two:

1. **The correlation window blurs depth steps** over ~3 px. Belt pixels next to a tall object
   read a few centimetres high and pass ``min_height_mm``. A step of height ``A`` blurred by a
   symmetric kernel crosses ``A / 2`` exactly at the true edge; a wall (slope ``s`` mm/px, seen
   in perspective) blurred by a Gaussian of ``sigma`` px reads ``sigma s / sqrt(2 pi)`` at its
   foot. A pixel is object when its height is at least
   ``edge_alpha * A + edge_blur_px * s / sqrt(2 pi)``, with ``A`` and ``s`` read 2 and 4 px
   further into the blob along its inward normal (beyond the blur) and extrapolated back to
   the pixel (:func:`refine_steps`).
2. **Depth drops out on rims and in projector shadows.** Object pixels without depth at a rim
   are object; belt pixels in the projector's shadow are belt. A depth-less pixel within
   ``rim_px`` of a blob joins it when more valid pixels of its 5x5 neighbourhood belong to the
   blob than to the belt, unless it lies in the part of a shadow that the occluder's geometry
   predicts: with the projector on the camera's right (``projector_side``), a row's run of
   invalid pixels that has belt on its left end and the object on its right end starts with
   ``w = fx * baseline_m * (1 / Z_object - 1 / Z_belt)`` shadow pixels (:func:`fill_rim`).

Neither step merges blobs: a rim pixel joins only a blob that is the only one within
``rim_px + 2`` px, and one that ends up unconnected to its blob is dropped.
"""

from __future__ import annotations

from typing import Final

import cv2
import numpy as np
from numba import njit

from wastseg.labels import grow_box, nonzero_box, padded_box
from wastseg.params import BackgroundParams

#: Step test: inner height samples this far (px) inside the pixel along the inward normal.
EDGE_NEAR_PX: Final = 2.0
EDGE_FAR_PX: Final = 4.0
#: Step test: the inward normal is the gradient of the mask smoothed with this sigma (px).
_NORMAL_SIGMA_PX: Final = 1.5
#: Step test: below this gradient of the smoothed mask (0..255, Sobel) a pixel has no
#: direction and is kept.
_MIN_NORMAL: Final = 1.0
#: 1 / sqrt(2 pi): a Gaussian-blurred ramp of slope s reads sigma * s / sqrt(2 pi) at its foot.
_INV_SQRT_2PI: Final = 0.3989422804014327
#: Rim fill: side of the square window of the valid-neighbour vote (px).
RIM_VOTE_PX: Final = 5
#: Rim fill: invalid runs are followed this far (px) to find their belt and object ends.
SHADOW_SEARCH_PX: Final = 16
#: Rim fill: the occluder's depth is the nearest object pixel within this many px of the run.
_OCCLUDER_PX: Final = 4
#: Rim fill: a pixel counts as shadow when it lies this far (px) inside the predicted width.
SHADOW_SLACK_PX: Final = 1.0
#: Rim fill: stands for "no blob" in the minimum filter of the labels.
_NO_LABEL: Final = np.float32(3e38)


def refine_steps(
    cand: np.ndarray,
    height: np.ndarray,
    p: BackgroundParams,
    box: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """Remove the belt pixels of the blurred depth steps round each blob.

    Parameters
    ----------
    cand : (H, W) bool ndarray
        Candidate foreground (after hysteresis and the local refit).
    height : (H, W) float32 ndarray
        Height above the belt in mm; NaN where unknown.
    p : BackgroundParams
        Uses ``edge_alpha``, ``edge_blur_px`` and ``edge_band_px``.
    box : tuple of int, optional
        The bounding box ``(y0, y1, x0, x1)`` of ``cand``, if known (else found; None when
        ``cand`` is empty).

    Returns
    -------
    (H, W) bool ndarray
        ``cand`` without the pixels of its outer ``edge_band_px`` px whose height is below
        ``edge_alpha * A + edge_blur_px * s / sqrt(2 pi)`` (module docstring). A subset of
        ``cand``; pixels whose inner samples have no height are kept.
    """
    pad = p.edge_band_px + int(EDGE_FAR_PX) + 4
    box = padded_box(cand, pad) if box is None else grow_box(box, pad, cand.shape)
    if box is None:
        return cand
    r0, r1, c0, c1 = box
    c = np.ascontiguousarray(cand[r0:r1, c0:c1])
    h = height[r0:r1, c0:c1].astype(np.float32, copy=False)  # OpenCV takes row-strided crops
    c8 = c.view(np.uint8)
    b = 2 * p.edge_band_px + 1
    inner = cv2.erode(c8, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (b, b)))
    pts = cv2.findNonZero(cv2.subtract(c8, inner))  # the outer edge_band_px px of the blobs
    if pts is None:
        return cand
    pts = pts.reshape(-1, 2)
    rr, cc = pts[:, 1], pts[:, 0]
    smooth = cv2.GaussianBlur(c8 * np.uint8(255), (0, 0), _NORMAL_SIGMA_PX)
    gx, gy = _sobel_at(smooth, rr, cc)
    norm = np.hypot(gx, gy)
    has_dir = norm > _MIN_NORMAL
    norm = np.maximum(norm, np.float32(_MIN_NORMAL))
    nx, ny = gx / norm, gy / norm
    x, y = cc.astype(np.float32), rr.astype(np.float32)

    def sample(d: float) -> np.ndarray:
        mx = (x + np.float32(d) * nx)[:, None]
        my = (y + np.float32(d) * ny)[:, None]
        out = cv2.remap(
            h, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan
        )
        return out[:, 0]

    near, far = sample(EDGE_NEAR_PX), sample(EDGE_FAR_PX)
    slope = np.maximum((far - near) / np.float32(EDGE_FAR_PX - EDGE_NEAR_PX), 0)
    step = np.maximum(near - np.float32(EDGE_NEAR_PX) * slope, 0)
    level = np.float32(p.edge_alpha) * step + np.float32(p.edge_blur_px * _INV_SQRT_2PI) * slope
    with np.errstate(invalid="ignore"):  # NaN samples: no decision, the pixel stays
        drop = has_dir & (h[rr, cc] < level)
    if not drop.any():
        return cand
    out = cand.copy()
    out[rr[drop] + r0, cc[drop] + c0] = False
    return out


@njit(cache=True, nogil=True)
def _sobel_at(img, rr, cc):
    """3x3 Sobel x and y derivatives of uint8 ``img`` at the pixels (rr, cc), float32: what
    ``cv2.Sobel(img, CV_16S, ...)[rr, cc]`` gives (default border: reflect-101), without
    filtering the whole image."""
    h, w = img.shape
    m = rr.shape[0]
    gx = np.empty(m, np.float32)
    gy = np.empty(m, np.float32)
    for i in range(m):
        y, x = rr[i], cc[i]
        ya = y - 1 if y > 0 else min(1, h - 1)
        yb = y + 1 if y < h - 1 else max(h - 2, 0)
        xa = x - 1 if x > 0 else min(1, w - 1)
        xb = x + 1 if x < w - 1 else max(w - 2, 0)
        a00, a01, a02 = np.int32(img[ya, xa]), np.int32(img[ya, x]), np.int32(img[ya, xb])
        a10, a12 = np.int32(img[y, xa]), np.int32(img[y, xb])
        a20, a21, a22 = np.int32(img[yb, xa]), np.int32(img[yb, x]), np.int32(img[yb, xb])
        gx[i] = np.float32((a02 + 2 * a12 + a22) - (a00 + 2 * a10 + a20))
        gy[i] = np.float32((a20 + 2 * a21 + a22) - (a00 + 2 * a01 + a02))
    return gx, gy


def fill_rim(
    labels: np.ndarray,
    height: np.ndarray,
    depth: np.ndarray,
    fx: float,
    p: BackgroundParams,
) -> np.ndarray:
    """Give depth-less rim pixels to the blob they belong to.

    Parameters
    ----------
    labels : (H, W) int32 ndarray
        Local masks 1..N (connected components, raster order); 0 elsewhere.
    height : (H, W) float32 ndarray
        Height above the belt in mm; NaN where unknown (these are the pixels decided).
    depth : (H, W) float32 ndarray
        Depth in metres, 0 = invalid (for the shadow widths).
    fx : float
        Focal length of ``depth`` in px.
    p : BackgroundParams
        Uses ``rim_px``, ``projector_side`` and ``baseline_m``.

    Returns
    -------
    (H, W) int32 ndarray
        ``labels`` with the added pixels, still N connected components in raster order;
        each added pixel is 8-connected to its blob and no two blobs touch that did not.
    """
    return _fill_rim(labels, height, depth, fx, p, int(labels.max(initial=0)), None)[0]


def _fill_rim(
    labels: np.ndarray,
    height: np.ndarray,
    depth: np.ndarray,
    fx: float,
    p: BackgroundParams,
    n: int,
    tight: tuple[int, int, int, int] | None,
) -> tuple[np.ndarray, tuple[int, int, int, int] | None]:
    """:func:`fill_rim` of ``labels`` (``n`` blobs in the box ``tight``, None: find it), and
    the box ``(y0, y1, x0, x1)`` of the blobs it returns (None when there are none)."""
    if tight is None:
        tight = nonzero_box(labels, 0)
        if tight is None:
            return labels, None
    pad = p.rim_px + SHADOW_SEARCH_PX + _OCCLUDER_PX + 2
    r0, r1, c0, c1 = grow_box(tight, pad, labels.shape)
    lab = labels[r0:r1, c0:c1]
    hgt = height[r0:r1, c0:c1]
    z = depth[r0:r1, c0:c1]
    flip = p.projector_side == "left"  # mirror so the projector is always on the right
    if flip:  # OpenCV takes row-strided crops, not mirrored ones
        lab, hgt, z = (np.ascontiguousarray(a[:, ::-1]) for a in (lab, hgt, z))
    # Object pixels are a blob's pixels with a height, belt pixels the others with one; the
    # kernels read both from ``lab`` and ``hgt`` where they look (no crop-sized masks).
    r = p.rim_px
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    dy, dx = (a.astype(np.int64) - r for a in np.nonzero(disc))
    ys, xs = _rim_points(lab, hgt, z, dy, dx)
    if len(ys) == 0:
        return labels, tight
    # Vote of the valid neighbours, and the only blob near enough (no merges) where the vote
    # takes the pixel; then the shadow test where both hold.
    only = _rim_votes(ys, xs, lab, hgt, RIM_VOTE_PX // 2, r + 2)
    take = only > 0
    if not take.any():
        return labels, tight
    ys, xs, only = ys[take], xs[take], only[take]
    if p.projector_side != "none" and p.baseline_m > 0:
        take = ~_in_shadow(ys, xs, lab, hgt, z, fx * p.baseline_m)
        if not take.any():
            return labels, tight
        ys, xs, only = ys[take], xs[take], only[take]
    grown = lab.copy()
    grown[ys, xs] = only
    if flip:
        grown = grown[:, ::-1]
        xs = (c1 - c0 - 1) - xs
    # Components of the grown mask in raster order are the blobs (nothing merged); one made
    # of added pixels only is not connected to its blob and is dropped.
    m, comp = cv2.connectedComponents(
        np.ascontiguousarray(grown > 0).view(np.uint8), connectivity=8, ltype=cv2.CV_32S
    )
    out = labels.copy()
    if m - 1 != n:
        orig = lab[:, ::-1] if flip else lab
        keep = np.bincount(comp[orig > 0], minlength=m) > 0
        keep[0] = False
        lut = np.zeros(m, np.int32)
        lut[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
        comp = np.take(lut, comp)
        m = int(keep.sum()) + 1
        assert m - 1 == n, "rim fill must neither merge nor split blobs"
        out[r0:r1, c0:c1] = comp
        return out, nonzero_box(out, 0)
    out[r0:r1, c0:c1] = comp  # every added pixel joined its blob
    return out, (
        min(tight[0], r0 + int(ys.min())),
        max(tight[1], r0 + int(ys.max()) + 1),
        min(tight[2], c0 + int(xs.min())),
        max(tight[3], c0 + int(xs.max()) + 1),
    )


@njit(cache=True, nogil=True)
def _rim_points(lab, height, z, dy, dx):
    """(ys, xs) int32, in raster order, of the pixels a rim fill may take (depth <= 0, no
    blob) with an object pixel (a blob's, with a height) at one of the offsets (dy, dx):
    where ``cv2.dilate`` of the object mask by the disc of those offsets is set."""
    h, w = lab.shape
    m = 0
    ys = np.empty(16, np.int32)
    xs = np.empty(16, np.int32)
    for y in range(h):
        for x in range(w):
            if z[y, x] > 0 or lab[y, x] != 0:
                continue
            near = False
            for i in range(dy.shape[0]):
                yy, xx = y + dy[i], x + dx[i]
                if 0 <= yy < h and 0 <= xx < w and lab[yy, xx] > 0 and np.isfinite(height[yy, xx]):
                    near = True
                    break
            if not near:
                continue
            if m == ys.shape[0]:
                ys = np.concatenate((ys, np.empty(m, np.int32)))
                xs = np.concatenate((xs, np.empty(m, np.int32)))
            ys[m] = y
            xs[m] = x
            m += 1
    return ys[:m].copy(), xs[:m].copy()


@njit(cache=True, nogil=True)
def _rim_votes(ys, xs, lab, height, rv, rl):
    """Per pixel (ys, xs) the blob it may join (int32; 0: none): where its (2 rv + 1)^2 window
    holds at least as many object pixels (a height, in a blob) as belt pixels (a height, in
    none) and at least one, the label of the only blob in its (2 rl + 1)^2 window (0 if
    there are several or none); windows clipped to the image (what box filters and dilations
    with an ignored border give). The second window is read only where the vote takes the
    pixel."""
    h, w = lab.shape
    m = ys.shape[0]
    only = np.zeros(m, np.int32)
    for i in range(m):
        y, x = ys[i], xs[i]
        n_obj = 0
        n_belt = 0
        for yy in range(max(y - rv, 0), min(y + rv + 1, h)):
            for xx in range(max(x - rv, 0), min(x + rv + 1, w)):
                if np.isfinite(height[yy, xx]):
                    if lab[yy, xx] > 0:
                        n_obj += 1
                    else:
                        n_belt += 1
        if n_obj == 0 or n_obj < n_belt:
            continue
        a = 0  # the largest label and the smallest blob label (-1: none yet)
        b = -1
        for yy in range(max(y - rl, 0), min(y + rl + 1, h)):
            for xx in range(max(x - rl, 0), min(x + rl + 1, w)):
                v = lab[yy, xx]
                if v > a:
                    a = v
                if v > 0 and (b < 0 or v < b):
                    b = v
        if a > 0 and a == b:
            only[i] = a
    return only


def _in_shadow(
    ys: np.ndarray,
    xs: np.ndarray,
    lab: np.ndarray,
    height: np.ndarray,
    z: np.ndarray,
    fb: float,
) -> np.ndarray:
    """Which of the invalid pixels ``(ys, xs)`` lie in the projector shadow a blob casts on
    the belt to its left (projector on the camera's right; rows are epipolar lines).

    Follow the pixel's run of invalid pixels to its first valid pixel on the left (``L``) and
    on the right (``R``). When ``L`` is belt and ``R`` is object, the shadow covers the run's
    first ``w = fb (1 / Z_occluder - 1 / Z_L)`` pixels, where ``Z_occluder`` is the nearest
    object depth within a few px of ``R``: the pixel is shadow when fewer than
    ``w - SHADOW_SLACK_PX`` invalid pixels lie between it and ``L``.
    """
    ends, kl, lx, zo = _shadow_runs(ys, xs, lab, height, z, SHADOW_SEARCH_PX, _OCCLUDER_PX)
    if not ends.any():
        return ends
    zl = z[ys, lx]
    with np.errstate(divide="ignore"):
        width = np.float32(fb) / zo - np.float32(fb) / zl
    return ends & (zl > 0) & (kl - 1 < width - np.float32(SHADOW_SLACK_PX))


@njit(cache=True, nogil=True)
def _shadow_runs(ys, xs, lab, height, z, s, occ):
    """Per pixel ``(ys, xs)``: whether its invalid run (no height) has a belt end ``L`` and
    an object end ``R`` within ``s`` px, the distance to ``L`` (``kl``), ``L``'s column and
    the nearest object depth in the ``occ`` px from ``R`` (float32, inf if none)."""
    m = ys.shape[0]
    w = lab.shape[1]
    ends = np.zeros(m, np.bool_)
    kl = np.ones(m, np.int64)
    lx = np.zeros(m, np.int64)
    zo = np.full(m, np.inf, np.float32)
    for i in range(m):
        y, x = ys[i], xs[i]
        a = 0
        for k in range(1, s + 1):
            if x - k >= 0 and np.isfinite(height[y, x - k]):
                a = k
                break
        b = 0
        for k in range(1, s + 1):
            if x + k < w and np.isfinite(height[y, x + k]):
                b = k
                break
        lx[i] = max(x - max(a, 1), 0)
        # the ends are valid: belt is no blob there, object a blob
        if a == 0 or b == 0 or lab[y, x - a] > 0 or lab[y, x + b] <= 0:
            continue
        ends[i] = True
        kl[i] = a
        for j in range(occ):
            c = min(x + b + j, w - 1)
            if lab[y, c] > 0 and np.isfinite(height[y, c]) and z[y, c] < zo[i]:
                zo[i] = z[y, c]
    return ends, kl, lx, zo
