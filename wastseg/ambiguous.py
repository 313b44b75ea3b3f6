"""Borderline superpixels, borderline regions, expansion and the score (paper §3.3, Eq. 3-6).

Per local mask ``M_local`` (a loop per local mask; everything inside is superpixel-graph
arithmetic):

1. Borderline superpixels ``B_sp`` (Eq. 3): superpixels holding at least ``min_edge_px`` inner
   edge pixels.
2. Borderline regions: connected sets of borderline superpixels in the superpixel adjacency
   graph of the local mask.
3. For each region, ``x = 0 .. max_expansions``: the region splits the mask when
   ``M_obj = M_local - B^x`` (Eq. 4) has two or more *effective parts* -- connected components
   of the graph of ``M_local`` minus the region with at least ``min_part_superpixels``
   superpixels; otherwise the region grows by its neighbouring superpixels (Eq. 5).
   With ``rim_close`` (beyond the paper, off by default), each step first tries growing the
   region only into its neighbours on the mask's rim (superpixels holding a contour pixel),
   one ring, and takes that when it splits: an inner edge usually stops a few pixels short of
   the contour (Eq. 1 removes the band, and a step detector needs room), and closing that gap
   splits off a small object before a full expansion swallows it.
4. With ``shrink`` (beyond the paper) a region that never splits -- typically one that
   swallowed most of the blob when the edge threshold is low -- is shrunk instead: step ``s``
   keeps only its superpixels whose inner-edge density (edge pixels / area) is at least
   ``s / (X + 1)`` of the region's strongest, for ``s = 1 .. X``; the first step that splits
   with ``S >= C`` is taken (else the best-scoring split).
5. The score (Eq. 6, DESIGN §5.1): ``S = (1 - |B_y| / |M_local|) ** y`` when the region splits
   (f = 1), else 0; ``score_form = "multiplier"`` gives the literal ``(1 - |B_y|/|M|) * y``.
   ``y`` counts the expansion (or shrink) steps taken. A region is accepted as ambiguous when
   ``S >= C``.
6. With ``joint`` (beyond the paper) the union of the mask's rejected regions is evaluated once
   more by steps 3-5: an outline seen as several broken pieces of edge can cut an object off
   only together. Accepted, it is one more ``CandidateRegion`` ("joint of regions ...").

The ambiguous set of a local mask is the union of its accepted regions; the effective parts of
``M_local`` minus that set are the *object bodies* (paper §3.4), and smaller parts join the
ambiguous set. A mask with no accepted region is one body: a single object.

Examples
--------
See ``tests/test_ambiguous.py`` for two touching boxes split by one accepted region.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from numba import njit

from wastseg.params import AmbiguousParams
from wastseg.superpixels import Superpixels


@dataclass(frozen=True)
class CandidateRegion:
    """One borderline region and what became of it.

    Attributes
    ----------
    id : int
        1-based id, the value of this region in the ``borderline`` layer.
    local : int
        Local-mask id.
    initial : tuple of int
        Superpixel ids of the borderline region as found (x = 0).
    superpixels : tuple of int
        Superpixel ids of the final region ``B_y`` (after expansion or shrinking).
    area_px : int
        Pixels of the final region.
    mask_area_px : int
        Pixels of the local mask.
    expansions : int
        Expansion steps taken (y of Eq. 6 when the region was grown).
    shrinks : int
        Shrink steps taken (beyond the paper; 0 when ``shrink`` is off).
    split : bool
        f of Eq. 6: the final region leaves two or more effective parts.
    parts : int
        Effective parts left by the final region.
    score : float
        Eq. 6.
    accepted : bool
        ``score >= C``: the region is ambiguous.
    reason : str
        One line, e.g. ``"accepted: S=0.62 >= C=0.40 after 1 expansion"``.
    """

    id: int
    local: int
    initial: tuple[int, ...]
    superpixels: tuple[int, ...]
    area_px: int
    mask_area_px: int
    expansions: int
    shrinks: int
    split: bool
    parts: int
    score: float
    accepted: bool
    reason: str


@dataclass(frozen=True, eq=False)
class Ambiguity:
    """Output of :func:`ambiguous_regions`.

    Attributes
    ----------
    borderline : (H, W) int32 ndarray
        Candidate-region id of every pixel of a borderline superpixel (initial regions), 0 else.
    ambiguous : (H, W) bool ndarray
        Pixels to relabel: accepted regions and parts too small to be bodies.
    bodies : (H, W) int32 ndarray
        Object-body label 1..B (unique across the frame), 0 on ambiguous and background pixels.
    regions : tuple of CandidateRegion
        Every candidate region, in id order.
    sp_borderline : (n,) bool ndarray
        Per superpixel (row i = id i + 1): borderline (Eq. 3).
    sp_ambiguous : (n,) bool ndarray
        Per superpixel: ambiguous.
    sp_body : (n,) int32 ndarray
        Per superpixel: body label, 0 for ambiguous ones.
    n_bodies : int
    """

    borderline: np.ndarray
    ambiguous: np.ndarray
    bodies: np.ndarray
    regions: tuple[CandidateRegion, ...]
    sp_borderline: np.ndarray
    sp_ambiguous: np.ndarray
    sp_body: np.ndarray
    n_bodies: int

    def __post_init__(self) -> None:  # cached by the pipeline: a stray write must fail
        for name in ("borderline", "ambiguous", "bodies", "sp_borderline", "sp_ambiguous"):
            getattr(self, name).flags.writeable = False
        self.sp_body.flags.writeable = False


def score(area_px: int, mask_area_px: int, y: int, split: bool, form: str = "exponent") -> float:
    """Eq. 6: importance score of a final borderline region.

    Parameters
    ----------
    area_px : int
        ``phi(B_y)``, pixels of the final region.
    mask_area_px : int
        ``phi(M_local)``.
    y : int
        Steps taken (expansions, or shrinks).
    split : bool
        f: whether the region leaves two or more effective parts.
    form : {"exponent", "multiplier"}
        ``(1 - a/m) ** y`` (DESIGN §5.1) or the literal ``(1 - a/m) * y``.

    Returns
    -------
    float
        0 when ``split`` is False.

    Raises
    ------
    ValueError
        If ``form`` is unknown or ``mask_area_px`` is not positive.

    Examples
    --------
    >>> score(200, 1000, 0, True), round(score(200, 1000, 2, True), 2), score(200, 1000, 1, False)
    (1.0, 0.64, 0.0)
    """
    if mask_area_px <= 0:
        raise ValueError(f"`mask_area_px` must be positive, got {mask_area_px}")
    if form not in ("exponent", "multiplier"):
        raise ValueError(f"`form` must be 'exponent' or 'multiplier', got {form!r}")
    if not split:
        return 0.0
    base = max(0.0, 1.0 - area_px / mask_area_px)
    return float(base**y if form == "exponent" else base * y)


def ambiguous_regions(sp: Superpixels, inner_edges: np.ndarray, p: AmbiguousParams) -> Ambiguity:
    """Candidate borderline regions, the accepted ambiguous set and the object bodies.

    Parameters
    ----------
    sp : Superpixels
        From :func:`wastseg.superpixels.superpixels`.
    inner_edges : (H, W) bool ndarray
        E_p of Eq. 2.
    p : AmbiguousParams

    Returns
    -------
    Ambiguity

    Raises
    ------
    ValueError
        If ``inner_edges`` does not have the shape of ``sp.labels``.
    """
    inner_edges = np.asarray(inner_edges, bool)
    if inner_edges.shape != sp.labels.shape:
        raise ValueError(
            f"`inner_edges` (shape {inner_edges.shape}) must have the shape of the superpixel "
            f"labels (shape {sp.labels.shape})"
        )
    n = sp.n
    y0, y1, x0, x1 = sp.box
    spl = sp.labels[y0:y1, x0:x1]  # no superpixel outside the box
    # edge pixels per superpixel, and the rim: superpixels holding a pixel of a local mask's
    # contour (contour_mask of the box's foreground)
    edge_px, rim = _edges_and_rim(spl, inner_edges[y0:y1, x0:x1], n)
    edge_px, rim = edge_px[1:], rim[1:]
    density = edge_px / np.maximum(sp.area, 1)
    sp_border = edge_px >= p.min_edge_px
    sp_amb = np.zeros(n, bool)
    sp_body = np.zeros(n, np.int32)
    sp_cand = np.zeros(n, np.int32)
    regions: list[CandidateRegion] = []
    indptr = sp.adjacency.indptr.astype(np.int64)
    indices = sp.adjacency.indices.astype(np.int64)
    n_bodies = 0
    order = np.argsort(sp.local, kind="stable")
    bounds = np.searchsorted(sp.local[order], np.arange(1, int(sp.local.max(initial=0)) + 2))
    for r in range(1, len(bounds)):
        nodes = order[bounds[r - 1] : bounds[r]]
        if nodes.size == 0:
            continue
        in_mask = np.zeros(n, bool)
        in_mask[nodes] = True
        mask_area = int(sp.area[nodes].sum())
        border = in_mask & sp_border
        if not border.any():  # no candidate region: the mask is one object
            n_bodies += 1
            sp_body[in_mask] = n_bodies
            continue
        comp, k = components(indptr, indices, border)
        accepted = np.zeros(n, bool)
        rejected: list[np.ndarray] = []
        rejected_ids: list[int] = []
        evaluate = partial(
            _evaluate,
            in_mask=in_mask,
            density=density,
            area=sp.area,
            mask_area=mask_area,
            indptr=indptr,
            indices=indices,
            rim=rim,
            nodes=nodes,
            p=p,
            local=r,
        )
        for c in range(k):
            initial = comp == c
            rec, final = evaluate(initial, cid=len(regions) + 1)
            regions.append(rec)
            sp_cand[initial] = rec.id
            if rec.accepted:
                accepted |= final
            else:
                rejected.append(initial)
                rejected_ids.append(rec.id)
        if p.joint and len(rejected) >= 2:
            # An outline broken into several regions: each alone leaves one part, together
            # they may cut the object off (a stone whose rim edge has gaps).
            joint = np.logical_or.reduce(rejected) & ~accepted
            rec, final = evaluate(joint, cid=len(regions) + 1) if joint.any() else (None, None)
            if rec is not None and rec.accepted:
                ids = ", ".join(map(str, rejected_ids))
                regions.append(replace(rec, reason=f"joint of regions {ids}: {rec.reason}"))
                accepted |= final
        rest = in_mask & ~accepted
        comp, k = components(indptr, indices, rest)
        sizes = np.bincount(comp[comp >= 0], minlength=k)
        effective = np.flatnonzero(sizes >= p.min_part_superpixels)
        if accepted.any() and effective.size >= 1:
            body_of_comp = np.zeros(k, np.int32)
            body_of_comp[effective] = n_bodies + 1 + np.arange(effective.size, dtype=np.int32)
            n_bodies += effective.size
            lab = np.where(comp >= 0, body_of_comp[np.maximum(comp, 0)], 0)
            sp_body[in_mask] = lab[in_mask]
            sp_amb |= in_mask & (sp_body == 0)
        else:  # no accepted region (or nothing effective left): the mask is one object
            n_bodies += 1
            sp_body[in_mask] = n_bodies
    crop = (slice(y0, y1), slice(x0, x1))
    borderline = np.zeros(sp.labels.shape, np.int32)
    ambiguous = np.zeros(sp.labels.shape, bool)
    bodies = np.zeros(sp.labels.shape, np.int32)
    _paint(
        spl,
        np.where(sp_border, sp_cand, 0).astype(np.int32),
        sp_amb,
        sp_body,
        borderline[crop],
        ambiguous[crop],
        bodies[crop],
    )
    return Ambiguity(
        borderline=borderline,
        ambiguous=ambiguous,
        bodies=bodies,
        regions=tuple(regions),
        sp_borderline=sp_border,
        sp_ambiguous=sp_amb,
        sp_body=sp_body,
        n_bodies=n_bodies,
    )


def _evaluate(
    initial: np.ndarray,
    in_mask: np.ndarray,
    density: np.ndarray,
    area: np.ndarray,
    mask_area: int,
    indptr: np.ndarray,
    indices: np.ndarray,
    rim: np.ndarray,
    nodes: np.ndarray,
    p: AmbiguousParams,
    *,
    cid: int,
    local: int,
) -> tuple[CandidateRegion, np.ndarray]:
    """Expand (and optionally shrink) one borderline region; score it (Eq. 4-6)."""
    region, parts, x, n_initial, top, steps_q, steps_area, area_px, initial_ids, region_ids = (
        _expand_and_shrink(
            indptr,
            indices,
            nodes,
            initial,
            in_mask,
            rim,
            density,
            area,
            p.max_expansions,
            p.min_part_superpixels,
            p.rim_close,
            p.shrink,
        )
    )
    shrinks = 0
    expansions = x
    how = ""
    if parts < 2 and p.shrink and n_initial > 1:
        best = None
        for s in range(1, max(1, p.max_expansions) + 1):
            q = int(steps_q[s])  # -1: the core is empty or the whole region
            if q < 2:
                continue
            core = initial & (density >= top * s / (p.max_expansions + 1))
            sc = score(int(steps_area[s]), mask_area, s, True, p.score_form)
            if best is None or sc > best[0]:
                best = (sc, core, q, s)
            if sc >= p.score_threshold:
                break
        if best is not None:
            _, region, parts, shrinks = best
            expansions = 0
            how = "shrink"
            area_px = area[region].sum()
            region_ids = np.flatnonzero(region) + 1
    split = parts >= 2
    y = shrinks if how == "shrink" else expansions
    area_px = int(area_px)
    s_val = score(area_px, mask_area, y, split, p.score_form)
    accepted = split and s_val >= p.score_threshold
    steps = (
        f"{shrinks} shrink{'s' if shrinks != 1 else ''}"
        if how == "shrink"
        else (f"{expansions} expansion{'s' if expansions != 1 else ''}")
    )
    if not split:
        tried = f"{expansions} expansion{'s' if expansions != 1 else ''}"
        if p.shrink:
            tried += " and shrinking"
        reason = f"rejected: no split after {tried} ({parts} effective part{'s' * (parts != 1)})"
    elif accepted:
        reason = f"accepted: S={s_val:.2f} >= C={p.score_threshold:.2f} after {steps}"
    else:
        reason = f"rejected: S={s_val:.2f} < C={p.score_threshold:.2f} after {steps}"
    rec = CandidateRegion(
        id=cid,
        local=local,
        initial=tuple(initial_ids.tolist()),
        superpixels=tuple(region_ids.tolist()),
        area_px=area_px,
        mask_area_px=mask_area,
        expansions=expansions,
        shrinks=shrinks,
        split=split,
        parts=int(parts),
        score=s_val,
        accepted=bool(accepted),
        reason=reason,
    )
    return rec, region


@njit(cache=True, nogil=True)
def _paint(spl, cand, amb, body, out_cand, out_amb, out_body):
    """The three per-superpixel values onto the pixels of ``spl`` (ids 1..n), in one pass."""
    h, w = spl.shape
    for y in range(h):
        for x in range(w):
            v = spl[y, x]
            if v > 0:
                out_cand[y, x] = cand[v - 1]
                out_amb[y, x] = amb[v - 1]
                out_body[y, x] = body[v - 1]


@njit(cache=True, nogil=True)
def _edges_and_rim(spl, edges, n):
    """Per superpixel id 0..n: its ``edges`` pixels (``np.bincount(spl[edges])``) and whether
    it holds a pixel of ``contour_mask(spl > 0)`` (a 4-neighbour at 0 or off ``spl``), in one
    pass."""
    h, w = spl.shape
    count = np.zeros(n + 1, np.int64)
    rim = np.zeros(n + 1, np.bool_)
    for y in range(h):
        for x in range(w):
            v = spl[y, x]
            if edges[y, x]:
                count[v] += 1
            if v == 0 or rim[v]:
                continue
            if (
                y == 0
                or x == 0
                or y == h - 1
                or x == w - 1
                or spl[y - 1, x] == 0
                or spl[y + 1, x] == 0
                or spl[y, x - 1] == 0
                or spl[y, x + 1] == 0
            ):
                rim[v] = True
    return count, rim


@njit(cache=True, nogil=True)
def _parts(indptr, indices, nodes, removed, in_mask, min_sp):
    """Effective parts: components of ``in_mask & ~removed`` with at least ``min_sp`` nodes;
    ``in_mask`` is True only at ``nodes`` (the local mask's superpixels)."""
    # one state byte per node (0 open, 1 closed or seen): one load per edge instead of three
    state = np.ones(in_mask.shape[0], np.uint8)
    for s in nodes:
        if in_mask[s] and not removed[s]:
            state[s] = 0
    stack = np.empty(nodes.shape[0], np.int64)
    out = 0
    for s in nodes:
        if state[s]:
            continue
        state[s] = 1
        stack[0] = s
        top = 1
        size = 0
        while top > 0:
            top -= 1
            v = stack[top]
            size += 1
            for e in range(indptr[v], indptr[v + 1]):
                u = indices[e]
                if state[u] == 0:
                    state[u] = 1
                    stack[top] = u
                    top += 1
        if size >= min_sp:
            out += 1
    return out


@njit(cache=True, nogil=True)
def _expand_and_shrink(
    indptr, indices, nodes, initial, in_mask, rim, density, area, max_exp, min_sp, rim_close, shrink
):
    """:func:`_expand`, then (when the region does not split, ``shrink`` is on and it has two
    or more superpixels) :func:`_shrink_steps`, in one call; with the region's size and
    strongest density, the final region's area and the ids (1-based) of both regions.
    Without rim closing the shrink steps continue the rings' union-find
    (:func:`_shrink_steps_uf`: the same answers)."""
    if rim_close:
        region, parts, x = _expand(
            indptr, indices, nodes, initial, in_mask, rim, max_exp, min_sp, rim_close
        )
    else:  # the rings' union-find ends holding M_local - initial: the shrink steps go on it
        region, parts, x, parent, size, added, eff = _rings(
            indptr, indices, nodes, initial, in_mask, max_exp, min_sp
        )
    n = initial.shape[0]
    n_initial = 0
    top = -np.inf
    for v in range(n):
        if initial[v]:
            n_initial += 1
            top = max(top, density[v])
    if parts < 2 and shrink and n_initial > 1:
        if rim_close:
            q, core_area = _shrink_steps(
                indptr, indices, nodes, initial, in_mask, density, area, top, max_exp, min_sp
            )
        else:
            q, core_area = _shrink_steps_uf(
                indptr, indices, parent, size, added, eff, nodes, initial, density, area, top,
                max_exp, min_sp,
            )  # fmt: skip
    else:
        q = np.full(max(1, max_exp) + 1, -1, np.int64)
        core_area = np.zeros(max(1, max_exp) + 1, np.int64)
    region_area = 0
    n_region = 0
    for v in range(n):
        if region[v]:
            region_area += area[v]
            n_region += 1
    initial_ids = np.empty(n_initial, np.int64)
    region_ids = np.empty(n_region, np.int64)
    i = 0
    j = 0
    for v in range(n):
        if initial[v]:
            initial_ids[i] = v + 1
            i += 1
        if region[v]:
            region_ids[j] = v + 1
            j += 1
    return region, parts, x, n_initial, top, q, core_area, region_area, initial_ids, region_ids


@njit(cache=True, nogil=True)
def _shrink_steps(indptr, indices, nodes, initial, in_mask, density, area, top, max_exp, min_sp):
    """Per shrink step ``s = 1 .. max(1, max_exp)`` (row s): the effective parts left by the
    core ``initial & (density >= top * s / (max_exp + 1))`` and the core's area; parts -1
    when the core is empty or all of ``initial``."""
    n = initial.shape[0]
    steps = max(1, max_exp)
    q = np.full(steps + 1, -1, np.int64)
    core_area = np.zeros(steps + 1, np.int64)
    n_initial = 0
    for v in range(n):
        if initial[v]:
            n_initial += 1
    core = np.zeros(n, np.bool_)
    for s in range(1, steps + 1):
        thr = top * s / (max_exp + 1)
        cnt = 0
        a = 0
        for v in range(n):
            c = initial[v] and density[v] >= thr
            core[v] = c
            if c:
                cnt += 1
                a += area[v]
        if cnt == 0 or cnt == n_initial:
            continue
        q[s] = _parts(indptr, indices, nodes, core, in_mask, min_sp)
        core_area[s] = a
    return q, core_area


@njit(cache=True, nogil=True)
def _shrink_steps_uf(
    indptr, indices, parent, size, added, eff, nodes, initial, density, area, top, max_exp,
    min_sp,
):  # fmt: skip
    """:func:`_shrink_steps` from the union-find that :func:`_rings` leaves (the components
    of ``M_local - initial``, ``eff`` of them effective; updated in place): the cores shrink
    as the threshold rises, so each step only adds the initial nodes that left the core
    since the last, lowest density first, instead of searching the whole mask again. The
    same parts and areas."""
    steps = max(1, max_exp)
    q = np.full(steps + 1, -1, np.int64)
    core_area = np.zeros(steps + 1, np.int64)
    m = 0
    for v in nodes:
        if initial[v]:
            m += 1
    ids = np.empty(m, np.int64)
    dens = np.empty(m)
    total = 0
    i = 0
    for v in nodes:
        if initial[v]:
            ids[i] = v
            dens[i] = density[v]
            total += area[v]
            i += 1
    o = np.argsort(dens, kind="mergesort")
    j = 0  # initial nodes added so far (out of the core)
    out_area = 0
    for s in range(1, steps + 1):
        thr = top * s / (max_exp + 1)
        while j < m and density[ids[o[j]]] < thr:  # the core is density >= thr
            v = ids[o[j]]
            eff = _uf_add(v, indptr, indices, parent, size, added, eff, min_sp)
            out_area += area[v]
            j += 1
        if j == m or j == 0:  # the core is empty, or all of initial
            continue
        q[s] = eff
        core_area[s] = total - out_area
    return q, core_area


@njit(cache=True, nogil=True)
def _grow_in(indptr, indices, nodes, member, allowed):
    """``member`` plus its ``allowed`` neighbours, visiting only ``nodes``."""
    out = member.copy()
    for v in nodes:
        if not member[v]:
            continue
        for e in range(indptr[v], indptr[v + 1]):
            u = indices[e]
            if allowed[u]:
                out[u] = True
    return out


@njit(cache=True, nogil=True)
def _expand_rings(indptr, indices, nodes, initial, in_mask, max_exp, min_sp):
    """Eq. 4-5 without rim closing: :func:`_rings`' region, effective parts and x."""
    region, parts, x, _, _, _, _ = _rings(indptr, indices, nodes, initial, in_mask, max_exp, min_sp)
    return region, parts, x


@njit(cache=True, nogil=True)
def _rings(indptr, indices, nodes, initial, in_mask, max_exp, min_sp):
    """Eq. 4-5 without rim closing, from one search instead of one per step.

    Expansion ``x`` is the set of mask nodes at most ``x`` hops from ``initial`` (through mask
    nodes), so one breadth-first search (to ``max_exp`` hops) gives every ring, and the
    effective parts of every ``M_local - B^x`` come from one union-find that adds the nodes
    farthest first. The loop of :func:`_expand` then runs on those counts: the same region,
    parts and x. Also returns that union-find as it ends (``parent``, ``size``, ``added``
    and the count of effective components: those of ``M_local - initial``), for
    :func:`_shrink_steps_uf`.
    """
    n = in_mask.shape[0]
    dist = np.full(n, -1, np.int64)  # hops from initial; -1: farther than max_exp (or never)
    queue = np.empty(nodes.shape[0], np.int64)
    tail = 0
    for v in nodes:
        if initial[v]:
            dist[v] = 0
            queue[tail] = v
            tail += 1
    ring = np.zeros(max_exp + 2, np.int64)  # nodes at each distance
    head = 0
    while head < tail:
        v = queue[head]
        head += 1
        dv = dist[v]
        ring[dv] += 1
        if dv >= max_exp:
            continue
        for e in range(indptr[v], indptr[v + 1]):
            u = indices[e]
            if in_mask[u] and dist[u] < 0:
                dist[u] = dv + 1
                queue[tail] = u
                tail += 1
    # effective parts of {dist > x} for x = max_exp .. 0: add nodes farthest first (those
    # never reached, then the queue backwards: it holds the others by distance)
    parent = np.arange(n)
    size = np.zeros(n, np.int64)
    added = np.zeros(n, np.bool_)
    parts = np.zeros(max_exp + 1, np.int64)
    eff = 0
    j = tail  # queue[j:] has been added
    for x in range(max_exp, -1, -1):
        if x == max_exp:
            for v in nodes:
                if in_mask[v] and dist[v] < 0:
                    eff = _uf_add(v, indptr, indices, parent, size, added, eff, min_sp)
        else:
            while j > 0 and dist[queue[j - 1]] == x + 1:
                j -= 1
                eff = _uf_add(queue[j], indptr, indices, parent, size, added, eff, min_sp)
        parts[x] = eff
    x = 0
    while parts[x] < 2 and x < max_exp:
        if ring[x + 1] == 0:  # nothing left to grow into
            break
        x += 1
    region = initial.copy()
    for v in nodes:
        if dist[v] > 0 and dist[v] <= x:
            region[v] = True
    # the union-find now holds every mask node but the initial ones (parts[0] effective)
    return region, parts[x], x, parent, size, added, eff


@njit(cache=True, nogil=True)
def _uf_add(v, indptr, indices, parent, size, added, eff, min_sp):
    """Add node ``v`` to a union-find of the ``added`` nodes (union by size, path halving);
    returns the new count of components with at least ``min_sp`` nodes."""
    added[v] = True
    size[v] = 1
    if min_sp <= 1:
        eff += 1
    rv = v  # the root of v's component
    for e in range(indptr[v], indptr[v + 1]):
        u = indices[e]
        if not added[u]:
            continue
        b = u
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if b == rv:
            continue
        sa, sb = size[rv], size[b]
        eff -= (sa >= min_sp) + (sb >= min_sp)
        eff += sa + sb >= min_sp
        if sa < sb:
            parent[rv] = b
            size[b] = sa + sb
            rv = b
        else:
            parent[b] = rv
            size[rv] = sa + sb
    return eff


@njit(cache=True, nogil=True)
def _expand(indptr, indices, nodes, initial, in_mask, rim, max_exp, min_sp, rim_close):
    """Eq. 4-5 (with optional rim closing): the final region, its effective parts and x.

    Without rim closing the answer comes from :func:`_expand_rings`; the step-by-step loop
    below (grow, then search the rest of the mask) is the rim-closing path only."""
    if not rim_close:
        return _expand_rings(indptr, indices, nodes, initial, in_mask, max_exp, min_sp)
    region = initial.copy()
    parts = _parts(indptr, indices, nodes, region, in_mask, min_sp)
    x = 0
    rim_ok = in_mask & rim
    while parts < 2 and x < max_exp:
        if rim_close:  # first grow along the rim only: it closes the edge's open ends
            along = _grow_in(indptr, indices, nodes, region, rim_ok)
            if along.sum() > region.sum():
                q = _parts(indptr, indices, nodes, along, in_mask, min_sp)
                if q >= 2:
                    return along, q, x + 1
        grown = _grow_in(indptr, indices, nodes, region, in_mask)
        if grown.sum() == region.sum():  # nothing left to grow into
            break
        region = grown
        x += 1
        parts = _parts(indptr, indices, nodes, region, in_mask, min_sp)
    return region, parts, x


@njit(cache=True, nogil=True)
def components(indptr, indices, active):
    """Connected components of the subgraph of a CSR adjacency induced by ``active`` nodes.

    Parameters
    ----------
    indptr, indices : int64 ndarrays
        CSR structure of a symmetric adjacency matrix with n nodes.
    active : (n,) bool ndarray

    Returns
    -------
    comp : (n,) int64 ndarray
        Component 0..k-1 of each active node (numbered by smallest node), -1 if inactive.
    k : int
    """
    n = active.shape[0]
    comp = np.full(n, -1, np.int64)
    stack = np.empty(n, np.int64)
    k = 0
    for s in range(n):
        if not active[s] or comp[s] >= 0:
            continue
        comp[s] = k
        stack[0] = s
        top = 1
        while top > 0:
            top -= 1
            v = stack[top]
            for e in range(indptr[v], indptr[v + 1]):
                u = indices[e]
                if active[u] and comp[u] < 0:
                    comp[u] = k
                    stack[top] = u
                    top += 1
        k += 1
    return comp, k
