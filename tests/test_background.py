"""wastseg.background: GMM and plane background models, foreground and local masks."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from wastseg.background import (
    FIT_FIELDS,
    Foreground,
    GmmModel,
    PlaneModel,
    back_project,
    fit_gmm,
    fit_plane,
    foreground,
)
from wastseg.errors import BackgroundError
from wastseg.params import BackgroundParams, Params
from wastseg.types import MM_PER_M, Frame, Intrinsics

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
MOSD = DATA / "mosd-learn"
MOSD_INTRINSICS = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)

H, W = 60, 80
K = Intrinsics.default_for(W, H)
BELT_M = 1.2


def frame(depth: np.ndarray, i: int = 0, k: Intrinsics = K) -> Frame:
    rgb = np.zeros((*depth.shape, 3), np.uint8)
    return Frame(rgb, depth.astype(np.float32), k, i, f"test-{i}")


def belt_frames(n: int, sigma_mm: float = 1.0, seed: int = 0, base=BELT_M) -> list[Frame]:
    rng = np.random.default_rng(seed)
    base = np.broadcast_to(np.asarray(base, np.float64), (H, W))
    return [frame(base + rng.normal(0, sigma_mm / MM_PER_M, (H, W)), i) for i in range(n)]


def noisy(depth: np.ndarray, sigma_mm: float = 1.0, seed: int = 99) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (depth + rng.normal(0, sigma_mm / MM_PER_M, depth.shape)).astype(np.float32)


def box_mask(rows: slice, cols: slice, shape=(H, W)) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[rows, cols] = True
    return m


def within_a_pixel(mask: np.ndarray, truth: np.ndarray) -> bool:
    """Every disagreement lies on the truth's outline (within one pixel of it)."""
    ring = ndimage.binary_dilation(truth) & ~ndimage.binary_erosion(truth)
    return bool(((mask ^ truth) & ~ring).sum() == 0)


@pytest.fixture(scope="module")
def flat_model() -> GmmModel:
    return fit_gmm(belt_frames(20), BackgroundParams())


# -- GMM training ----------------------------------------------------------------------------


def _other_value(spec):  # noqa: ANN001, ANN202
    """A valid value of a BackgroundParams field other than its default."""
    if spec.choices:
        return next(c for c in spec.choices if c != spec.default)
    if spec.type is bool:
        return not spec.default
    far = spec.max if spec.default != spec.max else spec.min
    return spec.type(far) if spec.type is int else float(far)


