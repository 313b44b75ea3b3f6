"""Depth edge map E_m and inner edges (paper §3.3, Eq. 1-2; DESIGN §5.3).

Two edge detectors, chosen by ``EdgeParams.method``:

``sobel`` (the paper)
    Sobel gradient magnitude of the hole-filled depth in mm per pixel, thresholded at
    ``max(threshold_mm_per_px, noise_sigmas * sigma_grad)``, where ``sigma_grad`` is the
    gradient noise implied by the frame's depth noise (estimated from second differences).
``step`` (beyond the paper)
    A metric depth step: along four directions, the depth change across ``2 r`` pixels minus
    what the surface just outside explains, ``|c| - |s_l| - |s_r|`` with
    ``c = d(+r) - d(-r)``, ``s_r = d(+2r) - d(+r)``, ``s_l = d(-r) - d(-2r)``. A plane answers
    0 and a step of height H answers H however the sensor blurs it over ~3 px (also on a
    sloped surface); a sharp crease a little off centre answers too (``r * |slope change|``),
    which on the synthetic complex scenes helps (smeared occlusion steps look like creases):
    ``|c| - 2 max(|s_l|, |s_r|)``, which is crease-blind, scored raw -1.36 against -0.78.
    Every sample must lie in the same local mask, so the object's own rim (a step onto the
    belt) never answers. Hysteresis between ``step_low_mm`` and ``step_mm``.

With ``normal_edges`` (beyond the paper), pixels where the surface bends by more than
``normal_angle_deg`` between the two sides (the angle between the 1-D slopes ``r`` pixels to
either side, in metric units: LCCP's normal discontinuity along four directions) are edges too;
``concave_only`` keeps only valleys (the junction of two touching or stacked objects is concave,
an object's own ridges are convex). With ``normal_radius_adapt`` the radius grows on a coarse
sensor, so that one step of its depth quantisation cannot make a crease
(:func:`crease_radius_px`, from the frame's own depths: :func:`estimate_step_mm`); with
``step_adapt`` the step detector's strong level rises to :data:`STEP_LEVEL_MARGIN` such steps,
so that a terrace of the quantisation is no step edge either. Hole pixels
(depth 0) never create edges: depth is filled from valid neighbours first, and a detector
sample that falls on an unfilled hole is skipped.

Examples
--------
>>> import numpy as np
>>> from wastseg.params import EdgeParams
>>> from wastseg.types import Intrinsics
>>> depth = np.full((30, 40), 1.15, np.float32); depth[:, 20:] = 1.10  # a 50 mm step
>>> local = np.zeros((30, 40), np.int32); local[3:27, 3:37] = 1
>>> e = depth_edges(depth, local, Intrinsics.default_for(40, 30), EdgeParams())
>>> bool(e[15, 18:22].any()), bool(e[15, 8].any())
(True, False)
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
from numba import njit

from wastseg.labels import grow_box, nonzero_box
from wastseg.params import EdgeParams
from wastseg.types import MM_PER_M, Intrinsics, invalid_as_zero

#: Robust std of a normal sample from its median absolute deviation.
MAD_TO_SIGMA = 1.4826
#: Sobel 3x3 weights sum to 8 per axis: divide to get mm per pixel.
SOBEL_NORM = 8.0
#: Noise std of one normalised Sobel component relative to the depth noise: sqrt(12) / 8.
SOBEL_NOISE_GAIN = float(np.sqrt(12.0) / 8.0)
#: Samples of the second difference the noise estimate uses at most.
NOISE_SAMPLES = 20000
#: Weak hysteresis level of the crease detector, relative to ``normal_angle_deg``.
CREASE_LOW = 0.6
#: A bend is skipped (left 0) below this share of the weak crease level's tangent: far from
#: the level, so rounding in the arctangent cannot move it across.
PRUNE_MARGIN = 0.999
#: Crease radius: one depth step of the sensor may tilt a slope by at most
#: 1 / CREASE_STEP_MARGIN of the strong crease's (:func:`crease_radius_px`).
CREASE_STEP_MARGIN = 1.5
#: Step detector (``step_adapt``): its strong level is at least this many of the sensor's
#: depth steps, midway between one step (the sensor's) and two (the scene's).
STEP_LEVEL_MARGIN = 1.5
#: Crease radius: the widest the sensor's depth step may make it (px).
MAX_CREASE_RADIUS_PX = 10
#: Depth-step estimate: histogram range (mm; deeper pixels are not counted) and the fewest
#: masked pixels with depth it needs.
STEP_HIST_MM = 20000
MIN_STEP_SAMPLES = 500
#: Depth-step estimate: only when at least this share of horizontal neighbours differ, by
#: 1 to STEP_MAX_DIFF_MM mm (:func:`estimate_step_mm`).
STEP_MIN_SHARE = 0.02
STEP_MAX_DIFF_MM = 40
#: Directions (dy, dx) of the 1-D detectors.
DIRS = np.array([[0, 1], [1, 0], [1, 1], [1, -1]], np.int64)


def depth_edges(
    depth: np.ndarray,
    local_masks: np.ndarray,
    intrinsics: Intrinsics,
    p: EdgeParams,
    noise_mm: float | None = None,
    box: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """The depth edge map E_m inside the foreground.

    Parameters
    ----------
    depth : (H, W) float32 ndarray
        Depth in metres; 0 marks invalid pixels (NaN, inf and negative values too).
    local_masks : (H, W) integer ndarray
        Local-mask ids (0 = background); edges are computed only inside them.
    intrinsics : Intrinsics
        Of the depth image; ``fx`` converts pixels to millimetres for the crease angle.
    p : EdgeParams
    noise_mm : float, optional
        Depth noise std in mm; estimated from the frame's second differences when None.
    box : (y0, y1, x0, x1), optional
        ``nonzero_box(local_masks, 0)`` when the caller has it; found here otherwise.

    Returns
    -------
    (H, W) bool ndarray
        Edge pixels (False outside the local masks).

    Raises
    ------
    ValueError
        If ``depth`` and ``local_masks`` differ in shape or do not match ``intrinsics``.
    """
    depth, local = _validate(depth, local_masks, intrinsics)
    out = np.zeros(depth.shape, bool)
    tight = nonzero_box(local, 0) if box is None else box
    if tight is None:
        return out
    adapt_radius = p.normal_edges and p.normal_radius_adapt
    adapt_step = p.method == "step" and p.step_adapt
    quant = (0.0, 0.0)  # the sensor's depth step and the median depth (mm), when needed
    if adapt_radius or adapt_step:
        y0, y1, x0, x1 = tight
        quant = estimate_step_mm(depth[y0:y1, x0:x1], local[y0:y1, x0:x1])
    if adapt_radius:
        radius = radius_for_step(*quant, intrinsics.fx, p)
        if radius != p.normal_radius_px:
            p = dataclasses.replace(p, normal_radius_px=radius)
    pad = 2 * max(p.step_radius_px, p.normal_radius_px) + int(np.ceil(3 * p.smooth_px)) + 1
    box = grow_box(tight, pad, depth.shape)
    crop = (slice(box[0], box[1]), slice(box[2], box[3]))
    loc = np.ascontiguousarray(local[crop])
    mask = loc > 0
    dc = np.ascontiguousarray(depth[crop])  # the compiled passes run 2-5x faster on it
    dmm, valid = fill_depth_mm(dc, mask)
    sigma = estimate_noise_mm(dc, mask) if noise_mm is None else float(noise_mm)
    if p.method == "sobel":
        e = _sobel(dmm, sigma, p)
    else:
        sm = _smooth(dmm, mask, p.smooth_px)
        key = _sample_key(valid, loc)  # a sample counts only in its mask
        hi, lo = _step_levels(sigma * _smoothing_gain(p.smooth_px), p, quant[0])
        strong, weak = _seeds(sm, key, intrinsics.fx, p, (hi, lo))
        e = _hysteresis(strong, weak)
    if p.normal_edges and p.method == "sobel":
        sm = _smooth(dmm, mask, p.smooth_px)
        key = _sample_key(valid, loc)
        cs, cw = _seeds(sm, key, intrinsics.fx, p, None)
        e |= _hysteresis(cs, cw)
    out[crop] = e & mask
    return out


def inner_edges(
    edges: np.ndarray,
    local_masks: np.ndarray,
    p: EdgeParams,
    box: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """Eq. 1-2: E_inner = E_m minus the local-mask contour dilated by a (2k+1) square.

    Parameters
    ----------
    edges : (H, W) bool ndarray
        E_m from :func:`depth_edges`.
    local_masks : (H, W) integer ndarray
        Local-mask ids, 0 = background.
    p : EdgeParams
        ``contour_k`` is k.
    box : (y0, y1, x0, x1), optional
        ``nonzero_box(local_masks, 0)`` when the caller has it; found here otherwise.

    Returns
    -------
    (H, W) bool ndarray
        The inner edge pixels E_p, inside the local masks.

    Raises
    ------
    ValueError
        If the shapes differ.
    """
    edges, local = np.asarray(edges), np.asarray(local_masks)
    if edges.shape != local.shape:
        raise ValueError(
            f"`edges` (shape {edges.shape}) must have the shape of `local_masks` "
            f"(shape {local.shape})"
        )
    out = np.zeros(local.shape, bool)
    # the local masks' box with a px of background round them (so the box's border is no
    # contour unless the image's is): all that the contour and its dilation can reach
    box = nonzero_box(local, 1) if box is None else grow_box(box, 1, local.shape)
    if box is None:
        return out
    crop = (slice(box[0], box[1]), slice(box[2], box[3]))
    loc = local[crop]
    if p.contour_k == 0:  # no dilation: one compiled pass (contour_mask's test inline)
        out[crop] = _inner_off_contour(edges[crop], loc)
        return out
    contour = contour_mask(loc)
    k = 2 * p.contour_k + 1
    near = cv2.dilate(contour.view(np.uint8), np.ones((k, k), np.uint8)).view(bool)
    out[crop] = edges[crop].astype(bool) & ~near & (loc > 0)
    return out


@njit(cache=True, nogil=True)
def _inner_off_contour(edges, loc):
    """``edges & ~contour_mask(loc) & (loc > 0)``: edge pixels of a mask whose four
    neighbours (0 beyond the image) all carry its id."""
    h, w = loc.shape
    out = np.zeros((h, w), np.bool_)
    for y in range(h):
        for x in range(w):
            v = loc[y, x]
            if v <= 0 or not edges[y, x]:
                continue
            if y == 0 or x == 0 or y == h - 1 or x == w - 1:
                continue  # beyond the image is 0: a contour pixel
            if loc[y - 1, x] == v and loc[y + 1, x] == v and loc[y, x - 1] == v:
                out[y, x] = loc[y, x + 1] == v
    return out


def contour_mask(local_masks: np.ndarray) -> np.ndarray:
    """F_c: pixels of a local mask with a 4-neighbour outside it (or on the image border).

    Parameters
    ----------
    local_masks : (H, W) integer ndarray

    Returns
    -------
    (H, W) bool ndarray
    """
    lm = np.asarray(local_masks)
    if lm.size and 0 <= lm.min() and lm.max() < 2**16:  # max != min filter, in OpenCV
        l16 = lm.astype(np.uint16)
        cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
        hi = cv2.dilate(l16, cross, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        lo = cv2.erode(l16, cross, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        return (hi != lo) & (l16 > 0)
    lm = np.pad(lm, 1)
    c = lm[1:-1, 1:-1]
    diff = (lm[:-2, 1:-1] != c) | (lm[2:, 1:-1] != c) | (lm[1:-1, :-2] != c) | (lm[1:-1, 2:] != c)
    return diff & (c > 0)


def fill_depth_mm(depth: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depth in mm with holes inside ``mask`` filled from valid neighbours.

    Holes take the Gaussian-weighted mean of valid pixels within a few pixels; larger holes
    are filled by repeated dilation of the valid depth; a mask with no valid pixel stays 0.

    Parameters
    ----------
    depth : (H, W) float32 ndarray
        Metres, 0 = invalid.
    mask : (H, W) bool ndarray

    Returns
    -------
    depth_mm : (H, W) float32 ndarray
        Filled depth in mm (valid pixels unchanged; outside ``mask`` unchanged).
    valid : (H, W) bool ndarray
        Pixels that hold a measured or filled value.
    """
    # the per-pixel arithmetic in two compiled passes round the OpenCV blurs; the values
    # are those of the numpy expressions (``d = depth * 1000``, ``valid = d > 0``, holes
    # ``mask & ~valid`` taking ``num / den`` where ``den > 1e-3``, all float32)
    d, valid, vf, n_holes = _mm_valid(np.asarray(depth, np.float32), mask, np.float32(MM_PER_M))
    if n_holes == 0:
        return d, valid
    num = cv2.GaussianBlur(d, (0, 0), 2.0)
    den = cv2.GaussianBlur(vf, (0, 0), 2.0)
    if _fill_from_blur(d, valid, mask, num, den) == 0:
        return d, valid
    remaining = mask & ~valid
    for _ in range(32):
        if not remaining.any():
            break
        grown = cv2.dilate(np.where(valid, d, 0).astype(np.float32), np.ones((3, 3), np.uint8))
        take = remaining & (grown > 0)
        if not take.any():
            break
        d[take] = grown[take]
        valid = valid | take
        remaining = remaining & ~take
    return d, valid


