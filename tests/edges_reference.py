"""The whole-image step and crease detectors that ``wastseg.edges._seeds`` replaced.

Kept as the oracle ``test_edges.py`` pins the one-pass kernel to: four full-crop response planes
per detector, then non-maximum suppression and the two hysteresis levels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from wastseg.edges import CREASE_LOW, DIRS, _step_levels
from wastseg.params import EdgeParams


def steps(
    sm: np.ndarray, key: np.ndarray, sigma: float, p: EdgeParams
) -> tuple[np.ndarray, np.ndarray]:
    """Strong and weak step pixels, whole-image passes (the reference ``_seeds`` is pinned to)."""
    resp = _directional_max(_step_response(sm, key, int(p.step_radius_px)), p.thin)
    hi, lo = _step_levels(sigma, p)
    return resp >= hi, resp >= lo


def creases(
    sm: np.ndarray, key: np.ndarray, fx: float, p: EdgeParams
) -> tuple[np.ndarray, np.ndarray]:
    bend = _crease_angle(sm, key, int(p.normal_radius_px), float(fx), bool(p.concave_only))
    ang = _directional_max(bend, p.thin)
    return ang >= p.normal_angle_deg, ang >= CREASE_LOW * p.normal_angle_deg


@njit(cache=True, nogil=True)
def _step_response(sm, key, r):
    """Per direction: |d(+r) - d(-r)| - |d(+2r) - d(+r)| - |d(-r) - d(-2r)|, all four
    samples in one mask."""
    h, w = sm.shape
    out = np.zeros((4, h, w), np.float32)
    for y in range(h):
        for x in range(w):
            k = key[y, x]
            if k <= 0:
                continue
            for q in range(4):
                dy = DIRS[q, 0]
                dx = DIRS[q, 1]
                ya, xa = y - 2 * r * dy, x - 2 * r * dx
                yb, xb = y + 2 * r * dy, x + 2 * r * dx
                if ya < 0 or yb < 0 or ya >= h or yb >= h or xa < 0 or xb < 0 or xa >= w or xb >= w:
                    continue
                y1, x1 = y - r * dy, x - r * dx
                y2, x2 = y + r * dy, x + r * dx
                if key[ya, xa] != k or key[y1, x1] != k or key[y2, x2] != k or key[yb, xb] != k:
                    continue
                m2, m1, p1, p2 = sm[ya, xa], sm[y1, x1], sm[y2, x2], sm[yb, xb]
                v = abs(p1 - m1) - abs(p2 - p1) - abs(m1 - m2)
                if v > 0:
                    out[q, y, x] = v
    return out


@njit(cache=True, nogil=True, fastmath=True)
def _crease_angle(sm, key, r, fx, concave_only):
    """Per direction: the bend atan(g_left) - atan(g_right) in degrees (> 0: a valley)."""
    h, w = sm.shape
    out = np.zeros((4, h, w), np.float32)
    for y in range(h):
        for x in range(w):
            k = key[y, x]
            if k <= 0:
                continue
            px_mm = max(sm[y, x], 1.0) / fx
            for q in range(4):
                dy = DIRS[q, 0]
                dx = DIRS[q, 1]
                ya, xa = y - r * dy, x - r * dx
                yb, xb = y + r * dy, x + r * dx
                if ya < 0 or yb < 0 or ya >= h or yb >= h or xa < 0 or xb < 0 or xa >= w or xb >= w:
                    continue
                if key[ya, xa] != k or key[yb, xb] != k:
                    continue
                run = r * px_mm * np.sqrt(dy * dy + dx * dx)
                gl = (sm[y, x] - sm[ya, xa]) / run
                gr = (sm[yb, xb] - sm[y, x]) / run
                dif = gl - gr
                if concave_only and dif <= 0.0:
                    continue
                # atan(gl) - atan(gr) = atan2(gl - gr, 1 + gl gr)
                out[q, y, x] = np.degrees(abs(np.arctan2(dif, 1.0 + gl * gr)))
    return out


@njit(cache=True, nogil=True)
def _directional_max(resp, thin):
    """Max over directions; with ``thin``, a response counts only where it is a maximum
    along its own direction (non-maximum suppression: >= the previous, > the next pixel)."""
    nd, h, w = resp.shape
    out = np.zeros((h, w), np.float32)
    for y in range(h):
        for x in range(w):
            best = np.float32(0.0)
            for q in range(nd):
                v = resp[q, y, x]
                if v <= best:
                    continue
                if thin:
                    dy = DIRS[q, 0]
                    dx = DIRS[q, 1]
                    ya, xa = y - dy, x - dx
                    yb, xb = y + dy, x + dx
                    if 0 <= ya < h and 0 <= xa < w and resp[q, ya, xa] > v:
                        continue
                    if 0 <= yb < h and 0 <= xb < w and resp[q, yb, xb] >= v:
                        continue
                best = v
            out[y, x] = best
    return out
