"""Give small edge-bounded pieces of a segment a label of their own (beyond the paper;
docs/algorithm.md, "Edge pieces").

A small object beside a big one is often seen only in part: a stone half under a plank, a
brick sliver in the shadow of another. When the relabeling hands its few visible pixels to the
big neighbour, the paper's precision of the small object falls far below zero (its
largest-overlap segment is the neighbour's, many times its size). The depth edges usually still
separate the two: the pixels of the small object form a *piece* of the merged segment, a
4-connected part of it that does not cross a depth-edge pixel and is not the segment's largest.

Such a piece becomes an object of its own when it holds ``edge_piece_min_px`` to
``edge_piece_max_px`` pixels (below the maximum) and either

- it lies on the segment's outer rim: more than ``edge_piece_rim_share`` of the pixels within
  :data:`RIM_RING_PX` of it (Chebyshev distance, the piece excluded) are background. A face of
  the same object that a crease edge cuts off lies inside the segment; a stone peeking out
  beside a plank lies on its rim; or
- it lies at another height: the median depth of its pixels next to the segment's largest
  piece (within :data:`STEP_RING_PX`) and the median depth of those neighbouring pixels differ
  by more than ``edge_piece_step_mm``. The faces of one object meet at their common edge.

Edge pixels keep their label; the new labels are made consecutive by the caller.

Examples
--------
>>> import numpy as np
>>> from wastseg.params import RefineParams
>>> labels = np.zeros((12, 20), np.int32); labels[2:10, 2:18] = 1
>>> edges = np.zeros(labels.shape, bool); edges[2:10, 13] = True  # cuts off columns 14-17
>>> depth = np.full(labels.shape, 1150.0)
>>> out = split_edge_pieces(labels, edges, depth, RefineParams())
>>> int(out[5, 15]), int(out[5, 5])
(2, 1)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from wastseg.labels import check_shapes, flood_pieces, largest_pieces
from wastseg.params import RefineParams

#: Width (px) of the ring round a piece whose background share puts it on the rim.
RIM_RING_PX = 2
#: Distance (px) within which a piece's pixels and its segment's pixels are compared in depth.
STEP_RING_PX = 4
#: Fewest pixels with depth on each side for the height test.
MIN_STEP_SAMPLES = 3


def split_edge_pieces(
    labels: np.ndarray, edges: np.ndarray, depth_mm: np.ndarray, p: RefineParams
) -> np.ndarray:
    """New labels for small pieces that depth edges cut off a segment's rim or at a step.

    Parameters
    ----------
    labels : (H, W) integer ndarray
        0 = background.
    edges : (H, W) bool ndarray
        The depth edge map E_m.
    depth_mm : (H, W) float ndarray
        Depth in mm, 0 = unknown.
    p : RefineParams
        ``edge_piece_min_px``, ``edge_piece_max_px`` (0 = off), ``edge_piece_rim_share`` and
        ``edge_piece_step_mm``.

    Returns
    -------
    (H, W) int32 ndarray
        ``labels`` with every such piece given a new label above all of them (not consecutive).

    Raises
    ------
    ValueError
        If the shapes differ.
    """
    labels = np.asarray(labels)
    check_shapes(labels=labels, edges=edges, depth_mm=depth_mm)
    out = labels.astype(np.int32, copy=True)
    if p.edge_piece_max_px <= 0:  # (all 0: the kernel floods no piece and changes nothing)
        return out
    _pieces_kernel(
        out,
        np.ascontiguousarray(edges, bool),
        np.ascontiguousarray(depth_mm, np.float32),
        np.int64(p.edge_piece_min_px),
        np.int64(p.edge_piece_max_px),
        np.float64(p.edge_piece_rim_share),
        np.float64(p.edge_piece_step_mm),
    )
    return out


@njit(cache=True, nogil=True)
def _pieces_kernel(out, edges, depth, min_px, max_px, rim_share, step_mm):
    """Flood the pieces (4-connected, equal label, no edge pixel; raster order), find each
    label's largest, test the small others and relabel the ones that pass, in place."""
    h, w = out.shape
    dy = (-1, 1, 0, 0)
    dx = (0, 0, -1, 1)
    piece, size, lab, firsts = flood_pieces(out, edges, True)
    n = size.shape[0] - 1
    if n < 2:
        return
    main = largest_pieces(size, lab)
    cand = np.zeros(n + 1, np.bool_)
    largest = 0
    for i in range(1, n + 1):
        if main[lab[i]] != i and min_px <= size[i] < max_px:
            cand[i] = True
            largest = max(largest, size[i])
    if largest == 0:
        return
    stamp = np.zeros((h, w), np.int32)  # the last piece that counted a pixel
    pix = np.empty(largest, np.int64)
    own = np.empty(largest, np.float32)
    other = np.empty(largest * (2 * STEP_RING_PX + 1) ** 2, np.float32)
    nxt = np.int64(out.max()) + 1
    for i in range(1, n + 1):
        if not cand[i]:
            continue
        # the piece's pixels: flood again from its first pixel over `piece == i`
        y0, x0 = divmod(firsts[i], w)
        pix[0] = firsts[i]
        m = 1
        k = 0
        stamp[y0, x0] = -i
        while k < m:
            py, px = divmod(pix[k], w)
            k += 1
            for q in range(4):
                ny = py + dy[q]
                nx = px + dx[q]
                if 0 <= ny < h and 0 <= nx < w and piece[ny, nx] == i and stamp[ny, nx] != -i:
                    stamp[ny, nx] = -i
                    pix[m] = ny * w + nx
                    m += 1
        # rim: the background share of the ring round the piece
        ring = 0
        background = 0
        for t in range(m):
            py, px = divmod(pix[t], w)
            for yy in range(max(py - RIM_RING_PX, 0), min(py + RIM_RING_PX + 1, h)):
                for xx in range(max(px - RIM_RING_PX, 0), min(px + RIM_RING_PX + 1, w)):
                    if piece[yy, xx] == i or stamp[yy, xx] == i:
                        continue
                    stamp[yy, xx] = i
                    ring += 1
                    if out[yy, xx] == 0:
                        background += 1
        split = ring > 0 and background > rim_share * ring
        if not split and step_mm > 0:
            # height: the piece's pixels beside the main piece against those main pixels
            mp = main[lab[i]]
            n_own = 0
            n_other = 0
            for t in range(m):
                py, px = divmod(pix[t], w)
                near = False
                for yy in range(max(py - STEP_RING_PX, 0), min(py + STEP_RING_PX + 1, h)):
                    for xx in range(max(px - STEP_RING_PX, 0), min(px + STEP_RING_PX + 1, w)):
                        if piece[yy, xx] != mp or depth[yy, xx] <= 0:
                            continue
                        near = True
                        if stamp[yy, xx] != n + i:
                            stamp[yy, xx] = n + i
                            other[n_other] = depth[yy, xx]
                            n_other += 1
                if near and depth[py, px] > 0:
                    own[n_own] = depth[py, px]
                    n_own += 1
            if n_own >= MIN_STEP_SAMPLES and n_other >= MIN_STEP_SAMPLES:
                dz = np.median(own[:n_own]) - np.median(other[:n_other])
                split = abs(dz) > step_mm
        if split:
            for t in range(m):
                py, px = divmod(pix[t], w)
                out[py, px] = nxt
            nxt += 1
