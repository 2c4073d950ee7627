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

import numpy as np


def ray_count(resolution: int) -> int:
    """Rays one hemi-cube casts: R² on top and 4 · R · R/2 on the sides."""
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


def pixel_samples_batch(
    resolution: int, cubes: int, rng: np.random.Generator | None
) -> tuple[np.ndarray, np.ndarray]:
    """``cubes`` independently jittered and rotated hemi-cubes: (C, n, 3) and (C, n)."""
    r = int(resolution)
    half = r // 2
    d = 2.0 / r
    c = cubes
    jt = rng.random((c, r, r, 2)) if rng is not None else np.full((c, r, r, 2), 0.5)
    ix, iy = np.meshgrid(np.arange(r), np.arange(r), indexing="ij")
    x = -1.0 + (ix + jt[..., 0]) * d
    y = -1.0 + (iy + jt[..., 1]) * d
    top_dir = np.stack([x, y, np.ones_like(x)], axis=-1).reshape(c, -1, 3)
    top_ff = (d * d / (np.pi * (x * x + y * y + 1.0) ** 2)).reshape(c, -1)
    # one side face (x = 1), coordinates (a along y, z up); the others are rotations of it
    js = rng.random((c, 4, r, half, 2)) if rng is not None else np.full((c, 4, r, half, 2), 0.5)
    ia, iz = np.meshgrid(np.arange(r), np.arange(half), indexing="ij")
    a = (-1.0 + (ia + js[..., 0]) * d).reshape(c, 4, -1)
    z = ((iz + js[..., 1]) * d).reshape(c, 4, -1)
    side_ff = (z * d * d / (np.pi * (a * a + z * z + 1.0) ** 2)).reshape(c, -1)
    one = np.ones_like(a[:, 0])
    sides = [
        np.stack([one, a[:, 0], z[:, 0]], -1),
        np.stack([-one, -a[:, 1], z[:, 1]], -1),
        np.stack([-a[:, 2], one, z[:, 2]], -1),
        np.stack([a[:, 3], -one, z[:, 3]], -1),
    ]
    dirs = np.concatenate([top_dir, *sides], axis=1)
    ff = np.concatenate([top_ff, side_ff], axis=1)
    if rng is not None:
        phi = rng.random(c)[:, None] * 2.0 * np.pi
        cs, sn = np.cos(phi), np.sin(phi)
        x0 = dirs[..., 0] * cs - dirs[..., 1] * sn
        y0 = dirs[..., 0] * sn + dirs[..., 1] * cs
        dirs = np.stack([x0, y0, dirs[..., 2]], axis=-1)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    ff /= ff.sum(axis=1, keepdims=True)
    return dirs, ff
