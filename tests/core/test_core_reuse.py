"""Pooling gathered light between neighbours where it is smooth (Ward's validity)."""

import numpy as np
import pytest

from radiosity_addon.core.reuse import Neighbours


def _row(count: int, spacing: float):
    """Points on a line along x, facing up, joined in a chain."""
    pos = np.zeros((count, 3))
    pos[:, 0] = np.arange(count) * spacing
    normal = np.tile([0.0, 0.0, 1.0], (count, 1))
    edges = np.stack([np.arange(count - 1), np.arange(1, count)], axis=1)
    return pos, normal, edges


def test_neighbours_pool_only_within_wards_validity():
    pos, normal, edges = _row(5, 0.1)
    hit = np.array([10.0, 10.0, 10.0, 0.5, 10.0])  # point 3 sees something close
    near = Neighbours.within(pos, normal, hit, edges, 0.1)
    pairs = {(int(i), int(j)): k for i, j, k in zip(near.i, near.j, near.k, strict=True)}
    # ε = d / R: 0.1 / 10 = 0.01 → weight 1 - 0.01 / 0.1 = 0.9; by point 3, R = 0.5 and
    # ε = 0.2 > a: no pooling across it
    assert set(pairs) == {(0, 1), (1, 2)}
    assert pairs[(0, 1)] == pytest.approx(0.9)
    # a turned neighbour: √(1 − cos 30°) = 0.37 > 0.1
    normal[1] = [0.5, 0.0, np.sqrt(0.75)]
    near = Neighbours.within(pos, normal, np.full(5, 10.0), edges, 0.1)
    assert not ({0, 1} & set(near.i.tolist()) & set(near.j.tolist()))
    assert len(Neighbours.within(pos, normal, hit, edges, 0.0).k) == 0  # off


def test_pooling_keeps_a_constant_and_a_linear_light_in_the_middle():
    pos, normal, edges = _row(9, 0.1)
    near = Neighbours.within(pos, normal, np.full(9, 10.0), edges, 0.1)
    share = np.full(9, 0.5)
    flat = np.full((9, 3), 2.0)
    assert np.allclose(near.pooled(flat * share[:, None], share), flat)
    ramp = (1.0 + pos[:, 0])[:, None] * np.ones(3)
    got = near.pooled(ramp * share[:, None], share)
    assert np.allclose(got[1:-1], ramp[1:-1])  # both sides alike: no first-order bias


def test_pooled_mean_counts_each_neighbour_by_its_rays_and_its_variance_is_right():
    pos, normal, edges = _row(3, 0.01)
    near = Neighbours.within(pos, normal, np.full(3, 100.0), edges, 0.1)
    k = near.k[0]
    share = np.array([1.0, 0.25, 1.0])
    truth, sigma = 1.0, 0.2  # σ of an estimate with all the rays
    rng = np.random.default_rng(1)
    est = truth + sigma / np.sqrt(share) * rng.standard_normal((100_000, 3))
    got = np.array([near.pooled(e * share, share)[1] for e in est[:2000]])
    # point 1's pool: its own rays (a quarter) and each neighbour's, weighed k
    expect = (0.25 * est[:2000, 1] + k * (est[:2000, 0] + est[:2000, 2])) / (0.25 + 2 * k)
    assert np.allclose(got, expect)
    var = near.pooled_variance(sigma**2 / share, share)[1]
    assert var == pytest.approx(np.var(expect), rel=0.1)
    assert var < sigma**2 / 0.25 / 4  # far less than its own quarter of the rays alone


def test_a_dense_floor_under_the_sky_takes_fewer_rays_for_the_same_error():
    """Light from the sky only, under a hovering square: the floor's light is all gather.
    Pooled with its neighbours, a point's estimate is cleaner, so adaptive sampling
    stops sooner, and the bake is as close to the reference as without pooling."""
    from dataclasses import replace

    from scenes import grid_quad

    from radiosity_addon.core.job import bake
    from radiosity_addon.core.scene import SceneInput
    from radiosity_addon.core.settings import BakeSettings
    from radiosity_addon.core.tuning import Tuning

    fv, ft = grid_quad([(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], 48)
    bv, bt = grid_quad([(-0.6, -0.6, 1.0), (-0.6, 0.6, 1.0), (0.6, 0.6, 1.0),
                        (0.6, -0.6, 1.0)], 2)
    sc = SceneInput(np.concatenate([fv, bv]), np.concatenate([ft, bt + len(fv)]),
                    np.r_[np.zeros(len(ft), np.int64), np.ones(len(bt), np.int64)],
                    np.array([[0.6, 0.6, 0.6], [0.5, 0.5, 0.5]]), np.zeros((2, 3)))
    sc.sky = np.array([1.0, 1.0, 1.0])
    quick = BakeSettings(max_element_size=0.5, refinement_passes=0, hemicube_resolution=16,
                         gather_rays=256, light_samples=32, noise_threshold=0.01)
    ref = bake(sc, replace(quick, gather_rays=4096, noise_threshold=0, seed=9),
               tuning=Tuning(reuse=0)).corner_radiance[: len(ft)]
    got = {}
    for a in (0.0, 0.1):
        runs = [bake(sc, replace(quick, seed=s), tuning=Tuning(reuse=a)) for s in range(3)]
        err = np.sqrt(np.mean([(r.corner_radiance[: len(ft)] - ref) ** 2 for r in runs]))
        got[a] = err / ref.mean(), np.mean([r.stats["gather_rays"] for r in runs])
    (err_own, rays_own), (err_pooled, rays_pooled) = got[0.0], got[0.1]
    assert rays_pooled < 0.8 * rays_own, got
    assert err_pooled < 1.1 * err_own, got
