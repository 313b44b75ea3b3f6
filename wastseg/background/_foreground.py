"""Foreground mask and local masks from a background model.

Both models reduce to the same picture: a height above the belt (or plane) per pixel, in mm,
NaN where it is unknown, and a high and a low threshold per pixel. From there:

1. hysteresis: pixels above the low threshold that connect (8-neighbourhood) to a pixel above
   the high threshold are candidates;
2. local refit (``p.local_refit``): around each candidate blob, a plane is fitted by trimmed
   least squares to the model offset of the belt pixels in a ring (2 px gap, then
   ``p.refit_ring_px`` wide); heights within the ring's outer radius are re-measured against
   that local belt and step 1 runs again;
3. step edges (``p.edge_refine``): in a blob's outer ``p.edge_band_px`` px, pixels below the
   midpoint of the blurred depth step they sit on are belt (:func:`refine_steps`);
4. holes without depth: a hole of the mask (4-connected, not reaching the image border) of at
   most ``p.max_hole_px`` pixels, at least half of them without a height, is filled;
5. opening with a disc of radius ``p.open_px``; connected components (8-neighbourhood) smaller
   than ``p.min_area_px`` are dropped, unless they hold at least ``p.min_raised_area_px``
   pixels and the median of their heights reaches ``p.min_raised_height_mm`` (a small part of
   an object, not a belt bump); the rest are numbered 1..N in raster order;
6. rim fill (``p.rim_fill``): depth-less pixels within ``p.rim_px`` of a blob join it by the
   vote of their valid neighbours, unless the projector-shadow geometry puts them on the belt
   (:func:`fill_rim`); no blob is merged, the numbering stays in raster order;
7. notch fill (``p.notch_fill``): a thick depth-less region on one blob's edge, outlined
   mostly by the blob and not its projector shadow, joins the blob (:func:`fill_notches`);
8. dropout fill (``p.dropout_fill``): a depth-less region on one blob's edge joins the blob
   where its colour is nearer the blob's than the belt's (:func:`fill_dropouts`);
9. objects without depth (``p.depthless_min_px``, GMM mode): a large depth-less region away
   from every blob, where the belt model saw depth, is a local mask of its own
   (:func:`add_depthless`); the local masks are renumbered in raster order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np
from numba import njit

from wastseg.background._boundary import (
    _OCCLUDER_PX,
    EDGE_FAR_PX,
    SHADOW_SEARCH_PX,
    _fill_rim,
    refine_steps,
)
from wastseg.background._depthless import add_depthless
from wastseg.background._dropouts import fill_dropouts
from wastseg.background._gmm import GmmModel
from wastseg.background._notches import fill_notches
from wastseg.background._plane import PlaneModel, fit_plane
from wastseg.errors import BackgroundError
from wastseg.labels import apply_lut, grow_box, padded_box
from wastseg.params import BackgroundParams
from wastseg.types import MM_PER_M, Frame

BackgroundModel = GmmModel | PlaneModel

#: Local refit: the ring starts this far (px) outside a blob (skips its blurred rim).
REFIT_GAP_PX: Final = 2.0
#: Local refit: a blob whose ring has fewer belt samples (strided pixels) keeps the model's
#: heights.
REFIT_MIN_RING_PX: Final = 20
#: Local refit: zones and rings are computed on every this-many-th pixel in each direction.
REFIT_STRIDE: Final = 2
#: Local refit: least-squares rounds of the ring's plane (each after trimming the last one's
#: outliers).
_REFIT_ROUNDS: Final = 2
#: Local refit: image coordinates are divided by this (px) before fitting (conditioning).
_REFIT_SCALE_PX: Final = 100.0
#: Local refit: ridge on the plane's slopes, relative to the ring's pixel count.
_REFIT_RIDGE: Final = 1e-3
#: Cached threshold maps per model (one per distinct set of threshold parameters).
_MAX_CACHED_LEVELS: Final = 4


@dataclass(frozen=True, eq=False)
class Foreground:
    """Foreground of one frame.

    Attributes
    ----------
    mask : (H, W) bool ndarray
        Object pixels (the union of the local masks). Read-only.
    height_mm : (H, W) float32 ndarray
        Height above the belt or plane in millimetres, after the local refit where it applied;
        NaN where the frame has no depth or the model never saw the belt. Read-only.
    local_masks : (H, W) int32 ndarray
        Connected components of ``mask``, 1..``n_local`` in raster order; 0 elsewhere. Read-only.
    n_local : int
        Number of local masks.
    belt_offset_mm : (H, W) float32 ndarray
        How far the locally refitted belt lies behind the model (positive: the belt sags away
        from the camera); 0 where no refit applied. Read-only.
    """

    mask: np.ndarray
    height_mm: np.ndarray
    local_masks: np.ndarray
    n_local: int
    belt_offset_mm: np.ndarray

    def __post_init__(self) -> None:
        for name in ("mask", "height_mm", "local_masks", "belt_offset_mm"):
            a = np.asarray(getattr(self, name)).view()
            a.flags.writeable = False
            object.__setattr__(self, name, a)


def foreground(frame: Frame, model: BackgroundModel | None, p: BackgroundParams) -> Foreground:
    """Separate objects from the belt (or table) in one frame.

    With a :class:`GmmModel`, a pixel is above the high threshold when its depth ``x`` (mm) is
    closer than every belt component ``k`` (the heaviest ones up to ``p.background_ratio`` of
    the weight) by more than ``max(p.threshold_sigma * sigma_k, p.min_height_mm)``, sigma
    floored at ``p.min_sigma_mm``; pixels behind the belt are never foreground. Its height is
    measured from the nearest belt component. With a :class:`PlaneModel`, height is the
    distance above the plane and the high threshold is
    ``max(p.threshold_sigma * noise, p.min_height_mm)``. The low (hysteresis) threshold is the
    high one scaled by ``p.low_height_mm / p.min_height_mm`` (at most 1). Then hysteresis,
    local refit, the step-edge cut, hole filling, opening, the area filter and the rim fill
    (module docstring; docs/algorithm.md, "Foreground boundary").

    Parameters
    ----------
    frame : Frame
        The frame; only ``depth`` and ``intrinsics`` (plane mode; ``fx`` for projector-shadow
        widths) are used.
    model : GmmModel, PlaneModel or None
        The background. The model's type decides the method; ``None`` fits a plane to this
        frame (:func:`fit_plane`) and needs ``p.mode == "plane"``.
    p : BackgroundParams
        Stage parameters.

    Returns
    -------
    Foreground

    Raises
    ------
    BackgroundError
        The frame's shape differs from the GMM's (both named), or ``model`` is None with
        ``p.mode == "gmm"``.

    Examples
    --------
    >>> import numpy as np
    >>> from wastseg.background import fit_gmm
    >>> from wastseg.types import Frame, Intrinsics
    >>> k = Intrinsics.default_for(40, 30)
    >>> rgb = np.zeros((30, 40, 3), np.uint8)
    >>> belt = np.full((30, 40), 1.2, np.float32)
    >>> model = fit_gmm([Frame(rgb, belt, k, i) for i in range(5)], BackgroundParams())
    >>> box = belt.copy(); box[10:20, 10:25] = 1.17
    >>> fg = foreground(Frame(rgb, box, k, 9), model, BackgroundParams(open_px=0, min_area_px=9))
    >>> fg.n_local, int(fg.mask.sum())
    (1, 150)
    """
    if not isinstance(frame, Frame):
        raise TypeError(f"`frame` must be a Frame, got {type(frame).__name__}")
    if not isinstance(p, BackgroundParams):
        raise TypeError(f"`p` must be BackgroundParams, got {type(p).__name__}")
    if model is None:
        if p.mode != "plane":
            raise BackgroundError(
                f"background.mode is {p.mode!r}: foreground needs a trained GmmModel, got None"
            )
        model = fit_plane(frame, p)
    if isinstance(model, GmmModel):
        if model.shape != frame.shape:
            raise BackgroundError(
                f"frame {frame.key!r} (shape {frame.shape}) does not match the background "
                f"model (shape {model.shape})"
            )
        surface, hi, lo, seen = _gmm_levels(model, p)
        height = _height_mm(surface, frame.depth, np.float32(MM_PER_M))
        fg = _segment(height, hi, lo, frame, p)
        if p.depthless_min_px <= 0:
            return fg
        labels, n = add_depthless(np.asarray(fg.local_masks), fg.n_local, frame.depth, seen, p)
        if n == fg.n_local:
            return fg
        return Foreground(labels > 0, fg.height_mm, labels, n, fg.belt_offset_mm)
    elif isinstance(model, PlaneModel):
        height = model.height_mm(frame.depth, frame.intrinsics)
        thr = max(p.threshold_sigma * max(model.noise_mm, p.min_sigma_mm), p.min_height_mm)
        hi = np.float32(thr)
        lo = np.float32(min(thr * _low_ratio(p), thr))
    else:
        raise TypeError(f"`model` must be GmmModel or PlaneModel, got {type(model).__name__}")
    return _segment(height, hi, lo, frame, p)


@njit(cache=True, nogil=True)
def _height_mm(surface, depth, scale):
    """``surface - depth * scale`` (float32 mm), NaN where the depth is invalid (<= 0) or
    the surface unobserved (NaN); one pass."""
    h, w = depth.shape
    out = np.empty((h, w), np.float32)
    for y in range(h):
        for x in range(w):
            z = depth[y, x]
            if z <= 0:
                out[y, x] = np.nan
            else:
                out[y, x] = surface[y, x] - z * scale
    return out


def _low_ratio(p: BackgroundParams) -> float:
    """Low threshold / high threshold of the hysteresis."""
    return min(1.0, p.low_height_mm / p.min_height_mm) if p.min_height_mm > 0 else 1.0


def _gmm_levels(model: GmmModel, p: BackgroundParams) -> tuple[np.ndarray, ...]:
    """Per-pixel belt surface (nearest belt component, mm; NaN if unobserved), the high and
    low height thresholds (mm) measured from it, and where the surface is observed (bool,
    ``np.isfinite(surface)``). Cached on the model per parameter set."""
    key = (
        "levels",
        p.background_ratio,
        p.threshold_sigma,
        p.min_height_mm,
        p.low_height_mm,
        p.min_sigma_mm,
    )
    cache = model._cache
    if key in cache:
        return cache[key]
    order = np.argsort(-model.weights, axis=0, kind="stable")
    w = np.take_along_axis(model.weights, order, axis=0)
    mu = np.take_along_axis(model.means_mm, order, axis=0)
    var = np.take_along_axis(model.vars_mm2, order, axis=0)
    belt = (w > 0) & (np.cumsum(w, axis=0) - w < np.float32(p.background_ratio))
    sigma = np.maximum(np.sqrt(var), np.float32(p.min_sigma_mm))
    thr_hi = np.maximum(np.float32(p.threshold_sigma) * sigma, np.float32(p.min_height_mm))
    thr_lo = np.minimum(
        np.maximum(
            np.float32(p.threshold_sigma * _low_ratio(p)) * sigma, np.float32(p.low_height_mm)
        ),
        thr_hi,
    )
    inf = np.float32(np.inf)
    surface = np.where(belt, mu, inf).min(axis=0)
    with np.errstate(invalid="ignore"):  # inf - inf at unobserved pixels, replaced below
        hi = surface - np.where(belt, mu - thr_hi, inf).min(axis=0)
        lo = surface - np.where(belt, mu - thr_lo, inf).min(axis=0)
    seen = np.isfinite(surface)
    surface = np.where(seen, surface, np.nan).astype(np.float32)
    levels = tuple(
        np.ascontiguousarray(np.where(seen, a, np.nan), dtype=np.float32) for a in (surface, hi, lo)
    )
    levels += (np.isfinite(levels[0]),)  # add_depthless's ``observed``, once per model
    while len(cache) >= _MAX_CACHED_LEVELS + 1:  # +1: the digest entry
        cache.pop(next(k for k in cache if k != "key"))
    cache[key] = levels
    return levels


def _segment(
    height: np.ndarray, hi: np.ndarray, lo: np.ndarray, frame: Frame, p: BackgroundParams
) -> Foreground:
    """Steps 1-6 of the module docstring on a height map (mm, NaN = unknown)."""
    hi = np.broadcast_to(hi, height.shape)
    lo = np.broadcast_to(lo, height.shape)
    cand, lab, n, state, cbox = _hysteresis_state(height, hi, lo)
    offset = np.zeros(height.shape, np.float32)
    if p.local_refit and n > 1:
        # the offset is added to ``height`` (this call's own array) where it is written
        rbox = _local_offset(height, hi, lo, cand, cbox, lab, n, p, offset)
        if rbox is not None:
            # heights changed only in ``rbox``, which holds the candidates' box
            cand, cbox = _rehysteresis(height, hi, lo, state, rbox)
    # Steps 3-6 look no further than a few px round the candidates: they run on the
    # candidates' box grown by every step's reach (each step then finds, inside it, the
    # very box it finds in the whole frame), with its origin on even coordinates so that
    # OpenCV's 2x2-block component labelling scans it as it scans the frame.
    box = None if cbox is None else grow_box(cbox, _crop_margin(p), height.shape)
    labels = np.zeros(height.shape, np.int32)
    n = 0
    crop_box = None
    if box is not None:
        y0, x0 = box[0] - box[0] % 2, box[2] - box[2] % 2
        crop = (slice(y0, box[1]), slice(x0, box[3]))
        crop_box = (y0, box[1], x0, box[3])
        labels[crop], n, tight = _segment_crop(
            np.ascontiguousarray(cand[crop]),
            height[crop],
            frame.depth[crop],
            frame.intrinsics.fx,
            p,
            (cbox[0] - y0, cbox[1] - y0, cbox[2] - x0, cbox[3] - x0),
        )
        if tight is not None:
            tight = (tight[0] + y0, tight[1] + y0, tight[2] + x0, tight[3] + x0)
    if p.notch_fill and n > 0:
        labels = fill_notches(
            labels,
            height,
            hi,  # NaN where the belt model never saw the belt
            frame.depth,
            frame.intrinsics.fx * p.baseline_m,
            p.projector_side,
            p.notch_min_share,
            p.notch_max_px,
            crop_box,  # the blobs lie in the crop
            tight,
        )
    if p.dropout_fill and n > 0:
        labels = fill_dropouts(
            labels,
            np.isfinite(height),
            frame.rgb,
            p.dropout_radius_px,
            p.dropout_max_px,
            p.dropout_min_contrast,
        )
    return Foreground(labels > 0, height, labels, n, offset)


def _crop_margin(p: BackgroundParams) -> int:
    """How far (px) outside the candidates steps 3-6 may look: the step test's box, one px of
    bridged cracks, the opening's disc and the rim fill's box, plus one."""
    return (
        max(
            p.edge_band_px + int(EDGE_FAR_PX) + 4,
            p.open_px + 2,
            p.rim_px + SHADOW_SEARCH_PX + _OCCLUDER_PX + 3,
        )
        + 1
    )


def _segment_crop(
    cand: np.ndarray,
    height: np.ndarray,
    depth: np.ndarray,
    fx: float,
    p: BackgroundParams,
    box: tuple[int, int, int, int] | None = None,
) -> tuple[np.ndarray, int, tuple[int, int, int, int] | None]:
    """Steps 3-6 on a crop that holds the candidates with :func:`_crop_margin` to spare:
    the labels of the crop, their number and their bounding box (None if there are none).
    ``box``: the candidates' bounding box in the crop, if known (else found)."""
    if box is None:
        box = padded_box(cand, 0)
    if p.edge_refine:
        cand = refine_steps(cand, height, p, box)
    mask = _fill_holes(cand, height, p.max_hole_px, box)
    mask = _bridge_unmodelled(mask, height, depth)
    if p.open_px > 0:
        r = p.open_px
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        mask = cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_OPEN, disc).view(bool)  # 0/1
    labels, n, tight = _label(
        mask, p.min_area_px, height, p.min_raised_area_px, p.min_raised_height_mm
    )
    if p.rim_fill and n > 0:
        labels, tight = _fill_rim(labels, height, depth, fx, p, n, tight)
    return labels, n, tight


