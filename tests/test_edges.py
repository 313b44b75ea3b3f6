from __future__ import annotations

import numpy as np
import pytest
from coarse_sensor import FB, coarse
from coarse_sensor import K as KC

from wastseg.edges import (
    CREASE_STEP_MARGIN,
    contour_mask,
    crease_radius_px,
    depth_edges,
    estimate_noise_mm,
    estimate_step_mm,
    inner_edges,
)
from wastseg.params import EdgeParams
from wastseg.types import Intrinsics

H, W = 60, 80
K = Intrinsics.default_for(W, H)
STEP = EdgeParams(method="step", normal_edges=False)
SOBEL = EdgeParams(method="sobel", normal_edges=False)


def _mask(margin: int = 5) -> np.ndarray:
    m = np.zeros((H, W), np.int32)
    m[margin:-margin, margin:-margin] = 1
    return m


def _step_scene(step_m: float = 0.05) -> np.ndarray:
    d = np.full((H, W), 1.15, np.float32)
    d[:, 40:] -= step_m
    return d


@pytest.mark.parametrize("p", [STEP, SOBEL], ids=["step", "sobel"])
def test_a_depth_step_inside_a_mask_is_an_inner_edge(p: EdgeParams) -> None:
    e = depth_edges(_step_scene(), _mask(), K, p)
    ie = inner_edges(e, _mask(), p)
    cols = np.flatnonzero(ie.any(axis=0))
    assert cols.size and cols.min() >= 36 and cols.max() <= 43
    assert ie[10:50, 38:42].any(axis=1).all()  # the whole step line, not a few pixels


def test_a_small_step_is_not_an_edge() -> None:
    e = depth_edges(_step_scene(0.004), _mask(), K, STEP)  # 4 mm < step_low_mm
    assert not e.any()


def test_step_method_ignores_the_objects_own_rim() -> None:
    d = np.full((H, W), 1.2, np.float32)
    d[15:45, 20:60] = 1.14  # a box on the belt
    local = np.zeros((H, W), np.int32)
    local[15:45, 20:60] = 1
    assert not depth_edges(d, local, K, STEP).any()
    # the paper's Sobel sees the rim in E_m; Eq. 1 removes it from the inner edges
    sob = depth_edges(d, np.where(d < 1.19, 1, 0).astype(np.int32), K, SOBEL)
    assert sob.any() and not inner_edges(sob, local, SOBEL).any()


@pytest.mark.parametrize("p", [STEP, SOBEL, EdgeParams()], ids=["step", "sobel", "default"])
def test_depth_holes_never_create_edges(p: EdgeParams) -> None:
    d = np.full((H, W), 1.15, np.float32)
    d[20:24, 30:50] = 0.0
    d[35, 10:70] = 0.0
    assert not depth_edges(d, _mask(), K, p).any()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1.0])
def test_nan_inf_or_negative_depth_is_invalid_like_0(bad: float) -> None:
    d = _step_scene() + 0.001 * np.random.default_rng(3).standard_normal((H, W)).astype(np.float32)
    d[20:30, 20:30] = 0.0
    odd = np.where(d > 0, d, np.float32(bad)).astype(np.float32)
    for p in (EdgeParams(), SOBEL):  # (with NaN the step detector stopped on a division by 0)
        want = depth_edges(d, _mask(), K, p)
        np.testing.assert_array_equal(depth_edges(odd, _mask(), K, p), want)


#: A Kinect's focal length: 2.2 mm per pixel at 1.15 m.
KF = Intrinsics(525.0, 525.0, 39.5, 29.5, W, H)


def _roof(valley: bool) -> np.ndarray:
    x = np.arange(W, dtype=np.float32)
    px_m = 1.15 / KF.fx
    slope = np.tan(np.radians(40.0))  # each side tilted 40 deg: an 80 deg bend (~60 measured)
    z = np.abs(x - 40) * px_m * slope
    return np.tile((1.15 + (-z if valley else z)).astype(np.float32), (H, 1))


def test_normal_edges_find_a_concave_crease_only() -> None:
    p = EdgeParams(method="step", normal_edges=True, concave_only=True)
    valley = depth_edges(_roof(valley=True), _mask(), KF, p)
    cols = np.flatnonzero(valley.any(axis=0))
    assert cols.size and cols.min() >= 40 - p.normal_radius_px - 1
    assert cols.max() <= 40 + p.normal_radius_px + 1
    assert not depth_edges(_roof(valley=False), _mask(), KF, p).any()  # convex ridge
    both = EdgeParams(method="step", normal_edges=True, concave_only=False)
    assert depth_edges(_roof(valley=False), _mask(), KF, both).any()
    assert not depth_edges(_roof(valley=True), _mask(), KF, STEP).any()  # no step in a crease


