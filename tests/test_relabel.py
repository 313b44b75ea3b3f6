from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import ndimage as ndi

from wastseg.ambiguous import ambiguous_regions
from wastseg.params import AmbiguousParams, RefineParams, RelabelParams, SlicParams
from wastseg.relabel import SPREAD_STRIDE, _body_spreads, consecutive, refine, relabel
from wastseg.superpixels import superpixels

H, W = 60, 100
STEP_X = 53  # the true boundary; the inner edge is drawn at x = 50, off by 3 px


def _scene():
    rng = np.random.default_rng(0)
    rgb = np.clip(110 + rng.normal(0, 3, (H, W, 3)), 0, 255).astype(np.uint8)
    depth = np.full((H, W), 1.15, np.float32)
    depth[:, STEP_X:] = 1.11  # 40 mm higher on the right
    local = np.zeros((H, W), np.int32)
    local[5:55, 5:95] = 1
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=40, depth_weight=0.0))
    e = np.zeros((H, W), bool)
    e[8:52, 48:52] = True
    amb = ambiguous_regions(sp, e, AmbiguousParams())
    return sp, amb, e


def _made_ambiguous(sp, amb, which: np.ndarray):  # noqa: ANN001, ANN202
    """``amb`` with the superpixels ``which`` (bool per superpixel) moved from their bodies to
    the ambiguous set, layers included."""
    sp_amb = amb.sp_ambiguous | which
    sp_body = np.where(which, 0, amb.sp_body).astype(np.int32)
    lut_a, lut_b = np.r_[False, sp_amb], np.r_[0, sp_body]
    return dataclasses.replace(
        amb,
        sp_ambiguous=sp_amb,
        sp_body=sp_body,
        ambiguous=lut_a[sp.labels],
        bodies=lut_b[sp.labels].astype(np.int32),
    )


def test_ambiguous_pixels_go_to_the_body_of_their_depth() -> None:
    sp, amb, _ = _scene()
    assert amb.n_bodies == 2 and amb.ambiguous.any()
    labels = relabel(sp, amb, RelabelParams())
    fg = sp.labels > 0
    assert np.array_equal(labels > 0, fg)
    band = amb.ambiguous
    truth = np.where(np.arange(W)[None, :] < STEP_X, 1, 2) * np.ones((H, 1), int)
    left_body = int(np.bincount(labels[10:50, 10:20].ravel()).argmax())
    truth = np.where(truth == 1, left_body, 3 - left_body)
    assert (labels[band] == truth[band]).mean() > 0.97  # depth decides, not the edge line
    assert np.array_equal(labels[~band & fg], amb.bodies[~band & fg])  # bodies keep theirs


def test_without_depth_weight_position_decides() -> None:
    sp, amb, _ = _scene()
    labels = relabel(sp, amb, RelabelParams(w_depth=0.0, w_lab=0.0, w_xy=1.0))
    band = amb.ambiguous
    right = labels[30, 60]
    ys, xs = np.nonzero(band & (labels == right))
    assert xs.min() >= 45  # near the right bodies' superpixels
    assert (labels[band] == right).mean() < 0.9


def test_region_normalisation_gives_the_same_clear_answer() -> None:
    sp, amb, _ = _scene()
    fixed = relabel(sp, amb, RelabelParams())
    region = relabel(sp, amb, RelabelParams(normalisation="region"))
    assert (fixed == region).mean() > 0.99


def test_edge_bounded_pieces_touching_no_body_become_objects() -> None:
    sp, amb, e = _scene()
    # a pocket of superpixels inside the right body, made ambiguous and fenced by edges
    cx, cy = sp.xy[:, 0], sp.xy[:, 1]
    inside = (cx > 70) & (cx < 84) & (cy > 20) & (cy < 40)
    amb2 = _made_ambiguous(sp, amb, inside)
    pocket = amb2.ambiguous & ~amb.ambiguous
    fence = pocket & ~ndi.binary_erosion(pocket)  # edges round the pocket's rim
    new = relabel(sp, amb2, RelabelParams(new_body_px=50), inner_edges=e | fence)
    assert new.max() == amb.n_bodies + 1
    assert (new[pocket] == new.max()).mean() > 0.3  # the rim is shared out as usual
    off = relabel(sp, amb2, RelabelParams(new_body_px=0), inner_edges=e | fence)
    assert off.max() == amb.n_bodies and np.all(off[pocket] == off[30, 90])


