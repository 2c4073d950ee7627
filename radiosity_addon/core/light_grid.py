"""Which light sources matter where: a grid over the scene with, per cell, the lamps
that must be looked at one by one and the far ones that share a few rays (no bpy).

A lamp's light falls off as 1/d², so at the far end of a level it is a sliver of what
the lamps close by give. Per cell, each lamp gets a bound of what it could give there
(its intensity over the squared distance to the cell); the lamps whose bounds together
are at most FAR_SHARE of the cell's total are its far lamps. A point estimates the near
lamps one by one and the far ones as one group, each of its rays to that group picking
one lamp in proportion to its bound (Conty & Kulla 2018 do the same with a tree).
A point inside a gather, which samples one light, draws it from all lamps of its cell
by their bounds, in one lookup (``pick_one``; direct.py resamples it by what the lamp
would give the point). The bound only steers the rays: every lamp that can reach a
point keeps a nonzero chance, so the estimate stays unbiased whether the bound is tight
or not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import luminance, normalize
from .scene import AreaLight, SpotLight, SunLight

CELLS = 32  # cells along the scene's longest side
FAR_SHARE = 1.0 / 16.0  # at most this share of a cell's total bound goes to the far group
CLOSE = 0.1  # the nearest a lamp counts as, in cell sides
MAX_ENTRIES = 1 << 21  # most cells × lights (each a few bytes in five tables)
# the share of a one-light choice spread evenly over the lamps that reach a cell, so a
# lamp whose bound is a poor guess there is still picked now and then
ONE_EVEN = 0.1


@dataclass(frozen=True)
class LightGrid:
    lo: np.ndarray  # (3,) the grid's corner
    cell: float  # its cells' side
    shape: tuple[int, int, int]
    near: np.ndarray  # (lights, cells) bool: looked at one by one in that cell
    far_bound: np.ndarray  # (cells,) what the far lamps could give there together
    far_order: np.ndarray  # (cells, lights) the far lamps of each cell, brightest first
    # (cells × lights,) the cumulative odds of picking each far lamp in that order, row
    # by row, each row offset by its cell: every row runs from 0 to 1, so they are one
    # increasing sequence, searched for all points at once
    far_cdf: np.ndarray
    # (cells, lights + 1) float32: the share of the far bound in the ranks from k on
    far_tail: np.ndarray
    far_odds: np.ndarray  # (cells, lights) the odds of picking each (0 if near)
    far_sides: np.ndarray  # (cells, 6) the far bound split by direction (``facing``)
    # every lamp of a cell as one choice, for points that sample one light (inside a
    # gather): cumulative odds as ``far_cdf`` and the odds (cells, lights), ``ONE_EVEN``
    # of them spread evenly over the lamps that can reach the cell, the rest by bound
    one_cdf: np.ndarray
    one_odds: np.ndarray
    one_total: np.ndarray  # (cells,) the sum of every lamp's bound there

    @classmethod
    def of(cls, lights: list, vertices: np.ndarray) -> LightGrid | None:
        """The grid over ``vertices``' bounds, or None where it cannot help (fewer than
        two lamps that are not suns: every light is then looked at everywhere)."""
        local = [x for x in lights if not isinstance(x, SunLight)]
        if len(local) < 2 or not len(vertices):
            return None
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        side = max(float((hi - lo).max()), 1e-9) / CELLS
        while True:  # coarser cells for many lamps: (cells, lights) tables stay small
            shape = tuple(int(k) for k in np.maximum(np.ceil((hi - lo) / side), 1))
            if np.prod(shape) * len(lights) <= MAX_ENTRIES or np.prod(shape) == 1:
                break
            side *= 1.25
        centre = centres(lo, side, shape)
        bound = np.stack([in_cells(x, centre, side)[0] for x in lights], axis=1)
        near = near_lamps(bound, [isinstance(x, SunLight) for x in lights])
        far = np.where(near, 0.0, bound)
        sides = facing(lights, far, centre, side)
        total = far.sum(axis=1)
        odds = far / np.maximum(total, 1e-300)[:, None]
        order = np.argsort(-far, axis=1, kind="stable").astype(np.int32)
        ranked = np.take_along_axis(odds, order, axis=1)
        tail = np.zeros((len(far), len(lights) + 1), np.float32)
        tail[:, :-1] = np.cumsum(ranked[:, ::-1], axis=1)[:, ::-1]
        reaches = bound > 0
        every = bound.sum(axis=1)
        one = np.where(reaches, (1.0 - ONE_EVEN) * bound / np.maximum(every, 1e-300)[:, None]
                       + ONE_EVEN / np.maximum(reaches.sum(axis=1), 1)[:, None], 0.0)
        return cls(lo, side, shape, np.ascontiguousarray(near.T), total, order,
                   _rows_cdf(ranked), tail, odds, sides, _rows_cdf(one), one, every)

    def cell_of(self, p: np.ndarray) -> np.ndarray:
        """(m,) the cell of each point (points outside go to the nearest cell)."""
        ijk = np.floor((p - self.lo) / self.cell).astype(np.int64)
        ijk = np.clip(ijk, 0, np.asarray(self.shape) - 1)
        return (ijk[:, 0] * self.shape[1] + ijk[:, 1]) * self.shape[2] + ijk[:, 2]

    def far_facing(self, cell: np.ndarray, n: np.ndarray) -> np.ndarray:
        """(m,) what the far lamps could give points in ``cell`` of normal ``n``."""
        a = self.far_sides[cell]
        return (np.einsum("ij,ij->i", np.maximum(n, 0.0), a[:, :3])
                + np.einsum("ij,ij->i", np.maximum(-n, 0.0), a[:, 3:]))

    def pick_far(self, cell: np.ndarray, u: np.ndarray, skip: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """A far lamp for each of ``cell`` (m,) by uniform ``u`` (m,), and its odds;
        ``skip`` (m,): among the cell's far lamps but its ``skip`` brightest (which the
        point looks at one by one, see ``looked_at``)."""
        lowest, rest = 0, 1.0
        if skip is not None:
            lowest, rest = skip, self.far_tail[cell, skip].astype(float)
            u = 1.0 - rest + u * rest  # into the ranks from ``skip`` on
        lamp = self.far_order[cell, _rank(self.far_cdf, self.far_odds.shape[1], cell, u,
                                          lowest)]
        return lamp, self.far_odds[cell, lamp] / np.maximum(rest, 1e-300)

    def looked_at(self, cell: np.ndarray, share: np.ndarray) -> np.ndarray:
        """(m,) how many of the brightest far lamps of each ``cell`` a point must look
        at one by one for the rest to hold at most ``share`` (m,) of the cell's far
        bound: the fewest k with far_tail[cell, k] <= share."""
        return (self.far_tail[cell] > np.asarray(share, np.float32)[:, None]).sum(axis=1)

    def pick_one(self, cell: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Any lamp for each of ``cell`` (m,) by uniform ``u`` (m,), and its odds (0
        where no lamp can reach the cell)."""
        return _pick(self.one_cdf, self.one_odds, cell, u)


