"""The "depth image has no valid pixel" note: raised for every encoding exactly when no pixel
is a measurement (OpenCV's first-non-zero test replaced a full ``depth.max()`` pass)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from wastseg.errors import RecordingWarning
from wastseg.io import open_recording


def _depth_only(rh, tmp_path, encoding: str, depth: np.ndarray):  # noqa: ANN001, ANN202
    msgs = [("/cam/calib", rh.calibration(rh.T0, rh.K), rh.T0)]
    for i in range(2):
        t = rh.T0 + i * rh.DT
        msgs.append(("/cam/depth", rh.raw_image(t, rh.W, rh.H, encoding, depth.tobytes()), t))
        msgs.append(("/cam/color", rh.raw_image(t, rh.W, rh.H, "rgb8", rh.rgb_bytes()), t))
    return rh.write_foxglove(tmp_path / f"{encoding}.mcap", msgs)


def _notes(path) -> tuple[list[str], np.ndarray]:  # noqa: ANN001
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with open_recording(path) as rec:
            depth = rec[1].depth
    return [str(w.message) for w in caught if issubclass(w.category, RecordingWarning)], depth


@pytest.mark.parametrize("encoding", ["16UC1", "mono16"])
def test_one_valid_pixel_at_the_very_end_is_enough(tmp_path, rh, encoding):
    mm = np.zeros((rh.H, rh.W), "<u2")
    mm[-1, -1] = 1  # 1 mm, the smallest measurement, in the last pixel scanned
    notes, depth = _notes(_depth_only(rh, tmp_path, encoding, mm))
    assert not [n for n in notes if "no valid pixel" in n]
    assert depth[-1, -1] == np.float32(0.001) and np.count_nonzero(depth) == 1


@pytest.mark.parametrize("encoding", ["16UC1", "mono16"])
def test_all_zero_millimetres_warn(tmp_path, rh, encoding):
    notes, depth = _notes(_depth_only(rh, tmp_path, encoding, np.zeros((rh.H, rh.W), "<u2")))
    assert [n for n in notes if "no valid pixel" in n] and not depth.any()


def test_32fc1_nan_inf_negative_and_negative_zero_are_no_valid_pixel(tmp_path, rh):
    d = np.zeros((rh.H, rh.W), "<f4")
    d.flat[:4] = [np.nan, np.inf, -1.0, -0.0]
    notes, depth = _notes(_depth_only(rh, tmp_path, "32FC1", d))
    assert [n for n in notes if "no valid pixel" in n] and not depth.any()
    d[-1, -1] = 1e-6  # one tiny positive depth in the last pixel: valid
    notes, depth = _notes(_depth_only(rh, tmp_path, "32FC1", d))
    assert not [n for n in notes if "no valid pixel" in n]
    assert depth[-1, -1] == np.float32(1e-6) and np.count_nonzero(depth) == 1