def test_relabel_errors() -> None:
    sp, amb, _ = _scene()
    with pytest.raises(ValueError, match="relabel weights w_lab, w_depth and w_xy are all 0"):
        relabel(sp, amb, RelabelParams(w_lab=0.0, w_depth=0.0, w_xy=0.0))
    other = superpixels(
        np.zeros((H, W, 3), np.uint8),
        np.ones((H, W), np.float32),
        np.ones((H, W), np.int32),
        SlicParams(px_per_superpixel=500),
    )
    with pytest.raises(ValueError, match=r"`amb` describes \d+ superpixels"):
        relabel(other, amb, RelabelParams())
    with pytest.raises(ValueError, match=r"`inner_edges` \(shape \(60, 99\)\)"):
        relabel(sp, amb, RelabelParams(), inner_edges=np.zeros((H, W - 1), bool))


def test_refine_gives_isolated_fragments_their_surroundings_label() -> None:
    lab = np.zeros((20, 30), np.int32)
    lab[2:18, 2:14] = 5
    lab[2:18, 14:28] = 9
    lab[8:11, 6:9] = 9  # a stray island of 9 inside 5 (not 9's largest piece)
    lab[15:17, 20:22] = 7  # a 4 px object inside 9
    out = refine(lab, RefineParams(min_fragment_px=10))
    assert out[9, 7] == out[5, 5] and out[16, 21] == out[5, 20]
    assert set(np.unique(out)) == {0, 1, 2}  # consecutive, in raster order
    assert out[5, 5] == 1 and out[5, 20] == 2
    assert np.array_equal(out > 0, lab > 0)
    keep = refine(lab, RefineParams(min_fragment_px=0))
    assert keep[16, 21] != keep[5, 20]  # a lone main body is kept when small is allowed
    assert keep[9, 7] == keep[5, 5]  # the island is still not 9's main body


def test_a_large_cut_off_piece_becomes_an_object_of_its_own() -> None:
    lab = np.zeros((40, 60), np.int32)
    lab[2:38, 2:30] = 5
    lab[2:38, 30:58] = 9
    lab[10:20, 8:18] = 9  # 100 px of 9 inside 5: pixels given to a body they do not touch
    lab[25:29, 8:12] = 9  # 16 px: a fragment as before
    out = refine(lab, RefineParams())
    assert len({out[15, 12], out[5, 5], out[5, 40]}) == 3  # the large piece is an object
    assert out[26, 9] == out[5, 5]  # the small one joins its surroundings
    assert set(np.unique(out)) == {0, 1, 2, 3} and np.array_equal(out > 0, lab > 0)
    paper = refine(lab, RefineParams(keep_piece_px=0))
    assert paper[15, 12] == paper[5, 5] and set(np.unique(paper)) == {0, 1, 2}
    assert refine(lab, RefineParams(keep_piece_px=101))[15, 12] == out[5, 5]


def test_refine_keeps_a_fragment_with_no_labelled_neighbour() -> None:
    lab = np.zeros((10, 20), np.int32)
    lab[1:4, 1:4] = 3
    lab[6:9, 12:19] = 3  # two separate pieces of one label, apart
    out = refine(lab, RefineParams(min_fragment_px=0))
    assert out[2, 2] == out[7, 15] == 1


def test_consecutive_known_answer() -> None:
    lab = np.array([[0, 7, 7], [3, 0, 9], [3, 9, 9]])
    assert consecutive(lab).tolist() == [[0, 1, 1], [2, 0, 3], [2, 3, 3]]


