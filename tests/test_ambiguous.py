from __future__ import annotations

import numpy as np
import pytest

from wastseg.ambiguous import ambiguous_regions, score
from wastseg.params import AmbiguousParams, SlicParams
from wastseg.superpixels import superpixels

H, W = 60, 100


def _blob():
    """One local mask (two touching boxes, left and right of x = 50) and its superpixels."""
    rng = np.random.default_rng(0)
    rgb = np.clip(110 + rng.normal(0, 3, (H, W, 3)), 0, 255).astype(np.uint8)
    depth = np.full((H, W), 1.15, np.float32)
    depth[:, 50:] = 1.12
    local = np.zeros((H, W), np.int32)
    local[5:55, 5:95] = 1
    return superpixels(rgb, depth, local, SlicParams(px_per_superpixel=40, depth_weight=2.0))


def _line(x: int = 50) -> np.ndarray:
    e = np.zeros((H, W), bool)
    e[8:52, x] = True
    return e


def test_score_known_answers() -> None:
    assert score(200, 1000, 0, True) == 1.0
    assert score(200, 1000, 2, True) == pytest.approx(0.64)
    assert score(200, 1000, 2, True, "multiplier") == pytest.approx(1.6)
    assert score(200, 1000, 0, True, "multiplier") == 0.0  # why the exponent reading
    assert score(200, 1000, 3, False) == 0.0
    assert score(1200, 1000, 1, True) == 0.0


def test_score_errors() -> None:
    with pytest.raises(ValueError, match="`mask_area_px` must be positive"):
        score(1, 0, 1, True)
    with pytest.raises(ValueError, match="`form` must be 'exponent' or 'multiplier'"):
        score(1, 10, 1, True, "power")


def test_an_inner_edge_across_the_blob_splits_it_into_two_bodies() -> None:
    sp = _blob()
    amb = ambiguous_regions(sp, _line(), AmbiguousParams())
    assert len(amb.regions) == 1
    r = amb.regions[0]
    assert r.accepted and r.split and r.parts == 2 and r.expansions == 0 and r.score == 1.0
    assert r.reason == "accepted: S=1.00 >= C=0.40 after 0 expansions"
    assert amb.n_bodies == 2
    assert set(np.unique(amb.bodies[10:50, 8:40])) == {1}
    assert set(np.unique(amb.bodies[10:50, 60:92])) == {2}
    assert amb.ambiguous[30, 50] and not amb.ambiguous[30, 20]
    assert np.array_equal(amb.borderline > 0, amb.ambiguous)  # here: the region is the band
    assert not (amb.ambiguous & (amb.bodies > 0)).any()


def test_no_edges_means_one_object() -> None:
    sp = _blob()
    amb = ambiguous_regions(sp, np.zeros((H, W), bool), AmbiguousParams())
    assert amb.regions == () and amb.n_bodies == 1
    assert np.array_equal(amb.bodies > 0, sp.labels > 0) and not amb.ambiguous.any()


def test_an_edge_that_cannot_split_is_rejected_after_expanding() -> None:
    sp = _blob()
    e = np.zeros((H, W), bool)
    e[28:32, 20:24] = True  # a blemish in the middle of the left box
    # 5: at the default 4 the fourth expansion leaves two 4-superpixel parts of this tiny box,
    # a split the score rejects (0.09 < 0.4); this test is about the no-split path
    amb = ambiguous_regions(sp, e, AmbiguousParams(shrink=False, min_part_superpixels=5))
    (r,) = amb.regions
    assert not r.split and not r.accepted and r.score == 0.0
    assert r.expansions == 4 and len(r.superpixels) > len(r.initial)
    assert r.reason.startswith("rejected: no split after 4 expansions")
    assert amb.n_bodies == 1 and not amb.ambiguous.any()


def test_expansion_closes_a_gapped_edge() -> None:
    sp = _blob()
    e = _line()
    e[18:42] = False  # the edge has a hole: the region does not cut the blob at x = 0
    amb = ambiguous_regions(sp, e, AmbiguousParams(shrink=False))
    accepted = [r for r in amb.regions if r.accepted]
    assert accepted and all(r.expansions >= 1 for r in accepted) and amb.n_bodies == 2
    assert all(0.4 <= r.score < 1.0 for r in accepted)


def test_threshold_c_and_the_multiplier_form() -> None:
    sp = _blob()
    e = _line()
    e[18:42] = False
    strict = ambiguous_regions(sp, e, AmbiguousParams(shrink=False, score_threshold=0.99))
    assert not any(r.accepted for r in strict.regions) and strict.n_bodies == 1
    assert all("rejected: S=" in r.reason for r in strict.regions if r.split)
    mult = ambiguous_regions(sp, _line(), AmbiguousParams(score_form="multiplier"))
    assert not mult.regions[0].accepted and mult.regions[0].score == 0.0  # y = 0


