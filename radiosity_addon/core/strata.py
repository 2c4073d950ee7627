"""Sample patterns that a point's passes share, for adaptive sampling (no bpy).

Adaptive sampling gathers a point in passes, and the passes together must be as clean as
one stratified set. So a point keeps one pattern (and one turn about its normal) for all
its passes, and each pass takes its own slice of that pattern. The pattern's points are
ordered as a scrambled nesting of its grid (Owen 1995): each point alone is uniform over
the square, so every slice is an unbiased estimate; the first 4^k points fill a
2^k × 2^k grid once; and the whole pattern is the jittered grid one pass would draw.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


def nested_2d(n: int, rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` patterns of ``n`` points in [0,1)², (count, n, 2), in nested order: as
    many scrambled 4^L grids as fit (4^L the largest power of four ≤ n), then uniform
    points for the rest."""
    if n <= 0:
        return np.zeros((count, 0, 2))
    levels = int(np.floor(np.log(n) / np.log(4) + 1e-9))
    grid = 4**levels
    parts = [_scrambled_grid(levels, rng, count) for _ in range(n // grid)]
    if n % grid:
        parts.append(rng.random((count, n % grid, 2)))
    return np.concatenate(parts, axis=1)


def _scrambled_grid(levels: int, rng: np.random.Generator, count: int) -> np.ndarray:
    """(count, 4^levels, 2) jittered grid points; point i's base-4 digits, lowest first,
    choose its quadrant at each level down, through a random permutation per block."""
    size = 4**levels
    i = np.arange(size)
    block = np.zeros((count, size), np.int64)  # the cell chosen so far, as a block index
    x = np.zeros((count, size), np.int64)
    y = np.zeros((count, size), np.int64)
    rows = np.arange(count)[:, None]
    for level in range(levels):
        digit = (i >> (2 * level)) & 3
        perms = np.argsort(rng.random((count, 4**level, 4)), axis=2)
        quadrant = perms[rows, block, digit[None]]
        block = block * 4 + quadrant
        x, y = 2 * x + (quadrant & 1), 2 * y + (quadrant >> 1)
    cells = np.stack([x, y], axis=-1).astype(float)
    return (cells + rng.random((count, size, 2))) / (1 << levels)


@dataclass(frozen=True)
class Strata:
    """One pass's slice [start, stop) of the patterns of points ``key`` (m,) (a random
    integer per point, the same in every pass: it picks the point's pattern and turn)."""

    seed: int
    start: float
    stop: float
    key: np.ndarray
    tables: dict = field(default_factory=dict, compare=False)  # shared by all passes

    def subset(self, index: np.ndarray | slice) -> Strata:
        return replace(self, key=self.key[index])

    def with_slice(self, start: float, stop: float) -> Strata:
        return replace(self, start=start, stop=stop)

    def patterns(self, count: int, npat: int, salt: int) -> tuple[np.ndarray, np.ndarray]:
        """(npat, k, 2) this pass's k points of each of ``npat`` patterns of ``count``,
        and the pattern each point uses (m,). ``salt`` tells apart the lights and the
        gather, so that their patterns are not the same. A slice too small for a point
        takes one (any point alone is unbiased)."""
        name = (count, npat, salt)
        table = self.tables.get(name)
        if table is None:
            table = nested_2d(count, np.random.default_rng([self.seed, count, npat, salt + 1]),
                              npat)
            self.tables[name] = table
        a = int(round(self.start * count))
        b = max(int(round(self.stop * count)), a + 1)
        pick = (self.key * (2 * salt + 3) + salt) % npat
        return table[:, np.arange(a, b) % count], pick

    def turn(self) -> np.ndarray:
        """(m,) each point's fixed turn about its normal, in radians."""
        return ((self.key >> 16) % 65536 + 0.5) * (2 * np.pi / 65536)