def test_refine_error() -> None:
    with pytest.raises(ValueError, match="`labels` must be a 2-D integer image"):
        refine(np.zeros((4, 4), float), RefineParams())


@pytest.mark.parametrize("seed", [0, 1, 2, 5, 6, 7])
def test_new_bodies_equal_the_opencv_formulation(seed: int) -> None:
    """The compiled pieces match connected components, a body dilation and a lookup."""
    import cv2

    from wastseg.params import RelabelParams
    from wastseg.relabel import CROSS, _new_bodies

    rng = np.random.default_rng(seed)
    h, w = 90, 120
    blobs = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 3.0)
    ambiguous = blobs > np.quantile(blobs, 0.45)
    edges = rng.random((h, w)) < 0.02
    bodies = np.where(~ambiguous & (rng.random((h, w)) < 0.3), 3, 0).astype(np.int32)
    bodies[:, :75] = 0
    out = np.where(ambiguous, 0, bodies).astype(np.int32)
    p = RelabelParams(new_body_px=40)
    # reference: OpenCV components, the body test by dilation, ids in component order
    cut = ambiguous & ~cv2.dilate(edges.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    n, pieces = cv2.connectedComponents(cut.view(np.uint8), connectivity=4)
    size = np.bincount(pieces.ravel(), minlength=n)
    size[0] = 0
    size[pieces[cv2.dilate((bodies > 0).view(np.uint8), CROSS).view(bool)]] = 0
    big = np.flatnonzero(size >= p.new_body_px)
    want = out.copy()
    lut = np.zeros(n, np.int32)
    lut[big] = 5 + np.arange(big.size, dtype=np.int32)
    take = lut[pieces]
    np.copyto(want, take, where=take > 0)
    got = out.copy()
    _new_bodies(got, ambiguous, edges, bodies, 4, p)
    assert big.size >= 2 and (size[1:] > 0).sum() > big.size  # some pieces kept, some not
    np.testing.assert_array_equal(got, want)


def test_a_piece_far_in_depth_from_every_body_becomes_an_object() -> None:
    # a low stone seen beside a plank: its superpixels are ambiguous, it touches the plank's
    # body, no edge fences it; depth alone says it is no part of the plank
    rng = np.random.default_rng(0)
    rgb = np.clip(110 + rng.normal(0, 3, (H, W, 3)), 0, 255).astype(np.uint8)
    depth = np.full((H, W), 1.12, np.float32)
    depth[18:42, 66:90] = 1.15  # 30 mm lower than the plank round it
    local = np.zeros((H, W), np.int32)
    local[5:55, 5:95] = 1
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=40, depth_weight=2.0))
    amb = ambiguous_regions(sp, np.zeros((H, W), bool), AmbiguousParams())
    assert amb.n_bodies == 1
    low = (sp.depth_mm > 1135.0) & (sp.xy[:, 0] > 60)
    amb2 = _made_ambiguous(sp, amb, low)
    none = np.zeros((H, W), bool)
    on = relabel(sp, amb2, RelabelParams(new_body_step_mm=10.0), inner_edges=none)
    assert on.max() == 2 and (on[22:38, 70:86] == 2).all()  # the stone's core, whole
    assert np.all(on[~amb2.ambiguous & (sp.labels > 0)] == 1)  # the plank keeps its own
    off = relabel(sp, amb2, RelabelParams(new_body_step_mm=0.0), inner_edges=none)
    assert off.max() == 1
    deep = relabel(sp, amb2, RelabelParams(new_body_step_mm=40.0), inner_edges=none)
    assert deep.max() == 1  # 30 mm is not 40


