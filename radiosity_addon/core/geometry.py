"""Small vectorised geometry helpers on triangle arrays."""

from __future__ import annotations

import numpy as np


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis; zero vectors stay zero."""
    v = np.asarray(v)
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]  # half np.linalg.norm's time
    return np.divide(v, n, out=np.zeros_like(v, dtype=np.float64), where=n > 0)


def triangle_cross(corners: np.ndarray) -> np.ndarray:
    """(…,3,3) corners → (…,3) cross product whose length is twice the area."""
    return np.cross(
        corners[..., 1, :] - corners[..., 0, :], corners[..., 2, :] - corners[..., 0, :]
    )


def triangle_areas_normals(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = triangle_cross(corners)
    length = np.linalg.norm(c, axis=-1)
    return 0.5 * length, normalize(c)


def orthonormal_frames(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangent and bitangent for unit normals (Duff et al. 2017, branchless)."""
    sign = np.where(n[..., 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n[..., 2])
    b = n[..., 0] * n[..., 1] * a
    t = np.stack([1.0 + sign * n[..., 0] ** 2 * a, sign * b, -sign * n[..., 0]], axis=-1)
    s = np.stack([b, sign + n[..., 1] ** 2 * a, -n[..., 1]], axis=-1)
    return t, s


def uniform_barycentric(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(…, 3) barycentric weights of uniform points on a triangle from uniform (u, v) in
    [0,1)² (square-root mapping)."""
    su = np.sqrt(u)
    return np.stack([1.0 - su, su * (1.0 - v), su * v], axis=-1)


def uniform_disk(uv: np.ndarray) -> np.ndarray:
    """(…, 2) uniform points on the unit disk from uniform ``uv`` (…, 2) in [0,1)²
    (polar: radius √u, angle 2πv)."""
    r = np.sqrt(uv[..., 0])
    ang = 2 * np.pi * uv[..., 1]
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1)


def sample_triangles(corners: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Uniform points on triangles from uniform (u, v) in [0,1)²."""
    b = uniform_barycentric(u, v)
    return (
        b[..., 0:1] * corners[..., 0, :]
        + b[..., 1:2] * corners[..., 1, :]
        + b[..., 2:3] * corners[..., 2, :]
    )


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of linear RGB (used only to rank shooters and split elements)."""
    rgb = np.asarray(rgb)
    # einsum, not `@`: a matrix-vector product this long is threaded by OpenBLAS, whose
    # idle workers then spin (sched_yield) on the cores the bake's own threads need
    flat = np.einsum("ic,c->i", rgb.reshape(-1, 3), np.array([0.2126, 0.7152, 0.0722]))
    return flat.reshape(rgb.shape[:-1])
