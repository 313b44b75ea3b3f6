"""Pixel relabeling of ambiguous regions (paper §3.4, Eq. 7-8; DESIGN §5.2) and refinement.

For every connected ambiguous region (in the superpixel graph), the *adjacent superpixel
sets* are the body superpixels adjacent to it, grouped by body label. A pixel's distance to a
superpixel ``i`` is Eq. 7,

    d_i = (w_lab * d_lab / s_lab + w_depth * d_depth / s_depth + w_xy * d_xy / s_xy)
          / (w_lab + w_depth + w_xy),

with Euclidean distances to the superpixel's mean LAB colour, mean depth and mean position.
The scales ``s`` make the weights 4/3/3 meaningful: ``normalisation = "fixed"`` uses SLIC-style
constants (``lab_scale`` LAB units, ``depth_scale_mm``, and the superpixel grid step ``S`` for
xy); ``"region"`` divides each term by its spread over the region's pixels instead. Eq. 8 takes
the minimum over a set's superpixels, and the pixel takes the label of the nearest set --
which is the body of the single nearest candidate superpixel. Beyond the paper, pieces of
the ambiguous set that no body fits (fenced by inner edges, or unlike the body they were given
in depth or colour) become objects of their own (``new_body_*``, docs/algorithm.md).

:func:`refine` then gives every isolated fragment (a connected piece of a label that is not
its largest piece, or smaller than ``min_fragment_px``) the label most common on its boundary,
and makes labels consecutive.
"""

from __future__ import annotations

from typing import Final

import cv2
import numpy as np
from numba import njit

from wastseg.ambiguous import Ambiguity, components
from wastseg.labels import consecutive, flood_pieces, largest_pieces
from wastseg.necks import split_necks
from wastseg.occlusion import join_hidden, join_occluded
from wastseg.params import RefineParams, RelabelParams
from wastseg.pieces import split_edge_pieces
from wastseg.superpixels import Superpixels
from wastseg.surfaces import merge_surfaces
from wastseg.walls import merge_walls

#: 4-neighbourhood structuring element.
CROSS = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)
#: Spreads below these floors are treated as the floor (region normalisation).
MIN_SPREAD = {"lab": 1.0, "depth_mm": 1.0, "xy": 1.0}
#: Eq. 8's search: a region's candidates are kept in horizontal bands this many of their
#: largest grid steps high (a pixel's nearest lies within a few steps: 2.5x fewer
#: candidates tried than with one band; the time is flat from 3 to 6).
NEAREST_BAND_STEPS = 4


