"""Small label-image helpers shared by the pipeline, the baselines and the editor."""

from __future__ import annotations

import numpy as np
from numba import njit


class Joins:
    """Transitive joins of labels 0..n-1; every group is named by its smallest label.

    Examples
    --------
    >>> j = Joins(5)
    >>> j.join(3, 1); j.join(4, 3)
    >>> j.root(4), j.joined().tolist()
    (1, [3, 4])
    >>> j.lut().tolist()
    [0, 1, 2, 1, 1]
    """

    def __init__(self, n: int) -> None:
        self._parent = np.arange(n)

    def root(self, x: int) -> int:
        """The smallest label of ``x``'s group."""
        parent = self._parent
        while parent[x] != x:
            x = int(parent[x])
        return x

    def join(self, a: int, b: int) -> None:
        """Put ``a`` and ``b`` in one group."""
        ra, rb = self.root(a), self.root(b)
        if ra != rb:
            self._parent[max(ra, rb)] = min(ra, rb)

    def joined(self) -> np.ndarray:
        """Labels that have joined a smaller one (their group's root is another label)."""
        return np.flatnonzero(self._parent != np.arange(self._parent.size))

    def lut(self) -> np.ndarray:
        """(n,) int32: each label's root."""
        return np.array([self.root(x) for x in range(self._parent.size)], np.int32)


def relabel_consecutive(labels: np.ndarray) -> np.ndarray:
    """Map the non-zero ids of ``labels`` to 1..N, keeping their order; 0 stays 0.

    Parameters
    ----------
    labels : (H, W) integer ndarray
        Instance ids, 0 = background; need not be consecutive.

    Returns
    -------
    (H, W) int32 ndarray

    Examples
    --------
    >>> relabel_consecutive(np.array([[0, 7], [7, 3]])).tolist()
    [[0, 2], [2, 1]]
    """
    ids, inverse = np.unique(labels, return_inverse=True)
    nonzero = ids != 0
    rank = np.where(nonzero, np.cumsum(nonzero), 0).astype(np.int32)
    return rank[inverse].reshape(labels.shape)


def grow_box(
    box: tuple[int, int, int, int], pad: int, shape: tuple[int, ...]
) -> tuple[int, int, int, int]:
    """A half-open box ``(y0, y1, x0, x1)`` grown by ``pad`` px on every side and clipped to an
    image of ``shape`` (H, W).

    Examples
    --------
    >>> grow_box((2, 3, 3, 4), 1, (5, 6))
    (1, 4, 2, 5)
    >>> grow_box((0, 5, 1, 6), 2, (5, 6))
    (0, 5, 0, 6)
    """
    y0, y1, x0, x1 = box
    h, w = shape[:2]
    return max(0, y0 - pad), min(h, y1 + pad), max(0, x0 - pad), min(w, x1 + pad)


def padded_box(mask: np.ndarray, pad: int) -> tuple[int, int, int, int] | None:
    """Bounding box ``(y0, y1, x0, x1)`` of ``mask`` grown by ``pad`` px and clipped to the
    image (half-open, ready for slicing), or None when ``mask`` is empty.

    Examples
    --------
    >>> m = np.zeros((5, 6), bool); m[2, 3] = True
    >>> padded_box(m, 1)
    (1, 4, 2, 5)
    """
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    box = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    return grow_box(box, pad, mask.shape)


def nonzero_box(
    image: np.ndarray, pad: int, within: tuple[int, int, int, int] | None = None
) -> tuple[int, int, int, int] | None:
    """``padded_box(image != 0, pad)`` (:func:`padded_box`) in one pass over
    ``image``, without the boolean temporary.

    Parameters
    ----------
    image : (H, W) integer or bool ndarray
    pad : int
        Pixels added on every side (the box is clipped to the image).
    within : (y0, y1, x0, x1), optional
        A half-open box outside which ``image`` is known to be 0 (not checked): only this box
        is scanned. The result is the same as without it.

    Returns
    -------
    tuple of int or None
        ``(y0, y1, x0, x1)``, half-open; None when ``image`` is all 0.

    Examples
    --------
    >>> m = np.zeros((5, 6), np.int32); m[2, 3] = 7
    >>> nonzero_box(m, 1)
    (1, 4, 2, 5)
    """
    if within is None:
        y0, y1, x0, x1 = _nonzero_box(np.ascontiguousarray(image))
        oy = ox = 0
    else:  # the box's view as it is (a strided array compiles once more; no copy)
        oy, _, ox, _ = within
        y0, y1, x0, x1 = _nonzero_box(image[within[0] : within[1], within[2] : within[3]])
    if y1 < 0:
        return None
    box = (int(y0) + oy, int(y1) + 1 + oy, int(x0) + ox, int(x1) + 1 + ox)
    return grow_box(box, pad, image.shape)


