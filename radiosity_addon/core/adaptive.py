"""Adaptive sampling per output point: rays go where the estimate is still noisy (no bpy).

A point is gathered in passes that take 1/16, 1/16 and 1/8 of its rays, then an eighth
at a time (``Tuning.adaptive_passes``), each pass a slice of the point's own stratified
patterns (see strata.py), so that the passes a point takes together are one stratified
set, as clean as a bake without adaptive sampling. After the second pass and each one
after it, the new pass and the ones before it are two estimates of the same light; their
difference gives the standard error of the combined one (an overestimate: the slices are
stratified against each other). A point's shadow rays and its gather rays are two such
estimates, and each stops on its own: in full sun the shadow rays agree at once while
the bounce light is still noisy, in a penumbra the other way round. A part stops once
the error of its mesh neighbours, relative to √(their light × the scene's mean light) as
Cycles weighs its pixels, is below its share of the threshold: pooled, as one pair of
estimates is a poor judge of its own spread, and not its own, which would bias it (see
``still_noisy``). The shadow rays' share is fixed; the gather's is what they leave of
the threshold (``gather_allowance``), so where the shadow rays are clean the gather
stops sooner for the same total error. A point that never stops takes exactly the
rays of a bake without adaptive sampling, so the threshold only ever takes rays from
where they were not needed.

The gather's threshold holds for a point's first quarter of rays
(``Tuning.threshold_holds``) and grows with the root of its rays after that
(``grown``): there its rays grow with its standard deviation, not its variance, which
for a given number of rays gives the least total squared error (Neyman's allocation).
One threshold for all spends most of a level's rays on shaded, bounce-lit points that
cannot reach it, each ray there buying less than one elsewhere.
"""

from __future__ import annotations

import numpy as np

MIN_ADAPTIVE = 32  # fewer rays than this per point are cast in one pass
# a part (shadow rays, gather rays) with fewer rays than this takes all of them: its
# first two passes would hold under 16, too few for their agreement to mean anything
MIN_PART = 128
DARK = 0.1  # points darker than this × the mean light are judged as that bright
# the share of a point's squared error allowed to its shadow rays (the rest is its gather's)
LIGHT_ERROR_SHARE = 0.25


def is_adaptive(gather_rays: int, light_samples: int, threshold: float) -> bool:
    """Whether points are gathered in passes: not when adaptive sampling is off or the
    counts are too small to slice."""
    return threshold > 0 and max(gather_rays, light_samples) >= MIN_ADAPTIVE


def pair_variance(before: np.ndarray, new: np.ndarray, w_before, w_new) -> np.ndarray:
    """(m,) squared standard error of the weighted mean of two independent estimates
    ``before`` and ``new`` (m,) with ray shares ``w_before`` and ``w_new``: a share w of
    the rays has variance σ²/w, so E[(a − b)²] = σ²(1/w_a + 1/w_b), and the mean of both
    has σ²/(w_a + w_b)."""
    sigma2 = (before - new) ** 2 / (1.0 / w_before + 1.0 / w_new)
    return sigma2 / (w_before + w_new)


def relative(variance: np.ndarray, light: np.ndarray, level: float) -> np.ndarray:
    """(m,) a squared standard error relative to √(light × level), ``level`` the scene's
    mean light, as Cycles weighs its pixels: a point brighter than the scene's mean is
    held to a smaller share of its light (its error is what a bake's RMS error is made
    of), a darker one to a larger; points darker than DARK × level count as that bright."""
    return variance / (np.maximum(light, DARK * level) * level)


def still_noisy(err2: np.ndarray, active: np.ndarray, edges: np.ndarray | None,
                threshold: float | np.ndarray) -> np.ndarray:
    """(n,) bool: the ``active`` points that go on. ``err2`` (n,) is each active point's
    squared relative error; ``edges`` (K, 2) join neighbouring points (or None).

    A point is judged by its active neighbours' errors, not its own: where a point's
    rays happened to miss something bright, its two estimates agree, and were that to
    stop it, the points that stop would be the ones that came out dark (a bias of a few
    per cent on a dimly lit face, measured). The neighbours' rays are their own, so
    what a point found cannot decide whether it keeps it. A point with no active
    neighbour is judged by its own error."""
    return active & (judged(err2, active, edges) > np.square(threshold))


def judged(err2: np.ndarray, active: np.ndarray, edges: np.ndarray | None) -> np.ndarray:
    """(n,) each point's squared error as its ``active`` neighbours show it (the mean of
    theirs, see ``still_noisy``); its own where it has none."""
    n = len(err2)
    own = np.where(active, err2, 0.0)
    total = np.zeros(n)
    count = np.zeros(n)
    if edges is not None and len(edges):
        both = active[edges[:, 0]] & active[edges[:, 1]]
        i, j = edges[both, 0], edges[both, 1]
        total = np.bincount(i, own[j], n) + np.bincount(j, own[i], n)
        count = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    return np.where(count > 0, total / np.maximum(count, 1.0), own)


def gather_allowance(light_err2: np.ndarray, threshold: float) -> np.ndarray:
    """(n,) the squared error allowed to a point's gather: what its shadow rays leave of
    threshold² (their error ``light_err2`` (n,), as the neighbours show it), never less
    than the gather's own share. In full sun the shadow rays agree at once and the
    gather may take the whole threshold; where they are still noisy it keeps
    1 − LIGHT_ERROR_SHARE of it."""
    t2 = threshold * threshold
    return t2 - np.minimum(light_err2, LIGHT_ERROR_SHARE * t2)


def grown(threshold: float | np.ndarray, share: np.ndarray, holds: float) -> np.ndarray:
    """(n,) the threshold held to a part that took ``share`` (n,) of its rays: the
    ``threshold`` until ``holds`` of them, × √(share / holds) after. Past that a part
    stops at N rays once its error σ / √N is under threshold × √(N / N_h), that is at
    N = σ √N_h / threshold: rays in proportion to σ, for the least total of σ² / N
    over the points for the rays they take."""
    return threshold * np.sqrt(np.maximum(share / holds, 1.0))
