"""Depth background model and foreground (paper §3.2; DESIGN §5 item 7).

Two background models give a height above the belt for every pixel:

- :class:`GmmModel` — Zivkovic's adaptive Gaussian mixture of the empty belt's depth (K = 3
  per pixel, mm), learned by :func:`fit_gmm` from empty-belt frames; invalid depth never
  trains it; saved to and loaded from ``.npz``.
- :class:`PlaneModel` — a RANSAC support plane (:func:`fit_plane`, open3d) for scenes with no
  empty frames, such as table tops.

:func:`foreground` turns a frame and a model into the foreground mask, the height map and the
local masks (connected components), with hysteresis, a belt re-fitted locally round each blob,
hole filling and an area filter, and refines each blob's outline at blurred depth steps and
depth-less rims. See docs/algorithm.md, "Background model" and "Foreground boundary".
"""

from __future__ import annotations

from wastseg.background._foreground import BackgroundModel, Foreground, foreground
from wastseg.background._gmm import FIT_FIELDS, GmmModel, fit_gmm
from wastseg.background._plane import PlaneModel, back_project, fit_plane

__all__ = [
    "FIT_FIELDS",
    "BackgroundModel",
    "Foreground",
    "GmmModel",
    "PlaneModel",
    "back_project",
    "fit_gmm",
    "fit_plane",
    "foreground",
]
