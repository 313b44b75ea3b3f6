"""Triangle meshes of construction waste: irregular rounded stones, chipped bricks, wood planks.

Meshes are built in an object-local frame (x = longest axis, z = the axis that ends up
vertical when the object lies in its most stable pose), centred on the volume centroid, with
consistent outward (counter-clockwise) winding so that vertex normals and the signed volume are
meaningful. All lengths are metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from wastseg.synth.fields import fbm

#: Densities used for the belt-sag load, kg/m^3 (granite-like stone, fired clay, dry softwood).
DENSITY = {"stone": 2600.0, "brick": 1800.0, "wood": 550.0}


@dataclass(frozen=True)
class Mesh:
    """A closed triangle mesh.

    Attributes
    ----------
    vertices : (N, 3) float64 ndarray
        Positions, metres.
    triangles : (M, 3) int32 ndarray
        Vertex indices, counter-clockwise seen from outside.
    smooth : bool
        Shade with interpolated vertex normals (stones) rather than face normals (bricks, wood).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    smooth: bool = False

    def transformed(self, rotation: np.ndarray, translation: np.ndarray) -> Mesh:
        """``R @ v + t`` for every vertex."""
        v = self.vertices @ np.asarray(rotation).T + np.asarray(translation)
        return Mesh(v, self.triangles, self.smooth)

    def to_open3d(self) -> o3d.t.geometry.TriangleMesh:
        m = o3d.t.geometry.TriangleMesh()
        m.vertex.positions = o3d.core.Tensor(self.vertices.astype(np.float32))
        m.triangle.indices = o3d.core.Tensor(self.triangles.astype(np.int32))
        return m


def face_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unnormalised face normals (length = 2 x area), (M, 3) float64."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    return np.cross(b - a, c - a)


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals, (N, 3) float64."""
    fn = face_normals(vertices, triangles)
    vn = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(vn, triangles[:, k], fn)
    n = np.linalg.norm(vn, axis=1, keepdims=True)
    return vn / np.maximum(n, 1e-12)


def volume_and_centroid(mesh: Mesh) -> tuple[float, np.ndarray]:
    """Enclosed volume (m^3) and volume centroid of a closed, outward-wound mesh."""
    v, t = mesh.vertices, mesh.triangles
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
    vol = vol6.sum() / 6.0
    cen = ((a + b + c) * vol6[:, None]).sum(0) / (24.0 * vol)
    return float(vol), cen


def sample_surface(mesh: Mesh, rng: np.random.Generator, spacing: float) -> np.ndarray:
    """Points spread over the surface at about one per ``spacing**2`` of area, plus the vertices.

    Returns
    -------
    (P, 3) float64 ndarray
    """
    v, t = mesh.vertices, mesh.triangles
    area = 0.5 * np.linalg.norm(face_normals(v, t), axis=1)
    n = int(area.sum() / spacing**2) + 1
    f = rng.choice(len(t), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w0, w1, w2 = 1 - s, s * (1 - r2), s * r2
    p = w0[:, None] * v[t[f, 0]] + w1[:, None] * v[t[f, 1]] + w2[:, None] * v[t[f, 2]]
    return np.concatenate([p, v])


# -- building blocks -------------------------------------------------------------------------------


def _weld(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    key = np.round(vertices * 1e7).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return vertices[first], inverse.reshape(-1)[triangles].astype(np.int32)


def grid_box(half: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed box ``[-half, half]`` with faces split into ~``cell``-sized quads (welded)."""
    half = np.asarray(half, np.float64)
    verts, tris, off = [], [], 0
    for k in range(3):
        for s in (1.0, -1.0):
            i, j = ((k + 1) % 3, (k + 2) % 3) if s > 0 else ((k + 2) % 3, (k + 1) % 3)
            ni = max(1, int(np.ceil(2 * half[i] / cell)))
            nj = max(1, int(np.ceil(2 * half[j] / cell)))
            uu, vv = np.meshgrid(
                np.linspace(-half[i], half[i], ni + 1),
                np.linspace(-half[j], half[j], nj + 1),
                indexing="ij",
            )
            p = np.zeros((ni + 1, nj + 1, 3))
            p[..., i], p[..., j], p[..., k] = uu, vv, s * half[k]
            idx = np.arange((ni + 1) * (nj + 1)).reshape(ni + 1, nj + 1) + off
            q00, q10 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
            q11, q01 = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
            tris.append(np.stack([q00, q10, q11], 1))
            tris.append(np.stack([q00, q11, q01], 1))
            verts.append(p.reshape(-1, 3))
            off += p.shape[0] * p.shape[1]
    return _weld(np.concatenate(verts), np.concatenate(tris))


