"""Pooling gathered indirect light between neighbouring output samples (no bpy)."""

from __future__ import annotations

import numpy as np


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
    if passes <= 0 or len(edges) == 0:
        return indirect
    a, b = edges[:, 0], edges[:, 1]
    d = np.linalg.norm(position[a] - position[b], axis=1)
    w = np.clip(1.0 - d / (radius * np.minimum(hmean[a], hmean[b])), 0.0, None)
    keep = w > 0
    a, b, w = a[keep], b[keep], w[keep]
    s = len(indirect)
    wsum = 1.0 + np.bincount(a, w, minlength=s) + np.bincount(b, w, minlength=s)
    out = indirect
    for _ in range(passes):
        acc = out.copy()
        for c in range(3):
            acc[:, c] += np.bincount(a, w * out[b, c], minlength=s)
            acc[:, c] += np.bincount(b, w * out[a, c], minlength=s)
        out = acc / wsum[:, None]
    return out
