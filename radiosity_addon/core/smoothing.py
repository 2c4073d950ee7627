"""Pooling gathered indirect light between neighbouring output samples (no bpy)."""

from __future__ import annotations

import numpy as np

from .reuse import Neighbours


def smooth_indirect(
    indirect: np.ndarray,  # (S, 3)
    hmean: np.ndarray,  # (S,) harmonic mean distance of each sample's gather hits
    position: np.ndarray,  # (S, 3)
    edges: np.ndarray,  # (K, 2) neighbouring samples on one surface
    radius: float,
    passes: int,
) -> np.ndarray:
    """Average gathered indirect light over mesh neighbours closer than ``radius`` × their
    harmonic mean hit distance (Ward's irradiance-cache validity), ``passes`` times.

    Indirect light changes over the distance to what is seen, so on a dense mesh many
    neighbours share one value and their gathers can pool their rays; near contacts and
    corners the hit distance is short and nothing is averaged. Direct light, with its
    sharp shadows, is never smoothed."""
    near = Neighbours.within(position, None, hmean, edges, radius)
    if passes <= 0 or not len(near.k):
        return indirect
    one = np.ones(len(indirect))
    out = indirect
    for _ in range(passes):
        out = near.pooled(out, one)
    return out