def test_a_thin_depth_off_band_is_a_rim_not_an_object() -> None:
    rng = np.random.default_rng(0)
    rgb = np.clip(110 + rng.normal(0, 3, (H, W, 3)), 0, 255).astype(np.uint8)
    depth = np.full((H, W), 1.12, np.float32)
    depth[10:50, 60:64] = 1.15  # a 4 px band 30 mm off: a smeared step, ~2 thick
    local = np.zeros((H, W), np.int32)
    local[5:55, 5:95] = 1
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=40, depth_weight=2.0))
    amb = ambiguous_regions(sp, np.zeros((H, W), bool), AmbiguousParams())
    band = (sp.xy[:, 0] > 54) & (sp.xy[:, 0] < 70)
    amb2 = _made_ambiguous(sp, amb, band)
    p = RelabelParams(new_body_step_mm=10.0, new_body_px=50)
    assert relabel(sp, amb2, p, inner_edges=np.zeros((H, W), bool)).max() == 1


def _flat_plank(rgb: np.ndarray):  # noqa: ANN202
    """One flat plank of colours ``rgb`` (no depth cue anywhere), one body, with the
    superpixels of its right part (x > 58, 10 < y < 50) made ambiguous."""
    depth = np.full((H, W), 1.12, np.float32)
    local = np.zeros((H, W), np.int32)
    local[5:55, 5:95] = 1
    sp = superpixels(rgb, depth, local, SlicParams(px_per_superpixel=40))
    amb = ambiguous_regions(sp, np.zeros((H, W), bool), AmbiguousParams())
    assert amb.n_bodies == 1
    x, y = sp.xy[:, 0], sp.xy[:, 1]
    return sp, _made_ambiguous(sp, amb, (x > 58) & (y > 10) & (y < 50))


def _stone_in_plank(noise: float, stone_rgb: tuple[int, int, int]):  # noqa: ANN202
    """A plank of one grey (pixel noise ``noise``) with a stone of colour ``stone_rgb`` at the
    plank's own height; the stone and a ring of plank round it ambiguous."""
    rng = np.random.default_rng(0)
    rgb = np.clip(120 + rng.normal(0, noise, (H, W, 3)), 0, 255).astype(np.uint8)
    rgb[18:42, 66:90] = stone_rgb
    return _flat_plank(rgb)


def test_a_piece_unlike_its_body_in_colour_becomes_an_object() -> None:
    # a stone wedged beside a brick of its own height: depth sees one surface, colour two
    sp, amb = _stone_in_plank(3.0, (70, 80, 150))
    none = np.zeros((H, W), bool)
    p = RelabelParams(new_body_step_mm=0.0)  # the colour test alone
    on = relabel(sp, amb, p, inner_edges=none)
    assert on.max() == 2 and (on[22:38, 70:86] == 2).all()  # the stone's core, whole
    assert (on[18:42, 66:90] == 2).mean() > 0.9
    plank = (sp.labels > 0) & (on != 2)
    assert np.all(on[plank] == 1)
    assert (on == 2).sum() < 1.25 * 24 * 24  # its blurred rim at most; the plank ring is not
    off = relabel(sp, amb, dataclasses.replace(p, new_body_lab=0.0), inner_edges=none)
    assert off.max() == 1
    far = relabel(sp, amb, dataclasses.replace(p, new_body_lab=90.0), inner_edges=none)
    assert far.max() == 1  # the stone is ~60 LAB from the plank, not 90


def test_a_textured_body_keeps_its_own_colours() -> None:
    # a grained or printed surface (colour blobs ~6 px across): its pixels stray from their
    # superpixels' means by more than new_body_lab; the spread bound keeps them in the body
    rng = np.random.default_rng(0)
    blobs = np.stack([ndi.gaussian_filter(rng.normal(0, 1, (H, W)), 3.0) for _ in range(3)], -1)
    sp, amb = _flat_plank(np.clip(120 + 30 * blobs / blobs.std(), 0, 255).astype(np.uint8))
    none = np.zeros((H, W), bool)
    p = RelabelParams(new_body_step_mm=0.0)
    assert relabel(sp, amb, p, inner_edges=none).max() == 1
    ungated = relabel(sp, amb, dataclasses.replace(p, new_body_lab_spread=0.0), inner_edges=none)
    assert ungated.max() > 1  # without the spread bound its own pattern is cut out


