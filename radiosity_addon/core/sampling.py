"""Stratified sample patterns shared by the hemi-cube, the gather and light sampling."""

from __future__ import annotations

import numpy as np


def stratified_2d(n: int, rng: np.random.Generator, count: int = 1) -> np.ndarray:
    """``count`` independent jittered patterns of ``n`` points in [0,1)², shape (count, n, 2).

    Uses a k×k grid (k = ⌊√n⌋) jittered per cell; leftover points are uniform.
    """
    k = int(np.sqrt(n))
    grid = k * k
    iy, ix = np.divmod(np.arange(grid), k)
    base = np.stack([ix, iy], axis=-1).astype(np.float64)
    pts = (base[None] + rng.random((count, grid, 2))) / k
    if n > grid:
        pts = np.concatenate([pts, rng.random((count, n - grid, 2))], axis=1)
    return pts


def cosine_hemisphere(uv: np.ndarray) -> np.ndarray:
    """Map [0,1)² to cosine-weighted directions about +z (Shirley–Chiu concentric disk),
    which keeps strata compact so stratification survives the mapping."""
    a = 2.0 * uv[..., 0] - 1.0
    b = 2.0 * uv[..., 1] - 1.0
    use_a = np.abs(a) > np.abs(b)
    safe_a = np.where(a == 0, 1.0, a)
    safe_b = np.where(b == 0, 1.0, b)
    r = np.where(use_a, a, b)
    phi = np.where(use_a, (np.pi / 4) * (b / safe_a), (np.pi / 2) - (np.pi / 4) * (a / safe_b))
    x = r * np.cos(phi)
    y = r * np.sin(phi)
    z = np.sqrt(np.clip(1.0 - x * x - y * y, 0.0, 1.0))
    return np.stack([x, y, z], axis=-1)


def to_world(local: np.ndarray, t: np.ndarray, s: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Local (x, y, z) about frame (t, s, n) → world directions; frames broadcast."""
    return local[..., 0:1] * t + local[..., 1:2] * s + local[..., 2:3] * n


POINTS_PER_PATTERN = 16  # points of a call that share one stratified pattern, at most


def pattern_count(m: int, least: int) -> int:
    """Stratified patterns to draw for a call of ``m`` points: at least ``least``, no
    fewer than one per POINTS_PER_PATTERN points, at most ``m``. Points that share a
    pattern share its error, and an average over many of them (a gather over element
    vertices) keeps it: a bigger call must not mean more points per pattern."""
    return max(1, min(m, max(least, -(-m // POINTS_PER_PATTERN))))


def cosine_directions(
    n: np.ndarray, count: int, rng: np.random.Generator, patterns: int, strata=None
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` cosine-weighted directions about each of the (m, 3) unit normals ``n``:
    a few stratified patterns per call, each point one of them at a random turn about its
    normal. Returns (m, k, 3) local directions and (m, 3, 3) frames (rows t, s, n), both
    float32: the world directions are ``local @ frame``. With ``strata`` (a
    :class:`strata.Strata`) each point keeps its own pattern and turn, and k is this
    pass's slice of the ``count``."""
    from .geometry import orthonormal_frames

    m = len(n)
    if strata is not None:
        uv, pick = strata.patterns(count, patterns, -1)
        loc = np.take(cosine_hemisphere(uv).astype(np.float32), pick, axis=0)
        phi = strata.turn()
    else:
        npat = pattern_count(m, patterns)
        local = cosine_hemisphere(stratified_2d(count, rng, npat)).astype(np.float32)
        loc = np.take(local, rng.permutation(m) % npat, axis=0)
        phi = rng.random(m) * 2 * np.pi
    t, s = orthonormal_frames(n)
    c, si = np.cos(phi)[:, None], np.sin(phi)[:, None]
    t, s = c * t + si * s, -si * t + c * s
    return loc, np.stack([t, s, n], axis=1).astype(np.float32)