def _round_box(v: np.ndarray, half: np.ndarray, radius: float) -> np.ndarray:
    """Project box-surface vertices onto the box with edges rounded to ``radius``."""
    inner = np.maximum(half - radius, 1e-6)
    q = np.clip(v, -inner, inner)
    d = v - q
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return q + radius * d / np.maximum(n, 1e-12)


def _clip_plane(v: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Move every vertex beyond the plane ``n . x = offset`` onto it (a planar cut of a convex
    body, i.e. a chip or a broken face)."""
    n = normal / np.linalg.norm(normal)
    excess = np.maximum(v @ n - offset, 0.0)
    return v - excess[:, None] * n


def _displace(v: np.ndarray, t: np.ndarray, amp: float, freq: float, volume: np.ndarray):
    """Displace vertices along their normals by fractal solid noise (amplitude in metres)."""
    n = vertex_normals(v, t)
    return v + (amp * fbm(volume, v, freq, octaves=3))[:, None] * n


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    x = rng.standard_normal(3)
    return x / np.linalg.norm(x)


def _finish(v: np.ndarray, t: np.ndarray, smooth: bool) -> Mesh:
    mesh = Mesh(v, t, smooth)
    vol, cen = volume_and_centroid(mesh)
    assert vol > 0, "mesh winding must be outward"
    return Mesh(v - cen, t, smooth)


# -- object kinds ---------------------------------------------------------------------------------


def make_stone(rng: np.random.Generator, size: float, volume: np.ndarray) -> Mesh:
    """An irregular, rounded stone with a few flattened facets; ``size`` = longest extent (m).

    Built from a subdivided icosahedron: low-frequency radial noise, anisotropic scaling
    (flattened: lying stones show their largest face), 1-4 planar cuts of a broken rock,
    Taubin smoothing to round the cut edges, fine surface noise.
    """
    ico = o3d.geometry.TriangleMesh.create_icosahedron(1.0).subdivide_midpoint(3)
    v = np.asarray(ico.vertices, np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    t = np.asarray(ico.triangles, np.int32)
    offset = rng.uniform(-10, 10, 3)
    lumps = fbm(volume, v * 0.05 + offset, 40.0 * rng.uniform(0.7, 1.3), octaves=3)
    v = v * (1.0 + 0.16 * lumps)[:, None]
    axes = np.array([1.0, rng.uniform(0.5, 0.9), rng.uniform(0.32, 0.62)])
    v = v * axes
    for _ in range(int(rng.integers(2, 7))):
        n = _random_unit(rng)
        extent = (v @ n).max()
        v = _clip_plane(v, n, extent * rng.uniform(0.68, 0.92))
    legacy = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(t)
    ).filter_smooth_taubin(number_of_iterations=int(rng.integers(1, 4)))
    v = np.asarray(legacy.vertices, np.float64)
    v = v * (size / np.ptp(v[:, 0]))
    v = _displace(v, t, 0.0012 * rng.uniform(0.5, 1.5), 90.0, volume)
    return _finish(v, t, smooth=True)


#: A brick's chip keeps at least this share of the brick's extent along the chip's normal.
MIN_CHIP_KEEP = 0.2


def make_brick(rng: np.random.Generator, dims: np.ndarray, half: bool, volume: np.ndarray) -> Mesh:
    """A worn brick (or a broken half) ``dims = (length, width, height)`` in metres.

    Rounded edges (radius 1.5-4 mm), 1-4 chips at corners and edges (planar cuts 5-25 mm
    deep), a rough broken end on halves, 0.5-1 mm surface roughness.
    """
    dims = np.asarray(dims, np.float64) * rng.uniform(0.97, 1.03, 3)
    if half:
        dims[0] = dims[0] * rng.uniform(0.42, 0.6)
    hx = dims / 2
    v, t = grid_box(hx, 0.008)
    v = _round_box(v, hx, rng.uniform(0.0015, 0.004))
    for _ in range(int(rng.integers(1, 5))):
        corner = hx * rng.choice([-1.0, 1.0], 3)
        if rng.random() < 0.5:  # an edge rather than a corner
            corner[int(rng.integers(3))] *= rng.uniform(-0.8, 0.8)
        n = corner / np.linalg.norm(corner) + 0.35 * rng.standard_normal(3)
        n /= np.linalg.norm(n)
        offset = corner @ n - rng.uniform(0.005, 0.025)
        lo, hi = (v @ n).min(), (v @ n).max()
        if offset < lo + MIN_CHIP_KEEP * (hi - lo):
            # the noise turned the normal away from its corner: the plane would cut most of the
            # brick away or flatten it onto itself (a zero-volume mesh), so no chip is made
            continue
        v = _clip_plane(v, n, offset)
    if half:  # the broken end: a tilted, rough fracture face
        n = np.array([1.0, rng.normal(0, 0.25), rng.normal(0, 0.25)])
        v = _clip_plane(v, n, hx[0] * 0.9)
        rough = np.abs(v[:, 0] - v[:, 0].max()) < 0.012
        shift = 0.006 * fbm(volume, v[rough] * 0.5 + 3.0, 60.0, 2)
        v[rough, 0] += np.minimum(shift, 0.0) * 1.5
    v = _displace(v, t, 0.0007, 120.0, volume)
    return _finish(v, t, smooth=False)


def make_wood(rng: np.random.Generator, dims: np.ndarray, volume: np.ndarray) -> Mesh:
    """A plank ``dims = (length, width, thickness)``: slightly bent and twisted, sawn or
    splintered ends, eased edges."""
    dims = np.asarray(dims, np.float64)
    hx = dims / 2
    v, t = grid_box(hx, 0.01)
    v = _round_box(v, hx, min(0.002, hx[2] * 0.3))
    xs = v[:, 0] / hx[0]
    v[:, 2] += rng.normal(0, 0.003) * (xs**2 - 1.0 / 3.0)  # bend
    v[:, 2] += rng.normal(0, 0.0015) * xs * v[:, 1] / hx[1]  # twist
    for s in (1.0, -1.0):
        end = s * v[:, 0] > hx[0] - 0.05
        if rng.random() < 0.55:  # sawn, a little off square
            n = np.array([s, rng.normal(0, 0.12), rng.normal(0, 0.05)])
            v = _clip_plane(v, n, hx[0] * 0.985)
        else:  # broken: splinters along the grain
            phase = rng.uniform(0, 2 * np.pi)
            k = rng.uniform(40, 120)
            depth = 0.025 * rng.uniform(0.4, 1.0)
            cut = hx[0] - depth * (0.5 + 0.5 * np.sin(k * v[:, 1] + phase) ** 2)
            cut -= 0.01 * np.abs(fbm(volume, v * 0.3 + 7.0, 80.0, 2))
            v[end, 0] = s * np.minimum(s * v[end, 0], cut[end])
    v = _displace(v, t, 0.0004, 150.0, volume)
    return _finish(v, t, smooth=False)
