"""Adaptive sampling per output point: nested strata, the error estimate, and the bake."""

from dataclasses import replace

import numpy as np
import pytest
from scenes import cornell_box, grid_quad

from radiosity_addon.core.adaptive import (
    LIGHT_ERROR_SHARE,
    gather_allowance,
    grown,
    pair_variance,
    relative,
    still_noisy,
)
from radiosity_addon.core.job import bake
from radiosity_addon.core.scene import SceneInput, SunLight
from radiosity_addon.core.settings import BakeSettings
from radiosity_addon.core.strata import Strata, nested_2d
from radiosity_addon.core.tuning import Tuning


def _cells(points: np.ndarray, k: int) -> set:
    return {tuple(c) for c in np.floor(points * k).astype(int)}


def test_nested_patterns_are_stratified_in_every_slice_and_as_a_whole():
    pts = nested_2d(1024, np.random.default_rng(3), 4)
    for pat in pts:
        for n in (4, 16, 64, 256, 1024):  # every prefix of 4^k fills its grid once
            assert len(_cells(pat[:n], int(np.sqrt(n)))) == n
        # each pass's slice is stratified on its own: [64, 128) fills the 8 × 8 grid
        assert len(_cells(pat[64:128], 8)) == 64
        assert len(_cells(pat[512:1024], 16)) == 256  # and half of it twice the 16 × 16
    # any single point is uniform over the square (so any slice is unbiased)
    one = np.array([nested_2d(64, np.random.default_rng(s), 1)[0, 37] for s in range(3000)])
    hist = np.histogram2d(one[:, 0], one[:, 1], bins=4, range=[[0, 1], [0, 1]])[0]
    assert np.abs(hist / hist.mean() - 1).max() < 0.35
    assert abs(one.mean() - 0.5) < 0.02


def test_a_point_keeps_its_pattern_across_passes():
    key = np.arange(10) * 7919
    whole = Strata(5, 0.0, 1.0, key)
    uv, pick = whole.patterns(256, 16, 2)
    parts = [whole.with_slice(a, b).patterns(256, 16, 2) for a, b in
             [(0, 1 / 16), (1 / 16, 1 / 8), (1 / 8, 1 / 4), (1 / 4, 1 / 2), (1 / 2, 1)]]
    assert all((p == pick).all() for _, p in parts)
    assert np.array_equal(np.concatenate([u for u, _ in parts], axis=1), uv)
    assert not np.array_equal(whole.patterns(256, 16, 3)[0], uv)  # another light, others


def test_error_estimate_matches_the_spread_of_two_estimates():
    rng = np.random.default_rng(0)
    truth, sigma = 2.0, 0.1  # σ of an estimate with half the rays
    a, b = truth + sigma * rng.standard_normal((2, 200_000))
    # the combined estimate (a + b) / 2 has variance σ² / 2
    assert np.mean(pair_variance(a, b, 0.5, 0.5)) == pytest.approx(sigma**2 / 2, rel=0.02)
    # unequal shares: 1/4 of the rays before, 3/4 new (variance ∝ 1 / share)
    a = truth + sigma * np.sqrt(2) * rng.standard_normal(200_000)
    b = truth + sigma * np.sqrt(2 / 3) * rng.standard_normal(200_000)
    var = pair_variance(a, b, 0.25, 0.75)
    assert np.mean(var) == pytest.approx(sigma**2 / 2, rel=0.02)
    # against the scene's mean light: a point 4× brighter than it is held to half the
    # share of its light (√4), one below a tenth of it as if that bright
    assert np.mean(relative(var, np.full(len(var), truth), truth / 4)) == pytest.approx(
        4 * sigma**2 / 2 / truth**2, rel=0.02)
    dark = relative(var / 100**2, np.full(len(var), truth / 100), truth)
    assert np.mean(dark) == pytest.approx((sigma / 100) ** 2 / 2 / (truth**2 / 10), rel=0.02)