def _rows_cdf(odds: np.ndarray) -> np.ndarray:
    """(cells × lights,) each row's cumulative odds offset by its row number: every row
    runs from r to r + 1 (r + 0 where it has no odds), one increasing sequence."""
    cdf = np.cumsum(odds, axis=1)
    cdf[:, -1] = np.where(odds.sum(axis=1) > 0, 1.0, 0.0)
    cdf += np.arange(len(cdf), dtype=float)[:, None]
    return cdf.reshape(-1)


def _pick(cdf: np.ndarray, odds: np.ndarray, cell: np.ndarray, u: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """A light of each of ``cell``'s rows of ``cdf`` (see ``_rows_cdf``) by ``u``, and
    its odds."""
    lamp = _rank(cdf, odds.shape[1], cell, u)
    return lamp, odds[cell, lamp]


def _rank(cdf: np.ndarray, lights: int, cell: np.ndarray, u: np.ndarray, lowest=0
          ) -> np.ndarray:
    """The place in each of ``cell``'s rows of ``cdf`` (see ``_rows_cdf``) where ``u``
    falls, no lower than ``lowest``."""
    at = np.searchsorted(cdf, cell + u, side="right")
    return np.clip(at - cell * lights, lowest, lights - 1)


def reach(light) -> tuple[float, np.ndarray, float]:
    """(S, centre, extent): a lamp gives at most about S / d² at distance d from its
    centre beyond its extent (S: intensity, or radiance × area, in luminance)."""
    if isinstance(light, AreaLight):
        area = light.size_u * light.size_v
        return (float(luminance(np.asarray(light.radiance, float))) * area,
                np.asarray(light.center, float), 0.5 * float(np.hypot(light.size_u,
                                                                       light.size_v)))
    return (float(luminance(np.asarray(light.intensity, float))),
            np.asarray(light.position, float), float(light.radius))


def centres(lo: np.ndarray, side: float, shape) -> np.ndarray:
    """(cells, 3) the centres of the grid's cells, in its cell order."""
    axes = [lo[k] + side * (np.arange(shape[k]) + 0.5) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def in_cells(light, centre: np.ndarray, side: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What ``light`` could give in cells of ``side`` at ``centre`` (cells, 3): S / d²
    with d the distance from the cell to the lamp, no less than CLOSE of a side (so a
    lamp in or next to a cell is near there, whatever its power), 0 where the cell is
    wholly outside a spot's cone, times an area light's largest cosine toward the cell;
    a sun its irradiance. And from each centre the unit direction to the lamp (cells, 3)
    and the sine of the angle the lamp can be off it (cells,), 1 when close."""
    half = 0.5 * side * np.sqrt(3.0)  # a cell's half diagonal
    cells = len(centre)
    if isinstance(light, SunLight):
        spread = np.sin(light.angle / 2)
        return (np.full(cells, luminance(np.asarray(light.irradiance, float)) * (1 + spread)),
                np.tile(normalize(np.asarray(light.direction, float)), (cells, 1)),
                np.full(cells, spread))
    s, c, extent = reach(light)
    gap = np.maximum(np.abs(centre - c) - 0.5 * side, 0.0)
    d = np.maximum(np.sqrt(np.einsum("ij,ij->i", gap, gap)) - extent, CLOSE * side)
    bound = s / (d * d)
    vec = c - centre
    dist = np.sqrt(np.einsum("ij,ij->i", vec, vec))
    toward = vec / np.maximum(dist, 1e-30)[:, None]
    # the sine of the largest angle between the centre's direction and any point's in
    # the cell to any point of the lamp
    sin = np.minimum((half + extent) / np.maximum(dist, 1e-30), 1.0)
    if isinstance(light, SpotLight):
        # outside the cone when the angle to the axis exceeds the cone's and the cell's:
        # cos(axis, cell) < cos(half angle + spread)
        cos_axis = -toward @ normalize(np.asarray(light.direction, float))
        ch = light.cos_half_angle
        reach_cos = ch * np.sqrt(1.0 - sin * sin) - np.sqrt(max(1.0 - ch * ch, 0.0)) * sin
        bound = bound * ((cos_axis >= reach_cos) | (sin >= 1.0))
    if isinstance(light, AreaLight):
        # at most the cosine of the light's normal with a direction into the cell (0
        # behind it; widened as in ``facing``)
        cos_l = -toward @ normalize(np.asarray(light.normal, float))
        bound = bound * np.clip(cos_l + np.sqrt(2.0) * sin, 0.0, 1.0)
    return bound, toward, sin


def facing(lights: list, far: np.ndarray, centre: np.ndarray, side: float) -> np.ndarray:
    """(cells, 6) per cell, the bounds ``far`` (cells, lights) of its far lamps split
    over the six axis directions (+x, +y, +z, −x, −y, −z) by the cosine their light can
    come in at: a point of normal n gets at most Σ_k n_k⁺ A_k + n_k⁻ A_{k+3} (as n·w ≤
    Σ_k n_k⁺ w_k⁺ + n_k⁻ w_k⁻), so a floor does not count the lamps level with it in
    full."""
    out = np.zeros((len(centre), 6))
    for li in np.flatnonzero(far.any(axis=0)):
        _, toward, spread = in_cells(lights[li], centre, side)
        # any direction w within the spread of the centre's u has |w_k - u_k| <=
        # 2 sin(θ/2) <= sqrt(2) sin θ (θ at most 90°): widen each component by that
        slack = np.sqrt(2.0) * spread[:, None]
        out[:, :3] += far[:, li, None] * np.minimum(np.maximum(toward, 0.0) + slack, 1.0)
        out[:, 3:] += far[:, li, None] * np.minimum(np.maximum(-toward, 0.0) + slack, 1.0)
    return out


def near_lamps(bound: np.ndarray, always: list[bool]) -> np.ndarray:
    """(cells, lights) bool: all lamps but the dimmest whose bounds sum to at most
    FAR_SHARE of the cell's total; ``always`` near (suns: they reach everything)."""
    order = np.argsort(bound, axis=1)  # dimmest first
    tail = np.cumsum(np.take_along_axis(bound, order, axis=1), axis=1)
    far_sorted = tail <= FAR_SHARE * bound.sum(axis=1, keepdims=True)
    near = np.ones(bound.shape, bool)
    np.put_along_axis(near, order, ~far_sorted, axis=1)
    return near | np.asarray(always, bool)[None, :]
