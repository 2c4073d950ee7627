"""Hemi-cube of delta form factors whose pixels are ray cast instead of z-buffered.

Local frame: the shooter's normal is +z. The top face (z = 1) has R×R pixels over
[-1, 1]²; each of the four sides (x = ±1, y = ±1) has R×R/2 pixels over [-1, 1]×[0, 1].
Delta form factors (Cohen & Greenberg 1985):
    top:  ΔF = ΔA / (π (x² + y² + 1)²)
    side: ΔF = z ΔA / (π (y² + z² + 1)²)
They sum to 1 as R → ∞; each shot rescales them to sum exactly to 1 so that a closed
scene conserves energy to rounding.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def ray_count(resolution):
    """Rays one hemi-cube casts: R² on top and 4 · R · R/2 on the sides (elementwise on
    an integer array)."""
    half = resolution // 2
    return resolution * resolution + 4 * resolution * half


def pixel_samples(
    resolution: int, rng: np.random.Generator | None
) -> tuple[np.ndarray, np.ndarray]:
    """Directions (unit, local frame) and delta form factors of every hemi-cube pixel.

    With ``rng`` each pixel is sampled at a jittered point inside it and the cube is
    rotated by a random angle about the normal, so aliasing becomes noise that averages
    out over shots; without it pixel centres are used (deterministic)."""
    d, f = pixel_samples_batch(resolution, 1, rng)
    return d[0], f[0]


@lru_cache(maxsize=16)
def _layout(resolution: int) -> tuple[np.ndarray, ...]:
    """Every pixel as (a, b) lower corner in face coordinates and the face's axes.

    A pixel's direction is C0 + a·Ca + b·Cb: top (0,0,1) + a x̂ + b ŷ; the sides
    (±1,·,·) / (·,±1,·) with b = z. Its length is √(1 + a² + b²) on every face, and its
    delta form factor w·ΔA / (π (1 + a² + b²)²) with w = 1 on top and w = b = z on a side."""
    r = int(resolution)
    half = r // 2
    d = 2.0 / r
    ix, iy = np.meshgrid(np.arange(r), np.arange(r), indexing="ij")
    top = np.stack([-1.0 + ix * d, -1.0 + iy * d], -1).reshape(-1, 2)
    ia, iz = np.meshgrid(np.arange(r), np.arange(half), indexing="ij")
    side = np.stack([-1.0 + ia * d, iz * d], -1).reshape(-1, 2)
    corner = np.concatenate([top] + [side] * 4)
    faces = [
        ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
        ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
        ((-1, 0, 0), (0, -1, 0), (0, 0, 1)),
        ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
        ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    ]
    count = [len(top)] + [len(side)] * 4
    c0, ca, cb = (np.repeat(np.array([f[k] for f in faces], float), count, 0) for k in range(3))
    weighted = np.repeat([False, True, True, True, True], count)
    f32 = np.float32
    return corner.astype(f32), c0.astype(f32), ca.astype(f32), cb.astype(f32), weighted, d


def pixel_samples_batch(
    resolution: int, cubes: int, rng: np.random.Generator | None
) -> tuple[np.ndarray, np.ndarray]:
    """``cubes`` independently jittered and rotated hemi-cubes: (C, n, 3) unit directions
    (float32) and (C, n) delta form factors that sum to 1 per cube."""
    corner, c0, ca, cb, weighted, d = _layout(resolution)
    n = len(corner)
    f32 = np.float32
    if rng is not None:
        jit = rng.random((cubes, n, 2), dtype=f32)
    else:
        jit = np.full((cubes, n, 2), 0.5, f32)
    ab = corner + jit * f32(d)  # (C, n, 2)
    a, b = ab[..., 0], ab[..., 1]
    q = 1.0 + a * a + b * b
    ff = np.where(weighted, b, f32(1.0)) / (q * q)  # ΔA / π cancel in the normalisation
    ff = ff.astype(np.float64)
    ff /= ff.sum(axis=1, keepdims=True)  # in float64: a closed scene keeps its energy
    dirs = (c0 + a[..., None] * ca + b[..., None] * cb) / np.sqrt(q)[..., None]
    if rng is not None:  # a random turn about the normal per cube
        phi = rng.random(cubes) * 2.0 * np.pi
        cs, sn = np.cos(phi), np.sin(phi)
        rot = np.zeros((cubes, 3, 3), f32)  # row-vector convention: dirs @ rot
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = cs, sn, -sn, cs
        rot[:, 2, 2] = 1.0
        dirs = np.matmul(dirs, rot)
    return dirs, ff


POOL_CUBES = 16  # cubes per pool, built once per process for every level
POOL_MAX_RAYS = 8192  # bigger cubes are jittered afresh


@lru_cache(maxsize=16)
def pattern_pool(resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """A fixed set of jittered hemi-cubes, each with its pixels in a random order:
    (P, n, 3) float32 directions and (P, n) delta form factors summing to 1 per cube.

    Shooting draws a cube from it and turns it by a random angle about the normal (in
    the frame it builds anyway), which is ~5× cheaper than jittering every pixel anew;
    the origins, laid out in stratified order over the shooter, meet the pixels in this
    random order from a random starting pixel. Seeded by the resolution: the same cubes
    in every run, so a bake stays deterministic. For ray counts up to ``POOL_MAX_RAYS``
    (``POOL_CUBES`` cubes: at most 2.6 MB)."""
    n = ray_count(resolution)
    rng = np.random.default_rng(resolution)
    dirs, ff = pixel_samples_batch(resolution, POOL_CUBES, rng)
    order = rng.permuted(np.broadcast_to(np.arange(n), (POOL_CUBES, n)), axis=1)
    dirs = np.take_along_axis(dirs, order[..., None], axis=1)
    ff = np.take_along_axis(ff, order, axis=1)
    dirs.flags.writeable = False
    ff.flags.writeable = False
    return dirs, ff


def resolution_levels(resolution: int, lowest: int) -> np.ndarray:
    """Even resolutions from ``resolution`` down to ``lowest`` in steps of √2 in size
    (2× in rays), so that weak shooters share a few pattern pools."""
    levels = {int(resolution)}
    r = float(resolution)
    while r / np.sqrt(2) >= lowest - 1e-9:
        r /= np.sqrt(2)
        levels.add(max(lowest, 2 * round(r / 2)))
    return np.array(sorted(levels))
