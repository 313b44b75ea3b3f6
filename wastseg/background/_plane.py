"""Support-plane background for scenes without empty-belt frames (table tops, mOSD).

The plane is found by open3d's RANSAC (seeded, on one thread: reproducible) on a seeded random
subsample of the frame's valid back-projected points, then refined by least squares on all its
inliers. Height above the plane is positive on the camera side.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

from wastseg.errors import BackgroundError
from wastseg.params import BackgroundParams
from wastseg.types import MM_PER_M, Frame, Intrinsics

#: RANSAC runs on at most this many randomly chosen valid points.
PLANE_MAX_POINTS: Final = 20000
#: RANSAC iterations (open3d stops earlier once its probability target is met).
PLANE_ITERATIONS: Final = 1000
#: Most least-squares refinement rounds after RANSAC.
PLANE_REFINE_ROUNDS: Final = 20
#: A frame needs at least this many valid pixels to fit a plane.
PLANE_MIN_POINTS: Final = 100
#: MAD -> standard deviation of a normal distribution.
_MAD_TO_SIGMA: Final = 1.4826


@dataclass(frozen=True, eq=False)
class PlaneModel:
    """A support plane ``normal . X + offset_m = 0`` in camera coordinates (metres).

    Attributes
    ----------
    normal : (3,) float64 ndarray
        Unit normal, oriented towards the camera (``offset_m > 0``: the optical centre is on
        the positive side). Read-only.
    offset_m : float
        Signed distance of the camera centre from the plane, metres.
    inlier_ratio : float
        Share of the frame's valid pixels within ``plane_distance_mm`` of the plane.
    noise_mm : float
        Robust spread (1.4826 MAD) of the inliers' distances, millimetres.
    """

    normal: np.ndarray
    offset_m: float
    inlier_ratio: float
    noise_mm: float = 0.0

    def __post_init__(self) -> None:
        n = np.asarray(self.normal, dtype=np.float64).reshape(-1)
        if n.shape != (3,) or not np.isfinite(n).all() or abs(np.linalg.norm(n) - 1.0) > 1e-6:
            raise BackgroundError(f"`normal` must be a finite unit 3-vector, got {self.normal!r}")
        n = n.copy()
        n.flags.writeable = False
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "offset_m", float(self.offset_m))
        object.__setattr__(self, "inlier_ratio", float(self.inlier_ratio))
        object.__setattr__(self, "noise_mm", float(self.noise_mm))

    @property
    def key(self) -> str:
        """Stable identity for stage caches."""
        a, b, c = self.normal
        return f"plane:{a:.9f},{b:.9f},{c:.9f},{self.offset_m:.9f},{self.noise_mm:.6f}"

    def height_mm(self, depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
        """Height of every pixel's point above the plane.

        Parameters
        ----------
        depth : (H, W) float32 ndarray
            Metres; 0 marks invalid pixels.
        intrinsics : Intrinsics
            Of ``depth``.

        Returns
        -------
        (H, W) float32 ndarray
            Millimetres, positive towards the camera; NaN at invalid pixels.
        """
        h, w = depth.shape
        k = intrinsics
        # n . X with X = z ((u - cx) / fx, (v - cy) / fy, 1): separable in u and v.
        gu = (self.normal[0] * (np.arange(w) - k.cx) / k.fx).astype(np.float32)
        gv = (self.normal[1] * (np.arange(h) - k.cy) / k.fy + self.normal[2]).astype(np.float32)
        ray = gv[:, None] + gu[None, :]
        out = (depth * ray + np.float32(self.offset_m)) * np.float32(MM_PER_M)
        return np.where(depth > 0, out, np.float32(np.nan)).astype(np.float32)


def back_project(depth: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points of the valid pixels.

    Returns
    -------
    points : (N, 3) float64 ndarray
        Metres, in row-major pixel order.
    index : (N,) int64 ndarray
        Flat pixel index of each point.
    """
    k = intrinsics
    index = np.flatnonzero(depth > 0)
    v, u = np.divmod(index, depth.shape[1])
    z = depth.reshape(-1)[index].astype(np.float64)
    pts = np.stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z], axis=1)
    return pts, index


