"""Albedo and emission of elements where they vary over a surface (no bpy).

The input gives them per corner (``SceneInput.corner_reflectance``/``corner_emission``)
and, inside triangles, as one stratified sample per lattice sub-triangle
(``scene.Texture``). An element takes their mean over its own area: what it reflects and
emits as a whole, so a checker bounces its mean colour however it is cut.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .geometry import triangle_areas_normals
from .mesh import ElementMesh, lattice, lattice_index

if TYPE_CHECKING:
    from .prepare import Prepared


def _rule(m: int) -> np.ndarray:
    """(m², 3) barycentric points of equal weight: the centroids of ``lattice(m)``."""
    bary, tris = lattice(m)
    return bary[tris].mean(axis=1)


# points an element is read at, by how many texture sub-triangles it covers
_RULES = {1: _rule(1), 2: _rule(2), 4: _rule(4), 8: _rule(8)}


def barycentric(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(…, 3) barycentric coordinates of ``points`` (…, 3) in the planes of triangles
    ``corners`` (…, 3, 3)."""
    a = corners[..., 0, :]
    v0, v1, v2 = corners[..., 1, :] - a, corners[..., 2, :] - a, points - a
    d00, d01, d11 = (v0 * v0).sum(-1), (v0 * v1).sum(-1), (v1 * v1).sum(-1)
    d20, d21 = (v2 * v0).sum(-1), (v2 * v1).sum(-1)
    den = np.maximum(d00 * d11 - d01 * d01, 1e-300)
    b1 = (d11 * d20 - d01 * d21) / den
    b2 = (d00 * d21 - d01 * d20) / den
    return np.stack([1.0 - b1 - b2, b1, b2], axis=-1)


def _interpolate(corner_values: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Linear interpolation of (n, 3, 3) corner values at (n, 3) barycentrics, written
    from corner 0 so that equal corners give exactly their value."""
    c0 = corner_values[:, 0]
    return (c0 + (corner_values[:, 1] - c0) * bary[:, 1:2]
            + (corner_values[:, 2] - c0) * bary[:, 2:3])


def element_surface(prep: Prepared, mesh: ElementMesh) -> tuple[np.ndarray, np.ndarray]:
    """(reflectance, emission) (E, 3) each: the area mean over every element of the
    input's per-corner and texture values (``prep.corner_reflectance`` must be set).

    Without texture samples in its triangle the mean is the corners' interpolation at
    the element's centroid (exact for linear values such as vertex colours). With them
    the element averages the samples at m² evenly spread points (m from 1 to 8, about
    one point per sub-triangle it covers)."""
    src = prep.occluders[mesh.source]
    tri = prep.corners[src]
    bary = barycentric(mesh.corners, tri[:, None])  # (E, 3 element corners, 3)
    centroid = bary.mean(axis=1)
    rho = _interpolate(prep.corner_reflectance[src], centroid)
    emit = _interpolate(prep.corner_emission[src], centroid)
    tex = prep.texture
    if tex is None:
        return rho, emit
    cuts = tex.cuts[src]
    has = np.flatnonzero(cuts > 0)
    if not len(has):
        return rho, emit
    offsets = tex.offsets()
    tri_area = triangle_areas_normals(tri[has])[0]
    covers = mesh.area[has] / np.maximum(tri_area, 1e-300) * cuts[has] ** 2
    level = np.select([covers < 0.5, covers < 4.0, covers < 16.0], [1, 2, 4], 8)
    for m, rule in _RULES.items():
        sel = has[level == m]
        if not len(sel):
            continue
        q = len(rule)
        pts = np.einsum("qk,ekc->eqc", rule, bary[sel]).reshape(-1, 3)
        k = np.repeat(cuts[sel], q)
        rows = lattice_index(pts, k) + np.repeat(offsets[src[sel]], q)
        rho[sel] = _mean(tex.reflectance[rows].reshape(-1, q, 3))
        emit[sel] = _mean(tex.emission[rows].reshape(-1, q, 3))
    return rho, emit


def _mean(values: np.ndarray) -> np.ndarray:
    """Mean over axis 1 (a power of two long) by pairwise halving: equal values give
    exactly their value (a running sum of them rounds at 3x)."""
    n = values.shape[1]
    while values.shape[1] > 1:
        values = values[:, 0::2] + values[:, 1::2]
    return values[:, 0] / n