def relabel(
    sp: Superpixels, amb: Ambiguity, p: RelabelParams, inner_edges: np.ndarray | None = None
) -> np.ndarray:
    """Labels for every foreground pixel: bodies keep theirs, ambiguous pixels take the
    nearest adjacent body's (Eq. 7-8).

    Parameters
    ----------
    sp : Superpixels
    amb : Ambiguity
        From :func:`wastseg.ambiguous.ambiguous_regions` on the same superpixels.
    p : RelabelParams
    inner_edges : (H, W) bool ndarray, optional
        E_p. With ``p.new_body_px > 0`` (beyond the paper), a 4-connected piece of the
        ambiguous set cut by the (1 px dilated) inner edges that holds at least that many
        pixels and touches no body becomes an object of its own instead of being shared out:
        an object the ambiguous regions swallowed whole (a stone wedged between two bricks)
        is kept. With ``p.new_body_step_mm > 0`` too, a compact piece of at least
        ``new_body_px`` ambiguous pixels whose depth is that far from the superpixel each was
        given to becomes an object of its own (a stone under a plank, seen beside it); with
        ``p.new_body_lab > 0``, so do the pixels whose colour is that far from it and more
        than ``p.new_body_lab_spread`` times its body's own colour spread (a stone wedged
        beside a brick of its height), pooled with the depth-off ones.

    Returns
    -------
    (H, W) int32 ndarray
        Body labels 1..B on the whole foreground (B + 1.. for new pieces), 0 on the background.

    Raises
    ------
    ValueError
        If ``amb`` was computed on other superpixels, all three weights are 0, or
        ``inner_edges`` has another shape.
    """
    if amb.sp_body.shape[0] != sp.n or amb.bodies.shape != sp.labels.shape:
        raise ValueError(
            f"`amb` describes {amb.sp_body.shape[0]} superpixels of an image of shape "
            f"{amb.bodies.shape}, `sp` has {sp.n} of shape {sp.labels.shape}"
        )
    if p.w_lab + p.w_depth + p.w_xy <= 0:
        raise ValueError("relabel weights w_lab, w_depth and w_xy are all 0")
    if inner_edges is not None and np.shape(inner_edges) != sp.labels.shape:
        raise ValueError(
            f"`inner_edges` (shape {np.shape(inner_edges)}) must have the shape of the "
            f"superpixel labels (shape {sp.labels.shape})"
        )
    labels = amb.bodies.copy()
    if not amb.sp_ambiguous.any():
        return labels
    indptr = sp.adjacency.indptr.astype(np.int64)
    indices = sp.adjacency.indices.astype(np.int64)
    comp, k = components(indptr, indices, amb.sp_ambiguous)
    cand_ptr, cand = _candidates(indptr, indices, comp, k, amb.sp_body, sp.local)
    y0, y1, x0, x1 = sp.box
    crop = (slice(y0, y1), slice(x0, x1))
    spl = sp.labels[crop]
    amb_crop = amb.ambiguous[crop]
    ys, xs, pix_comp, lab, dep, xy = _gather(
        amb_crop,
        np.count_nonzero(amb_crop),
        spl,
        comp,
        sp.pixel_lab,
        sp.pixel_depth_mm,
        np.int64(y0),
        np.int64(x0),
    )
    if p.normalisation == "region":
        s_lab, s_dep, s_xy = _region_spreads(pix_comp, k, lab, dep, xy)
    else:
        s_lab = np.full(k, p.lab_scale, np.float32)
        s_dep = np.full(k, p.depth_scale_mm, np.float32)
        s_xy = np.zeros(k, np.float32)  # 0: use each candidate's grid step
    nearest = _nearest(
        pix_comp,
        lab,
        dep,
        xy,
        cand_ptr,
        cand,
        sp.lab,
        sp.depth_mm,
        sp.xy,
        sp.step_px,
        s_lab,
        s_dep,
        s_xy,
        np.float32(p.w_lab),
        np.float32(p.w_depth),
        np.float32(p.w_xy),
    )
    out = labels[crop]
    out[ys, xs] = amb.sp_body[nearest]
    if inner_edges is not None and p.new_body_px > 0:
        edges = np.asarray(inner_edges, bool)[crop]
        _new_bodies(out, amb.ambiguous[crop], edges, amb.bodies[crop], amb.n_bodies, p)
    if p.new_body_px > 0 and (p.new_body_step_mm > 0 or p.new_body_lab > 0):
        off = np.zeros(ys.shape[0], np.bool_)
        if p.new_body_step_mm > 0:
            off |= _plane_residual(sp, crop, nearest, ys, xs, dep) > p.new_body_step_mm
        if p.new_body_lab > 0:
            off |= _colour_off(sp, amb, crop, nearest, lab, p)
        _off_bodies(out, ys[off], xs[off], p.new_body_px)
    return labels


def _colour_off(
    sp: Superpixels,
    amb: Ambiguity,
    crop: tuple[slice, slice],
    nearest: np.ndarray,
    lab: np.ndarray,
    p: RelabelParams,
) -> np.ndarray:
    """Which ambiguous pixels (LAB ``lab``, given to superpixel rows ``nearest``) are unlike
    the body they were given in colour: their LAB distance to the superpixel's mean exceeds
    both ``p.new_body_lab`` and ``p.new_body_lab_spread`` times the body's colour spread
    (:func:`_body_spreads`). Dust leaves a stone, a brick or a plank one muted colour, so a
    pixel far from its body's is another object's; a printed or grained surface spreads its
    own colours, and the second bound keeps its patterns in it."""
    dist = _lab_distances(lab, sp.lab, nearest)
    off = dist > p.new_body_lab
    if p.new_body_lab_spread <= 0 or not off.any():
        return off
    body = amb.sp_body[nearest]
    need = np.zeros(amb.n_bodies + 1, np.bool_)  # only the bodies of pixels past the first bound
    need[body[off]] = True
    spread = _body_spreads(amb.bodies[crop], sp.pixel_lab, need)
    return off & (dist > p.new_body_lab_spread * spread[body])


#: The colour test samples a body's colours on every this-many-th row and column (a spread
#: is a statistic of thousands of pixels; the full scan cost 0.2 ms a frame).
SPREAD_STRIDE: Final = 2


@njit(cache=True, nogil=True)
def _body_spreads(bodies, pixel_lab, need):
    """Per body label (row 0 unused; float64): the RMS LAB distance of its pixels from their
    mean, ``sqrt`` of the three channels' variances summed, over the pixels on every
    :data:`SPREAD_STRIDE`-th row and column, for the labels ``need`` marks (a bool per label,
    row 0 included); 0 for the others and for a body with no such pixel."""
    n_bodies = need.shape[0] - 1
    m = np.zeros((n_bodies + 1, 7))
    h, w = bodies.shape
    for y in range(0, h, SPREAD_STRIDE):
        for x in range(0, w, SPREAD_STRIDE):
            b = bodies[y, x]
            if b == 0 or not need[b]:
                continue
            m[b, 0] += 1.0
            for c in range(3):
                v = np.float64(pixel_lab[y, x, c])
                m[b, 1 + c] += v
                m[b, 4 + c] += v * v
    out = np.zeros(n_bodies + 1)
    for b in range(1, n_bodies + 1):
        n = m[b, 0]
        if n == 0:
            continue
        var = 0.0
        for c in range(3):
            mean = m[b, 1 + c] / n
            var += m[b, 4 + c] / n - mean * mean
        out[b] = np.sqrt(max(var, 0.0))
    return out


