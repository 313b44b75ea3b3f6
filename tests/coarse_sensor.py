"""A coarse structured-light sensor for tests of the depth-step estimate (imported by test
modules, as ``flat_belt`` is): fx 540 px, baseline 75 mm, disparity in 1/4 px steps (12 mm
between depth values at 1.4 m; docs/synth/coarse_sensor.toml), on 80 x 60 px frames."""

from __future__ import annotations

import numpy as np

from wastseg.types import Intrinsics

H, W = 60, 80
K = Intrinsics(540.0, 540.0, 39.5, 29.5, W, H)
#: fx * baseline, px * m.
FB = 540.0 * 0.075


def coarse(z: np.ndarray, seed: int, noise_px: float = 0.06, steps: int = 4) -> np.ndarray:
    """What the coarse sensor reads of the true depth ``z`` (m): disparity noise, then the
    disparity quantised to 1 / ``steps`` px, then depth on a 1 mm grid."""
    rng = np.random.default_rng(seed)
    d = np.round((FB / z + noise_px * rng.standard_normal(z.shape)) * steps) / steps
    return (np.round(FB / d * 1000) / 1000).astype(np.float32)
