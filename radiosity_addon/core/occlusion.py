"""Ambient occlusion at points: the share of a cosine-weighted hemisphere that is open
within a distance (no bpy). Cycles' Ambient Occlusion bake gives the same quantity."""

from __future__ import annotations

import numpy as np

from .raycast import RayEngine
from .sampling import cosine_directions

PATTERNS = 32  # stratified direction patterns drawn per call


def ambient_occlusion(
    engine: RayEngine,
    p: np.ndarray,  # (m, 3) points
    n: np.ndarray,  # (m, 3) shading normals
    ng: np.ndarray,  # (m, 3) surface normals (ray origins leave along them)
    rays: int,
    distance: float,  # normalised units
    eps: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """(m,) fraction of cosine-weighted rays that meet nothing within ``distance``; rays
    that dip below the surface (a tilted shading normal) count as blocked."""
    m = len(p)
    if m == 0 or rays <= 0:
        return np.ones(m)
    loc, frame = cosine_directions(n, rays, rng, PATTERNS)
    d = np.matmul(loc, frame)  # (m, rays, 3)
    up = np.einsum("mkj,mj->mk", d, ng.astype(np.float32)) > 0
    start = np.repeat((p + ng * eps).astype(np.float32), rays, axis=0)
    tfar = np.where(up.reshape(-1), np.float32(distance), np.float32(0))
    blocked = engine.occluded(start, d.reshape(-1, 3), tfar).reshape(m, rays)
    return (up & ~blocked).mean(axis=1)