@njit(cache=True, nogil=True)
def _lab_distances(lab, sp_lab, rows):
    """Euclidean distance (float64) of each pixel's ``lab`` to the mean of superpixel row
    ``rows[i]``."""
    out = np.empty(lab.shape[0], np.float64)
    for i in range(lab.shape[0]):
        k = rows[i]
        d = 0.0
        for c in range(3):
            t = np.float64(lab[i, c]) - np.float64(sp_lab[k, c])
            d += t * t
        out[i] = np.sqrt(d)
    return out


def _plane_residual(
    sp: Superpixels,
    crop: tuple[slice, slice],
    nearest: np.ndarray,
    ys: np.ndarray,
    xs: np.ndarray,
    dep: np.ndarray,
) -> np.ndarray:
    """Depth of each ambiguous pixel minus the plane of the superpixel it was given to (mm).

    The plane is the least-squares fit of depth on image position over the superpixel's pixels
    (the smoothed, hole-filled depth), centred on its mean: a superpixel on a tilted face
    predicts the face's depth a few pixels away, where its mean depth alone can be 20 mm off
    (a box seen obliquely). The prediction is clipped to the depths the superpixel holds: a
    superpixel on the smeared step beside a stone would otherwise extrapolate its ramp into
    the stone. A superpixel too thin to fix a plane keeps its mean.
    """
    used = np.zeros(sp.n + 1, np.bool_)  # by superpixel id; id 0 (background) stays False
    used[nearest + 1] = True
    m = _plane_moments(sp.labels[crop], sp.pixel_depth_mm, used)
    count = np.maximum(m[0], 1.0)
    cx, cy, cz = m[1] / count, m[2] / count, m[3] / count
    sxx = m[4] - m[1] * cx
    syy = m[5] - m[2] * cy
    sxy = m[6] - m[1] * cy
    sxz = m[7] - m[1] * cz
    syz = m[8] - m[2] * cz
    z_min, z_max = m[9], m[10]
    det = sxx * syy - sxy * sxy
    ok = det > 1e-6 * np.maximum(sxx * syy, 1e-12)
    safe = np.where(ok, det, 1.0)
    gx = np.where(ok, (syy * sxz - sxy * syz) / safe, 0.0)
    gy = np.where(ok, (sxx * syz - sxy * sxz) / safe, 0.0)
    return _residuals(nearest + 1, ys, xs, dep, cx, cy, cz, gx, gy, z_min, z_max)


@njit(cache=True, nogil=True)
def _residuals(k, ys, xs, dep, cx, cy, cz, gx, gy, z_min, z_max):
    """|dep - the clipped plane of superpixel row k| for every pixel."""
    out = np.empty(k.shape[0], np.float64)
    for t in range(k.shape[0]):
        i = k[t]
        pred = cz[i] + gx[i] * (xs[t] - cx[i]) + gy[i] * (ys[t] - cy[i])
        pred = min(max(pred, z_min[i]), z_max[i])
        out[t] = abs(dep[t] - pred)
    return out


@njit(cache=True, nogil=True)
def _plane_moments(spl, depth, used):
    """Per superpixel id (row 0 unused) over the pixels of the ``used`` ones: count, sums of
    x, y, z, xx, yy, xy, xz, yz, and the least and largest z (one pass, float64)."""
    m = np.zeros((11, used.shape[0]), np.float64)
    m[9, :] = np.inf
    m[10, :] = -np.inf
    h, w = spl.shape
    for y in range(h):
        for x in range(w):
            k = spl[y, x]
            if k == 0 or not used[k]:
                continue
            z = np.float64(depth[y, x])
            m[0, k] += 1.0
            m[1, k] += x
            m[2, k] += y
            m[3, k] += z
            m[4, k] += x * x
            m[5, k] += y * y
            m[6, k] += x * y
            m[7, k] += x * z
            m[8, k] += y * z
            if z < m[9, k]:
                m[9, k] = z
            if z > m[10, k]:
                m[10, k] = z
    return m


#: A depth- or colour-off piece thinner than this (area / outline pixels; a band of width w
#: gives ~w / 2) is the smeared step along an object's rim, not an object.
MIN_PIECE_THICKNESS = 2.5


