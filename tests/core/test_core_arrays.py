"""Array helpers: unique_rows must be np.unique(axis=0) exactly (order, first indices,
inverse); ranges must be the concatenated aranges."""

import numpy as np
import pytest

from radiosity_addon.core.arrays import ranges, unique_rows


@pytest.mark.parametrize("wide", [False, True])
def test_unique_rows_matches_numpy(wide):
    rng = np.random.default_rng(3)
    a = rng.integers(-5, 6, size=(2000, 4))
    if wide:  # ranges too wide to pack into one int64: the lexsort path
        a[:, 0] *= 2**40
        a[:, 1] *= 2**40
    want_u, want_first, want_inv = np.unique(a, axis=0, return_index=True, return_inverse=True)
    got_u, got_first, got_inv = unique_rows(a)
    assert np.array_equal(got_u, want_u)
    assert np.array_equal(got_first, want_first)
    assert np.array_equal(got_inv, want_inv.reshape(-1))
    assert np.array_equal(got_u[got_inv], a)


def test_unique_rows_of_nothing():
    u, first, inv = unique_rows(np.zeros((0, 3), np.int64))
    assert u.shape == (0, 3) and len(first) == 0 and len(inv) == 0


def test_ranges_is_the_concatenation_of_aranges():
    rng = np.random.default_rng(5)
    starts = rng.integers(-50, 50, 40)
    lengths = rng.integers(0, 6, 40)  # zero-length runs included
    runs = [np.arange(s, s + n) for s, n in zip(starts, lengths, strict=True)]
    expected = np.concatenate(runs)
    assert np.array_equal(ranges(starts, lengths), expected)
    assert len(ranges(np.zeros(0, int), np.zeros(0, int))) == 0