@njit(cache=True, nogil=True)
def _nonzero_box(image):
    """First and last row and column holding a nonzero pixel (-1s when there is none)."""
    h, w = image.shape
    y0, y1, x0, x1 = -1, -1, w, -1
    for y in range(h):
        row = image[y]
        a = 0
        while a < w and row[a] == 0:
            a += 1
        if a == w:
            continue
        b = w - 1
        while row[b] == 0:
            b -= 1
        if y0 < 0:
            y0 = y
        y1 = y
        x0 = min(x0, a)
        x1 = max(x1, b)
    return y0, y1, x0, x1


def label_stats(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per label: pixel count, bounding box and first and second moments, in one pass.

    Parameters
    ----------
    labels : (H, W) integer ndarray
        Ids >= 0, 0 = background.

    Returns
    -------
    boxes : (N + 1, 4) int64 ndarray
        ``(y0, y1, x0, x1)`` half-open per id 0..N (N = max id); ``(0, 0, 0, 0)`` for absent ids.
    moments : (N + 1, 6) float64 ndarray
        ``(n, sum x, sum y, sum x^2, sum x y, sum y^2)`` per id.

    Examples
    --------
    >>> boxes, m = label_stats(np.array([[0, 2], [2, 2]]))
    >>> boxes[2].tolist(), float(m[2, 0])
    ([0, 2, 0, 2], 3.0)
    """
    lab = np.ascontiguousarray(labels)
    if lab.dtype.kind not in "iu":
        raise ValueError(f"`labels` must be an integer image, got {lab.dtype}")
    n = int(lab.max(initial=0))
    return _label_stats(lab, n)


@njit(cache=True, nogil=True)
def _label_stats(lab, n):
    """One pass over runs of equal labels along the rows; a run adds its pixel count and its
    sums of x, y, x^2, x y, y^2 in closed form. Every sum is an integer below 2**53, so the
    float64 totals are exact and equal to adding pixel by pixel."""
    h, w = lab.shape
    boxes = np.zeros((n + 1, 4), np.int64)
    boxes[:, 0] = h
    boxes[:, 2] = w
    m = np.zeros((n + 1, 6), np.float64)
    for y in range(h):
        x = 0
        while x < w:
            v = lab[y, x]
            e = x + 1
            while e < w and lab[y, e] == v:
                e += 1
            if v >= 0:
                if y < boxes[v, 0]:
                    boxes[v, 0] = y
                if y + 1 > boxes[v, 1]:
                    boxes[v, 1] = y + 1
                if x < boxes[v, 2]:
                    boxes[v, 2] = x
                if e > boxes[v, 3]:
                    boxes[v, 3] = e
                cnt = np.int64(e - x)
                sx = (np.int64(x) + e - 1) * cnt // 2
                a = np.int64(x) - 1  # sum of k^2 for k = x .. e-1: S(e-1) - S(x-1)
                b = np.int64(e) - 1
                sxx = b * (b + 1) * (2 * b + 1) // 6 - a * (a + 1) * (2 * a + 1) // 6
                yy = np.int64(y)
                m[v, 0] += cnt
                m[v, 1] += sx
                m[v, 2] += yy * cnt
                m[v, 3] += sxx
                m[v, 4] += yy * sx
                m[v, 5] += yy * yy * cnt
            x = e
    for v in range(n + 1):
        if m[v, 0] == 0:
            boxes[v, 0] = 0
            boxes[v, 2] = 0
    return boxes, m


def consecutive(labels: np.ndarray) -> np.ndarray:
    """Renumber nonzero labels 1..N in order of first appearance (raster order); 0 stays 0.

    Parameters
    ----------
    labels : (H, W) integer ndarray

    Returns
    -------
    (H, W) int32 ndarray
    """
    flat = labels.ravel()
    if flat.dtype.kind in "iu" and flat.size:
        top = int(flat.max())
        if top <= 0:
            return labels.astype(np.int32)
        if top <= 4 * flat.size:  # one raster pass through a lookup table (no sort)
            return _first_seen(flat, np.zeros(top + 1, np.int32)).reshape(labels.shape)
    nz = flat > 0
    if not nz.any():
        return labels.astype(np.int32)
    values, first = np.unique(flat[nz], return_index=True)
    rank = np.empty(values.size, np.int32)
    rank[np.argsort(first, kind="stable")] = np.arange(1, values.size + 1, dtype=np.int32)
    out = np.zeros(flat.shape, np.int32)
    out[nz] = rank[np.searchsorted(values, flat[nz])]
    return out.reshape(labels.shape)


@njit(cache=True, nogil=True)
def _first_seen(flat, rank):
    """Labels > 0 of ``flat`` renumbered 1..N in order of first appearance; ``rank`` is a
    zeroed int32 table indexed by label."""
    out = np.zeros(flat.size, np.int32)
    n = 0
    for i in range(flat.size):
        v = flat[i]
        if v > 0:
            r = rank[v]
            if r == 0:
                n += 1
                rank[v] = n
                r = n
            out[i] = r
    return out


@njit(cache=True, nogil=True)
def apply_lut(labels, lut):
    """``labels[...] = lut[labels]`` in place, without a temporary image or index conversion
    (``np.take`` or fancy indexing cost about twice as much); returns ``labels``."""
    h, w = labels.shape
    for y in range(h):
        for x in range(w):
            labels[y, x] = lut[labels[y, x]]
    return labels


def check_shapes(**arrays: object) -> None:
    """Raise ``ValueError`` naming every array and its shape unless all have one shape.

    >>> check_shapes(labels=np.zeros((2, 3)), edges=np.zeros((2, 3)))
    >>> check_shapes(labels=np.zeros((2, 3)), edges=np.zeros((3, 2)))
    Traceback (most recent call last):
    ...
    ValueError: `labels` (2, 3) and `edges` (3, 2) must have one shape
    """
    shapes = {name: np.shape(a) for name, a in arrays.items()}
    if len(set(shapes.values())) > 1:
        named = [f"`{name}` {shape}" for name, shape in shapes.items()]
        raise ValueError(f"{', '.join(named[:-1])} and {named[-1]} must have one shape")


@njit(cache=True, nogil=True)
def flood_pieces(labels, blocked, use_blocked):
    """4-connected pieces of equal nonzero label, numbered 1..n in raster order of their first
    pixel; with ``use_blocked``, pixels where ``blocked`` is True belong to no piece and cut
    the pieces they run through (``blocked`` is not read otherwise and may be a 1x1 array).

    Returns the (H, W) int32 piece image (0 outside) and, per piece (entry 0 unused), its
    size, its label and the flat index of its first pixel (int64 arrays of length n + 1).
    """
    h, w = labels.shape
    piece = np.zeros((h, w), np.int32)  # int32 pieces and int32 stacks: half the memory
    stack_y = np.empty(h * w, np.int32)  # rows and columns apart: no division per pixel
    stack_x = np.empty(h * w, np.int32)
    dy = (-1, 1, 0, 0)
    dx = (0, 0, -1, 1)
    sizes = [0]
    owner = [np.int64(0)]
    firsts = [0]
    n = 0
    for y in range(h):
        for x in range(w):
            v = np.int64(labels[y, x])
            if v == 0 or piece[y, x] != 0 or (use_blocked and blocked[y, x]):
                continue
            n += 1
            piece[y, x] = n
            stack_y[0] = y
            stack_x[0] = x
            top = 1
            count = 0
            while top > 0:
                top -= 1
                py, px = stack_y[top], stack_x[top]
                count += 1
                for q in range(4):
                    ny = py + dy[q]
                    nx = px + dx[q]
                    if (
                        0 <= ny < h and 0 <= nx < w and piece[ny, nx] == 0
                        and labels[ny, nx] == v and not (use_blocked and blocked[ny, nx])
                    ):  # fmt: skip
                        piece[ny, nx] = n
                        stack_y[top] = ny
                        stack_x[top] = nx
                        top += 1
            sizes.append(count)
            owner.append(v)
            firsts.append(y * w + x)
    return piece, np.array(sizes, np.int64), np.array(owner), np.array(firsts, np.int64)


@njit(cache=True, nogil=True)
def largest_pieces(size, owner):
    """Per label (index = label), its largest piece of :func:`flood_pieces` (the first one on
    ties); 0 for labels without a piece."""
    main = np.zeros(owner.max() + 1, np.int64)
    for i in range(1, size.shape[0]):
        if main[owner[i]] == 0 or size[i] > size[main[owner[i]]]:
            main[owner[i]] = i
    return main