def fit_plane(frame: Frame, p: BackgroundParams) -> PlaneModel:
    """Fit the dominant support plane of one frame by RANSAC (open3d), then least squares.

    Parameters
    ----------
    frame : Frame
        Its valid depth pixels are back-projected with its intrinsics.
    p : BackgroundParams
        ``plane_distance_mm`` (inlier distance) and ``plane_seed`` (RANSAC and subsample
        seed) are read.

    Returns
    -------
    PlaneModel
        Normal oriented towards the camera.

    Raises
    ------
    BackgroundError
        The frame has fewer than ``PLANE_MIN_POINTS`` valid pixels, or RANSAC finds no plane.
    """
    if not isinstance(frame, Frame):
        raise TypeError(f"`frame` must be a Frame, got {type(frame).__name__}")
    if not isinstance(p, BackgroundParams):
        raise TypeError(f"`p` must be BackgroundParams, got {type(p).__name__}")
    import open3d as o3d  # lazy: importing open3d takes about a second

    pts, _ = back_project(frame.depth, frame.intrinsics)
    if len(pts) < PLANE_MIN_POINTS:
        raise BackgroundError(
            f"frame {frame.key!r}: only {len(pts)} valid depth pixels, a plane needs "
            f"{PLANE_MIN_POINTS}"
        )
    rng = np.random.default_rng(p.plane_seed)
    sample = pts
    if len(pts) > PLANE_MAX_POINTS:
        sample = pts[np.sort(rng.choice(len(pts), PLANE_MAX_POINTS, replace=False))]
    thr_m = p.plane_distance_mm / MM_PER_M
    o3d.utility.random.seed(p.plane_seed)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sample))
    # One thread: open3d's RANSAC shares its seeded sampler between threads, so with several
    # the hypotheses each iteration tests depend on scheduling. The refinement below then
    # reached one of two fixed points that differ by an inlier (3 of the 45 mOSD scenes, run
    # to run); a ground-truth tool must give the same plane for the same frame and seed.
    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        coeffs, inliers = cloud.segment_plane(
            distance_threshold=thr_m, ransac_n=3, num_iterations=PLANE_ITERATIONS
        )
    finally:
        o3d.utility.set_max_threads(threads)
    coeffs = np.asarray(coeffs, dtype=np.float64).reshape(-1)
    norm = np.linalg.norm(coeffs[:3])
    if len(inliers) < 3 or not np.isfinite(coeffs).all() or norm == 0:
        raise BackgroundError(f"frame {frame.key!r}: RANSAC found no support plane")
    normal, offset = coeffs[:3] / norm, coeffs[3] / norm
    # Least squares on the sample's inliers, until the inlier set stops changing.
    inl = np.zeros(len(sample), bool)
    for _ in range(PLANE_REFINE_ROUNDS):
        new = np.abs(sample @ normal + offset) <= thr_m
        if new.sum() < 3 or np.array_equal(new, inl):
            break
        inl = new
        normal, offset = _lsq_plane(sample[inl])
    if offset < 0:
        normal, offset = -normal, -offset
    dist = pts @ normal + offset
    inl = np.abs(dist) <= thr_m
    resid = dist[inl]
    noise = _MAD_TO_SIGMA * float(np.median(np.abs(resid - np.median(resid)))) if inl.any() else 0
    return PlaneModel(normal, offset, float(inl.mean()), noise * MM_PER_M)


def _lsq_plane(pts: np.ndarray) -> tuple[np.ndarray, float]:
    """Total least squares plane through points: (unit normal, offset)."""
    c = pts.mean(axis=0)
    q = pts - c
    _, vecs = np.linalg.eigh(q.T @ q)
    n = vecs[:, 0]  # eigenvector of the smallest eigenvalue
    return n, float(-n @ c)