def _tilted(slope: float, z0: float = 1.4) -> np.ndarray:
    x = np.arange(W, dtype=np.float64)
    return np.tile(z0 + x * (z0 / KC.fx) * slope, (H, 1))


@pytest.mark.parametrize("slope", [0.0, 0.3])
def test_the_depth_step_estimate_finds_the_sensors_quantisation(slope: float) -> None:
    d = coarse(_tilted(slope), seed=1)
    step, median = estimate_step_mm(d, _mask() > 0)
    q = (median / 1000) ** 2 / (FB * 4) * 1000  # z^2 / (f b s), mm
    assert 11.5 < q < 13 and step == pytest.approx(q, rel=0.05)
    # a sensor finer than the millimetre grid: about 1 mm
    fine = (_tilted(0.3) + 0.002 * np.random.default_rng(2).standard_normal((H, W))).astype(
        np.float32
    )
    assert estimate_step_mm(fine, _mask() > 0)[0] == pytest.approx(1.0, abs=0.15)
    # flat, noise-free boxes show no step of a sensor, only the 50 mm where they meet
    boxes = np.full((H, W), 1.15, np.float32)
    boxes[:, 40:] = 1.10
    assert estimate_step_mm(boxes, _mask() > 0) == (0.0, 1150.0)
    assert crease_radius_px(boxes, _mask() > 0, KC.fx, EdgeParams()) == 3
    # too few pixels, and a wrong shape
    assert estimate_step_mm(d, np.zeros((H, W), bool)) == (0.0, 0.0)
    with pytest.raises(ValueError, match=r"`mask` \(shape \(60, 79\)\) must have the shape"):
        estimate_step_mm(d, np.ones((H, W - 1), bool))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_coarse_sensors_depth_steps_make_no_creases(seed: int) -> None:
    d = coarse(_tilted(0.1), seed)
    p = EdgeParams()
    step, median = estimate_step_mm(d, _mask() > 0)
    want = int(np.ceil(CREASE_STEP_MARGIN * step / (median / KC.fx * np.tan(np.radians(50.0)))))
    assert crease_radius_px(d, _mask() > 0, KC.fx, p) == want == 6
    # at the fixed 3 px, one step between two noisy levels tilts a slope by 57 deg: creases
    assert depth_edges(d, _mask(), KC, EdgeParams(normal_radius_adapt=False)).sum() > 100
    assert not depth_edges(d, _mask(), KC, p).any()
    # a real valley (two sides 40 deg steep) on the same sensor is still found, where it is
    x = np.arange(W, dtype=np.float64)
    valley = np.tile(1.4 - np.abs(x - 40) * (1.4 / KC.fx) * np.tan(np.radians(40.0)), (H, 1))
    e = depth_edges(coarse(valley, seed), _mask(), KC, p)
    assert e[10:50, 40 - want : 41 + want].any(axis=1).all()


def test_a_fine_sensor_keeps_the_crease_radius() -> None:
    p = EdgeParams()
    assert crease_radius_px(_roof(valley=True), _mask() > 0, KF.fx, p) == p.normal_radius_px
    fixed = EdgeParams(normal_radius_adapt=False)
    for valley in (True, False):
        d = _roof(valley)
        assert np.array_equal(depth_edges(d, _mask(), KF, p), depth_edges(d, _mask(), KF, fixed))
    # the radius never shrinks below the parameter, and stops at the largest allowed
    assert crease_radius_px(_roof(True), _mask() > 0, KF.fx, EdgeParams(normal_radius_px=8)) == 8
    d = coarse(_tilted(0.3), seed=0, steps=2)  # half-pixel disparities: 24 mm steps
    assert crease_radius_px(d, _mask() > 0, KC.fx, p) == 10


