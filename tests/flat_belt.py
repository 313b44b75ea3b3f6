"""A flat, empty belt for end-to-end tests on small rendered frames (imported by test modules,
as ``edges_reference`` is)."""

from __future__ import annotations

import numpy as np

from wastseg.background import GmmModel, fit_gmm
from wastseg.params import Params
from wastseg.types import Frame, Intrinsics

BELT_M = 1.2
NOISE_M = 5e-4


def flat_belt(
    k: Intrinsics, seed: int, n_frames: int = 8
) -> tuple[np.random.Generator, np.ndarray, GmmModel]:
    """The scene's random generator (after the belt frames' noise was drawn from it), a flat
    grey colour image and the belt model learned from ``n_frames`` frames of a belt
    :data:`BELT_M` from the camera with :data:`NOISE_M` of depth noise."""
    rng = np.random.default_rng(seed)
    rgb = np.full((k.height, k.width, 3), 110, np.uint8)
    shape = (k.height, k.width)
    belt = [
        Frame(rgb, (BELT_M + rng.normal(0, NOISE_M, shape)).astype(np.float32), k, i)
        for i in range(n_frames)
    ]
    return rng, rgb, fit_gmm(belt, Params().background)