def _hysteresis(
    height: np.ndarray, hi: np.ndarray, lo: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """Pixels above ``lo`` (or ``hi``) whose 8-connected component holds a pixel above ``hi``.

    Parameters
    ----------
    height, hi, lo : (H, W) float32 ndarray
        Height and the high and low thresholds (mm); NaN compares false.

    Returns
    -------
    cand : (H, W) bool ndarray
    lab : (H, W) int32 ndarray
        The kept components numbered 1..n-1 in raster order of their first pixel above
        ``hi``; 0 elsewhere.
    n : int
        Number of components plus one (the background's 0).
    """
    cand, lab, n, _, _ = _hysteresis_state(height, hi, lo)
    return cand, lab, n


def _hysteresis_state(
    height: np.ndarray, hi: np.ndarray, lo: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int, np.ndarray, tuple[int, int, int, int] | None]:
    """:func:`_hysteresis`, with the kernel's state image (for :func:`_rehysteresis`) and the
    bounding box ``(y0, y1, x0, x1)`` of ``cand`` (None if it is empty)."""
    h, w = height.shape
    state = np.empty(0, np.uint8)  # the kernel allocates it (zero border)
    cand, lab, n, state, box = _hysteresis_kernel(height, hi, lo, True, state, 0, h, 0, w)
    return cand, lab, n, state, (box if box[1] > 0 else None)


def _rehysteresis(
    height: np.ndarray,
    hi: np.ndarray,
    lo: np.ndarray,
    state: np.ndarray,
    box: tuple[int, int, int, int],
) -> tuple[np.ndarray, tuple[int, int, int, int] | None]:
    """The ``cand`` of :func:`_hysteresis` (and its bounding box, None if empty) after
    ``height`` changed only within ``box``, from the ``state`` that
    :func:`_hysteresis_state` left (consumed).

    ``box`` must hold the last ``cand``'s box: outside it, no pixel was strong (every strong
    pixel was reached), and the weak ones are as they were, so only ``box`` is classified
    again and scanned for strong pixels; the flood still runs over the whole frame.
    """
    cand, _, _, _, cbox = _hysteresis_kernel(height, hi, lo, False, state, *box)
    return cand, (cbox if cbox[1] > 0 else None)


@njit(cache=True, nogil=True)
def _hysteresis_kernel(height, hi, lo, numbered, state, y0, y1, x0, x1):
    # Classify every pixel of the box y0:y1, x0:x1 into a zero-bordered state image (0 below
    # ``lo``, 1 weak, 2 strong, 3 reached, 4 queued; allocated here when empty, else left by
    # a previous call and valid outside the box, with no 2 there), then flood the weak pixels
    # from every strong pixel not yet reached, in raster order, a row run at a time. The
    # border spares the flood its bounds checks (cv2 connected components + a lookup cost
    # three full-frame passes more). Also returns the state and cand's box (y0, y1, x0, x1;
    # all 0 when cand is empty).
    h, w = height.shape
    wp = w + 2
    if state.shape[0] == 0:
        state = np.zeros((h + 2) * wp, np.uint8)
    _classify(height, hi, lo, state, y0, y1, x0, x1)
    cand = np.zeros((h, w), np.bool_)
    lab = np.zeros((h, w) if numbered else (1, 1), np.int32)  # ``numbered``: fill it
    stack_y = np.empty(h * w, np.int32)  # a pixel is queued once at most
    stack_x = np.empty(h * w, np.int32)
    n = 1
    by0, by1, bx0, bx1 = h, 0, w, 0
    for y in range(h):  # the whole frame: (no 2 outside the box) faster than the box alone
        row = (y + 1) * wp + 1
        for x in range(w):
            if state[row + x] != 2:
                continue
            stack_y[0] = y
            stack_x[0] = x
            top = 1
            while top > 0:
                top -= 1
                qy = stack_y[top]
                k = (qy + 1) * wp + 1
                xl = stack_x[top]
                if state[k + xl] == 3:
                    continue
                # the pixel's run of weak, strong or queued pixels in its row
                xr = xl
                while state[k + xl - 1] != 0 and state[k + xl - 1] != 3:
                    xl -= 1
                while state[k + xr + 1] != 0 and state[k + xr + 1] != 3:
                    xr += 1
                for i in range(xl, xr + 1):
                    state[k + i] = 3
                    cand[qy, i] = True
                    if numbered:
                        lab[qy, i] = n
                by0 = min(by0, qy)
                by1 = max(by1, qy + 1)
                bx0 = min(bx0, xl)
                bx1 = max(bx1, xr + 1)
                # queue one pixel of each run touching it (8-neighbourhood) above and below
                for ny in (qy - 1, qy + 1):
                    kn = (ny + 1) * wp + 1
                    i = xl - 1
                    while i <= xr + 1:
                        v = state[kn + i]
                        if v == 0 or v == 3:
                            i += 1
                            continue
                        if v != 4:
                            state[kn + i] = 4
                            stack_y[top] = ny
                            stack_x[top] = i
                            top += 1
                        i += 1
                        while i <= xr + 1 and state[kn + i] != 0 and state[kn + i] != 3:
                            i += 1
            n += 1
    if by1 == 0:
        by0 = bx0 = 0
    return cand, lab, n, state, (by0, by1, bx0, bx1)


@njit(cache=True, nogil=True)
def _classify(height, hi, lo, state, y0, y1, x0, x1):
    """Into the zero-bordered state image (row stride W + 2), within the box y0:y1, x0:x1:
    0 below ``lo``, 1 weak (above ``lo``), 2 strong (above ``hi``); NaN compares false.
    Row slices, so that the loop vectorises."""
    wp = height.shape[1] + 2
    for y in range(y0, y1):
        k = (y + 1) * wp + 1
        st = state[k + x0 : k + x1]
        hr, hir, lor = height[y, x0:x1], hi[y, x0:x1], lo[y, x0:x1]
        for x in range(x1 - x0):
            v = hr[x]
            strong = v > hir[x]
            st[x] = np.uint8(strong) + np.uint8(strong | (v > lor[x]))


def _local_offset(
    height: np.ndarray,
    hi: np.ndarray,
    lo: np.ndarray,
    cand: np.ndarray,
    box: tuple[int, int, int, int] | None,
    lab: np.ndarray,
    n: int,
    p: BackgroundParams,
    out: np.ndarray,
) -> tuple[int, int, int, int] | None:
    """Offset (mm) of the belt re-fitted round each candidate blob from the model's belt.

    Every pixel within ``REFIT_GAP_PX + p.refit_ring_px`` of a blob belongs to its nearest
    blob (its zone). The blob's belt pixels in the ring (known height, below the low threshold)
    give samples ``-height`` of the offset; a plane ``c + a u + b v`` is fitted to them by
    least squares, trimming samples that lie more than the low threshold above or the high
    threshold below it, and evaluated over the zone, clipped to ``p.refit_max_mm``. ``lab``
    (``n`` labels) numbers the blobs of ``cand``, whose bounding box is ``box``. Zones and
    rings are computed on every ``REFIT_STRIDE``-th pixel: the belt is smooth, and this keeps
    a 640x480 frame within its time budget; and only on the strided pixels of the candidates'
    box grown by the zones' reach and a margin (nothing beyond can be in a zone, and the
    distance transform there is the whole frame's: every source lies inside).

    The offset is written into ``out`` (zeros, the frame's shape) and added to ``height``
    (in place) within the returned box ``(y0, y1, x0, x1)``, which holds ``box``; None (both
    untouched) when no blob has a ring.
    """
    s = REFIT_STRIDE
    hgt, wid = height.shape
    reach = np.float32((REFIT_GAP_PX + p.refit_ring_px) / s)
    gap = np.float32(REFIT_GAP_PX / s)
    if box is None:
        return None
    margin = int(np.ceil(reach)) + 2  # strided px
    hs, ws = (hgt + s - 1) // s, (wid + s - 1) // s
    ys0, ys1 = max(0, box[0] // s - margin), min(hs, (box[1] - 1) // s + 1 + margin)
    xs0, xs1 = max(0, box[2] // s - margin), min(ws, (box[3] - 1) // s + 1 + margin)
    # zone: the blob whose zone each (strided) pixel is in; ring: belt pixels in it
    dist, zone, n_src = _zones(cand, lab, s, ys0, ys1, xs0, xs1, int(reach))
    if n_src == 0:
        return None
    at = (slice(ys0 * s, None), slice(xs0 * s, None))
    blob, rr, rc, sample, lo_r, hi_r = _ring_samples(
        dist, zone, height[at], lo[at], hi[at], s, gap, reach
    )
    if len(blob) == 0:
        return None
    # the samples' (u, v) = (column, row) * s / _REFIT_SCALE_PX centred on their blob's mean
    cu, cv, du, dv = _centred(blob, rr, rc, ys0, xs0, s / _REFIT_SCALE_PX, n)
    keep = np.ones(len(blob), np.float64)
    coef = np.zeros((n, 3))
    ok = np.zeros(n, bool)
    for _ in range(_REFIT_ROUNDS):
        coef, ok = _fit_planes(blob, du, dv, sample, keep, n)
        _trim(blob, coef, du, dv, sample, lo_r, hi_r, keep)
    # Evaluate each blob's plane over its zone: offset = c0 + a0 u + b0 v in strided pixels,
    # every strided pixel standing for its s x s block.
    a0 = np.where(ok, coef[:, 1] * (s / _REFIT_SCALE_PX), 0).astype(np.float32)
    b0 = np.where(ok, coef[:, 2] * (s / _REFIT_SCALE_PX), 0).astype(np.float32)
    c0 = np.where(ok, coef[:, 0] - coef[:, 1] * cu - coef[:, 2] * cv, 0).astype(np.float32)
    _eval_planes(
        dist, zone, reach, c0, a0, b0, np.float32(p.refit_max_mm), s, ys0, xs0, out, height
    )
    return ys0 * s, min(ys1 * s, hgt), xs0 * s, min(xs1 * s, wid)


@njit(cache=True, nogil=True)
def _centred(blob, rr, rc, ys0, xs0, scale, n):
    """Per blob the mean ``cu``, ``cv`` of its samples' ``u = (rc + xs0) * scale`` and
    ``v = (rr + ys0) * scale``, and per sample ``du = u - cu[blob]``, ``dv = v - cv[blob]``
    (float64; the sums in sample order, as ``np.bincount`` adds them)."""
    m = blob.shape[0]
    cnt = np.zeros(n, np.int64)
    su = np.zeros(n)
    sv = np.zeros(n)
    u = np.empty(m)
    v = np.empty(m)
    for i in range(m):
        j = blob[i]
        u[i] = np.float64(rc[i] + xs0) * scale
        v[i] = np.float64(rr[i] + ys0) * scale
        cnt[j] += 1
        su[j] += u[i]
        sv[j] += v[i]
    cu = np.empty(n)
    cv = np.empty(n)
    for j in range(n):
        safe = max(cnt[j], 1)
        cu[j] = su[j] / safe
        cv[j] = sv[j] / safe
    for i in range(m):
        u[i] -= cu[blob[i]]
        v[i] -= cv[blob[i]]
    return cu, cv, u, v


@njit(cache=True, nogil=True)
def _trim(blob, coef, du, dv, sample, lo_r, hi_r, keep):
    """``keep`` (float64 1/0, in place): the samples whose residual from their blob's plane
    ``coef`` (c, a, b) lies within ``[-lo_r, hi_r]``, as ``sample - (c + a du + b dv)``."""
    for i in range(blob.shape[0]):
        j = blob[i]
        resid = sample[i] - (coef[j, 0] + coef[j, 1] * du[i] + coef[j, 2] * dv[i])
        keep[i] = 1.0 if (resid >= -lo_r[i]) and (resid <= hi_r[i]) else 0.0


#: The distance transform's 5x5 chamfer steps (cv2.DIST_L2, mask 5: 1, 1.4, 2.1969) in
#: OpenCV's 16.16 fixed point, and its "unreached" value.
_DT_HV: Final = 65536
_DT_DIAG: Final = 91750
_DT_LONG: Final = 143976
_DT_MAX: Final = 0xFFFFFFFF - _DT_LONG


@njit(cache=True, nogil=True)
def _zones(cand, lab, s, ys0, ys1, xs0, xs1, band):
    """Distance to the nearest candidate and that candidate's blob, on the strided crop
    ``cand[::s, ::s][ys0:ys1, xs0:xs1]``: what ``cv2.distanceTransformWithLabels`` (DIST_L2,
    mask 5, DIST_LABEL_CCOMP) of the crop's non-candidates gives, each label then mapped to
    the ``lab`` of the last candidate (raster order) of its 8-connected component, wherever
    the distance is at most ``band`` (a whole number of strided px); elsewhere only that it
    is more. Also returns the number of candidates.

    OpenCV's two chamfer passes run on the pixels within ``band`` px (Chebyshev) of a
    candidate alone, the others staying unreached: a chamfer distance is no less than the
    Chebyshev one, so every pixel within ``band`` of a candidate reaches it through such
    pixels, and ties go the same way (an unreached pixel never wins one)."""
    h, w = ys1 - ys0, xs1 - xs0
    # src: 1 at a candidate (a source of the transform), val: its lab, both in a zero border
    # of 1 px; mixed: two 8-adjacent sources of different labs
    src = np.zeros((h + 2, w + 2), np.uint8)
    val = np.zeros((h + 2, w + 2), np.int32)
    n_src = 0
    mixed = False
    for y in range(h):
        yf = (y + ys0) * s
        for x in range(w):
            xf = (x + xs0) * s
            if not cand[yf, xf]:
                continue
            v = lab[yf, xf]
            src[y + 1, x + 1] = 1
            val[y + 1, x + 1] = v
            n_src += 1
            for yy, xx in ((y + 1, x), (y, x), (y, x + 1), (y, x + 2)):
                if src[yy, xx] and val[yy, xx] != v:
                    mixed = True
    if mixed:
        # each source takes the lab of its 8-connected component's last source (raster
        # order): components by a flood a row run at a time (0 unseen, 1 done, 2 queued)
        seen = np.zeros((h + 2, w + 2), np.uint8)
        qy = np.empty(n_src, np.int32)  # a source is queued once at most
        qx = np.empty(n_src, np.int32)
        run_y = np.empty(n_src, np.int32)
        run_x0 = np.empty(n_src, np.int32)
        run_x1 = np.empty(n_src, np.int32)
        for y0 in range(1, h + 1):
            for x0 in range(1, w + 1):
                if not src[y0, x0] or seen[y0, x0]:
                    continue
                qy[0], qx[0] = y0, x0
                top = 1
                runs = 0
                last_k, last_v = -1, 0
                while top > 0:
                    top -= 1
                    y, xl = qy[top], qx[top]
                    if seen[y, xl] == 1:
                        continue
                    xr = xl
                    while src[y, xl - 1] and seen[y, xl - 1] != 1:
                        xl -= 1
                    while src[y, xr + 1] and seen[y, xr + 1] != 1:
                        xr += 1
                    seen[y, xl : xr + 1] = 1
                    run_y[runs], run_x0[runs], run_x1[runs] = y, xl, xr
                    runs += 1
                    if y * (w + 2) + xr > last_k:
                        last_k, last_v = y * (w + 2) + xr, val[y, xr]
                    for ny in (y - 1, y + 1):
                        i = xl - 1
                        while i <= xr + 1:
                            if not src[ny, i] or seen[ny, i] == 1:
                                i += 1
                                continue
                            if seen[ny, i] == 0:
                                seen[ny, i] = 2
                                qy[top], qx[top] = ny, i
                                top += 1
                            i += 1
                            while i <= xr + 1 and src[ny, i] and seen[ny, i] != 1:
                                i += 1
                for r in range(runs):
                    val[run_y[r], run_x0[r] : run_x1[r] + 1] = last_v
    # (else every component is of one blob: its last source's lab is each source's own)
    # in_band: within ``band`` px (Chebyshev) of a source; col: sources in rows y +- band
    in_band = np.zeros((h, w), np.uint8)
    col = np.zeros(w, np.int32)
    for y in range(min(band, h)):
        for x in range(w):
            col[x] += src[y + 1, x + 1]
    for y in range(h):
        if y + band < h:
            for x in range(w):
                col[x] += src[y + band + 1, x + 1]
        if y - band - 1 >= 0:
            for x in range(w):
                col[x] -= src[y - band, x + 1]
        c = 0
        for x in range(min(band, w)):
            c += col[x] > 0
        for x in range(w):
            if x + band < w:
                c += col[x + band] > 0
            if x - band - 1 >= 0:
                c -= col[x - band - 1] > 0
            in_band[y, x] = c > 0
    # OpenCV's distanceTransformEx_5x5: a 2-px border of unreached pixels, forward pass
    # (neighbours above and to the left), backward pass; strict comparisons in its order
    B = 2
    wp = w + 2 * B
    dmax = np.uint32(_DT_MAX)
    hv, dg, lg = np.uint32(_DT_HV), np.uint32(_DT_DIAG), np.uint32(_DT_LONG)
    tmp = np.full((h + 2 * B) * wp, dmax, np.uint32)
    lb = np.zeros((h + 2 * B) * wp, np.int32)
    for y in range(h):
        k = (y + B) * wp + B
        for x in range(w):
            if not in_band[y, x]:
                continue
            j = k + x
            if src[y + 1, x + 1]:
                tmp[j] = 0
                lb[j] = val[y + 1, x + 1]
                continue
            t0 = dmax
            l0 = 0
            t = tmp[j - 2 * wp - 1] + lg
            if t0 > t:
                t0 = t
                l0 = lb[j - 2 * wp - 1]
            t = tmp[j - 2 * wp + 1] + lg
            if t0 > t:
                t0 = t
                l0 = lb[j - 2 * wp + 1]
            t = tmp[j - wp - 2] + lg
            if t0 > t:
                t0 = t
                l0 = lb[j - wp - 2]
            t = tmp[j - wp - 1] + dg
            if t0 > t:
                t0 = t
                l0 = lb[j - wp - 1]
            t = tmp[j - wp] + hv
            if t0 > t:
                t0 = t
                l0 = lb[j - wp]
            t = tmp[j - wp + 1] + dg
            if t0 > t:
                t0 = t
                l0 = lb[j - wp + 1]
            t = tmp[j - wp + 2] + lg
            if t0 > t:
                t0 = t
                l0 = lb[j - wp + 2]
            t = tmp[j - 1] + hv
            if t0 > t:
                t0 = t
                l0 = lb[j - 1]
            tmp[j] = t0
            lb[j] = l0
    dist = np.empty((h, w), np.float32)
    zone = np.empty((h, w), np.int32)
    scale = np.float32(1.0 / (1 << 16))
    for y in range(h - 1, -1, -1):
        k = (y + B) * wp + B
        for x in range(w - 1, -1, -1):
            j = k + x
            t0 = tmp[j]
            l0 = lb[j]
            if in_band[y, x] and t0 > hv:
                t = tmp[j + 2 * wp + 1] + lg
                if t0 > t:
                    t0 = t
                    l0 = lb[j + 2 * wp + 1]
                t = tmp[j + 2 * wp - 1] + lg
                if t0 > t:
                    t0 = t
                    l0 = lb[j + 2 * wp - 1]
                t = tmp[j + wp + 2] + lg
                if t0 > t:
                    t0 = t
                    l0 = lb[j + wp + 2]
                t = tmp[j + wp + 1] + dg
                if t0 > t:
                    t0 = t
                    l0 = lb[j + wp + 1]
                t = tmp[j + wp] + hv
                if t0 > t:
                    t0 = t
                    l0 = lb[j + wp]
                t = tmp[j + wp - 1] + dg
                if t0 > t:
                    t0 = t
                    l0 = lb[j + wp - 1]
                t = tmp[j + wp - 2] + lg
                if t0 > t:
                    t0 = t
                    l0 = lb[j + wp - 2]
                t = tmp[j + 1] + hv
                if t0 > t:
                    t0 = t
                    l0 = lb[j + 1]
                tmp[j] = t0
                lb[j] = l0
            dist[y, x] = np.float32(t0) * scale
            zone[y, x] = l0
    return dist, zone, n_src


@njit(cache=True, nogil=True)
def _ring_samples(dist, zone, height, lo, hi, s, gap, reach):
    """In raster order of the strided ring pixels (in a zone, beyond the gap, height <= the
    low threshold, NaN never): their blob, strided row and column (of the strided crop
    ``dist``, whose origin is that of ``height``, ``lo`` and ``hi``), sample ``-height`` and
    the two thresholds."""
    hs, ws = dist.shape
    m = hs * ws  # room for every strided pixel: one pass, the used part returned
    blob = np.empty(m, np.int64)
    rr = np.empty(m, np.int64)
    rc = np.empty(m, np.int64)
    sample = np.empty(m, np.float64)
    lo_r = np.empty(m, np.float32)
    hi_r = np.empty(m, np.float32)
    i = 0
    for y in range(hs):
        for x in range(ws):
            d = dist[y, x]
            if d <= reach and d > gap and height[y * s, x * s] <= lo[y * s, x * s]:
                blob[i] = zone[y, x]
                rr[i] = y
                rc[i] = x
                sample[i] = -np.float64(height[y * s, x * s])
                lo_r[i] = lo[y * s, x * s]
                hi_r[i] = hi[y * s, x * s]
                i += 1
    return blob[:i], rr[:i], rc[:i], sample[:i], lo_r[:i], hi_r[:i]


def _fit_planes(
    blob: np.ndarray, du: np.ndarray, dv: np.ndarray, y: np.ndarray, wt: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares ``y = c + a du + b dv`` per blob id (0..n-1), small slope ridge.

    Returns the (n, 3) coefficients ``(c, a, b)`` and which blobs had enough samples."""

    m = _plane_sums(blob, du, dv, y, wt, n)  # the 9 weighted sums per blob, in one pass
    cnt, su, sv, suu, suv, svv = (m[:, i] for i in range(6))
    a = np.empty((n, 3, 3))
    a[:, 0, 0], a[:, 0, 1], a[:, 0, 2] = cnt, su, sv
    a[:, 1, 0], a[:, 1, 1], a[:, 1, 2] = su, suu + _REFIT_RIDGE * cnt, suv
    a[:, 2, 0], a[:, 2, 1], a[:, 2, 2] = sv, suv, svv + _REFIT_RIDGE * cnt
    b = np.ascontiguousarray(m[:, 6:9])
    ok = cnt >= REFIT_MIN_RING_PX
    ok[0] = False
    coef = np.zeros((n, 3))
    if ok.any():
        coef[ok] = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    return coef, ok


@njit(cache=True, nogil=True)
def _eval_planes(dist, zone, reach, c0, a0, b0, lim, s, ys0, xs0, out, height):
    """Into ``out`` (the frame, float32): ``c0 + a0 x + b0 y`` of the blob of each strided
    pixel (x, y) in a zone (``dist <= reach``; ``dist`` is the strided crop whose origin is
    the strided pixel (xs0, ys0)), clipped to +-``lim``, on its s x s block (what a
    nearest-neighbour upscale of the strided image gives), also added to ``height`` there;
    pixels off zone are not written."""
    hs, ws = dist.shape
    hgt, wid = out.shape
    for y in range(hs):
        fy = np.float32(y + ys0)
        for x in range(ws):
            if not dist[y, x] <= reach:
                continue
            k = zone[y, x]
            v = c0[k] + a0[k] * np.float32(x + xs0) + b0[k] * fy
            if v < -lim:
                v = -lim
            elif v > lim:
                v = lim
            for yy in range((y + ys0) * s, min((y + ys0) * s + s, hgt)):
                for xx in range((x + xs0) * s, min((x + xs0) * s + s, wid)):
                    out[yy, xx] = v
                    height[yy, xx] += v


@njit(cache=True, nogil=True)
def _plane_sums(blob, du, dv, y, wt, n):
    """Per blob (in sample order, as ``np.bincount``): sums of ``wt``, ``wt du``, ``wt dv``,
    ``wt du du``, ``wt du dv``, ``wt dv dv``, ``wt y``, ``wt y du``, ``wt y dv``; (n, 9)."""
    m = np.zeros((n, 9))
    for i in range(blob.shape[0]):
        j = blob[i]
        w = wt[i]
        wu = w * du[i]
        wv = w * dv[i]
        wy = w * y[i]
        m[j, 0] += w
        m[j, 1] += wu
        m[j, 2] += wv
        m[j, 3] += wu * du[i]
        m[j, 4] += wu * dv[i]
        m[j, 5] += wv * dv[i]
        m[j, 6] += wy
        m[j, 7] += wy * du[i]
        m[j, 8] += wy * dv[i]
    return m


#: Largest depth difference (mm) between a bridged unmodelled pixel and the mask pixels beside it.
BRIDGE_MM: Final = 10.0


def _bridge_unmodelled(mask: np.ndarray, height: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Close 1-px cracks of ``mask`` made of pixels the belt model never saw.

    A pixel that had no depth in every belt frame (the shadow line of a rail) has no model,
    hence no height, even when an object over it is measured; an object lying across that line
    would be cut in two along it. Such pixels (valid depth, no height) that a 3x3 closing of
    the mask covers, and whose depth is within :data:`BRIDGE_MM` of every mask pixel beside
    them (the same surface, not a belt gap between two objects), are object. Pixels without
    depth are left to the hole and rim fills.
    """
    unmodelled = np.isnan(height) & (depth > 0)
    if not unmodelled.any() or not mask.any():
        return mask
    closed = cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    ys, xs = np.nonzero(closed.view(bool) & unmodelled & ~mask)
    if ys.size == 0:
        return mask
    h, w = mask.shape
    z = depth[ys, xs] * MM_PER_M
    ok = np.ones(ys.size, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            ny, nx = np.clip(ys + dy, 0, h - 1), np.clip(xs + dx, 0, w - 1)
            beside = mask[ny, nx]
            ok &= ~beside | (np.abs(depth[ny, nx] * MM_PER_M - z) <= BRIDGE_MM)
    out = mask.copy()
    out[ys[ok], xs[ok]] = True
    return out


def _fill_holes(
    mask: np.ndarray,
    height: np.ndarray,
    max_hole_px: int,
    box: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """Fill holes of ``mask`` (4-connected parts of its complement that do not reach the image
    border) of at most ``max_hole_px`` pixels, at least half of which have no height (NaN).
    ``box``: a box ``(y0, y1, x0, x1)`` that holds the mask, if known (else its bounding box
    is found; None when the mask is empty)."""
    if max_hole_px <= 0:
        return mask
    if box is None:
        box = padded_box(mask, 0)
        if box is None:
            return mask
    r0, r1, c0, c1 = box
    # Within a box round the mask padded by one pixel of background, whatever the flood from
    # the corner does not reach is enclosed by the mask (the same holes in any such box).
    outside = np.zeros((r1 - r0 + 2, c1 - c0 + 2), np.uint8)
    outside[1:-1, 1:-1] = mask[r0:r1, c0:c1]
    flood = np.zeros((outside.shape[0] + 2, outside.shape[1] + 2), np.uint8)
    cv2.floodFill(outside, flood, (0, 0), 1, flags=4)
    hgt = height[r0:r1, c0:c1]
    holes, any_depthless = _holes(outside, hgt)
    if not any_depthless:
        return mask
    n, lab = cv2.connectedComponents(holes, connectivity=4, ltype=cv2.CV_32S)
    area, n_depthless = _hole_counts(lab, hgt, n)
    fill = (area <= max_hole_px) & (2 * n_depthless >= area)
    fill[0] = False
    if not fill.any():
        return mask
    out = mask.copy()
    _fill_where(out[r0:r1, c0:c1], lab, fill)
    return out


@njit(cache=True, nogil=True)
def _holes(outside, height):
    """uint8 1 where the flood left ``outside`` (1-px frame excluded) at 0, and whether one of
    those pixels has no height."""
    h, w = height.shape
    holes = np.zeros((h, w), np.uint8)
    depthless = False
    for y in range(h):
        for x in range(w):
            if outside[y + 1, x + 1] == 0:
                holes[y, x] = 1
                if not np.isfinite(height[y, x]):
                    depthless = True
    return holes, depthless


@njit(cache=True, nogil=True)
def _hole_counts(lab, height, n):
    """Pixels of each label 1..n-1 and how many of them have no height (NaN) (int64, int64;
    entry 0 stays 0)."""
    area = np.zeros(n, np.int64)
    dl = np.zeros(n, np.int64)
    h, w = lab.shape
    for y in range(h):
        for x in range(w):
            v = lab[y, x]
            if v != 0:  # label 0 (not a hole) is most of the box; its counts are unused
                area[v] += 1
                dl[v] += not np.isfinite(height[y, x])
    return area, dl


@njit(cache=True, nogil=True)
def _fill_where(out, lab, fill):
    """``out |= fill[lab]`` in place (``out`` may be a view)."""
    h, w = lab.shape
    for y in range(h):
        for x in range(w):
            if fill[lab[y, x]]:
                out[y, x] = True


def _label(
    mask: np.ndarray,
    min_area_px: int,
    height: np.ndarray | None = None,
    raised_area_px: int = 0,
    raised_mm: float = 0.0,
) -> tuple[np.ndarray, int, tuple[int, int, int, int] | None]:
    """8-connected components of at least ``min_area_px`` pixels, numbered 1..N (int32), N,
    and their bounding box ``(y0, y1, x0, x1)`` (None if N is 0).

    With ``height`` and ``0 < raised_area_px < min_area_px``, a smaller component of at least
    ``raised_area_px`` pixels is kept too when the median of its known heights reaches
    ``raised_mm``."""
    n, lab = cv2.connectedComponents(mask.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    area, boxes = _areas(lab, n)  # (cv2's WithStats costs 5x: centroids in double)
    keep = area >= min_area_px
    if height is not None and 0 < raised_area_px < min_area_px:
        small = (area >= raised_area_px) & ~keep
        small[0] = False
        if small.any():
            keep |= _raised(lab, height, small, area, np.float32(raised_mm))
    keep[0] = False
    n_keep = int(keep.sum())
    tight = None
    if n_keep > 0:
        b = boxes[keep]
        tight = int(b[:, 0].min()), int(b[:, 1].max()), int(b[:, 2].min()), int(b[:, 3].max())
    if n_keep == n - 1:  # cv2 numbers components 1..n-1 in raster order already
        return lab, n_keep, tight
    lut = np.zeros(n, np.int32)
    lut[keep] = np.arange(1, n_keep + 1, dtype=np.int32)
    apply_lut(lab, lut)
    return lab, n_keep, tight


@njit(cache=True, nogil=True)
def _areas(lab, n):
    """Pixels of each label 1..n-1 (int64; entry 0, the background, stays 0) and its
    bounding box ``(y0, y1, x0, x1)`` ((n, 4) int64; ``(h, 0, w, 0)`` for entry 0)."""
    area = np.zeros(n, np.int64)
    h, w = lab.shape
    box = np.empty((n, 4), np.int64)
    box[:, 0], box[:, 1], box[:, 2], box[:, 3] = h, 0, w, 0
    for y in range(h):
        for x in range(w):
            v = lab[y, x]
            if v != 0:
                area[v] += 1
                box[v, 0] = min(box[v, 0], y)
                box[v, 1] = max(box[v, 1], y + 1)
                box[v, 2] = min(box[v, 2], x)
                box[v, 3] = max(box[v, 3], x + 1)
    return area, box


@njit(cache=True, nogil=True)
def _raised(lab, height, small, area, raised_mm):
    """For the components flagged in ``small``: whether the median of their finite heights
    reaches ``raised_mm`` (False without any)."""
    n = small.shape[0]
    start = np.zeros(n + 1, np.int64)
    for j in range(n):
        start[j + 1] = start[j] + (area[j] if small[j] else 0)
    vals = np.empty(start[n], np.float32)
    fill = start[:n].copy()
    h, w = lab.shape
    for y in range(h):
        for x in range(w):
            v = lab[y, x]
            if v != 0 and small[v]:
                z = height[y, x]
                if z == z:  # NaN: unknown height
                    vals[fill[v]] = z
                    fill[v] += 1
    out = np.zeros(n, np.bool_)
    for j in range(n):
        if small[j] and fill[j] > start[j]:
            out[j] = np.median(vals[start[j] : fill[j]]) >= raised_mm
    return out