@pytest.mark.parametrize("seed", [0, 1])
def test_a_coarse_sensors_terraces_make_no_step_edges(seed: int) -> None:
    d = coarse(_tilted(0.3), seed, steps=2)  # half-pixel disparities: 24 mm between depths
    off = EdgeParams(normal_edges=False, step_adapt=False)
    assert depth_edges(d, _mask(), KC, off).sum() > 100  # a jump of one level answers ~24 mm
    p = EdgeParams(normal_edges=False)
    assert not depth_edges(d, _mask(), KC, p).any()
    # a real step of three of its depth steps (75 mm) is still found, along its whole line
    z = _tilted(0.3)
    z[:, 40:] -= 0.075
    e = depth_edges(coarse(z, seed, steps=2), _mask(), KC, p)
    assert e[10:50, 36:44].any(axis=1).all()


def test_the_step_level_rises_only_above_the_sensors_step() -> None:
    from wastseg.edges import STEP_LEVEL_MARGIN, _step_levels

    p = EdgeParams()
    assert _step_levels(1.0, p, 4.0) == _step_levels(1.0, p)  # 1.5 x 4 mm < step_mm
    assert _step_levels(1.0, p, 12.0)[0] == pytest.approx(STEP_LEVEL_MARGIN * 12.0) == 18.0
    assert _step_levels(1.0, EdgeParams(step_adapt=False), 12.0) == _step_levels(1.0, p)
    # the weak level stays: a real step's blurred flanks still join it
    assert _step_levels(1.0, p, 12.0)[1] == _step_levels(1.0, p)[1]
    # a fine sensor's edges are the same with and without the rule
    d = _step_scene() + 0.001 * np.random.default_rng(0).standard_normal((H, W)).astype(np.float32)
    fixed = EdgeParams(step_adapt=False)
    assert np.array_equal(depth_edges(d, _mask(), K, p), depth_edges(d, _mask(), K, fixed))


def test_thin_edges_are_thinner() -> None:
    d = _step_scene()
    thick = depth_edges(d, _mask(), K, EdgeParams(normal_edges=False, thin=False))
    thin = depth_edges(d, _mask(), K, EdgeParams(normal_edges=False, thin=True))
    assert thin.sum() < thick.sum() and thin[30].sum() <= 2 and np.all(thin <= thick)


def test_noise_raises_the_threshold() -> None:
    rng = np.random.default_rng(1)
    d = (_step_scene(0.015) + rng.normal(0, 0.002, (H, W))).astype(np.float32)
    assert estimate_noise_mm(d, _mask() > 0) == pytest.approx(2.0, rel=0.25)
    quiet = depth_edges(d, _mask(), K, STEP, noise_mm=0.5)
    # 3 sigma of the smoothed step response: 3 * sqrt(2) * 20 mm * 0.28 = 24 mm > 15 mm
    noisy = depth_edges(d, _mask(), K, STEP, noise_mm=20.0)
    assert quiet[10:50, 36:44].any(axis=1).all() and not noisy.any()


def test_contour_and_inner_edge_band() -> None:
    local = _mask(10)
    c = contour_mask(local)
    assert c.sum() == 2 * (40 + 60) - 4 and c[10, 30] and not c[11, 30]
    edges = np.zeros((H, W), bool)
    edges[12, 20:60] = True  # 2 px inside the contour
    edges[30, 20:60] = True
    ie = inner_edges(edges, local, EdgeParams(contour_k=2))
    assert not ie[12].any() and ie[30, 20:60].all()
    assert inner_edges(edges, local, EdgeParams(contour_k=1))[12, 20:60].all()


def test_errors_name_the_shapes() -> None:
    d = _step_scene()
    with pytest.raises(ValueError, match=r"`local_masks` \(shape \(60, 79\)\)"):
        depth_edges(d, _mask()[:, :-1], K, STEP)
    with pytest.raises(ValueError, match="does not match the intrinsics"):
        depth_edges(d, _mask(), Intrinsics.default_for(40, 30), STEP)
    with pytest.raises(ValueError, match=r"`depth` must be \(H, W\)"):
        depth_edges(d[..., None], _mask(), K, STEP)
    with pytest.raises(ValueError, match=r"`edges` \(shape \(60, 80\)\)"):
        inner_edges(np.zeros((H, W), bool), _mask()[:-1], STEP)


def test_noise_estimate_known_answer_and_shape_check() -> None:
    # second differences of a depth ramp with one 3 mm bump: the median absolute deviation
    # of {0, ..., 0, 3, -6, 3} mm is 0, so the estimate is 0; a too-small mask is refused
    d = np.tile(np.linspace(1.0, 1.1, 40, dtype=np.float32), (6, 1))
    assert estimate_noise_mm(d, np.ones(d.shape, bool)) == pytest.approx(0.0, abs=1e-3)
    assert estimate_noise_mm(d, np.zeros(d.shape, bool)) == 0.0
    with pytest.raises(ValueError, match=r"`mask` \(shape \(6, 39\)\) must have the shape"):
        estimate_noise_mm(d, np.ones((6, 39), bool))