def _off_bodies(out: np.ndarray, ys: np.ndarray, xs: np.ndarray, min_px: int) -> None:
    """Compact pieces of ambiguous pixels unlike the body they were given become objects of
    their own (in place).

    ``ys, xs`` are the ambiguous pixels whose depth differs by more than ``new_body_step_mm``
    from the superpixel they were given to (:func:`_plane_residual`), or whose colour does
    (:func:`_colour_off`). The mask of them is opened (3 x 3 cross, pixel noise), split into
    4-connected pieces, and a piece of at least
    ``min_px`` pixels that is not a thin band (:data:`MIN_PIECE_THICKNESS`) gets a new label
    above every label in ``out``, in raster order of the pieces.
    """
    if ys.size < min_px:
        return
    y0, x0 = int(ys.min()), int(xs.min())  # work on the pixels' box only
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    mask = np.zeros((int(ys.max()) - y0 + 1, int(xs.max()) - x0 + 1), np.uint8)
    mask[ys - y0, xs - x0] = 1
    mask = cv2.morphologyEx(
        mask, cv2.MORPH_OPEN, cross, borderType=cv2.BORDER_CONSTANT, borderValue=0
    )
    n, pieces, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=4)
    new = np.zeros(n, np.int32)
    top = int(out.max())
    nxt = top + 1
    for j in range(1, n):
        area = int(stats[j, cv2.CC_STAT_AREA])
        if area < min_px:
            continue
        x, y, w, h = (int(v) for v in stats[j, :4])
        piece = (pieces[max(y - 1, 0) : y + h + 1, max(x - 1, 0) : x + w + 1] == j).view(np.uint8)
        outline = area - int(np.count_nonzero(cv2.erode(piece, cross, borderValue=0)))
        if area / max(outline, 1) < MIN_PIECE_THICKNESS:
            continue
        new[j] = nxt
        nxt += 1
    if nxt > top + 1:
        lab = new[pieces]
        box = out[y0 : y0 + mask.shape[0], x0 : x0 + mask.shape[1]]
        np.copyto(box, lab, where=lab > 0)


def _new_bodies(
    out: np.ndarray,
    ambiguous: np.ndarray,
    edges: np.ndarray,
    bodies: np.ndarray,
    n_bodies: int,
    p: RelabelParams,
) -> None:
    """Large edge-bounded pieces of the ambiguous set become objects of their own (in place).

    A piece is a 4-connected component of the ambiguous pixels away from the (3x3 dilated)
    edges; it becomes object ``n_bodies + 1 + j`` (j: its rank among the new ones in raster
    order of first pixels) when it holds ``p.new_body_px`` pixels and no pixel of it is a
    body pixel or 4-adjacent to one (a piece that touches a body is that body's margin).
    ``bodies`` holds the body labels (0 elsewhere).
    """
    if np.count_nonzero(ambiguous) < p.new_body_px:  # pieces are cut from the ambiguous set
        return
    edge = cv2.dilate(edges.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)  # 0/1
    _new_body_kernel(
        out, np.ascontiguousarray(ambiguous), edge, np.ascontiguousarray(bodies),
        np.int64(n_bodies), np.int64(p.new_body_px),
    )  # fmt: skip


@njit(cache=True, nogil=True)
def _new_body_kernel(out, ambiguous, edge, bodies, n_bodies, min_px):
    """Flood the pieces of ``ambiguous & ~edge`` (4-connected, raster order), note their size
    and whether they touch a body, and label the large free ones in ``out``."""
    h, w = ambiguous.shape
    piece, sizes, _, _ = flood_pieces(ambiguous, edge, True)
    n = sizes.shape[0] - 1
    touch = np.zeros(n + 1, np.bool_)  # a piece pixel on a body or 4-adjacent to one
    for y in range(h):
        for x in range(w):
            i = piece[y, x]
            if i == 0 or touch[i]:
                continue
            if (
                bodies[y, x] > 0
                or (y > 0 and bodies[y - 1, x] > 0)
                or (y + 1 < h and bodies[y + 1, x] > 0)
                or (x > 0 and bodies[y, x - 1] > 0)
                or (x + 1 < w and bodies[y, x + 1] > 0)
            ):
                touch[i] = True
    if n == 0:
        return
    new = np.zeros(n + 1, np.int32)
    k = 0
    for i in range(1, n + 1):
        if sizes[i] >= min_px and not touch[i]:
            k += 1
            new[i] = n_bodies + k
    if k == 0:
        return
    for y in range(h):
        for x in range(w):
            i = piece[y, x]
            if i != 0 and new[i] != 0:
                out[y, x] = new[i]


