"""Array helpers the core uses in its bookkeeping."""

from __future__ import annotations

import numpy as np


def sum_rows(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(n, C) float64 sums of the rows of ``values`` (K, C) that share each index in
    [0, n): one bincount per column. (One bincount over (index, column) pairs gives the
    same sums but builds a K·C key array and a float64 copy: 3–5× slower.)"""
    values = np.asarray(values)
    index = np.asarray(index)
    out = np.empty((n, values.shape[1]))
    for c in range(values.shape[1]):
        out[:, c] = np.bincount(index, values[:, c], minlength=n)
    return out


def ranges(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``np.concatenate([np.arange(s, s + n) for s, n in zip(starts, lengths)])``
    without the loop: runs of consecutive integers, one per (start, length)."""
    lengths = np.asarray(lengths, np.int64)
    offset = np.repeat(np.asarray(starts, np.int64) - (np.cumsum(lengths) - lengths), lengths)
    return np.arange(int(lengths.sum())) + offset


def unique_rows(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(a, axis=0, return_index=True, return_inverse=True)`` for integer rows.

    Rows are packed into one int64 key (or ranked by a lexsort when their ranges are too
    wide to pack), so the sort is a fast 1-D one instead of numpy's row-wise compare,
    which dominated the meshing of large scenes. Same order and first indices."""
    a = np.asarray(a)
    if a.ndim == 1:
        a = a[:, None]
    a = a.astype(np.int64, copy=False)
    if len(a) == 0:
        return a.copy(), np.zeros(0, np.int64), np.zeros(0, np.int64)
    lo = a.min(axis=0)
    span_f = a.max(axis=0).astype(float) - lo.astype(float) + 1.0  # no int64 wrap-around
    if float(np.prod(span_f)) < 2.0**62:
        span = span_f.astype(np.int64)
        key = np.zeros(len(a), np.int64)
        for c in range(a.shape[1]):  # row-major packing keeps lexicographic order
            key = key * span[c] + (a[:, c] - lo[c])
    else:
        order = np.lexsort(a.T[::-1])
        s = a[order]
        new = np.ones(len(a), bool)
        new[1:] = (s[1:] != s[:-1]).any(axis=1)
        key = np.empty(len(a), np.int64)
        key[order] = np.cumsum(new) - 1
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    return a[first], first, inv.reshape(-1)