def _rough_scene(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed depth (mm) with steps, creases, noise and holes, and its sample key."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    sm = 1150.0 - 0.4 * np.abs(xx - 30) - 25.0 * (yy > 35) + rng.normal(0, 2.0, (H, W))
    key = np.zeros((H, W), np.int32)
    key[4:-4, 4:44] = 1
    key[4:-4, 44:-4] = 2
    key[rng.random((H, W)) < 0.03] = -1  # unfilled holes
    return sm.astype(np.float32), key


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"thin": False},
        {"concave_only": False},
        {"normal_edges": False},
        {"step_low_mm": 0.5, "normal_angle_deg": 5.0},  # the lowest weak levels allowed
        {"normal_angle_deg": 8.0, "step_mm": 4.0, "step_low_mm": 2.0},
    ],
    ids=["default", "thick", "both-creases", "no-creases", "lowest-weak", "low-levels"],
)
def test_one_pass_seeds_equal_the_whole_image_detectors(seed: int, kw: dict) -> None:
    from edges_reference import creases, steps

    from wastseg.edges import _seeds, _step_levels

    p = EdgeParams(method="step", **kw)
    sm, key = _rough_scene(seed)
    sigma = 0.7
    strong, weak = steps(sm, key, sigma, p)
    if p.normal_edges:
        cs, cw = creases(sm, key, K.fx, p)
        strong, weak = strong | cs, weak | cw
    s2, w2 = _seeds(sm, key, K.fx, p, _step_levels(sigma, p))
    assert strong.any() and weak.sum() > strong.sum()
    np.testing.assert_array_equal(s2, strong)
    np.testing.assert_array_equal(w2, weak)
    if p.normal_edges:  # creases alone (the sobel method's normal edges)
        cs, cw = creases(sm, key, K.fx, p)
        s3, w3 = _seeds(sm, key, K.fx, p, None)
        np.testing.assert_array_equal(s3, cs)
        np.testing.assert_array_equal(w3, cw)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("thin", [True, False])
def test_one_pass_seeds_equal_the_whole_image_detectors_at_the_image_border(
    seed: int, thin: bool
) -> None:
    # masks reaching every side of the image: the row kernels' first and last columns
    from edges_reference import creases, steps

    from wastseg.edges import _seeds, _step_levels

    p = EdgeParams(method="step", thin=thin, normal_angle_deg=20.0, step_mm=6.0, step_low_mm=3.0)
    sm, key = _rough_scene(seed)
    key = np.where(key < 0, -1, 1 + (np.arange(W) >= 44)).astype(np.int32)
    key[:, 0] = np.where(key[:, 0] > 0, 3, -1)  # one-pixel runs at the left border
    sigma = 0.7
    strong, weak = steps(sm, key, sigma, p)
    cs, cw = creases(sm, key, K.fx, p)
    s2, w2 = _seeds(sm, key, K.fx, p, _step_levels(sigma, p))
    assert (strong | cs)[:, [0, 1, -2, -1]].any() or (weak | cw)[:, [0, 1, -2, -1]].any()
    np.testing.assert_array_equal(s2, strong | cs)
    np.testing.assert_array_equal(w2, weak | cw)


def test_noise_samples_equal_the_numpy_second_differences() -> None:
    from wastseg.edges import _second_differences

    rng = np.random.default_rng(5)
    d = (1.1 + 0.01 * rng.standard_normal((41, 57))).astype(np.float32)
    d[rng.random(d.shape) < 0.1] = 0.0
    mask = rng.random(d.shape) < 0.8
    e, m = d[::2], mask[::2]
    ok = m[:, 1:-1] & (e[:, :-2] > 0) & (e[:, 1:-1] > 0) & (e[:, 2:] > 0)
    want = (e[:, :-2] - 2 * e[:, 1:-1] + e[:, 2:])[ok] * 1000.0
    got = _second_differences(d, mask, np.float32(1000.0))
    assert got.dtype == want.dtype == np.float32 and got.size > 100
    np.testing.assert_array_equal(got, want)