def refine(
    labels: np.ndarray,
    p: RefineParams,
    neck_support: np.ndarray | None = None,
    depth_mm: np.ndarray | None = None,
    edges: np.ndarray | None = None,
    focal_px: float | None = None,
    camera: tuple[float, float, float, float] | None = None,
    height_mm: np.ndarray | None = None,
) -> np.ndarray:
    """Give isolated fragments their neighbours' label; split necks and edge pieces; join
    segments of one surface and side faces to their tops; make labels consecutive.

    A fragment is a 4-connected piece of one label that is not the label's largest piece, or
    is smaller than ``min_fragment_px``; it takes the label most common on its outer boundary
    (4-neighbours with another nonzero label). With ``keep_piece_px > 0``, a piece that is not
    its label's largest but holds at least that many (and ``min_fragment_px``) pixels is no
    fragment: it gets a label of its own (pixels relabeled to a body they do not touch). A
    fragment without labelled neighbours keeps its label. Two passes settle fragments that
    only touch other fragments. Then, with ``p.split_necks`` and a ``neck_support``, segments
    are cut where their outline pinches (:func:`wastseg.necks.split_necks`). Then, with
    ``p.edge_piece_max_px > 0``, ``edges`` and ``depth_mm``, small pieces that depth edges cut
    off a segment's rim or at another height get labels of their own
    (:func:`wastseg.pieces.split_edge_pieces`). Then, with ``p.merge_surfaces``, ``edges``,
    ``depth_mm`` and ``focal_px``, touching segments of one surface are joined
    (:func:`wastseg.surfaces.merge_surfaces`): a piece cut off one segment joins the
    neighbour it continues. Last, with ``p.wall_max_offset_mm > 0``, ``depth_mm`` and
    ``camera``, a segment that is the side face below its neighbour's edge joins it
    (:func:`wastseg.walls.merge_walls`), and, with ``p.hidden_max_gap_ratio > 0``,
    ``depth_mm`` and ``focal_px``, the two apart pieces of an object whose middle others hide join
    (:func:`wastseg.occlusion.join_hidden`).

    Parameters
    ----------
    labels : (H, W) integer ndarray
        0 = background.
    p : RefineParams
    neck_support : (H, W) bool ndarray, optional
        Where a neck cut may run (:func:`wastseg.necks.neck_support`); None: no neck cuts.
    depth_mm : (H, W) float ndarray, optional
        Depth in mm (0 = unknown); with ``p.join_occluded``, the two parts of an object that
        another lies across get one label (:func:`wastseg.occlusion.join_occluded`).
    edges : (H, W) bool ndarray, optional
        The depth edge map E_m, for one-surface joins and edge pieces; None: neither.
    focal_px : float, optional
        Focal length in pixels, for one-surface joins; None: no joins.
    camera : (fx, fy, cx, cy), optional
        Pinhole intrinsics in ``labels``' pixel coordinates, for side faces; None: none.
    height_mm : (H, W) float ndarray, optional
        Height above the belt in mm (NaN = unknown), for sides that lean
        (``p.wall_lean``); None: the fixed offset only.

    Returns
    -------
    (H, W) int32 ndarray
        Labels 1..N in order of first appearance in raster order, 0 = background.

    Raises
    ------
    ValueError
        If ``labels`` is not a 2-D integer image.
    """
    labels = np.asarray(labels)
    if labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"`labels` must be a 2-D integer image, got {labels.shape} {labels.dtype}")
    out = labels.astype(np.int32, copy=True)
    fg = out > 0
    if not fg.any():
        return out
    rows, cols = np.flatnonzero(fg.any(axis=1)), np.flatnonzero(fg.any(axis=0))
    crop = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    work = np.ascontiguousarray(out[crop])
    for _ in range(2):
        if not _refine_pass(work, p.min_fragment_px, p.keep_piece_px):
            break
    if p.split_necks and neck_support is not None:
        work = split_necks(work, np.asarray(neck_support, bool)[crop], p)
    if p.join_occluded and depth_mm is not None:
        work = join_occluded(work, np.asarray(depth_mm)[crop], p)
    out[crop] = work
    if p.edge_piece_max_px > 0 and edges is not None and depth_mm is not None:
        # on the whole image, not the labels' box: the rim test's ring reaches 2 px beyond
        out = split_edge_pieces(out, edges, depth_mm, p)
    if p.merge_surfaces and edges is not None and depth_mm is not None and focal_px:
        out = merge_surfaces(out, edges, depth_mm, focal_px, p)
    if p.wall_max_offset_mm > 0 and depth_mm is not None and camera is not None:
        out = merge_walls(out, depth_mm, camera, p, height_mm)
    if p.hidden_max_gap_ratio > 0 and depth_mm is not None and focal_px:
        out = join_hidden(out, depth_mm, focal_px, p)
    return consecutive(out)


# -- internals ------------------------------------------------------------------------------


