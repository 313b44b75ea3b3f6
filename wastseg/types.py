"""Core value types shared by every part of wastseg.

Depth is in metres everywhere inside the library (``0`` marks an invalid pixel); millimetres only
appear at the I/O edge. Arrays held by :class:`Frame` and :class:`GroundTruth` are made
read-only so that a stray in-place write fails loudly instead of corrupting a cached frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import numpy as np

MM_PER_M: Final = 1000.0
NS_PER_S: Final = 1_000_000_000

#: Object classes of the ground truth and of the COCO export, in category-id order (1-based).
CLASSES: Final = ("stone", "brick", "wood", "other")
#: Scene kinds a frame can carry: ``belt`` = empty belt (background training), ``simple`` =
#: isolated objects, ``complex`` = touching or stacked objects.
SCENE_KINDS: Final = ("belt", "simple", "complex")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    if a.flags.writeable:
        a = a.view()
        a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the (colour-registered) depth camera, in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive (fx={self.fx}, fy={self.fy})")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive ({self.width}x{self.height})")

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, the shape of the images these intrinsics describe."""
        return (self.height, self.width)

    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix ``K`` as float64."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @classmethod
    def default_for(cls, width: int, height: int) -> Intrinsics:
        """Fallback when a recording has no calibration: an Xtion/Kinect-like 58 deg x 45 deg
        field of view scaled to the image size (fx = fy = 525 at 640x480), centred principal
        point. Documented in docs/formats.md."""
        f = 525.0 * width / 640.0
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, int(width), int(height))


def invalid_as_zero(depth: np.ndarray) -> np.ndarray:
    """``depth`` with NaN, inf and negative values (how a 32FC1 image or a caller may mark
    invalid pixels) set to 0, this package's mark; the same array when there are none.

    >>> invalid_as_zero(np.array([1.2, np.nan, -1.0, np.inf], np.float32)).tolist()
    [1.2000000476837158, 0.0, 0.0, 0.0]
    """
    if depth.size and not (depth.min() >= 0 and depth.max() < np.inf):  # NaN fails both
        return np.where(np.isfinite(depth) & (depth > 0), depth, depth.dtype.type(0))
    return depth


@dataclass(frozen=True)
class Frame:
    """One registered RGB-D frame.

    Attributes
    ----------
    rgb : (H, W, 3) uint8 ndarray
        Colour in RGB order, read-only.
    depth : (H, W) float32 ndarray
        Depth along the optical axis in metres; 0 marks invalid pixels (NaN, inf and negative
        values, as a 32FC1 image marks them, are stored as 0). Read-only.
    intrinsics : Intrinsics
        Of the depth image (registered to colour).
    timestamp_ns : int
        Log time of the depth message, nanoseconds.
    key : str
        Stable identity of the frame (recording identity and index), used by caches.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: Intrinsics
    timestamp_ns: int
    key: str = ""

    def __post_init__(self) -> None:
        rgb = np.asarray(self.rgb)
        depth = np.asarray(self.depth)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"`rgb` must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        if depth.dtype != np.float32 or depth.ndim != 2:
            raise ValueError(f"`depth` must be (H, W) float32, got {depth.shape} {depth.dtype}")
        if rgb.shape[:2] != depth.shape:
            raise ValueError(
                f"`rgb` (shape {rgb.shape[:2]}) and `depth` (shape {depth.shape}) differ in size"
            )
        if depth.shape != self.intrinsics.shape:
            raise ValueError(
                f"`depth` (shape {depth.shape}) does not match the intrinsics "
                f"({self.intrinsics.height}x{self.intrinsics.width})"
            )
        depth = invalid_as_zero(depth)
        object.__setattr__(self, "rgb", _readonly(rgb))
        object.__setattr__(self, "depth", _readonly(depth))

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape  # type: ignore[return-value]

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: pixels with a depth measurement."""
        return self.depth > 0


@dataclass(frozen=True)
class GroundTruth:
    """Instance ground truth of one frame.

    Attributes
    ----------
    labels : (H, W) uint16 ndarray
        Instance ids, 0 = background (belt, invalid). Read-only.
    classes : dict[int, str]
        Class name (one of :data:`CLASSES`) of every id present in ``labels``.
    scene_kind : str
        One of :data:`SCENE_KINDS`.
    """

    labels: np.ndarray
    classes: dict[int, str] = field(default_factory=dict)
    scene_kind: str = "simple"

    def __post_init__(self) -> None:
        labels = np.asarray(self.labels)
        if labels.dtype != np.uint16 or labels.ndim != 2:
            raise ValueError(f"`labels` must be (H, W) uint16, got {labels.shape} {labels.dtype}")
        if self.scene_kind not in SCENE_KINDS:
            raise ValueError(f"scene_kind {self.scene_kind!r} is not one of {SCENE_KINDS}")
        bad = {c for c in self.classes.values() if c not in CLASSES}
        if bad:
            raise ValueError(f"unknown classes {sorted(bad)}; known: {CLASSES}")
        object.__setattr__(self, "labels", _readonly(labels))
        object.__setattr__(self, "classes", {int(k): str(v) for k, v in self.classes.items()})

    @property
    def ids(self) -> list[int]:
        """Sorted instance ids present in ``labels`` (without 0)."""
        u = np.unique(self.labels)
        return [int(i) for i in u if i != 0]