def test_points_are_judged_by_their_neighbours_noise():
    # a chain 0 - 1 - 2 - ... - 9 with a noisy stretch at 5 and 6 (threshold² 0.01)
    edges = np.stack([np.arange(9), np.arange(1, 10)], axis=1)
    active = np.ones(10, bool)
    err2 = np.zeros(10)
    err2[5] = err2[6] = 0.03
    go = still_noisy(err2, active, edges, 0.1)
    assert go.tolist() == [i in (4, 5, 6, 7) for i in range(10)]
    # a point that stopped earlier stays stopped, and judges no one
    active[4] = False
    go = still_noisy(err2, active, edges, 0.1)
    assert not go[4] and go[5] and not go[3]
    # a point whose own estimates agree by chance goes on among noisy neighbours, and
    # one whose own disagree by chance stops among quiet ones: its own rays decide nothing
    err2 = np.full(10, 0.02)
    err2[2], err2[8] = 0.0, 0.0
    go = still_noisy(err2, np.ones(10, bool), edges, 0.1)
    assert go[2] and go[8]
    err2 = np.zeros(10)
    err2[2] = 1.0
    assert not still_noisy(err2, np.ones(10, bool), edges, 0.1)[2]
    # alone (no neighbours) a point is judged by its own error
    assert still_noisy(err2, np.ones(10, bool), None, 0.1).tolist() == [i == 2 for i in range(10)]


