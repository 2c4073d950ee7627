"""Full-matrix radiosity for small scenes: the reference that progressive shooting is
tested against (not part of the product). Stores the E×E form-factor matrix, so keep E
to a few thousand."""

from __future__ import annotations

import numpy as np

from radiosity_addon.core.geometry import orthonormal_frames, sample_triangles
from radiosity_addon.core.hemicube import pixel_samples
from radiosity_addon.core.mesh import ElementMesh
from radiosity_addon.core.raycast import RayEngine
from radiosity_addon.core.sampling import to_world


def form_factor_rows(
    mesh: ElementMesh,
    engine: RayEngine,
    rows: np.ndarray,
    resolution: int,
    cubes: int,
    rng: np.random.Generator,
    eps: float = 1e-5,
) -> np.ndarray:
    """F[i, j] from each element i in ``rows`` (front side) to every element j (front
    hits only), by ray-cast hemi-cubes with origins spread over element i."""
    out = np.zeros((len(rows), len(mesh)))
    for r, i in enumerate(rows):
        n = mesh.normal[i]
        t, s = orthonormal_frames(n[None])
        for _ in range(cubes):
            d, ff = pixel_samples(resolution, rng)
            o = sample_triangles(
                mesh.corners[np.full(len(d), i)], rng.random(len(d)), rng.random(len(d))
            )
            w = to_world(d, t, s, n[None])
            hits = engine.intersect(o + n * eps, w)
            ok = hits.prim >= 0
            j = hits.prim[ok]
            front = np.einsum("ij,ij->i", w[ok], mesh.normal[j]) < 0
            out[r] += np.bincount(j[front], ff[ok][front], minlength=len(mesh)) / cubes
    return out


def gather_solve(
    form_factors: np.ndarray,
    reflectance: np.ndarray,
    emission: np.ndarray,
    iterations: int = 200,
    method: str = "gauss-seidel",
    tol: float = 1e-7,
) -> np.ndarray:
    """Solve L = Le + ρ F L for element radiance (E, 3) by Jacobi or Gauss–Seidel."""
    f = form_factors
    lum = emission.astype(float).copy()
    for _ in range(iterations):
        before = lum.copy()
        if method == "jacobi":
            lum = emission + reflectance * (f @ lum)
        else:
            for i in range(len(lum)):
                lum[i] = emission[i] + reflectance[i] * (f[i] @ lum)
        if np.abs(lum - before).max() <= tol * max(np.abs(lum).max(), 1e-30):
            break
    return lum
