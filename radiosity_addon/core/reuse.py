"""Reuse of gathered light between neighbouring output points where it is smooth (no bpy).

Indirect light changes over the distance to what a point sees (Ward, Rubinstein & Clear
1988): where mesh neighbours are closer than a small share ``a`` of their harmonic mean
hit distance R and face the same way, each one's gather estimates the others' light as
well, so their rays can be pooled. Ward's error measure ε = d / R + √(1 − n·n′) gives
each neighbour the weight 1 − ε / a (0 beyond ``a``): at a contact or in a corner R is
short and nothing is pooled; on an open wall of a dense mesh every neighbour is. Each
estimate is weighed by its rays as well (its share of the full count), so the pool is
the mean of all the rays it holds, the point's own rays counting fully. Direct light,
with its sharp shadows, is never pooled, also not the part of it the gather rays find
(emitters they hit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Neighbours:
    """Pairs of points (i, j) that pool their light, with weight ``k`` in (0, 1]."""

    i: np.ndarray  # (K,)
    j: np.ndarray  # (K,)
    k: np.ndarray  # (K,)
    n: int  # points

    @classmethod
    def none(cls, n: int) -> Neighbours:
        z = np.zeros(0, np.int64)
        return cls(z, z, np.zeros(0), n)

    @classmethod
    def within(cls, position: np.ndarray, normal: np.ndarray | None,
               hit_distance: np.ndarray, edges: np.ndarray | None, a: float) -> Neighbours:
        """The ``edges`` (K, 2) whose ends are within Ward's ε < ``a`` of each other, R
        the smaller of their harmonic mean hit distances (``hit_distance`` (n,));
        ``normal`` None: by distance alone."""
        n = len(position)
        if a <= 0 or edges is None or not len(edges):
            return cls.none(n)
        i, j = edges[:, 0], edges[:, 1]
        d = np.linalg.norm(position[i] - position[j], axis=1)
        r = np.maximum(np.minimum(hit_distance[i], hit_distance[j]), 1e-30)
        turn = 0.0 if normal is None else np.sqrt(
            np.clip(1.0 - np.einsum("ij,ij->i", normal[i], normal[j]), 0.0, None))
        k = 1.0 - (d / r + turn) / a
        keep = k > 0
        return cls(i[keep], j[keep], k[keep], n)

    def total(self, values: np.ndarray) -> np.ndarray:
        """(n, ...) each point's value plus its neighbours' weighted by k."""
        out = np.array(values, float, copy=True)
        if not len(self.k):
            return out
        flat = out.reshape(self.n, -1)
        src = np.asarray(values, float).reshape(self.n, -1)
        for c in range(flat.shape[1]):
            flat[:, c] += np.bincount(self.i, self.k * src[self.j, c], self.n)
            flat[:, c] += np.bincount(self.j, self.k * src[self.i, c], self.n)
        return out

    def pooled(self, sums: np.ndarray, share: np.ndarray) -> np.ndarray:
        """(n, ...) the pooled mean: ``sums`` (n, ...) are each point's estimates times
        its ``share`` (n,) of the rays, so each neighbour counts by its rays."""
        weight = self.total(share)
        return self.total(sums) / np.maximum(weight, 1e-30).reshape((-1,) + (1,) * (
            np.ndim(sums) - 1))

    def pooled_variance(self, variance: np.ndarray, share: np.ndarray) -> np.ndarray:
        """(n,) variance of ``pooled`` from each point's own (n,): Σ (k s)² v / (Σ k s)²."""
        weight = self.total(share)
        sq = (share * share) * variance
        acc = sq.copy()
        if len(self.k):
            k2 = self.k * self.k
            acc += np.bincount(self.i, k2 * sq[self.j], self.n)
            acc += np.bincount(self.j, k2 * sq[self.i], self.n)
        return acc / np.maximum(weight * weight, 1e-60)