@njit(cache=True, nogil=True)
def _mm_valid(depth, mask, scale):
    """``d = depth * scale`` (float32), ``valid = d > 0`` (bool and float32 1/0) and the
    number of ``mask`` pixels without a valid depth."""
    h, w = depth.shape
    d = np.empty((h, w), np.float32)
    valid = np.empty((h, w), np.bool_)
    vf = np.empty((h, w), np.float32)
    holes = 0
    for y in range(h):
        for x in range(w):
            v = depth[y, x] * scale
            ok = v > 0
            d[y, x] = v
            valid[y, x] = ok
            vf[y, x] = np.float32(1.0) if ok else np.float32(0.0)
            if mask[y, x] and not ok:
                holes += 1
    return d, valid, vf, holes


@njit(cache=True, nogil=True)
def _fill_from_blur(d, valid, mask, num, den):
    """In place: ``mask`` pixels without a valid depth where ``den > 1e-3`` (float32) take
    ``num / den`` and become valid; returns how many ``mask`` pixels are still not valid."""
    h, w = d.shape
    eps = np.float32(1e-3)
    left = 0
    for y in range(h):
        for x in range(w):
            if mask[y, x] and not valid[y, x]:
                if den[y, x] > eps:
                    d[y, x] = num[y, x] / den[y, x]
                    valid[y, x] = True
                else:
                    left += 1
    return left