def _shadowed_floor() -> tuple[SceneInput, np.ndarray]:
    """A floor under a hovering square, lit by a wide sun and the sky: a soft shadow,
    open floor far from it. Returns the scene and each floor vertex's distance from the
    square's shadow centre."""
    fv, ft = grid_quad([(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], 32)
    h = 1.5  # high enough that no gather hit is close (those are re-evaluated on their own)
    bv, bt = grid_quad([(-0.5, -0.5, h), (-0.5, 0.5, h), (0.5, 0.5, h), (0.5, -0.5, h)], 2)
    v = np.concatenate([fv, bv])
    t = np.concatenate([ft, bt + len(fv)])
    mat = np.r_[np.zeros(len(ft), np.int64), np.ones(len(bt), np.int64)]
    flags = np.full(len(t), SceneInput.OCCLUDER | SceneInput.REFLECTS, np.uint8)
    flags[len(ft):] |= SceneInput.TWO_SIDED
    sc = SceneInput(v, t, mat, np.array([[0.7, 0.7, 0.7], [0.5, 0.3, 0.2]]), np.zeros((2, 3)),
                    tri_flags=flags)
    sun = np.array([0.4, 0.0, 1.0])
    sc.lights = [SunLight(sun / np.linalg.norm(sun), np.array([3.0, 3.0, 3.0]),
                          angle=np.radians(20))]
    sc.sky = np.array([0.3, 0.35, 0.45])
    centre = np.array([h * sun[0] / sun[2], 0.0])
    return sc, np.linalg.norm(fv[:, :2] - centre, axis=1)


@pytest.fixture(scope="module")
def shadowed():
    sc, dist = _shadowed_floor()
    quick = BakeSettings(max_element_size=0.25, refinement_passes=0, hemicube_resolution=32,
                         gather_rays=256, light_samples=256)
    ref = bake(sc, replace(quick, gather_rays=4096, light_samples=4096, noise_threshold=0,
                           seed=99))
    return sc, dist, quick, ref


def _corner_floor(sc, res) -> np.ndarray:
    """(floor corners, 3) corner values of the floor's triangles."""
    return res.corner_radiance[: 2 * 32 * 32].reshape(-1, 3)


def test_adaptive_sampling_spends_fewer_rays_for_the_noise_it_is_asked_for(shadowed):
    sc, dist, quick, ref = shadowed
    want = _corner_floor(sc, ref)
    runs = {}
    for thr in (0.0, 0.01, 1e-9):
        got = [bake(sc, replace(quick, noise_threshold=thr, seed=s)) for s in range(3)]
        err = np.sqrt(np.mean([np.mean((_corner_floor(sc, r) - want) ** 2) for r in got]))
        rays = np.mean([r.stats["gather_rays"] for r in got])
        runs[thr] = err / want.mean(), rays, got
    (_, rays_off, _), (err_on, rays_on, got) = runs[0.0], runs[0.01]
    # a threshold of 1 %: far fewer rays, and the error within it
    assert rays_on < 0.6 * rays_off, runs
    assert err_on < 0.01, runs
    # a threshold below what all the rays reach: every point's gather takes every pass,
    # and its passes together are one stratified set, the very rays of a single pass;
    # only rays that all agreed (no variance at all: full sun, or nothing but sky in
    # both of the first passes) stop early
    _, rays_low, low = runs[1e-9]
    assert rays_low > 0.8 * rays_off, runs
    assert (low[0].corner_passes["rays"][: 2 * 32 * 32, :, 1] == 1).mean() > 0.99  # floor
    # (each point's own rays: neighbours that stopped early would be pooled in)
    own = replace(quick, noise_threshold=1e-9)
    unpooled = bake(sc, own, tuning=Tuning(reuse=0))
    every = unpooled.corner_passes["rays"][..., 1] == 1
    one = bake(sc, own, tuning=Tuning(adaptive_passes=(0, 1), reuse=0))
    assert np.allclose(one.corner_passes["indirect"][every],
                       unpooled.corner_passes["indirect"][every], rtol=1e-6, atol=0)
    assert np.allclose(one.corner_radiance[every], unpooled.corner_radiance[every], rtol=1e-5,
                       atol=0)
    # no bias: the mean of the runs is the reference's light
    mean = np.mean([_corner_floor(sc, r) for r in got], axis=0)
    assert mean.mean() == pytest.approx(want.mean(), rel=0.005)
    # the same seed gives the same bake
    again = bake(sc, replace(quick, noise_threshold=0.01, seed=0))
    assert np.array_equal(again.corner_radiance, got[0].corner_radiance)
    assert got[0].stats["rays_per_point_p95"] > got[0].stats["rays_per_point_mean"]


def test_the_rays_go_where_the_light_changes(shadowed):
    sc, dist, quick, ref = shadowed
    res = bake(sc, replace(quick, noise_threshold=0.01))
    rays = res.corner_passes["rays"][: 2 * 32 * 32].reshape(-1, 3)  # floor corners
    share = rays[:, 2]
    sun = ref.corner_passes["direct"][: 2 * 32 * 32, :, 1].reshape(-1)
    sun = sun / sun.max()
    penumbra = (sun > 0.2) & (sun < 0.8)
    open_floor = (sun > 0.97) & (dist[sc.triangles[: 2 * 32 * 32]].reshape(-1) > 1.6)
    assert rays[:, :2].max() == pytest.approx(1.0) and share.min() == pytest.approx(1 / 8)
    assert share[penumbra].mean() > 1.5 * share[open_floor].mean()
    # each part stops on its own noise: the gather, whose sky light is a small part of
    # the floor's light, after the probe; the shadow rays go on longest in the penumbra
    shadow, gather = rays[:, 0], rays[:, 1]
    assert np.allclose(gather[open_floor | penumbra], 1 / 8)
    assert shadow[penumbra].mean() > 1.5 * shadow[open_floor].mean()
    assert np.allclose(share, (shadow + gather) / 2)
    # a part with too few rays to judge by its first passes (under 16 in them) takes
    # them all; the other still stops where it is clean
    few = bake(sc, replace(quick, noise_threshold=0.01, light_samples=64))
    rays = few.corner_passes["rays"][: 2 * 32 * 32].reshape(-1, 3)
    assert (rays[:, 0] == 1).all() and rays[:, 1].min() == pytest.approx(1 / 8)
    # off, every point takes all of its rays
    off = bake(sc, replace(quick, noise_threshold=0))
    assert (off.corner_passes["rays"][: 2 * 32 * 32] == 1).all()


def test_the_gather_takes_what_the_shadow_rays_leave_of_the_threshold():
    t = 0.02
    share = LIGHT_ERROR_SHARE * t * t
    light = np.array([0.0, 0.25 * share, share, 4 * share])
    spare = gather_allowance(light, t)
    # clean shadow rays leave the gather all of it; noisy ones its own share, no less
    assert spare[0] == pytest.approx(t * t)
    assert spare[-1] == pytest.approx(t * t - share) == spare[-2]
    # between, the two parts together are held to the threshold
    assert light[1] + spare[1] == pytest.approx(t * t)


def _simulated_rays(sigma: np.ndarray, threshold: float, growth: bool, seed: int):
    """Each point's share of its rays when a noisy estimate (standard deviation
    ``sigma`` (n,) per ray, light 1) is gathered in Tuning's passes and stopped as the
    final gather does: its own pair estimate of the error, held to ``threshold`` or to
    the grown one."""
    rng = np.random.default_rng(seed)
    bounds = Tuning().adaptive_passes
    n, rays = len(sigma), 1024
    # each point judged by its neighbours, as on a mesh: the next and previous 8 (of
    # the same σ, but at the ends of a run)
    i = np.arange(n)
    edges = np.concatenate([np.column_stack([i[:-k], i[k:]]) for k in range(1, 9)])
    total, share, var = np.zeros(n), np.zeros(n), np.zeros(n)
    active = np.ones(n, bool)
    for k in range(len(bounds) - 1):
        w = bounds[k + 1] - bounds[k]
        new = 1.0 + rng.normal(size=n) * sigma / np.sqrt(w * rays)
        at = active
        if k > 0:
            var[at] = pair_variance(total[at] / share[at], new[at], share[at], w)
        total[at] += w * new[at]
        share[at] += w
        if 0 < k < len(bounds) - 2:
            allowed = grown(threshold, share, Tuning().threshold_holds if growth else 1.0)
            active = still_noisy(var, active, edges, allowed)
    return share


def test_a_grown_threshold_gives_rays_by_the_standard_deviation_for_less_error():
    sigma = np.repeat([0.5, 1.0, 2.0], 4000)
    levels = (0.5, 1.0, 2.0)
    grow = _simulated_rays(sigma, 0.042, True, 1)
    mean = np.array([grow[sigma == s].mean() for s in levels])
    # rays in proportion to σ (Neyman; up to the passes' eighths), not to σ²
    assert np.all((mean[1:] / mean[:-1] > 1.5) & (mean[1:] / mean[:-1] < 2.3)), mean
    # one threshold for all, set to spend as many rays: rays by σ², and a larger total
    # squared error σ²/N (where the threshold grows, each ray goes where it buys most)
    lo, hi = 0.003, 0.3
    for _ in range(25):
        mid = np.sqrt(lo * hi)
        fixed = _simulated_rays(sigma, mid, False, 1)
        lo, hi = (mid, hi) if fixed.sum() > grow.sum() else (lo, mid)
    assert fixed.sum() == pytest.approx(grow.sum(), rel=0.03)
    same = np.array([fixed[sigma == s].mean() for s in levels])
    assert same[1] / same[0] > 2.5, same
    assert np.sum(sigma**2 / grow) < 0.97 * np.sum(sigma**2 / fixed), (mean, same)


def test_points_that_cannot_reach_the_threshold_stop_short_of_all_their_rays():
    sc = cornell_box(cuts=6)
    st = BakeSettings(refinement_passes=0, hemicube_resolution=32, gather_rays=512,
                      light_samples=256, noise_threshold=0.006)
    one = bake(sc, replace(st, seed=1), tuning=Tuning(threshold_holds=1.0))
    grow = bake(sc, replace(st, seed=1))
    full = [(r.corner_passes["rays"][..., 1] == 1).mean() for r in (one, grow)]
    # one threshold: the bounce light in the box cannot reach it and most points take
    # every gather ray; grown past a quarter, those points stop at a fraction of them
    assert full[0] > 0.6
    assert full[1] < 0.6 * full[0]
    assert grow.stats["gather_rays"] < 0.95 * one.stats["gather_rays"]
    # and stay unbiased: the box's mean light is that of a bake with every ray
    every = bake(sc, replace(st, noise_threshold=0, seed=2))
    assert grow.corner_radiance.mean() == pytest.approx(every.corner_radiance.mean(),
                                                        rel=0.005)