def test_fit_fields_are_exactly_what_the_model_is_fitted_with() -> None:
    """A tuner keeps the model and searches the other background fields (wastseg.tune): so
    each field outside FIT_FIELDS must leave the fitted model unchanged, and each inside must
    change it (on a noisy belt that flaps between two depths and has invalid pixels)."""
    rng = np.random.default_rng(5)
    frames = []
    for i in range(40):
        d = BELT_M + rng.normal(0, 4 / MM_PER_M, (H, W))
        d[:, : W // 2] += 0.03 * (i % 3 == 0)  # a flap: a second component on the left
        d[rng.random((H, W)) < 0.05] = 0.0
        frames.append(frame(d, i))
    base = fit_gmm(frames, BackgroundParams())
    # values of the fit fields that matter on this belt (4 mm noise, 40 frames, a 30 mm flap)
    telling = dict(
        n_mixtures=1,
        history=5,
        match_sigma=1.0,
        init_sigma_mm=20.0,
        complexity_prior=0.2,
        min_sigma_mm=6.0,
    )
    assert set(telling) == set(FIT_FIELDS)
    for spec in BackgroundParams.specs():
        if spec.name == "mode":
            continue
        p = BackgroundParams(**{spec.name: telling.get(spec.name, _other_value(spec))})
        m = fit_gmm(frames, p)
        same = m.means_mm.shape == base.means_mm.shape and all(
            np.array_equal(getattr(m, a), getattr(base, a))
            for a in ("weights", "means_mm", "vars_mm2")
        )
        assert same == (spec.name not in FIT_FIELDS), spec.name


def test_constant_belt_gives_one_component_at_its_depth() -> None:
    depth = np.full((H, W), BELT_M, np.float32)
    model = fit_gmm([frame(depth, i) for i in range(10)], BackgroundParams())
    assert model.shape == (H, W) and model.n_mixtures == 3 and model.n_frames == 10
    np.testing.assert_array_equal(model.weights[0], 1.0)
    np.testing.assert_array_equal(model.weights[1:], 0.0)
    np.testing.assert_allclose(model.means_mm[0], BELT_M * MM_PER_M, rtol=1e-6)
    np.testing.assert_allclose(model.mean_depth(), BELT_M, rtol=1e-6)
    assert model.mean_depth().dtype == np.float32 and model.spread().dtype == np.float32


def test_spread_converges_to_the_belt_noise() -> None:
    rng, k = np.random.default_rng(1), Intrinsics.default_for(12, 12)
    depths = BELT_M + rng.normal(0, 2.0 / MM_PER_M, (300, 12, 12))
    model = fit_gmm((frame(d, i, k) for i, d in enumerate(depths)), BackgroundParams())
    assert abs(float(np.median(model.spread())) - 2.0) < 0.2
    assert np.abs(model.mean_depth() - BELT_M).max() < 0.6 / MM_PER_M


def flapping_belt_model() -> GmmModel:
    """A belt edge at 1215 mm that lifts to 1200 mm every third frame."""
    depths = [np.full((H, W), 1.2 + 0.015 * (i % 3 != 0), np.float32) for i in range(45)]
    return fit_gmm([frame(d, i) for i, d in enumerate(depths)], BackgroundParams())


def test_a_flapping_belt_learns_two_components() -> None:
    model = flapping_belt_model()
    np.testing.assert_allclose(model.weights[:2].sum(axis=0), 1.0, atol=1e-5)
    assert np.all(model.weights[1] > 0.25)
    np.testing.assert_allclose(model.means_mm[:2, 0, 0], [1215.0, 1200.0], atol=0.01)
    np.testing.assert_allclose(model.mean_depth(), 1.215, atol=1e-6)  # the dominant one


def test_invalid_depth_never_trains_the_model() -> None:
    frames = belt_frames(20)
    block = box_mask(slice(10, 30), slice(20, 50))
    rng = np.random.default_rng(5)
    training = []
    for f in frames:
        d = f.depth.copy()
        d[block] = 0  # never measured
        d[rng.random((H, W)) < 0.3] = 0  # random dropouts elsewhere
        training.append(frame(d, len(training)))
    model = fit_gmm(training, BackgroundParams())
    assert not model.observed()[block].any()
    assert model.observed()[~block].all()
    np.testing.assert_array_equal(model.weights[:, block], 0.0)
    np.testing.assert_array_equal(model.mean_depth()[block], 0.0)
    np.testing.assert_array_equal(model.spread()[block], 0.0)
    # No component anywhere learned the zeros.
    assert model.means_mm[model.weights > 0].min() > 1190.0
    # The unobserved block is not foreground by itself, even with an object over it ...
    scene = noisy(np.full((H, W), BELT_M))
    box = box_mask(slice(20, 45), slice(40, 70))
    scene[box] -= 0.030
    fg = foreground(frame(scene), model, BackgroundParams())
    assert not fg.mask[block].any()
    assert np.isnan(fg.height_mm[block]).all()
    # ... and the rest of the box is found: the dropouts did not poison the belt model.
    assert within_a_pixel(fg.mask, box & ~block)


# -- GMM foreground --------------------------------------------------------------------------


def test_box_10mm_above_a_flat_belt_is_exactly_the_box(flat_model: GmmModel) -> None:
    depth = noisy(np.full((H, W), BELT_M))
    box = box_mask(slice(20, 40), slice(25, 55))
    depth[box] -= 0.010
    fg = foreground(frame(depth), flat_model, BackgroundParams())
    assert fg.n_local == 1
    assert within_a_pixel(fg.mask, box)
    np.testing.assert_array_equal(fg.mask, fg.local_masks > 0)
    assert abs(float(np.median(fg.height_mm[box])) - 10.0) < 1.0
    assert abs(float(np.median(fg.height_mm[~box]))) < 1.0


def test_empty_belt_and_depth_behind_the_belt_are_never_foreground(flat_model) -> None:
    depth = noisy(np.full((H, W), BELT_M))
    depth[10:40, 10:40] += 0.050  # a dip or a hole in the belt: behind it
    fg = foreground(frame(depth), flat_model, BackgroundParams(min_area_px=0))
    assert fg.n_local == 0 and not fg.mask.any()
    assert float(np.nanmax(fg.height_mm[10:40, 10:40])) < -40.0


def test_foreground_must_clear_every_belt_component() -> None:
    model = flapping_belt_model()
    p = BackgroundParams(min_area_px=0, open_px=0, local_refit=False)
    for depth_mm, expected in [(1203.0, False), (1195.0, False), (1185.0, True)]:
        fg = foreground(frame(np.full((H, W), depth_mm / MM_PER_M)), model, p)
        assert fg.mask.all() == expected and fg.mask.any() == expected, depth_mm
    # Height is measured from the nearest belt component.
    fg = foreground(frame(np.full((H, W), 1.185)), model, p)
    np.testing.assert_allclose(fg.height_mm, 15.0, atol=0.01)


def test_hysteresis_keeps_a_low_rim_only_when_it_touches_a_blob(flat_model) -> None:
    depth = noisy(np.full((H, W), BELT_M), sigma_mm=0.3)
    box = box_mask(slice(20, 40), slice(20, 40))
    rim = box_mask(slice(20, 40), slice(40, 50))  # 6 mm, attached to the box
    lone = box_mask(slice(5, 15), slice(60, 76))  # 6 mm, on its own
    depth[box] -= 0.030
    depth[rim | lone] -= 0.006
    p = BackgroundParams(min_area_px=20, local_refit=False)
    fg = foreground(frame(depth), flat_model, p)
    assert fg.mask[rim].mean() > 0.95 and not fg.mask[lone].any()
    no_hyst = foreground(
        frame(depth), flat_model, BackgroundParams(min_area_px=20, low_height_mm=8)
    )
    assert no_hyst.mask[rim].mean() < 0.05


def sagging_scene() -> tuple[GmmModel, np.ndarray, np.ndarray, np.ndarray]:
    """A tilted belt; under load it sags by up to 6 mm round a 40 mm box with a 6 mm plank."""
    vv, uu = np.mgrid[0:H, 0:W]
    tilted = BELT_M + 0.0002 * uu + 0.0001 * vv
    model = fit_gmm(belt_frames(20, sigma_mm=0.5, base=tilted), BackgroundParams())
    sag = 0.006 * np.exp(-((uu - 30.0) ** 2 + (vv - 30.0) ** 2) / (2 * 30.0**2))
    box = box_mask(slice(20, 40), slice(20, 40))
    plank = box_mask(slice(25, 35), slice(40, 54))
    depth = tilted + sag
    depth[box] -= 0.040
    depth[plank] -= 0.006
    return model, noisy(depth, sigma_mm=0.5), box, plank


def test_local_refit_keeps_a_thin_plank_on_a_sagging_belt() -> None:
    model, depth, box, plank = sagging_scene()
    refit = foreground(frame(depth), model, BackgroundParams(min_area_px=20))
    plain = foreground(frame(depth), model, BackgroundParams(min_area_px=20, local_refit=False))
    assert refit.mask[plank].mean() > 0.9
    assert plain.mask[plank].mean() < 0.1
    assert refit.mask[box].mean() > 0.98 and plain.mask[box].mean() > 0.98
    assert not refit.mask[~(box | plank)].any()
    # The refitted belt is behind the model by about the sag (4-5 mm at the plank).
    assert 3.0 < float(np.median(refit.belt_offset_mm[plank])) < 6.0
    np.testing.assert_array_equal(plain.belt_offset_mm, 0.0)
    # Heights are measured against the refitted belt: the plank is ~6 mm high.
    assert abs(float(np.median(refit.height_mm[plank])) - 6.0) < 1.5


def test_invalid_holes_inside_a_blob_are_filled_others_not(flat_model) -> None:
    depth = noisy(np.full((H, W), BELT_M))
    box = box_mask(slice(15, 45), slice(15, 45))
    ring_obj = box_mask(slice(15, 45), slice(50, 78)) & ~box_mask(slice(22, 38), slice(57, 71))
    depth[box | ring_obj] -= 0.030
    inner = box_mask(slice(25, 30), slice(25, 30))  # depth-less, inside the box
    edge = box_mask(slice(35, 50), slice(20, 25))  # depth-less, reaching the belt
    depth[inner | edge] = 0
    holes_only = BackgroundParams(rim_fill=False, notch_fill=False)
    fg = foreground(frame(depth), flat_model, holes_only)
    assert fg.mask[inner].all()
    assert not fg.mask[edge & ~box].any() and not fg.mask[edge & box].any()
    assert not fg.mask[22:38, 57:71].any()  # belt seen through the ring: a real hole, kept
    assert np.isnan(fg.height_mm[inner]).all()
    no_fill = foreground(frame(depth), flat_model, dataclasses.replace(holes_only, max_hole_px=0))
    assert not no_fill.mask[inner].any()
    # The rim fill gives the open dropout's part on the box to the box (all but its middle
    # column, which has no valid neighbour within 2 px); its part on the belt stays belt.
    rim = foreground(frame(depth), flat_model, BackgroundParams(notch_fill=False))
    assert rim.mask[inner].all() and not rim.mask[22:38, 57:71].any()
    assert rim.mask[edge & box].mean() > 0.7 and not rim.mask[edge & ~box].any()
    # The notch fill takes the whole dropout: 5 px wide, and its outline is more the box's
    # (27 px) than the belt's (17 px); depth cannot say where the box ends inside it.
    notch = foreground(frame(depth), flat_model, BackgroundParams())
    assert notch.mask[edge].all() and not notch.mask[22:38, 57:71].any()


def test_opening_and_min_area_clean_the_local_masks(flat_model) -> None:
    depth = noisy(np.full((H, W), BELT_M))
    a, b = box_mask(slice(10, 40), slice(5, 30)), box_mask(slice(10, 40), slice(40, 70))
    speck = box_mask(slice(50, 54), slice(60, 64))
    depth[a | b | speck] -= 0.030
    depth[25, 30:40] -= 0.030  # a one-pixel bridge between the two boxes
    fg = foreground(frame(depth), flat_model, BackgroundParams())
    assert fg.n_local == 2 and not fg.mask[speck].any()
    assert fg.local_masks.dtype == np.int32
    assert set(np.unique(fg.local_masks)) == {0, 1, 2}
    assert fg.local_masks[20, 10] == 1 and fg.local_masks[20, 50] == 2  # raster order
    bridged = foreground(frame(depth), flat_model, BackgroundParams(open_px=0, min_area_px=0))
    assert bridged.n_local == 2  # the bridge joins a and b; the speck stays
    assert bridged.mask[speck].all()


def test_a_small_raised_part_is_kept_and_a_small_belt_bump_dropped(flat_model) -> None:
    """Below min_area_px, a component of min_raised_area_px or more survives when its median
    height reaches min_raised_height_mm (the visible tip of an occluded stone, 30 mm high), and
    not when it is a low bump of the belt (6 mm, with a 12 mm crest that seeds the hysteresis)."""
    depth = noisy(np.full((H, W), BELT_M))
    tip, bump = box_mask(slice(10, 18), slice(10, 18)), box_mask(slice(40, 50), slice(40, 50))
    depth[tip] -= 0.030
    depth[bump] -= 0.006
    depth[44:47, 44:47] -= 0.006
    p = BackgroundParams()
    assert 64 < p.min_area_px and p.min_raised_area_px <= 64
    fg = foreground(frame(depth), flat_model, p)
    assert fg.n_local == 1 and fg.mask[tip].mean() > 0.8 and not fg.mask[bump].any()
    by_area = foreground(frame(depth), flat_model, BackgroundParams(min_area_px=40))
    assert by_area.n_local == 2  # both pass an area filter alone: the height decides
    off = foreground(frame(depth), flat_model, BackgroundParams(min_raised_area_px=0))
    assert off.n_local == 0
    higher = foreground(frame(depth), flat_model, BackgroundParams(min_raised_height_mm=35.0))
    assert higher.n_local == 0  # the tip's 30 mm no longer reach
    assert Params.preset("paper").background.min_raised_area_px == 0


def test_a_large_depthless_region_away_from_blobs_is_an_object(flat_model) -> None:
    """A dark object returns no depth: a 12x14 px hole where the belt model saw depth is a
    local mask of its own, numbered in raster order with the raised blobs. Specks, thin
    dropout lines and a hole beside a blob (its rim or shadow) are not objects, nor is a hole
    where the belt was never measured."""
    depth = noisy(np.full((H, W), BELT_M))
    dark = box_mask(slice(5, 17), slice(40, 54))
    box = box_mask(slice(30, 45), slice(10, 25))
    depth[box] -= 0.030
    depth[dark] = 0.0
    depth[50:52, 40:42] = 0.0  # a speck
    depth[40, 40:75] = 0.0  # a one-pixel dropout line
    depth[30:45, 25:30] = 0.0  # a 5 px shadow beside the box
    p = BackgroundParams()
    assert p.depthless_min_px <= 12 * 14 - 2 * (12 + 14)  # the opened core of `dark`
    fg = foreground(frame(depth), flat_model, p)
    assert fg.n_local == 2
    assert fg.local_masks[dark].min() == 1 and fg.local_masks[box].max() == 2  # raster order
    assert (fg.local_masks == 1).sum() == dark.sum()  # grown back to the hole's outline
    assert not fg.mask[50:52, 40:42].any() and not fg.mask[40, 56:75].any()
    assert np.isnan(fg.height_mm[dark]).all()  # no height is invented
    off = foreground(frame(depth), flat_model, BackgroundParams(depthless_min_px=0))
    assert off.n_local == 1 and not off.mask[dark].any()
    bigger = foreground(frame(depth), flat_model, BackgroundParams(depthless_min_px=200))
    assert bigger.n_local == 1
    capped = foreground(frame(depth), flat_model, BackgroundParams(depthless_max_px=50))
    assert capped.n_local == 1
    # the same hole beside the box is the box's business (rim fill), not a new object
    beside = noisy(np.full((H, W), BELT_M))
    beside[box] -= 0.030
    beside[28:40, 25:39] = 0.0
    assert foreground(frame(beside), flat_model, p).n_local == 1
    # where the belt was never measured there is no evidence of an object
    unseen = [frame(np.where(dark, 0.0, f.depth), i) for i, f in enumerate(belt_frames(20))]
    blind = fit_gmm(unseen, BackgroundParams())
    assert foreground(frame(depth), blind, p).n_local == 1
    assert Params.preset("paper").background.depthless_min_px == 0


def test_foreground_result_is_read_only(flat_model) -> None:
    fg = foreground(frame(noisy(np.full((H, W), BELT_M))), flat_model, BackgroundParams())
    assert isinstance(fg, Foreground)
    for a in (fg.mask, fg.height_mm, fg.local_masks, fg.belt_offset_mm):
        assert not a.flags.writeable
    assert fg.height_mm.dtype == np.float32 and fg.mask.dtype == bool


@st.composite
def scenes(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    depth = np.full((H, W), BELT_M) + rng.normal(0, 0.001, (H, W))
    for _ in range(draw(st.integers(0, 4))):
        r, c = rng.integers(0, H - 5), rng.integers(0, W - 5)
        depth[r : r + rng.integers(4, 30), c : c + rng.integers(4, 30)] -= rng.uniform(0.002, 0.06)
    invalid = rng.random((H, W)) < draw(st.floats(0.0, 0.4))
    if draw(st.booleans()):
        r, c = rng.integers(0, H - 3), rng.integers(0, W - 3)
        invalid[r : r + rng.integers(2, 12), c : c + rng.integers(2, 12)] = True
    depth[invalid] = 0
    return depth.astype(np.float32)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    depth=scenes(),
    refit=st.booleans(),
    max_hole=st.sampled_from([0, 50, 1000]),
    steps=st.booleans(),
    rim_px=st.sampled_from([1, 3, 6]),
    side=st.sampled_from(["right", "left", "none"]),
)
def test_nothing_invalid_is_foreground_unless_an_interior_hole_or_a_rim(
    flat_model, depth, refit, max_hole, steps, rim_px, side
) -> None:
    # depthless_min_px 0: a depth-less region of 100+ px away from blobs is an object by
    # design (test_a_large_depthless_region_away_from_blobs_is_an_object); a 10 x 11 hole
    # of this strategy can be one
    p = BackgroundParams(
        local_refit=refit,
        max_hole_px=max_hole,
        open_px=0,
        min_area_px=0,
        edge_refine=steps,
        rim_px=rim_px,
        projector_side=side,
        depthless_min_px=0,
        notch_fill=False,  # reaches past rim_px by design (tests/test_notches.py)
    )
    plain = foreground(frame(depth), flat_model, dataclasses.replace(p, rim_fill=False))
    bad = plain.mask & (depth == 0)
    if max_hole == 0:
        assert not bad.any()
    # Without the rim fill, every depth-less foreground pixel lies in a hole enclosed by
    # measured foreground.
    assert not (bad & ~ndimage.binary_fill_holes(plain.mask & (depth > 0))).any()
    fg = foreground(frame(depth), flat_model, p)
    for f in (plain, fg):
        assert not (np.isfinite(f.height_mm) & (depth == 0)).any()
        np.testing.assert_array_equal(f.mask, f.local_masks > 0)
        assert sorted(np.unique(f.local_masks)) == list(range(f.n_local + 1))
        n, _ = cv2.connectedComponents(f.mask.view(np.uint8), connectivity=8)
        assert n - 1 == f.n_local  # local masks are the connected components
    # The rim fill only adds depth-less pixels to existing blobs, each within rim_px of a
    # measured pixel of its own blob: the same blobs (renumbered in raster order), none merged.
    assert fg.n_local == plain.n_local
    added = fg.mask & ~plain.mask
    assert not (added & (depth > 0)).any()
    pairs = np.unique(np.stack([plain.local_masks[plain.mask], fg.local_masks[plain.mask]]), axis=1)
    assert pairs.shape[1] == plain.n_local == len(set(pairs[1].tolist()))
    for i, j in pairs.T:
        own = (plain.local_masks == i) & (depth > 0)
        mine = added & (fg.local_masks == j)
        if mine.any():
            assert ndimage.distance_transform_edt(~own)[mine].max() <= rim_px + 1e-6


# -- foreground boundary ----------------------------------------------------------------------

#: A 60x80 crop of a 640x480 Kinect-class camera: shadows of the real width.
K570 = Intrinsics(570.3, 570.3, (W - 1) / 2, (H - 1) / 2, W, H)


@pytest.fixture(scope="module")
def quiet_model() -> GmmModel:
    return fit_gmm(belt_frames(20, sigma_mm=0.3), BackgroundParams())


def blurred(height_mm: np.ndarray, sigma_px: float = 0.9) -> np.ndarray:
    """Depth of a height field seen by a sensor whose correlation window blurs it."""
    depth = BELT_M - height_mm.astype(np.float64) / MM_PER_M
    return noisy(cv2.GaussianBlur(depth, (0, 0), sigma_px).astype(np.float32), sigma_mm=0.3)


def test_a_blurred_depth_step_is_cut_at_its_midpoint(quiet_model) -> None:
    box = box_mask(slice(20, 40), slice(25, 55))
    depth = blurred(np.where(box, 100.0, 0.0))  # a brick on end: a 10 cm step
    fg = foreground(frame(depth), quiet_model, BackgroundParams())
    assert within_a_pixel(fg.mask, box) and (fg.mask ^ box).sum() <= 4  # only the corners
    cols, rows = np.flatnonzero(fg.mask[30]), np.flatnonzero(fg.mask[:, 40])
    assert (cols[0], cols[-1], rows[0], rows[-1]) == (25, 54, 20, 39)
    # Without the step test the mask takes in the blur: 1-2 px of belt on every side.
    smeared = foreground(frame(depth), quiet_model, BackgroundParams(edge_refine=False))
    cols, rows = np.flatnonzero(smeared.mask[30]), np.flatnonzero(smeared.mask[:, 40])
    assert cols[0] <= 24 and cols[-1] >= 56 and rows[0] <= 18 and rows[-1] >= 41
    assert (smeared.mask ^ box).sum() > 100


def test_a_wall_seen_in_perspective_keeps_its_foot(quiet_model) -> None:
    """A 15 cm side face rising 25 mm/px (the camera looks at it obliquely) is object down to
    its foot; the slope term of the threshold keeps the blurred foot's belt pixel out."""
    vv, uu = np.mgrid[0:H, 0:W]
    true = box_mask(slice(15, 45), slice(20, 60))
    height = np.where(true, np.clip((uu - 19.5) * 25.0, 0.0, 150.0), 0.0)
    depth = blurred(height)
    fg = foreground(frame(depth), quiet_model, BackgroundParams())
    foot = [int(np.flatnonzero(fg.mask[r])[0]) for r in range(18, 42)]
    assert set(foot) == {20} and (fg.mask ^ true).sum() <= 4
    flat_rule = foreground(frame(depth), quiet_model, BackgroundParams(edge_blur_px=0.0))
    assert min(int(np.flatnonzero(flat_rule.mask[r])[0]) for r in range(18, 42)) == 19


def shadow_scene() -> tuple[np.ndarray, dict[str, np.ndarray], float]:
    """A 15 cm box; projector 7.5 cm to the camera's right: a shadow on the belt to its left,
    dropouts on its rims and one on the belt beside it."""
    depth = np.full((H, W), BELT_M, np.float32)
    parts = {
        "box": box_mask(slice(20, 40), slice(40, 60)),
        "shadow": box_mask(slice(20, 40), slice(35, 40)),  # on the belt
        "rim": box_mask(slice(20, 40), slice(40, 41))  # on the box: left column,
        | box_mask(slice(20, 40), slice(59, 60))  # right column,
        | box_mask(slice(20, 21), slice(44, 56)),  # top row
        "belt_drop": box_mask(slice(25, 35), slice(61, 62)),
    }
    depth[parts["box"]] = 1.05
    width = K570.fx * 0.075 * (1 / 1.05 - 1 / BELT_M)
    depth = noisy(depth, sigma_mm=0.3)
    depth[parts["shadow"] | parts["rim"] | parts["belt_drop"]] = 0
    return depth, parts, width


def test_rim_dropouts_join_the_object_and_its_shadow_stays_belt(quiet_model) -> None:
    depth, parts, width = shadow_scene()
    assert 5.0 < width < 5.2  # the 5 shadow columns
    scene = Frame(np.zeros((H, W, 3), np.uint8), depth, K570, 0, "shadow")
    fg = foreground(scene, quiet_model, BackgroundParams())
    assert fg.n_local == 1
    assert fg.mask[parts["rim"]].mean() > 0.8
    assert not fg.mask[parts["shadow"]].any() and not fg.mask[parts["belt_drop"]].any()
    assert (fg.mask ^ parts["box"]).sum() <= 12  # corners and the rim's ends
    # Votes alone give the shadow column next to the box to the box; the geometry keeps it.
    votes = foreground(scene, quiet_model, BackgroundParams(projector_side="none"))
    assert votes.mask[parts["shadow"]].sum() >= 10
    no_rim = foreground(scene, quiet_model, BackgroundParams(rim_fill=False))
    assert not no_rim.mask[parts["rim"]].any()
    # A projector on the left casts the mirrored shadow.
    mirrored = Frame(scene.rgb, np.ascontiguousarray(depth[:, ::-1]), K570, 1, "mirrored")
    left = foreground(mirrored, quiet_model, BackgroundParams(projector_side="left"))
    np.testing.assert_array_equal(left.mask, fg.mask[:, ::-1])


def test_rim_fill_never_merges_blobs_nor_leaves_detached_pixels(quiet_model) -> None:
    p = BackgroundParams(edge_refine=False, open_px=0, min_area_px=0, projector_side="none")
    # Two boxes with a depth-less gap of 3 px between them stay two.
    depth = noisy(np.full((H, W), BELT_M), sigma_mm=0.3)
    a, b = box_mask(slice(10, 50), slice(10, 35)), box_mask(slice(10, 50), slice(38, 60))
    depth[a | b] -= 0.04
    depth[10:50, 35:38] = 0
    fg = foreground(frame(depth), quiet_model, p)
    assert fg.n_local == 2
    grown = [ndimage.binary_dilation(fg.local_masks == i, np.ones((3, 3))) for i in (1, 2)]
    assert not (grown[0] & (fg.local_masks == 2)).any()
    # In a depth-less patch, the column left of a bar is too close to a second blob (3 px to
    # the bar's right) to join the bar; the column beyond it wins its vote and is far enough
    # from that blob, but would float free: neither is added (nor anything round the speck).
    depth = np.full((H, W), BELT_M, np.float32)
    depth[20:42, 36:58] = 0
    depth[28:33, 45] = BELT_M - 0.03  # the bar
    depth[30, 48] = BELT_M - 0.03  # the speck
    fg = foreground(frame(depth), quiet_model, dataclasses.replace(p, rim_px=2))
    plain = foreground(frame(depth), quiet_model, dataclasses.replace(p, rim_fill=False))
    assert fg.n_local == plain.n_local == 2
    np.testing.assert_array_equal(fg.local_masks, plain.local_masks)


# -- GMM persistence and errors ---------------------------------------------------------------


def test_save_load_round_trip_is_exact(tmp_path, flat_model) -> None:
    path = flat_model.save(tmp_path / "belt.npz")
    back = GmmModel.load(path)
    for name in ("weights", "means_mm", "vars_mm2"):
        np.testing.assert_array_equal(getattr(back, name), getattr(flat_model, name))
        assert getattr(back, name).dtype == np.float32
    assert back.n_frames == flat_model.n_frames and back.key == flat_model.key
    depth = noisy(np.full((H, W), BELT_M))
    depth[20:40, 20:50] -= 0.02
    a = foreground(frame(depth), flat_model, BackgroundParams())
    b = foreground(frame(depth), back, BackgroundParams())
    np.testing.assert_array_equal(a.local_masks, b.local_masks)
    np.testing.assert_array_equal(a.height_mm, b.height_mm)


def test_load_errors_name_the_file(tmp_path, flat_model) -> None:
    with pytest.raises(BackgroundError, match=r"missing\.npz: cannot read"):
        GmmModel.load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(BackgroundError, match=r"junk\.npz: not an \.npz background model"):
        GmmModel.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", weights=flat_model.weights)
    with pytest.raises(BackgroundError, match=r"other\.npz: not a wastseg GMM"):
        GmmModel.load(tmp_path / "other.npz")
    w, m, v = flat_model.weights, flat_model.means_mm, flat_model.vars_mm2
    common = {"format": np.array("wastseg.gmm"), "n_frames": np.array(3)}
    np.savez(tmp_path / "v9.npz", version=np.array(9), weights=w, means_mm=m, vars_mm2=v, **common)
    with pytest.raises(BackgroundError, match=r"v9\.npz: model version 9"):
        GmmModel.load(tmp_path / "v9.npz")
    np.savez(tmp_path / "part.npz", version=np.array(1), weights=w, **common)
    with pytest.raises(BackgroundError, match=r"part\.npz: missing entries \['means_mm', 'vars"):
        GmmModel.load(tmp_path / "part.npz")
    np.savez(
        tmp_path / "bad.npz",
        version=np.array(1),
        weights=w,
        means_mm=m[:, :5],
        vars_mm2=v,
        **common,
    )
    with pytest.raises(BackgroundError, match=r"bad\.npz: model arrays differ in shape"):
        GmmModel.load(tmp_path / "bad.npz")
    np.savez(
        tmp_path / "f64.npz",
        version=np.array(1),
        weights=w.astype(np.float64),
        means_mm=m,
        vars_mm2=v,
        **common,
    )
    with pytest.raises(BackgroundError, match=r"f64\.npz: `weights` must be \(K, H, W\) float32"):
        GmmModel.load(tmp_path / "f64.npz")


def test_model_validates_its_arrays() -> None:
    w = np.ones((1, 4, 4), np.float32)
    with pytest.raises(BackgroundError, match="`weights` must lie in"):
        GmmModel(w * 2, w, w, 1)
    with pytest.raises(BackgroundError, match="`vars_mm2` must be positive"):
        GmmModel(w, w, w * 0, 1)
    with pytest.raises(BackgroundError, match="`means_mm` contains NaN"):
        GmmModel(w, w * np.nan, w, 1)


def test_frame_of_another_size_is_a_one_line_error_naming_both(flat_model) -> None:
    small = frame(np.full((30, 40), BELT_M), k=Intrinsics.default_for(40, 30))
    with pytest.raises(
        BackgroundError, match=r"frame 'test-0' \(shape \(30, 40\)\) .* model \(shape \(60, 80\)\)"
    ):
        foreground(small, flat_model, BackgroundParams())


def test_fit_gmm_errors() -> None:
    with pytest.raises(BackgroundError, match="no training frames"):
        fit_gmm([], BackgroundParams())
    other = frame(np.full((30, 40), BELT_M), 7, Intrinsics.default_for(40, 30))
    with pytest.raises(BackgroundError, match=r"frame 1 'test-7' \(shape \(30, 40\)\) differs"):
        fit_gmm([belt_frames(1)[0], other], BackgroundParams())
    with pytest.raises(BackgroundError, match="no valid depth in 2 training frames"):
        fit_gmm([frame(np.zeros((H, W)), i) for i in range(2)], BackgroundParams())


def test_gmm_mode_without_a_model_is_an_error() -> None:
    with pytest.raises(BackgroundError, match="needs a trained GmmModel, got None"):
        foreground(frame(np.full((H, W), BELT_M)), None, BackgroundParams())


# -- plane mode ------------------------------------------------------------------------------


def tilted_table(shape=(120, 160)) -> tuple[Frame, np.ndarray, np.ndarray, np.ndarray]:
    """A plane tilted 30 deg about the camera x axis, with a 40 mm and a 25 mm box on it."""
    h, w = shape
    k = Intrinsics.default_for(w, h)
    tilt = np.deg2rad(30.0)
    normal = np.array([0.0, -np.sin(tilt), -np.cos(tilt)])  # points towards the camera
    offset = 1.0  # camera 1 m above the plane
    vv, uu = np.mgrid[0:h, 0:w]
    ray = np.stack([(uu - k.cx) / k.fx, (vv - k.cy) / k.fy, np.ones_like(uu, float)], -1)
    a = box_mask(slice(30, 60), slice(30, 70), shape)
    b = box_mask(slice(70, 100), slice(100, 140), shape)
    height = np.where(a, 0.040, np.where(b, 0.025, 0.0))
    # Point on the ray whose height above the plane is `height`: n.(z r) + d = height.
    depth = (height - offset) / (ray @ normal)
    depth = noisy(depth, sigma_mm=0.7)
    return frame(depth, 0, k), normal, a, b


def test_plane_mode_finds_two_boxes_on_a_tilted_table() -> None:
    f, normal, a, b = tilted_table()
    p = BackgroundParams(mode="plane")
    plane = fit_plane(f, p)
    assert isinstance(plane, PlaneModel)
    np.testing.assert_allclose(plane.normal, normal, atol=2e-3)
    assert abs(plane.offset_m - 1.0) < 2e-3 and plane.inlier_ratio > 0.75
    assert 0.3 < plane.noise_mm < 1.5
    fg = foreground(f, plane, p)
    assert fg.n_local == 2
    assert within_a_pixel(fg.local_masks == 1, a) and within_a_pixel(fg.local_masks == 2, b)
    assert abs(float(np.median(fg.height_mm[a])) - 40.0) < 1.0
    # No model: the plane is fitted to the frame itself.
    again = foreground(f, None, p)
    np.testing.assert_array_equal(again.local_masks, fg.local_masks)


def test_fit_plane_is_reproducible_and_validates() -> None:
    f, *_ = tilted_table()
    p1, p2 = fit_plane(f, BackgroundParams()), fit_plane(f, BackgroundParams())
    np.testing.assert_array_equal(p1.normal, p2.normal)
    assert p1.offset_m == p2.offset_m and p1.key == p2.key
    depth = np.zeros((H, W), np.float32)
    depth[0, :5] = 1.0
    with pytest.raises(BackgroundError, match=r"frame 'test-0': only 5 valid depth pixels"):
        fit_plane(frame(depth), BackgroundParams())


def test_back_project_inverts_the_pinhole() -> None:
    depth = np.zeros((H, W), np.float32)
    depth[10, 20], depth[40, 70] = 1.0, 2.0
    pts, idx = back_project(depth, K)
    assert idx.tolist() == [10 * W + 20, 40 * W + 70]
    u = pts[:, 0] / pts[:, 2] * K.fx + K.cx
    v = pts[:, 1] / pts[:, 2] * K.fy + K.cy
    np.testing.assert_allclose(np.stack([u, v], 1), [[20, 10], [70, 40]], atol=1e-9)


def test_plane_mode_on_a_real_mosd_scene() -> None:
    if not MOSD.is_dir():
        pytest.skip(f"real mOSD scenes not available ({MOSD} is absent)")
    depth_mm = cv2.imread(str(MOSD / "learn0_depth.png"), cv2.IMREAD_UNCHANGED)
    gt = cv2.imread(str(MOSD / "learn0_gt.png"), cv2.IMREAD_UNCHANGED)
    f = frame((depth_mm / MM_PER_M).astype(np.float32), 0, MOSD_INTRINSICS)
    p = Params().background
    fg = foreground(f, fit_plane(f, p), p)
    ids = [i for i in np.unique(gt) if i > 0]
    assert ids
    for i in ids:
        assert fg.mask[gt == i].mean() > 0.9, f"object {i}"
    table = (gt == 0) & (depth_mm > 0)
    assert fg.mask[table].mean() < 0.02


def test_plane_fit_is_reproducible_on_a_scene_where_threaded_ransac_is_not() -> None:
    # learn13: with open3d's RANSAC on several threads, 3 runs in 10 ended one inlier apart
    if not (MOSD / "learn13_depth.png").is_file():
        pytest.skip(f"real mOSD scenes not available ({MOSD} is absent)")
    o3d = pytest.importorskip("open3d")
    depth_mm = cv2.imread(str(MOSD / "learn13_depth.png"), cv2.IMREAD_UNCHANGED)
    f = frame((depth_mm / MM_PER_M).astype(np.float32), 13, MOSD_INTRINSICS)
    p = Params().background
    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(4)  # the threaded path (open3d caps it at the core count)
    before = o3d.utility.get_max_threads()
    try:
        planes = {(m.normal.tobytes(), m.offset_m) for m in (fit_plane(f, p) for _ in range(12))}
        assert o3d.utility.get_max_threads() == before  # the caller's setting is restored
    finally:
        o3d.utility.set_max_threads(threads)
    assert len(planes) == 1


# -- synthetic belt recordings ---------------------------------------------------------------


def test_foreground_on_synthetic_belt_recordings() -> None:
    synth = pytest.importorskip("wastseg.synth")
    seed = 3
    model = fit_gmm(
        [synth.render_frame("belt", i, seed)[0] for i in range(20)], Params().background
    )
    p = Params().background
    empty, _ = synth.render_frame("belt", 100, seed)
    assert foreground(empty, model, p).n_local == 0
    for kind, i in [("simple", 0), ("complex", 0), ("complex", 1)]:
        f, gt = synth.render_frame(kind, i, seed)
        fg = foreground(f, model, p)
        obj, valid = gt.labels > 0, f.depth > 0
        iou = (fg.mask & obj).sum() / (fg.mask | obj).sum()
        iou_valid = (fg.mask & obj & valid).sum() / ((fg.mask | obj) & valid).sum()
        assert iou > 0.85 and iou_valid > 0.9, (kind, i, iou, iou_valid)


def test_an_object_over_a_line_the_belt_model_never_saw_stays_one_blob() -> None:
    """A rail's shadow line has no depth in every belt frame, so no model; an object lying
    across it is measured there and must not be cut in two along it, while a belt gap between
    two objects on that line stays a gap."""
    frames = belt_frames(20)
    for f in frames:
        object.__setattr__(f, "depth", np.where(np.arange(W) == 40, 0.0, f.depth))
    model = fit_gmm(frames, BackgroundParams())
    depth = noisy(np.full((H, W), BELT_M))
    brick = box_mask(slice(10, 25), slice(20, 60))
    depth[brick] -= 0.050
    two = box_mask(slice(35, 50), slice(25, 40)) | box_mask(slice(35, 50), slice(41, 55))
    depth[two] -= 0.050  # column 40 between them reads the belt
    fg = foreground(frame(depth), model, BackgroundParams())
    assert np.isnan(fg.height_mm[:, 40]).all()  # the model has nothing there
    inside = box_mask(slice(11, 24), slice(21, 59))  # the opening may round the corners
    assert len(np.unique(fg.local_masks[inside])) == 1 and fg.mask[inside].all()
    assert fg.n_local == 3 and not fg.mask[35:50, 40].any()