def estimate_step_mm(depth: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """The depth sensor's resolution (mm between neighbouring depth values) and the median
    depth inside ``mask``.

    A structured-light or stereo sensor measures disparity in steps of a fraction of a pixel,
    so its depths take discrete values ``z^2 / (f b s)`` apart (``s`` the sub-pixel steps).
    Over the central 80 % of the masked depths (P10..P90 on a 1 mm grid, every other row),
    every value the sensor can give occurs: the step is that range over the number of values
    that occur, less one. A sensor finer than the millimetre grid answers about 1. Where fewer
    than :data:`STEP_MIN_SHARE` of horizontal neighbours differ (by 1 to
    :data:`STEP_MAX_DIFF_MM` mm), the depths show no step of a sensor (flat, noise-free
    surfaces differ only where one meets another) and the step is 0.

    Parameters
    ----------
    depth : (H, W) float32 ndarray
        Metres, 0 = invalid.
    mask : (H, W) bool or integer ndarray
        Nonzero pixels count (local-mask ids will do).

    Returns
    -------
    step_mm, median_mm : float
        Both 0 when fewer than :data:`MIN_STEP_SAMPLES` masked pixels have depth; the step
        alone 0 when the depths show no step.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)  # a table 1.4 m away; fx * baseline = 40.5 px m
    >>> disparity = 40.5 / 1.4 + 0.06 * rng.standard_normal((64, 64))
    >>> z = np.round(40.5 / (np.round(disparity * 4) / 4), 3)  # 1/4 px steps, 1 mm grid
    >>> step, median = estimate_step_mm(z.astype(np.float32), np.ones((64, 64), bool))
    >>> round(step), round(median)
    (12, 1397)
    >>> estimate_step_mm(np.full((64, 64), 1.4, np.float32), np.ones((64, 64), bool))
    (0.0, 1400.0)
    """
    if np.ndim(depth) != 2 or np.shape(mask) != np.shape(depth):
        raise ValueError(
            f"`mask` (shape {np.shape(mask)}) must have the shape of the 2-D `depth` "
            f"(shape {np.shape(depth)})"
        )
    mask = np.asarray(mask)
    if mask.dtype != np.bool_ and not np.issubdtype(mask.dtype, np.integer):
        mask = mask.astype(bool)
    step, median = _depth_levels(np.asarray(depth, np.float32), mask)
    return float(step), float(median)


def crease_radius_px(depth: np.ndarray, mask: np.ndarray, fx: float, p: EdgeParams) -> int:
    """The crease detector's radius for this frame: ``p.normal_radius_px``, or more on a coarse
    sensor.

    The detector compares the metric slopes ``r`` px either side of a pixel. One depth step
    ``q`` of the sensor inside that window tilts a slope by ``q / (r * pixel)``; where that
    comes near the strong crease's ``tan(normal_angle_deg)``, every terrace of a quantised
    surface is a crease. The radius is the least ``r >= p.normal_radius_px`` with
    ``CREASE_STEP_MARGIN * q / (r * pixel) <= tan(normal_angle_deg)``, at most
    ``MAX_CREASE_RADIUS_PX``; ``pixel`` is the footprint of a pixel (mm) at the masked median
    depth (docs/algorithm.md, "Depth edges").

    Parameters
    ----------
    depth : (H, W) float32 ndarray
        Metres, 0 = invalid.
    mask : (H, W) bool or integer ndarray
        The foreground (nonzero: the local masks will do).
    fx : float
        Focal length in px.
    p : EdgeParams

    Returns
    -------
    int
    """
    return radius_for_step(*estimate_step_mm(depth, mask), fx, p)


def radius_for_step(step_mm: float, median_mm: float, fx: float, p: EdgeParams) -> int:
    """The crease radius of :func:`crease_radius_px` for a depth step already measured
    (:func:`estimate_step_mm`'s ``step_mm, median_mm``); ``p.normal_radius_px`` when the step
    or the depth is 0.

    Examples
    --------
    >>> from wastseg.params import EdgeParams
    >>> p = EdgeParams()
    >>> radius_for_step(12.0, 1400.0, 540.0, p), radius_for_step(4.0, 1200.0, 570.0, p)
    (6, 3)
    """
    r = int(p.normal_radius_px)
    if step_mm <= 0 or median_mm <= 0 or fx <= 0:
        return r
    pixel = median_mm / fx
    need = CREASE_STEP_MARGIN * step_mm / (pixel * np.tan(np.deg2rad(p.normal_angle_deg)))
    return int(min(max(r, np.ceil(need - 1e-9)), max(r, MAX_CREASE_RADIUS_PX)))


@njit(cache=True, nogil=True)
def _depth_levels(depth, mask):
    """(step, median) in mm of the masked valid depths on a 1 mm grid (see
    :func:`estimate_step_mm`); one pass over every other row into a histogram of 1 mm bins."""
    h, w = depth.shape
    counts = np.zeros(STEP_HIST_MM, np.int64)
    n = 0
    pairs = 0
    small = 0
    for y in range(0, h, 2):  # every other row: as good, half the cost
        prev = -1
        for x in range(w):
            b = -1
            if mask[y, x] != 0:
                z = depth[y, x]
                if z > 0:
                    b = int(z * 1000.0 + 0.5)
                    if b < STEP_HIST_MM:
                        counts[b] += 1
                        n += 1
                    else:
                        b = -1
            if b >= 0 and prev >= 0:
                pairs += 1
                d = abs(b - prev)
                if 0 < d <= STEP_MAX_DIFF_MM:
                    small += 1
            prev = b
    if n < MIN_STEP_SAMPLES:
        return 0.0, 0.0
    lo_rank, mid_rank, hi_rank = n // 10, n // 2, n - 1 - n // 10
    seen = 0
    lo = mid = hi = -1
    for b in range(STEP_HIST_MM):
        c = counts[b]
        if c == 0:
            continue
        if lo < 0 and seen + c > lo_rank:
            lo = b
        if mid < 0 and seen + c > mid_rank:
            mid = b
        if seen + c > hi_rank:
            hi = b
            break
        seen += c
    levels = 0
    for b in range(lo, hi + 1):
        if counts[b] > 0:
            levels += 1
    if levels < 2 or small < STEP_MIN_SHARE * pairs:
        return 0.0, float(mid)
    return (hi - lo) / (levels - 1.0), float(mid)


def estimate_noise_mm(depth: np.ndarray, mask: np.ndarray) -> float:
    """Robust depth-noise std (mm) from horizontal second differences inside ``mask``.

    ``d(x-1) - 2 d(x) + d(x+1)`` is 0 on any plane and has std ``sqrt(6) sigma`` from noise;
    its median absolute deviation over valid pixels gives ``sigma``. Surfaces with strong
    curvature inflate it slightly; quantised depth can give 0.

    Parameters
    ----------
    depth : (H, W) float32 ndarray
        Metres, 0 = invalid.
    mask : (H, W) bool ndarray

    Returns
    -------
    float
        Millimetres (0 when fewer than 16 samples exist).

    Raises
    ------
    ValueError
        If ``depth`` is not 2-D or ``mask`` has another shape.
    """
    if np.ndim(depth) != 2 or np.shape(mask) != np.shape(depth):
        raise ValueError(
            f"`mask` (shape {np.shape(mask)}) must have the shape of the 2-D `depth` "
            f"(shape {np.shape(depth)})"
        )
    # every other row: as good, half the cost
    second = _second_differences(
        np.asarray(depth, np.float32), np.asarray(mask, bool), np.float32(MM_PER_M)
    )
    if second.size < 16:
        return 0.0
    if second.size > NOISE_SAMPLES:  # a regular subsample is as good and 5x cheaper
        second = second[:: second.size // NOISE_SAMPLES]
    # np.median(np.abs(second - np.median(second))) by two radix selections (exact)
    mad = np.float32(_mad(np.ascontiguousarray(second)))
    return float(MAD_TO_SIGMA * mad / np.sqrt(6.0))


# -- internals ------------------------------------------------------------------------------


def _validate(
    depth: np.ndarray, local_masks: np.ndarray, intrinsics: Intrinsics
) -> tuple[np.ndarray, np.ndarray]:
    depth, local = np.asarray(depth), np.asarray(local_masks)
    if depth.ndim != 2:
        raise ValueError(f"`depth` must be (H, W), got shape {depth.shape}")
    if local.shape != depth.shape:
        raise ValueError(
            f"`local_masks` (shape {local.shape}) must have the shape of `depth` "
            f"(shape {depth.shape})"
        )
    if depth.shape != intrinsics.shape:
        raise ValueError(
            f"`depth` (shape {depth.shape}) does not match the intrinsics "
            f"({intrinsics.height}x{intrinsics.width})"
        )
    return invalid_as_zero(depth.astype(np.float32, copy=False)), local.astype(np.int32, copy=False)


@njit(cache=True, nogil=True)
def _second_differences(d, mask, scale):
    """``(d(x-1) - 2 d(x) + d(x+1)) * scale`` (float32, as numpy computes it) on every other
    row, at pixels of ``mask`` whose three samples are > 0, in raster order."""
    h, w = d.shape
    two = np.float32(2.0)
    out = np.empty(((h + 1) // 2) * max(w - 2, 0), np.float32)  # one pass: room for all
    n = 0
    for y in range(0, h, 2):
        for x in range(1, w - 1):
            if mask[y, x] and d[y, x - 1] > 0 and d[y, x] > 0 and d[y, x + 1] > 0:
                out[n] = (d[y, x - 1] - two * d[y, x] + d[y, x + 1]) * scale
                n += 1
    return out[:n]


#: Radix selection: the widest digit (bits; its histograms have 2 ** this many bins).
RADIX_BITS = 11


@njit(cache=True, nogil=True)
def _rank_key(keys, rank):
    """The key of the given rank (0-based) among ``keys`` (uint32, nonempty): a radix
    selection, digit by digit (:data:`RADIX_BITS` at most) from the highest bit in which the
    smallest and the largest key differ (the bits above it are common to all); after each
    digit only the keys of the bin holding the rank go on (copied out without a branch).
    Each histogram is counted in four interleaved parts: keys of one bin (close depths) do
    not wait on each other's increments."""
    lo = keys[0]
    hi = keys[0]
    for i in range(keys.shape[0]):
        lo = min(lo, keys[i])
        hi = max(hi, keys[i])
    top = 0  # the bits below `top` vary, those above are common
    while top < 32 and (lo ^ hi) >> np.uint32(top) != 0:
        top += 1
    cur = keys
    while top > 0:
        width = min(RADIX_BITS, top)
        shift = np.uint32(top - width)
        nb = 1 << width
        mask = np.uint32(nb - 1)
        parts = np.zeros((4, nb), np.int32)
        m = cur.shape[0]
        for i in range(0, m - 3, 4):
            parts[0, (cur[i] >> shift) & mask] += 1
            parts[1, (cur[i + 1] >> shift) & mask] += 1
            parts[2, (cur[i + 2] >> shift) & mask] += 1
            parts[3, (cur[i + 3] >> shift) & mask] += 1
        for i in range(m - m % 4, m):
            parts[0, (cur[i] >> shift) & mask] += 1
        b = 0
        while True:
            c = parts[0, b] + parts[1, b] + parts[2, b] + parts[3, b]
            if rank < c:
                break
            rank -= c
            b += 1
        top -= width
        if top == 0:  # the keys left share all bits above this digit: the key is known
            return (cur[0] & ~mask) | np.uint32(b)
        nxt = np.empty(c + 1, np.uint32)  # one spare slot: every key is written, some over
        j = 0
        for i in range(m):
            v = cur[i]
            nxt[j] = v
            j += np.int64((v >> shift) & mask == b)
        cur = nxt[:c]
    return lo  # all keys equal


@njit(cache=True, nogil=True)
def _median32(keys):
    """``np.median`` of the float32 values whose :func:`_float_keys` are ``keys``: the middle
    order statistic, or for an even count the float32 sum of the two middle ones halved,
    as numpy's mean of the two computes it. The order statistic of rank ``n // 2`` by a
    radix selection (:func:`_rank_key`: linear and exact); the one below it is that key
    again when fewer than ``n // 2`` keys are smaller, else the largest smaller key."""
    n = keys.shape[0]
    k = n // 2
    kh = _rank_key(keys, k)
    hi = _key_value(kh)
    if n % 2 == 1:
        return hi
    below = 0
    kl = np.uint32(0)
    for i in range(n):
        v = keys[i]
        if v < kh:
            below += 1
            kl = max(kl, v)
    lo = hi if below < k else _key_value(kl)
    return np.float32(np.float32(lo + hi) / np.float32(2.0))


@njit(cache=True, nogil=True)
def _float_keys(vals):
    """uint32 keys that order like the float32 ``vals`` (no NaN): the sign bit flipped for
    positives, all bits for negatives."""
    bits = vals.view(np.uint32)
    keys = np.empty(vals.shape[0], np.uint32)
    for i in range(vals.shape[0]):
        b = bits[i]
        keys[i] = b ^ np.uint32(0xFFFFFFFF) if b >> np.uint32(31) else b ^ np.uint32(0x80000000)
    return keys


@njit(cache=True, nogil=True)
def _key_value(key):
    """The float32 whose :func:`_float_keys` key is ``key``."""
    b = key ^ np.uint32(0x80000000) if key >> np.uint32(31) else key ^ np.uint32(0xFFFFFFFF)
    return np.array([b], np.uint32).view(np.float32)[0]


@njit(cache=True, nogil=True)
def _mad(second):
    """The median absolute deviation from the median (float32) of a nonempty float32 vector,
    as ``np.median(np.abs(second - np.median(second)))``."""
    m = _median32(_float_keys(second))
    dev = np.empty_like(second)
    for i in range(second.shape[0]):
        dev[i] = abs(second[i] - m)
    return _median32(_float_keys(dev))


@njit(cache=True, nogil=True)
def _sample_key(valid, loc):
    """``np.where(valid, loc, -1)`` (int32): each pixel's mask id where it holds depth."""
    h, w = loc.shape
    out = np.empty((h, w), np.int32)
    for y in range(h):
        for x in range(w):
            out[y, x] = loc[y, x] if valid[y, x] else -1
    return out


def _smooth(dmm: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing normalised inside ``mask`` (the belt never bleeds into an object)."""
    if sigma <= 0:
        return dmm
    m, dm = _masked(dmm, mask)
    num = cv2.GaussianBlur(dm, (0, 0), sigma)
    den = cv2.GaussianBlur(m, (0, 0), sigma)
    return _normalised(num, den, dmm, mask)


@njit(cache=True, nogil=True)
def _masked(dmm, mask):
    """``m = mask`` as float32 1/0 and ``dmm * m`` (float32), in one pass."""
    h, w = dmm.shape
    m = np.empty((h, w), np.float32)
    dm = np.empty((h, w), np.float32)
    for y in range(h):
        for x in range(w):
            v = np.float32(1.0) if mask[y, x] else np.float32(0.0)
            m[y, x] = v
            dm[y, x] = dmm[y, x] * v
    return m, dm


@njit(cache=True, nogil=True)
def _normalised(num, den, dmm, mask):
    """``np.where(mask, num / np.maximum(den, 1e-6), dmm)`` in float32, in one pass."""
    h, w = dmm.shape
    out = np.empty((h, w), np.float32)
    eps = np.float32(1e-6)
    for y in range(h):
        for x in range(w):
            out[y, x] = num[y, x] / max(den[y, x], eps) if mask[y, x] else dmm[y, x]
    return out


def _smoothing_gain(sigma: float) -> float:
    """Noise std after a 2-D Gaussian of ``sigma`` px relative to before: 1 / (2 sqrt(pi) s)."""
    if sigma <= 0:
        return 1.0
    return float(min(1.0, 1.0 / (2.0 * np.sqrt(np.pi) * sigma)))


def _sobel(dmm: np.ndarray, sigma: float, p: EdgeParams) -> np.ndarray:
    gx = cv2.Sobel(dmm, cv2.CV_32F, 1, 0, ksize=3) / SOBEL_NORM
    gy = cv2.Sobel(dmm, cv2.CV_32F, 0, 1, ksize=3) / SOBEL_NORM
    thr = max(p.threshold_mm_per_px, p.noise_sigmas * SOBEL_NOISE_GAIN * sigma)
    return np.hypot(gx, gy) >= thr


def step_level_mm(step_mm: float, p: EdgeParams) -> float:
    """The step detector's strong level (mm) before its noise term: ``p.step_mm``, or
    :data:`STEP_LEVEL_MARGIN` of the sensor's depth steps ``step_mm``
    (:func:`estimate_step_mm`) when ``p.step_adapt`` asks for more.

    Examples
    --------
    >>> from wastseg.params import EdgeParams
    >>> step_level_mm(12.0, EdgeParams()), step_level_mm(4.0, EdgeParams())
    (18.0, 12.0)
    """
    return max(p.step_mm, STEP_LEVEL_MARGIN * step_mm if p.step_adapt else 0.0)


def _step_levels(sigma: float, p: EdgeParams, step_q: float = 0.0) -> tuple[float, float]:
    """Strong and weak hysteresis levels (mm) of the step detector at noise ``sigma``; with
    ``p.step_adapt`` the strong one is at least :data:`STEP_LEVEL_MARGIN` sensor depth steps
    ``step_q`` (mm, 0 = not quantised: :func:`estimate_step_mm`)."""
    noise = p.noise_sigmas * np.sqrt(2.0) * sigma
    hi = max(step_level_mm(step_q, p), noise)
    lo = min(hi, max(p.step_low_mm, 0.5 * noise))
    return hi, lo


def _seeds(
    sm: np.ndarray,
    key: np.ndarray,
    fx: float,
    p: EdgeParams,
    levels: tuple[float, float] | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Strong and weak hysteresis seeds of the step detector (``levels`` = its (hi, lo) mm;
    None: no steps) or'ed with the crease detector's (with ``p.normal_edges``), in one pass.

    The same as the whole-image detectors of ``tests/edges_reference.py`` (which
    ``tests/test_edges.py`` pins it to): the per-direction
    responses are computed one row ahead into a three-row ring, so the non-maximum suppression
    of row y reads rows y - 1 .. y + 1 from cache instead of four full-crop response planes.
    """
    s_hi, s_lo = levels if levels is not None else (0.0, 0.0)
    c_hi = float(p.normal_angle_deg)
    return _seed_kernel(
        sm,
        key,
        levels is not None,
        int(p.step_radius_px),
        float(s_hi),
        float(s_lo),
        bool(p.normal_edges),
        int(p.normal_radius_px),
        float(fx),
        bool(p.concave_only),
        c_hi,
        CREASE_LOW * c_hi,
        bool(p.thin),
    )


@njit(cache=True, nogil=True)
def _row_runs(key, y, ra, rb):
    """The runs ``[ra[i], rb[i])`` of ``key > 0`` along row ``y``; returns their number."""
    w = key.shape[1]
    row = key[y]
    n = 0
    x = 0
    while x < w:
        if row[x] <= 0:
            x += 1
            continue
        ra[n] = x
        while x < w and row[x] > 0:
            x += 1
        rb[n] = x
        n += 1
    return n


@njit(cache=True, nogil=True)
def _step_row(sm, key, r, y, out, ra, rb, nr):
    """Row ``y`` of the per-direction step response (``tests/edges_reference.py``) into
    ``out`` (4, W), which must be zero: |d(+r) - d(-r)| - |d(+2r) - d(+r)| - |d(-r) - d(-2r)|,
    all four samples in one mask; only the runs ``ra``, ``rb`` (``nr`` of them) of
    ``key > 0`` are visited. Each run is one branch-free loop per direction over contiguous
    rows (which the compiler vectorises; the same float32 expression, value for value)."""
    h, w = sm.shape
    kr = key[y]
    for q in range(4):
        dy = DIRS[q, 0]
        dx = DIRS[q, 1]
        if y - 2 * r * dy < 0 or y + 2 * r * dy >= h:
            continue
        e = 2 * r * abs(dx)  # the columns whose samples all lie in the image
        oa = -2 * r * dx  # column offsets of the samples at -2r and -r (+r, +2r: negated)
        o1 = -r * dx
        ka, k1 = key[y - 2 * r * dy], key[y - r * dy]
        k2, kb = key[y + r * dy], key[y + 2 * r * dy]
        sa, s1 = sm[y - 2 * r * dy], sm[y - r * dy]
        s2, sb = sm[y + r * dy], sm[y + 2 * r * dy]
        for i in range(nr):
            lo = max(ra[i], e)
            hi = min(rb[i], w - e)
            if hi <= lo:
                continue
            kc, oq = kr[lo:hi], out[q, lo:hi]
            kav, k1v = ka[lo + oa : hi + oa], k1[lo + o1 : hi + o1]
            k2v, kbv = k2[lo - o1 : hi - o1], kb[lo - oa : hi - oa]
            m2v, m1v = sa[lo + oa : hi + oa], s1[lo + o1 : hi + o1]
            p1v, p2v = s2[lo - o1 : hi - o1], sb[lo - oa : hi - oa]
            for t in range(hi - lo):
                k = kc[t]
                m2, m1, p1, p2 = m2v[t], m1v[t], p1v[t], p2v[t]
                v = abs(p1 - m1) - abs(p2 - p1) - abs(m1 - m2)
                ok = (kav[t] == k) & (k1v[t] == k) & (k2v[t] == k) & (kbv[t] == k) & (v > 0)
                oq[t] = v if ok else np.float32(0.0)


@njit(cache=True, nogil=True)
def _crease_flags(sm, key, r, fx, tan_floor, y, flags, ra, rb, nr):
    """Which pixels of the runs ``ra``, ``rb`` of row ``y`` :func:`_crease_row` must visit,
    per direction (``flags`` (4, W) uint8, zeroed here): both samples in the pixel's mask
    and a bend not certainly below the angle whose tangent is ``tan_floor``, by a margin
    (1 %) that rounding cannot bridge, so every pixel the exact test keeps is flagged. One
    branch-free loop per direction and run (vectorised)."""
    h, w = sm.shape
    flags[:] = 0
    lim = 0.99 * PRUNE_MARGIN * tan_floor
    kr = key[y]
    sr = sm[y]
    for q in range(4):
        dy = DIRS[q, 0]
        dx = DIRS[q, 1]
        if y - r * dy < 0 or y + r * dy >= h:
            continue
        e = r * abs(dx)
        oa = -r * dx
        ka, kb = key[y - r * dy], key[y + r * dy]
        sa, sb = sm[y - r * dy], sm[y + r * dy]
        run_q = r * np.sqrt(dy * dy + dx * dx) / fx
        for i in range(nr):
            lo = max(ra[i], e)
            hi = min(rb[i], w - e)
            if hi <= lo:
                continue
            kc, cv, fq = kr[lo:hi], sr[lo:hi], flags[q, lo:hi]
            kav, kbv = ka[lo + oa : hi + oa], kb[lo - oa : hi - oa]
            av, bv = sa[lo + oa : hi + oa], sb[lo - oa : hi - oa]
            for t in range(hi - lo):
                # the exact test multiplied through by run ** 2 > 0: no divisions
                c = np.float64(cv[t])
                run = max(c, 1.0) * run_q
                left = c - av[t]
                right = bv[t] - c
                den = run * run + left * right
                ok = (kav[t] == kc[t]) & (kbv[t] == kc[t])
                pruned = (den > 0.0) & (abs(left - right) * run < lim * den)
                fq[t] = ok & ~pruned


@njit(cache=True, nogil=True, fastmath=True)
def _crease_row(sm, key, r, fx, concave_only, tan_floor, y, out, flags, ra, rb, nr):
    """Row ``y`` of the per-direction bend atan(g_left) - atan(g_right) in degrees (> 0: a
    valley; ``tests/edges_reference.py``) into ``out`` (4, W), which must be zero; a bend
    certainly below the angle whose tangent is ``tan_floor`` (> 0) is left 0 without its
    arctangent (it can neither be a seed nor suppress one). Only the pixels of the runs
    ``ra``, ``rb`` of ``key > 0`` that :func:`_crease_flags` flagged are visited (the others
    are certainly left 0)."""
    h, w = sm.shape
    for i in range(nr):
        for x in range(ra[i], rb[i]):
            k = key[y, x]
            px_mm = max(sm[y, x], 1.0) / fx
            for q in range(4):
                if flags[q, x] == 0:
                    continue
                dy = DIRS[q, 0]
                dx = DIRS[q, 1]
                ya, xa = y - r * dy, x - r * dx
                yb, xb = y + r * dy, x + r * dx
                if ya < 0 or yb < 0 or ya >= h or yb >= h or xa < 0 or xb < 0 or xa >= w or xb >= w:
                    continue
                if key[ya, xa] != k or key[yb, xb] != k:
                    continue
                run = r * px_mm * np.sqrt(dy * dy + dx * dx)
                gl = (sm[y, x] - sm[ya, xa]) / run
                gr = (sm[yb, xb] - sm[y, x]) / run
                dif = gl - gr
                if concave_only and dif <= 0.0:
                    continue
                den = 1.0 + gl * gr
                if den > 0.0 and abs(dif) < PRUNE_MARGIN * tan_floor * den:
                    continue
                out[q, x] = np.degrees(abs(np.arctan2(dif, den)))


@njit(cache=True, nogil=True)
def _ring_max(ring, i0, i1, i2, y, x, h, w, thin, floor):
    """The max over directions at (y, x), with ``thin`` non-maximum suppression along each
    direction (>= the previous, > the next pixel), from the (3, 4, W) ring of responses whose slots
    ``i0``, ``i1``, ``i2`` hold rows y - 1, y, y + 1, with responses below ``floor`` taken
    as 0: when ``floor`` is the weak level (> 0), such a response can neither be a seed
    nor suppress one, so the seeds are the same."""
    best = np.float32(0.0)
    for q in range(4):
        v = ring[i1, q, x]
        if v <= best or v < floor:
            continue
        if thin:
            dy = DIRS[q, 0]
            dx = DIRS[q, 1]
            xa = x - dx
            xb = x + dx
            if 0 <= y - dy and 0 <= xa < w and ring[i0 if dy else i1, q, xa] > v:
                continue
            if y + dy < h and 0 <= xb < w and ring[i2 if dy else i1, q, xb] >= v:
                continue
        best = v
    return best


@njit(cache=True, nogil=True)
def _row_best(ring, i0, i1, i2, y, h, w, thin, floor, best, ra, rb, nr):
    """``best[x] = _ring_max(ring, i0, i1, i2, y, x, h, w, thin, floor)`` for the pixels of
    the runs ``ra``, ``rb``: the max over directions of the responses that pass the floor and
    the suppression (the order of the directions does not change a max). Interior pixels go
    through one branch-free loop per direction (vectorised); the image's first and last
    column through :func:`_ring_max`."""
    for i in range(nr):
        lo = max(ra[i], 1)
        hi = min(rb[i], w - 1)
        if ra[i] == 0:
            best[0] = _ring_max(ring, i0, i1, i2, y, 0, h, w, thin, floor)
        if rb[i] == w and w - 1 >= max(ra[i], 1):
            best[w - 1] = _ring_max(ring, i0, i1, i2, y, w - 1, h, w, thin, floor)
        if hi <= lo:
            continue
        bv = best[lo:hi]
        bv[:] = 0.0
        for q in range(4):
            dy = DIRS[q, 0]
            dx = DIRS[q, 1]
            cur = ring[i1, q, lo:hi]
            if not thin:
                for t in range(hi - lo):
                    v = cur[t]
                    bv[t] = max(bv[t], v if v >= floor else np.float32(0.0))
                continue
            prev = ring[i0 if dy else i1, q, lo - dx : hi - dx]
            nxt = ring[i2 if dy else i1, q, lo + dx : hi + dx]
            has_prev = 0 <= y - dy
            has_next = y + dy < h
            for t in range(hi - lo):
                v = cur[t]
                keep = (v >= floor) & ~(has_prev & (prev[t] > v)) & ~(has_next & (nxt[t] >= v))
                bv[t] = max(bv[t], v if keep else np.float32(0.0))


@njit(cache=True, nogil=True)
def _seed_kernel(
    sm, key, steps, r_step, s_hi, s_lo, creases, r_norm, fx, concave_only, c_hi, c_lo, thin
):  # fmt: skip
    """Strong and weak seeds of :func:`_seeds` in one pass over the rows."""
    h, w = sm.shape
    strong = np.zeros((h, w), np.bool_)
    weak = np.zeros((h, w), np.bool_)
    sring = np.zeros((3, 4, w), np.float32)
    cring = np.zeros((3, 4, w), np.float32)
    sbest = np.zeros(w, np.float32)
    cbest = np.zeros(w, np.float32)
    # the runs of rows y + 1 and y (slots (y + 1) % 2 and y % 2): each row's found once
    ra2 = np.empty((2, w), np.int64)
    rb2 = np.empty((2, w), np.int64)
    nr2 = np.zeros(2, np.int64)
    flags = np.zeros((4, w), np.uint8)
    zero = np.float32(0.0)
    # responses below the weak level only matter when that level is <= 0
    s_floor = s_lo if s_lo > 0 else -np.inf
    c_floor = c_lo if c_lo > 0 else -np.inf
    tan_floor = np.tan(np.radians(c_lo)) if 0 < c_lo < 90 else 0.0
    # a pixel outside every mask has no response: its seeds are these
    s0 = (steps and zero >= s_hi) or (creases and zero >= c_hi)
    w0 = (steps and zero >= s_lo) or (creases and zero >= c_lo)
    for y in range(-1, h):
        ny = y + 1  # compute row y + 1 (its slot held row y - 2, no longer read)
        if ny < h:
            ra, rb = ra2[ny % 2], rb2[ny % 2]
            nr = _row_runs(key, ny, ra, rb)
            nr2[ny % 2] = nr
            if steps:
                sring[ny % 3] = 0.0
                _step_row(sm, key, r_step, ny, sring[ny % 3], ra, rb, nr)
            if creases:
                cring[ny % 3] = 0.0
                _crease_flags(sm, key, r_norm, fx, tan_floor, ny, flags, ra, rb, nr)
                cr = cring[ny % 3]
                _crease_row(sm, key, r_norm, fx, concave_only, tan_floor, ny, cr, flags, ra, rb, nr)
        if y < 0:
            continue
        i0, i1, i2 = (y + 2) % 3, y % 3, (y + 1) % 3
        if s0:
            strong[y] = True
        if w0:
            weak[y] = True
        ra, rb, nr = ra2[y % 2], rb2[y % 2], nr2[y % 2]  # found as row y + 1 a row ago
        if steps:
            _row_best(sring, i0, i1, i2, y, h, w, thin, s_floor, sbest, ra, rb, nr)
        if creases:
            _row_best(cring, i0, i1, i2, y, h, w, thin, c_floor, cbest, ra, rb, nr)
        sr, wr = strong[y], weak[y]
        for i in range(nr):
            for x in range(ra[i], rb[i]):
                s = False
                wk = False
                if steps:
                    s = sbest[x] >= s_hi
                    wk = sbest[x] >= s_lo
                if creases:
                    s = s or cbest[x] >= c_hi
                    wk = wk or cbest[x] >= c_lo
                sr[x] = s
                wr[x] = wk
    return strong, weak


def _hysteresis(strong: np.ndarray, weak: np.ndarray) -> np.ndarray:
    """Weak pixels 8-connected to a strong one, plus the strong ones."""
    if not strong.any():
        return strong
    return _flood(np.ascontiguousarray(strong), np.ascontiguousarray(weak))


@njit(cache=True, nogil=True)
def _flood(strong, weak):
    """8-connected flood fill over ``weak | strong`` from every strong pixel (one pass; cv2
    connected components and a lookup table cost three full passes more)."""
    h, w = strong.shape
    out = np.zeros((h, w), np.bool_)
    stack_y = np.empty(h * w, np.int32)  # rows and columns apart: no division per pixel
    stack_x = np.empty(h * w, np.int32)
    for y in range(h):
        for x in range(w):
            if out[y, x] or not strong[y, x]:
                continue
            out[y, x] = True
            stack_y[0] = y
            stack_x[0] = x
            top = 1
            while top > 0:
                top -= 1
                qy, qx = stack_y[top], stack_x[top]
                for ny in range(max(qy - 1, 0), min(qy + 2, h)):
                    for nx in range(max(qx - 1, 0), min(qx + 2, w)):
                        if not out[ny, nx] and (weak[ny, nx] or strong[ny, nx]):
                            out[ny, nx] = True
                            stack_y[top] = ny
                            stack_x[top] = nx
                            top += 1
    return out
