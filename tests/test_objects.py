from __future__ import annotations

import numpy as np
import pytest

from wastseg.objects import TOP_BAND_MM, objects
from wastseg.types import Intrinsics

H, W = 120, 160
K = Intrinsics(525.0, 525.0, 79.5, 59.5, W, H)


def _box_scene():
    """A 40x60 px box whose top is 1.15 m from the camera, with a 20 mm bump on it."""
    depth = np.full((H, W), 1.2, np.float32)
    labels = np.zeros((H, W), np.int32)
    labels[40:80, 50:110] = 1
    depth[40:80, 50:110] = 1.15
    depth[50:60, 60:70] = 1.13  # a bump: the top surface
    return labels, depth


def test_box_record_known_answers() -> None:
    labels, depth = _box_scene()
    (o,) = objects(labels, depth, K)
    assert o.id == 1 and o.bbox == (50, 40, 110, 80) and o.area_px == 2400
    assert o.class_name == "other"
    # grasp on the bump, the object's top, with an upward (towards camera) normal
    gx, gy = o.grasp_px
    assert 60 <= gx < 70 and 50 <= gy < 60
    assert o.grasp_point_m[2] == pytest.approx(1.13, abs=1e-6)
    assert np.allclose(o.top_normal, [0, 0, -1], atol=1e-6)
    # the grasp point is the back-projection of its pixel
    x = (gx - K.cx) * 1.13 / K.fx
    assert o.grasp_point_m[0] == pytest.approx(x, abs=1e-9)
    # centroid: area-weighted mean of the two heights; box extents ~ the box's size
    assert o.centroid_m[2] == pytest.approx((2300 * 1.15 + 100 * 1.13) / 2400, abs=1e-6)
    ext = np.sort(o.obb.extent)
    assert ext[2] == pytest.approx(59 * 1.15 / K.fx, rel=0.05)
    assert ext[1] == pytest.approx(39 * 1.15 / K.fx, rel=0.05)
    assert np.allclose(o.obb.R.T @ o.obb.R, np.eye(3), atol=1e-9)
    xs, ys = o.contour[:, 0], o.contour[:, 1]
    assert (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1) == o.bbox
    o3d_box = o.obb.to_open3d()
    assert np.allclose(np.asarray(o3d_box.extent), o.obb.extent)


def test_top_normal_of_a_tilted_top() -> None:
    labels = np.zeros((H, W), np.int32)
    labels[30:90, 40:120] = 1
    x = np.arange(W, dtype=np.float64)
    # a plane tilted about the y axis: depth grows 1 mm per pixel (~2.2 mm) to the right
    depth = np.tile((1.15 + (x - 80) * 0.001).astype(np.float32), (H, 1))
    (o,) = objects(labels, depth, K)
    n = o.top_normal
    assert n[2] < 0 and abs(n[1]) < 0.02
    assert np.degrees(np.arctan2(abs(n[0]), -n[2])) == pytest.approx(24.5, abs=3)
    # the top band (10 mm = 10 px of this slope) is the near, left end: the grasp is there
    assert 40 <= o.grasp_px[0] <= 40 + TOP_BAND_MM + 2


def test_objects_in_label_order_and_missing_depth() -> None:
    labels, depth = _box_scene()
    labels[5:15, 5:15] = 2
    depth[5:15, 5:15] = 0.0  # no valid depth at all
    a, b = objects(labels, depth, K)
    assert (a.id, b.id) == (1, 2)
    assert np.isnan(b.centroid_m).all() and np.isnan(b.grasp_point_m).all()
    assert b.grasp_px == (-1, -1) and b.area_px == 100 and b.bbox == (5, 5, 15, 15)
    assert objects(np.zeros((H, W), np.int32), depth, K) == ()


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_and_inf_depth_are_invalid_like_0(bad: float) -> None:
    """A 32FC1 image decoded by the caller marks invalid pixels with NaN (or inf): the records
    are those with 0 there, and no other object's are disturbed (a NaN once took the
    neighbour's grasp point)."""
    labels = np.zeros((30, 40), np.int32)
    labels[5:15, 5:15] = 1
    labels[5:15, 20:30] = 2
    depth = np.full((30, 40), 1.2, np.float32)
    depth[5:15, 5:15] = 1.1
    depth[5:15, 20:30] = 1.15
    zero = depth.copy()
    zero[6:14, 6:14] = 0.0
    odd = depth.copy()
    odd[6:14, 6:14] = bad
    k = Intrinsics.default_for(40, 30)
    for want, got in zip(objects(labels, zero, k), objects(labels, odd, k), strict=True):
        assert got.grasp_px == want.grasp_px and got.area_px == want.area_px
        np.testing.assert_array_equal(got.centroid_m, want.centroid_m)
        np.testing.assert_array_equal(got.grasp_point_m, want.grasp_point_m)
        np.testing.assert_array_equal(got.obb.extent, want.obb.extent)
    assert objects(labels, odd, k)[1].grasp_px != (-1, -1)
    assert np.isnan(odd).any() or np.isinf(odd).any()  # the caller's array is left alone


def test_custom_up_direction() -> None:
    labels, depth = _box_scene()
    (o,) = objects(labels, depth, K, up=(0.0, 0.0, 1.0))  # "up" away from the camera
    assert o.grasp_point_m[2] == pytest.approx(1.15, abs=1e-6)
    assert np.allclose(o.top_normal, [0, 0, 1], atol=1e-6)


def test_errors() -> None:
    labels, depth = _box_scene()
    with pytest.raises(ValueError, match=r"`labels` \(shape \(120, 159\)\) and `depth`"):
        objects(labels[:, :-1], depth, K)
    with pytest.raises(ValueError, match="does not match the intrinsics"):
        objects(labels, depth, Intrinsics.default_for(80, 60))
    with pytest.raises(ValueError, match="`up` must be a nonzero 3-vector"):
        objects(labels, depth, K, up=(0.0, 0.0, 0.0))