def _candidates(
    indptr: np.ndarray,
    indices: np.ndarray,
    comp: np.ndarray,
    k: int,
    sp_body: np.ndarray,
    sp_local: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """CSR (ptr, superpixel indices) of the body superpixels adjacent to each region."""
    pc, pd = _pairs(indptr, indices, comp, sp_body)
    counts = np.bincount(pc, minlength=k)
    missing = np.flatnonzero(counts == 0)
    if missing.size:  # a region touching no body: every body superpixel of its local mask
        extra_c, extra_d = [], []
        for c in missing:
            local = sp_local[np.flatnonzero(comp == c)[0]]
            cand = np.flatnonzero((sp_local == local) & (sp_body > 0))
            extra_c.append(np.full(cand.size, c))
            extra_d.append(cand)
        pc = np.concatenate([pc, *extra_c])
        pd = np.concatenate([pd, *extra_d])
        order = np.argsort(pc, kind="stable")
        pc, pd = pc[order], pd[order]
        counts = np.bincount(pc, minlength=k)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return ptr, pd.astype(np.int64)


@njit(cache=True, nogil=True)
def _pairs(indptr, indices, comp, sp_body):
    """The distinct (region, adjacent body superpixel) pairs, sorted by region then superpixel:
    ``np.unique`` of the codes ``region * (n + 1) + superpixel`` over the CSR's edges, split."""
    n = comp.shape[0]
    codes = np.empty(indices.shape[0], np.int64)
    m = 0
    for v in range(n):
        c = comp[v]
        if c < 0:
            continue
        for e in range(indptr[v], indptr[v + 1]):
            u = indices[e]
            if sp_body[u] > 0:
                codes[m] = c * (n + 1) + u
                m += 1
    codes = np.sort(codes[:m])
    pc = np.empty(m, np.int64)
    pd = np.empty(m, np.int64)
    j = 0
    for t in range(m):
        if t == 0 or codes[t] != codes[t - 1]:
            pc[j] = codes[t] // (n + 1)
            pd[j] = codes[t] % (n + 1)
            j += 1
    return pc[:j], pd[:j]


@njit(cache=True, nogil=True)
def _gather(amb, m, spl, comp, pixel_lab, pixel_depth, y0, x0):
    """The ``m`` pixels of ``amb`` in raster order (``np.nonzero``): rows, columns, the region
    of their superpixel, their LAB and depth, and their frame position (x, y) as float32."""
    ys = np.empty(m, np.int64)
    xs = np.empty(m, np.int64)
    pix_comp = np.empty(m, np.int64)
    lab = np.empty((m, 3), np.float32)
    dep = np.empty(m, np.float32)
    xy = np.empty((m, 2), np.float32)
    h, w = amb.shape
    t = 0
    for y in range(h):
        for x in range(w):
            if not amb[y, x]:
                continue
            ys[t] = y
            xs[t] = x
            pix_comp[t] = comp[spl[y, x] - 1]
            lab[t, 0] = pixel_lab[y, x, 0]
            lab[t, 1] = pixel_lab[y, x, 1]
            lab[t, 2] = pixel_lab[y, x, 2]
            dep[t] = pixel_depth[y, x]
            xy[t, 0] = np.float32(x + x0)
            xy[t, 1] = np.float32(y + y0)
            t += 1
    return ys, xs, pix_comp, lab, dep, xy


def _region_spreads(
    pix_comp: np.ndarray, k: int, lab: np.ndarray, dep: np.ndarray, xy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per region: RMS distance of its pixels to their mean in LAB, depth and xy."""
    n = np.maximum(np.bincount(pix_comp, minlength=k), 1)

    def spread(v: np.ndarray) -> np.ndarray:
        v = v.reshape(len(v), -1).astype(np.float64)
        mean = np.stack([np.bincount(pix_comp, v[:, j], k) for j in range(v.shape[1])], 1)
        mean /= n[:, None]
        sq = ((v - mean[pix_comp]) ** 2).sum(axis=1)
        return np.sqrt(np.bincount(pix_comp, sq, k) / n)

    return (
        np.maximum(spread(lab), MIN_SPREAD["lab"]).astype(np.float32),
        np.maximum(spread(dep), MIN_SPREAD["depth_mm"]).astype(np.float32),
        np.maximum(spread(xy), MIN_SPREAD["xy"]).astype(np.float32),
    )


@njit(cache=True, nogil=True, inline="always")
def _eq7(f, e, l0, l1, l2, z, px, py, sl, sd, w_lab, w_dep, w_xy, wsum):
    """Eq. 7: the weighted distance of a pixel (LAB ``l0..l2``, depth ``z``, position
    ``px, py``) to the sorted candidate ``e`` of :func:`_nearest`'s table ``f``."""
    a0 = l0 - f[e, 0]
    a1 = l1 - f[e, 1]
    a2 = l2 - f[e, 2]
    d_lab = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2) / sl
    d_dep = abs(z - f[e, 3]) / sd
    b0 = px - f[e, 4]
    b1 = py - f[e, 5]
    d_xy = np.sqrt(b0 * b0 + b1 * b1) / f[e, 6]
    return (w_lab * d_lab + w_dep * d_dep + w_xy * d_xy) / wsum


@njit(cache=True, nogil=True)
def _nearest(
    pix_comp, lab, dep, xy, cand_ptr, cand, sp_lab, sp_dep, sp_xy, sp_step,
    s_lab, s_dep, s_xy, w_lab, w_dep, w_xy,
):  # fmt: skip
    """Index of the nearest candidate superpixel (Eq. 7-8) of every ambiguous pixel.

    Exact, without trying every candidate: a region's candidates lie in horizontal bands of
    :data:`NEAREST_BAND_STEPS` grid steps, sorted by x within each; a pixel searches its own
    band and then the bands above and below, each outward from the pixel's x, starting from
    the previous pixel's answer. The image term alone, ``w_xy |p - c| / (S_max wsum)``, with
    ``|p - c|`` at least the x gap and the band's vertical gap, bounds the distance of every
    candidate farther along x or in a farther band, so a search stops once it exceeds the best
    distance. Ties go to the lower superpixel index, as in a scan of all candidates in index
    order. The candidates' features (and xy scales) are copied once into arrays in that
    sorted order: a search reads them consecutively instead of gathering from four
    superpixel tables.
    """
    m = pix_comp.shape[0]
    k = cand_ptr.shape[0] - 1
    wsum = w_lab + w_dep + w_xy
    ne = cand.shape[0]
    order = np.empty(ne, np.int64)
    cx = np.empty(ne, np.float32)
    f = np.empty((ne, 7), np.float32)  # per sorted candidate: L, a, b, depth, x, y, xy scale
    # per region: its largest xy scale (a lower bound's divisor), its candidates' least y,
    # the bands' height and count; band j of region c holds the sorted candidates
    # bstart[bptr[c] + j] .. bstart[bptr[c] + j + 1], by x (a float64 key: band, then x)
    s_max = np.zeros(k, np.float32)
    y_min = np.zeros(k, np.float32)
    band_h = np.ones(k, np.float32)
    nb = np.zeros(k, np.int64)
    bptr = np.zeros(k + 1, np.int64)
    for c in range(k):
        a, b = cand_ptr[c], cand_ptr[c + 1]
        lo_y = np.inf
        hi_y = -np.inf
        for e in range(a, b):
            sc = s_xy[c] if s_xy[c] > 0 else sp_step[cand[e]]
            if sc > s_max[c]:
                s_max[c] = sc
            yv = sp_xy[cand[e], 1]
            lo_y = min(lo_y, yv)
            hi_y = max(hi_y, yv)
        if b > a:
            y_min[c] = lo_y
            band_h[c] = max(np.float32(NEAREST_BAND_STEPS) * s_max[c], np.float32(1.0))
            nb[c] = int((hi_y - lo_y) / band_h[c]) + 1
        bptr[c + 1] = bptr[c] + nb[c] + 1
    bstart = np.empty(bptr[k], np.int64)
    for c in range(k):
        a, b = cand_ptr[c], cand_ptr[c + 1]
        n = b - a
        key = np.empty(n, np.float64)
        band = np.empty(n, np.int64)
        for e in range(a, b):
            i = cand[e]
            bj = int((sp_xy[i, 1] - y_min[c]) / band_h[c])
            if bj >= nb[c]:
                bj = nb[c] - 1
            band[e - a] = bj
            key[e - a] = bj * 1e7 + sp_xy[i, 0]
        o = np.argsort(key, kind="mergesort")
        cnt = np.zeros(nb[c] + 1, np.int64)
        for e in range(n):
            cnt[band[e] + 1] += 1
        for j in range(nb[c]):
            cnt[j + 1] += cnt[j]
        for j in range(nb[c] + 1):
            bstart[bptr[c] + j] = a + cnt[j]
        for e in range(n):
            i = cand[a + o[e]]
            order[a + e] = i
            cx[a + e] = sp_xy[i, 0]
            f[a + e, 0] = sp_lab[i, 0]
            f[a + e, 1] = sp_lab[i, 1]
            f[a + e, 2] = sp_lab[i, 2]
            f[a + e, 3] = sp_dep[i]
            f[a + e, 4] = sp_xy[i, 0]
            f[a + e, 5] = sp_xy[i, 1]
            f[a + e, 6] = s_xy[c] if s_xy[c] > 0 else sp_step[i]
    out = np.empty(m, np.int64)
    # the margin absorbs float rounding of the bound against the same term inside Eq. 7
    margin = np.float32(1.0001)
    prev = -1  # sorted position of the previous pixel's answer
    for t in range(m):
        c = pix_comp[t]
        px = xy[t, 0]
        py = xy[t, 1]
        l0 = lab[t, 0]
        l1 = lab[t, 1]
        l2 = lab[t, 2]
        z = dep[t]
        sl = s_lab[c]
        sd = s_dep[c]
        best = np.inf
        arg = -1
        pos = -1
        scale = w_xy / (s_max[c] * wsum)
        if t > 0 and pix_comp[t - 1] == c and prev >= 0:  # the previous answer: a tight bound
            e = prev
            best = _eq7(f, e, l0, l1, l2, z, px, py, sl, sd, w_lab, w_dep, w_xy, wsum)
            arg = order[e]
            pos = e
        nbc = nb[c]
        if nbc == 0:
            out[t] = arg
            prev = pos
            continue
        j0 = int((py - y_min[c]) / band_h[c])
        if j0 < 0:
            j0 = 0
        if j0 >= nbc:
            j0 = nbc - 1
        up = True  # bands above j0 still to search
        down = True
        for step in range(2 * nbc):
            if step == 0:
                j = j0
            elif step % 2 == 1:
                if not up:
                    continue
                j = j0 - (step + 1) // 2
                if j < 0:
                    up = False
                    continue
            else:
                if not down:
                    continue
                j = j0 + step // 2
                if j >= nbc:
                    down = False
                    continue
            # the band's vertical gap (less a hundredth of a pixel for rounding)
            y_lo = y_min[c] + j * band_h[c]
            y_hi = y_lo + band_h[c]
            gy = max(np.float32(0.0), y_lo - py, py - y_hi) - np.float32(0.01)
            if gy < 0:
                gy = np.float32(0.0)
            if gy * scale > best * margin:  # and every band farther on this side
                if j < j0:
                    up = False
                elif j > j0:
                    down = False
                continue
            gy2 = gy * gy
            a = bstart[bptr[c] + j]
            b = bstart[bptr[c] + j + 1]
            lo, hi = a, b  # first candidate with x >= px
            while lo < hi:
                mid = (lo + hi) // 2
                if cx[mid] < px:
                    lo = mid + 1
                else:
                    hi = mid
            right = lo
            left = lo - 1
            while left >= a or right < b:
                if right < b and (left < a or cx[right] - px <= px - cx[left]):
                    e = right
                    gap = cx[right] - px
                    right += 1
                else:
                    e = left
                    gap = px - cx[left]
                    left -= 1
                # no candidate farther along x in this band can be nearer (squared: no root)
                lim = best * margin
                if (gap * gap + gy2) * (scale * scale) > lim * lim:
                    break
                d = _eq7(f, e, l0, l1, l2, z, px, py, sl, sd, w_lab, w_dep, w_xy, wsum)
                i = order[e]
                if d < best or (d == best and i < arg):
                    best = d
                    arg = i
                    pos = e
        out[t] = arg
        prev = pos
    return out


def _refine_pass(work: np.ndarray, min_px: int, keep_px: int = 0) -> bool:
    """One pass of fragment reassignment in place; True if anything changed. With
    ``keep_px > 0``, a piece that is not its label's largest but has at least ``keep_px``
    (and ``min_px``) pixels gets a new label above every label in ``work`` instead."""
    return bool(_refine_kernel(work, np.int64(min_px), np.int64(keep_px)))


@njit(cache=True, nogil=True)
def _refine_kernel(work, min_px, keep_px):
    h, w = work.shape
    dy = (-1, 1, 0, 0)
    dx = (0, 0, -1, 1)
    piece, size, lab, _ = flood_pieces(work, np.zeros((1, 1), np.bool_), False)
    n = size.shape[0] - 1
    if n == 0:
        return False
    nl = lab.max() + 1
    main = largest_pieces(size, lab)
    frag = np.zeros(n + 1, np.bool_)
    own = np.zeros(n + 1, np.int64)
    anyfrag = False
    nxt = nl
    for i in range(1, n + 1):
        if keep_px > 0 and main[lab[i]] != i and size[i] >= keep_px and size[i] >= min_px:
            own[i] = nxt
            nxt += 1
            anyfrag = True
        elif main[lab[i]] != i or size[i] < min_px:
            frag[i] = True
            anyfrag = True
    if not anyfrag:
        return False
    # boundary votes of every fragment for the other labels round it
    codes = np.empty(4 * h * w, np.int64)
    m = 0
    for y in range(h):
        for x in range(w):
            i = piece[y, x]
            if i == 0 or not frag[i]:
                continue
            for q in range(4):
                ny = y + dy[q]
                nx = x + dx[q]
                if 0 <= ny < h and 0 <= nx < w:
                    u = np.int64(work[ny, nx])
                    if u != 0 and u != lab[i]:
                        codes[m] = i * nl + u
                        m += 1
    codes = np.sort(codes[:m])
    best = np.zeros(n + 1, np.int64)
    best_votes = np.zeros(n + 1, np.int64)
    t = 0
    while t < m:  # runs of equal codes: (piece, label) and its vote count
        e = t
        while e < m and codes[e] == codes[t]:
            e += 1
        i = codes[t] // nl
        u = codes[t] % nl
        if e - t > best_votes[i]:  # ascending u within a piece: ties go to the lower label
            best_votes[i] = e - t
            best[i] = u
        t = e
    for i in range(1, n + 1):
        if own[i] != 0:
            best[i] = own[i]
    changed = False
    for y in range(h):
        for x in range(w):
            i = piece[y, x]
            if i != 0 and best[i] != 0:
                work[y, x] = best[i]
                changed = True
    return changed