def test_shrinking_recovers_a_region_that_swallowed_the_blob() -> None:
    sp = _blob()
    e = _line().copy()
    e[8:52, 49] = True  # dense along the boundary
    ys, xs = sp.xy[:, 1].round().astype(int), sp.xy[:, 0].round().astype(int)
    e[ys, xs] = True  # one noisy edge pixel in every superpixel: all are borderline
    grown = ambiguous_regions(sp, e, AmbiguousParams(shrink=False))
    assert len(grown.regions) == 1 and not grown.regions[0].accepted
    shrunk = ambiguous_regions(sp, e, AmbiguousParams(shrink=True))
    (r,) = shrunk.regions
    assert r.accepted and r.shrinks >= 1 and "shrink" in r.reason and shrunk.n_bodies == 2


def test_small_parts_join_the_ambiguous_set() -> None:
    sp = _blob()
    e = _line()
    e[8:52, 88] = True  # a second cut close to the right border: a sliver of a few superpixels
    e[8, 50:89] = True  # joined to the first: one borderline region
    amb = ambiguous_regions(sp, e, AmbiguousParams(min_part_superpixels=12))
    assert len(amb.regions) == 1 and amb.regions[0].accepted
    assert amb.n_bodies == 2
    assert amb.ambiguous[30, 93]  # the sliver right of x = 88 is not a body


def test_inner_edges_shape_error() -> None:
    with pytest.raises(ValueError, match=r"`inner_edges` \(shape \(60, 99\)\)"):
        ambiguous_regions(_blob(), np.zeros((H, W - 1), bool), AmbiguousParams())


def test_rim_closing_reaches_the_contour_without_swallowing() -> None:
    sp = _blob()
    e = np.zeros((H, W), bool)
    e[14:46, 50] = True  # stops ~9 px short of the contour at both ends
    (rim,) = ambiguous_regions(sp, e, AmbiguousParams(rim_close=True, shrink=False)).regions
    (full,) = ambiguous_regions(sp, e, AmbiguousParams(rim_close=False, shrink=False)).regions
    assert rim.accepted and full.accepted and rim.expansions == full.expansions == 1
    assert len(rim.superpixels) < len(full.superpixels) and rim.score > full.score
    assert set(rim.initial) < set(rim.superpixels) < set(full.superpixels)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_effective_parts_match_scipy_components(seed: int) -> None:
    import scipy.sparse as sps
    from scipy.sparse.csgraph import connected_components

    from wastseg.ambiguous import _parts

    rng = np.random.default_rng(seed)
    n = 300
    a = sps.random(n, n, density=0.006, random_state=seed, format="csr")
    a = ((a + a.T) > 0).astype(np.int8).tocsr()
    a.sort_indices()
    nodes = np.sort(rng.choice(n, 220, replace=False))  # the local mask
    in_mask = np.zeros(n, bool)
    in_mask[nodes] = True
    removed = rng.random(n) < 0.2
    keep = np.flatnonzero(in_mask & ~removed)
    _, comp = connected_components(a[keep][:, keep], directed=False)
    sizes = np.bincount(comp)
    assert (sizes == 1).any() and (sizes >= 4).any()  # isolated nodes and real parts
    indptr, indices = a.indptr.astype(np.int64), a.indices.astype(np.int64)
    for min_sp in (1, 2, 4):
        want = int((sizes >= min_sp).sum())
        assert _parts(indptr, indices, nodes, removed, in_mask, min_sp) == want


def _stone_on_plank():
    """A 40 x 50 px stone lying on a larger plank: one local mask, the stone 3 cm higher."""
    h, w = 90, 130
    rng = np.random.default_rng(1)
    rgb = np.clip(110 + rng.normal(0, 3, (h, w, 3)), 0, 255).astype(np.uint8)
    depth = np.full((h, w), 1.15, np.float32)
    depth[25:65, 40:90] = 1.12
    local = np.zeros((h, w), np.int32)
    local[5:85, 5:125] = 1
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=40, depth_weight=2.0))
    ring = np.zeros((h, w), bool)
    ring[25:65, 40] = ring[25:65, 89] = ring[25, 40:90] = ring[64, 40:90] = True
    left, right = ring.copy(), ring.copy()
    left[:, 58:] = False  # the stone's outline is seen as two arcs with gaps at top and bottom
    right[:, :72] = False
    return sp, left | right


def test_a_broken_outline_is_evaluated_jointly() -> None:
    sp, arcs = _stone_on_plank()
    kw = dict(max_expansions=1, shrink=False, rim_close=False)
    alone = ambiguous_regions(sp, arcs, AmbiguousParams(**kw, joint=False))
    assert len(alone.regions) == 2 and not any(r.accepted for r in alone.regions)
    assert alone.n_bodies == 1
    both = ambiguous_regions(sp, arcs, AmbiguousParams(**kw))
    *first, joint = both.regions
    assert [r.accepted for r in first] == [False, False]  # each arc alone still fails
    assert joint.accepted and joint.parts == 2 and joint.id == 3
    assert joint.reason.startswith("joint of regions 1, 2: accepted: S=")
    assert set(joint.initial) == set(first[0].initial) | set(first[1].initial)
    assert both.n_bodies == 2
    stone, plank = both.bodies[45, 65], both.bodies[10, 10]
    assert stone and plank and stone != plank
    assert both.borderline.max() == 2  # the joint region has no pixels of its own there
