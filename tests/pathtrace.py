"""A brute-force path tracer for reference values in tests (diffuse surfaces, uniform sky,
point-like sun lamps, no emitters): independent of the radiosity machinery, slow but
unbiased."""

from __future__ import annotations

import numpy as np

from radiosity_addon.core.geometry import normalize, orthonormal_frames, triangle_areas_normals
from radiosity_addon.core.raycast import EmbreeEngine


def outgoing_radiance(
    sc, points: np.ndarray, normals: np.ndarray, paths: int, bounces: int = 10, seed: int = 0
) -> np.ndarray:
    """(N, 3) radiance leaving ``points`` (on surfaces of reflectance ``sc.reflectance[0]``
    facing ``normals``): L = ρ · E[L_in] over cosine-sampled paths, every surface
    two-sided, rays that escape bring ``sc.sky``; each sun lamp (angle 0) of ``sc.lights``
    adds ρ E cos / π at every path vertex it reaches (next-event estimation)."""
    rng = np.random.default_rng(seed)
    v = np.asarray(sc.vertices, float)
    lo, hi = v.min(0), v.max(0)
    c, s = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    corners = ((v - c) / s)[sc.triangles]
    _, tri_n = triangle_areas_normals(corners)
    rho = np.asarray(sc.reflectance, float)[sc.tri_material]
    eng = EmbreeEngine(corners)
    eps = 1e-5
    n = len(points)
    p = np.repeat((np.asarray(points) - c) / s, paths, axis=0)
    nrm = np.repeat(np.asarray(normals, float), paths, axis=0)
    through = np.ones((len(p), 3))
    total = np.zeros((len(p), 3))
    alive = np.arange(len(p))
    first = True
    suns = [
        (normalize(np.asarray(sl.direction, float)), np.asarray(sl.irradiance, float))
        for sl in (sc.lights or [])
    ]
    for _ in range(bounces):
        if not len(alive):
            break
        for w, irr in suns:  # direct sun at the current path vertices
            cos = nrm[alive] @ w
            lit = alive[cos > 0]
            if len(lit):
                o = p[lit] + nrm[lit] * eps
                blocked = eng.occluded(o, np.repeat(w[None], len(lit), 0), np.full(len(lit), 1e30))
                ok = lit[~blocked]
                rho_here = np.asarray(sc.reflectance, float)[0] if first else 1.0
                total[ok] += (through[ok] * rho_here) * irr * (nrm[ok] @ w)[:, None] / np.pi
        u = rng.random((len(alive), 2))
        r, phi = np.sqrt(u[:, 0]), 2 * np.pi * u[:, 1]
        t, b = orthonormal_frames(nrm[alive])
        z = np.sqrt(np.clip(1 - u[:, 0], 0, 1))
        d = normalize(
            t * (r * np.cos(phi))[:, None]
            + b * (r * np.sin(phi))[:, None]
            + nrm[alive] * z[:, None]
        )
        if first:  # the reflectance at the start points
            through[alive] *= np.asarray(sc.reflectance, float)[0]
            first = False
        hits = eng.intersect(p[alive] + nrm[alive] * eps, d)
        miss = hits.prim < 0
        total[alive[miss]] += through[alive[miss]] * np.asarray(sc.sky, float)
        keep = ~miss
        idx, j = alive[keep], hits.prim[keep]
        y = p[idx] + d[keep] * hits.t[keep, None].astype(float)
        ny = tri_n[j] * np.where(np.einsum("ij,ij->i", d[keep], tri_n[j]) > 0, -1.0, 1.0)[:, None]
        p[idx], nrm[idx] = y, ny
        through[idx] *= rho[j]
        alive = idx
    eng.close()
    return total.reshape(n, paths, 3).mean(axis=1)