def test_body_spreads_equal_numpy() -> None:
    rng = np.random.default_rng(3)
    bodies = rng.integers(0, 4, (20, 30)).astype(np.int32)
    bodies[bodies == 2] = 0  # body 2 has no pixel
    lab = rng.normal(50, 20, (20, 30, 3)).astype(np.float32)
    got = _body_spreads(bodies, lab, np.ones(4, bool))
    assert got[0] == 0 and got[2] == 0
    k = SPREAD_STRIDE
    for b in (1, 3):
        v = lab[::k, ::k][bodies[::k, ::k] == b].astype(np.float64)
        assert got[b] == pytest.approx(np.sqrt(v.var(axis=0).sum()), rel=1e-9)
    some = _body_spreads(bodies, lab, np.array([False, False, False, True]))
    assert some[1] == 0 and some[3] == got[3]  # only the bodies asked for


@pytest.mark.parametrize("seed", range(6))
def test_nearest_search_equals_trying_every_candidate(seed: int) -> None:
    """The bounded search of Eq. 8 gives exactly the scan over all candidates in index order,
    ties (to the lower index) included: values are coarse so that ties happen."""
    from wastseg.relabel import _nearest

    rng = np.random.default_rng(seed)
    n_sp, k, m = 40, 4, 400
    sp_lab = rng.integers(0, 2, (n_sp, 3)).astype(np.float32) * 5
    sp_dep = rng.integers(0, 4, n_sp).astype(np.float32) * 10 + 1000
    spread = [4, 16][seed % 2]  # candidates in one or two bands, or in many
    sp_xy = rng.integers(0, 8, (n_sp, 2)).astype(np.float32) * spread
    sp_step = rng.choice([4.0, 4.0, 6.0], n_sp).astype(np.float32)
    cands = [np.sort(rng.choice(n_sp, rng.integers(1, 15), replace=False)) for _ in range(k)]
    cand_ptr = np.r_[0, np.cumsum([c.size for c in cands])].astype(np.int64)
    cand = np.concatenate(cands).astype(np.int64)
    pix_comp = np.sort(rng.integers(0, k, m)).astype(np.int64)
    lab = rng.integers(0, 2, (m, 3)).astype(np.float32) * 5
    dep = rng.integers(0, 4, m).astype(np.float32) * 10 + 1000
    lo, hi = (0, 8) if seed % 2 == 0 else (-1, 9)  # odd seeds: some pixels beyond every band
    xy = rng.integers(lo, hi, (m, 2)).astype(np.float32) * spread
    s_lab = np.full(k, 10.0, np.float32)
    s_dep = np.full(k, 10.0, np.float32)
    s_xy = np.where(rng.random(k) < 0.5, 0.0, 5.0).astype(np.float32)
    w = (np.float32(4.0), np.float32(6.0), np.float32(3.0 if seed < 5 else 0.0))  # 0: no bound
    got = _nearest(pix_comp, lab, dep, xy, cand_ptr, cand, sp_lab, sp_dep, sp_xy, sp_step,
                   s_lab, s_dep, s_xy, *w)  # fmt: skip
    wsum = w[0] + w[1] + w[2]
    ties = 0
    for t in range(m):
        c = pix_comp[t]
        ids = cand[cand_ptr[c] : cand_ptr[c + 1]]
        d_lab = np.sqrt(((lab[t] - sp_lab[ids]) ** 2).sum(1)) / s_lab[c]
        d_dep = np.abs(dep[t] - sp_dep[ids]) / s_dep[c]
        sxy = s_xy[c] if s_xy[c] > 0 else sp_step[ids]
        d_xy = np.sqrt(((xy[t] - sp_xy[ids]) ** 2).sum(1)) / sxy
        d = (w[0] * d_lab + w[1] * d_dep + w[2] * d_xy) / wsum
        assert got[t] == ids[np.argmin(d)]  # argmin: the first (lowest index) of equal ones
        ties += int((d == d.min()).sum() > 1)
    assert ties > 0  # the data did test the tie rule
