"""The light grid: far lamps as one group, bounded, picked by their odds, unbiased."""

import numpy as np
import pytest
from scenes import grid_quad, no_emitters

from radiosity_addon.core import light_grid
from radiosity_addon.core.direct import DirectLight, unshadowed
from radiosity_addon.core.lamps import LampTable
from radiosity_addon.core.light_grid import LightGrid
from radiosity_addon.core.raycast import make_engine
from radiosity_addon.core.scene import AreaLight, PointLight, SpotLight, SunLight

SQUARES, APART = 8, 40.0  # squares along a street, metres apart
STREET = SQUARES * APART


def street_lamps() -> list:
    """A sun and, on each square, five lamps of every kind 2–4 m up (a tiled level)."""
    rng = np.random.default_rng(7)
    lights = [SunLight(np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0]),
                       np.array([1.0, 1.0, 1.0]), angle=0.05)]
    for i in range(SQUARES * 5):
        x = (i // 5 + 0.5) * APART - STREET / 2 + rng.uniform(-3, 3)
        pos = np.array([x, rng.uniform(-3, 3), rng.uniform(2, 4)])
        power = rng.uniform(5, 20, 3)
        if i % 4 == 0:
            lights.append(SpotLight(pos, np.array([0.0, 0.3, -1.0]) / np.hypot(0.3, 1.0),
                                    power, np.cos(np.radians(35)), 0.3))
        elif i % 4 == 1:
            lights.append(AreaLight(pos, np.array([0.0, 0.0, -1.0]), np.array([1.0, 0, 0]),
                                    np.array([0.0, 1.0, 0.0]), 0.6, 0.4, power))
        else:
            lights.append(PointLight(pos, power, radius=0.05 * (i % 2)))
    return lights


def street(cuts: int = 48):
    """The street's paving (z = 0) and a row of low walls along it (y = 2)."""
    h = STREET / 2
    fv, ft = grid_quad([(-h, -4, 0), (h, -4, 0), (h, 4, 0), (-h, 4, 0)], cuts)
    wv, wt = grid_quad([(-h, 2, 0), (h, 2, 0), (h, 2, 1), (-h, 2, 1)], cuts)
    v = np.concatenate([fv, wv])
    t = np.concatenate([ft, wt + len(fv)])
    return v, v[t]


def test_far_lamps_are_a_small_bounded_share():
    """Per cell the far lamps' bounds add up to at most FAR_SHARE of the total, and at
    points of the paving the far group's bound (with the normal's cosine) is at least
    what those lamps give there unshadowed: the bound steers rays, it must not miss."""
    lights = street_lamps()
    v, _ = street()
    grid = LightGrid.of(lights, v)
    assert grid is not None
    rng = np.random.default_rng(3)
    p = np.c_[rng.uniform(-STREET / 2, STREET / 2, 4000), rng.uniform(-4, 4, 4000),
              np.zeros(4000)]
    n = np.tile([0.0, 0.0, 1.0], (4000, 1))
    cell = grid.cell_of(p)
    near = grid.near[:, cell]  # (lights, points)
    assert near[0].all()  # the sun is near everywhere
    far_lamps = (~near).sum(axis=0)
    assert far_lamps.mean() > 30  # most of the 40 lamps are far from any one point
    truth = np.stack([unshadowed(x, p, n) for x in lights], axis=1)
    far_light = np.where(near.T, 0.0, truth).sum(axis=1)
    bound = grid.far_facing(cell, n)
    assert np.all(bound >= far_light)
    assert np.all(grid.far_bound[cell] >= bound - 1e-12)
    # the far lamps give little next to the near ones
    assert np.median(far_light / truth.sum(axis=1)) < light_grid.FAR_SHARE


def test_a_far_lamp_is_picked_by_its_odds():
    lights = street_lamps()
    grid = LightGrid.of(lights, street()[0])
    cell = np.full(200_000, grid.cell_of(np.array([[0.0, 0.0, 0.0]]))[0])
    lamp, odds = grid.pick_far(cell, np.random.default_rng(1).random(len(cell)))
    want = grid.far_odds[cell[0]]
    assert not grid.near[lamp, cell[0]].any()  # never a near lamp
    np.testing.assert_allclose(odds, want[lamp])
    seen = np.bincount(lamp, minlength=len(lights)) / len(lamp)
    assert np.abs(seen - want).max() < 4 * np.sqrt(want.max() / len(lamp))


def test_any_lamp_that_reaches_a_cell_is_picked_by_its_odds():
    """The one-light choice: every lamp whose bound there is above 0 can be picked (so
    the estimate is unbiased), in proportion to its bound with a tenth spread evenly,
    and a lamp that cannot reach the cell (a spot turned away) never is."""
    lights = street_lamps()
    grid = LightGrid.of(lights, street()[0])
    c = grid.cell_of(np.array([[0.0, 0.0, 0.0]]))[0]
    cell = np.full(200_000, c)
    lamp, odds = grid.pick_one(cell, np.random.default_rng(1).random(len(cell)))
    bound = np.array([light_grid.in_cells(x, light_grid.centres(
        grid.lo, grid.cell, grid.shape)[c : c + 1], grid.cell)[0][0] for x in lights])
    reaches = bound > 0
    assert 0 < reaches.sum() < len(lights)  # the spots far away point elsewhere
    even = light_grid.ONE_EVEN / reaches.sum()
    want = np.where(reaches, (1 - light_grid.ONE_EVEN) * bound / bound.sum() + even, 0.0)
    np.testing.assert_allclose(grid.one_odds[c], want)
    np.testing.assert_allclose(odds, want[lamp])
    seen = np.bincount(lamp, minlength=len(lights)) / len(lamp)
    assert np.abs(seen - want).max() < 4 * np.sqrt(want.max() / len(lamp))
    assert seen[~reaches].sum() == 0 and (seen[reaches] > 0).all()


@pytest.mark.parametrize("one_light", [False, True])
def test_the_grid_gives_the_same_light_for_less_work(one_light, monkeypatch):
    """With the grid, points look at a few lamps one by one and the far ones as a
    group; averaged over seeds the light is what looking at every lamp gives, for
    shadow rays to each lamp (with the walls in the way) and for one light per point
    (inside a gather)."""
    lights = street_lamps()
    v, corners = street()
    engine = make_engine(corners.astype(np.float32), 1)
    empty = no_emitters()
    rng = np.random.default_rng(5)
    m = 600
    p = np.c_[rng.uniform(-STREET / 2, STREET / 2, m), rng.uniform(-4, 4, m), np.zeros(m)]
    n = np.tile([0.0, 0.0, 1.0], (m, 1))
    looked = []
    table_unshadowed = LampTable.unshadowed

    def counting(self, which, pts, nrm):
        looked.append(len(which))
        return table_unshadowed(self, which, pts, nrm)

    monkeypatch.setattr(LampTable, "unshadowed", counting)

    def mean_light(grid, runs, samples):
        dl = DirectLight(engine, empty, lights, 1e-5, grid=grid)
        looked.clear()
        got = np.mean([dl.irradiance(p, n, n, samples, np.random.default_rng(s),
                                     one_light=one_light) for s in range(runs)], axis=0)
        return got, sum(looked) / (runs * m)

    # (one light per point: the resampled pick's spread needs the runs)
    runs, samples = (1200, 4) if one_light else (12, 64)
    want, pairs_all = mean_light(None, runs, samples)
    got, pairs_grid = mean_light(LightGrid.of(lights, v), runs, samples)
    assert pairs_grid < 0.35 * pairs_all  # lamps looked at one by one, per point
    lum_w, lum_g = want.sum(axis=1), got.sum(axis=1)
    assert lum_g.sum() == pytest.approx(lum_w.sum(), rel=0.01)
    assert np.median(np.abs(lum_g / lum_w - 1)) < (0.05 if one_light else 0.01)


@pytest.mark.parametrize("one_light", [False, True])
def test_the_far_group_gives_the_far_lamps_light(one_light):
    """Where the lamps near the points cannot light them (under the paving, so only
    the far squares' lamps do), the far group alone makes the light: its estimate,
    averaged over seeds, is what those lamps give, lamp by lamp with many rays."""
    lights = street_lamps()[1:]  # no sun
    below = [PointLight(np.array([x, y, -1.0]), np.array([40.0, 40.0, 40.0]))
             for x in (-STREET / 2 + 4, -STREET / 2 + 8) for y in (-1.0, 1.0)]
    lights = below + lights
    v, corners = street()
    grid = LightGrid.of(lights, v)
    engine = make_engine(corners.astype(np.float32), 1)
    empty = no_emitters()
    rng = np.random.default_rng(2)
    m = 300
    p = np.c_[rng.uniform(-STREET / 2 + 3, -STREET / 2 + 9, m), rng.uniform(-1.5, 1.5, m),
              np.zeros(m)]
    n = np.tile([0.0, 0.0, 1.0], (m, 1))
    cell = grid.cell_of(p)
    near = grid.near[:, cell]
    assert near[: len(below)].all()  # the lamps under the paving are the near ones
    assert (~near).sum(axis=0).min() >= 20
    exact = DirectLight(engine, empty, lights, 1e-5, share_samples=False)
    lamp = np.stack([exact._light(li, p, n, n, 512, np.random.default_rng(li))[:, 1]
                     for li in range(len(lights))])  # (lights, m), green
    want = np.where(near, 0.0, lamp).sum(axis=0)
    dl = DirectLight(engine, empty, lights, 1e-5, grid=grid)
    if one_light:
        # one light per point picks among all lamps by the cell's odds, which the lamps
        # under the paving dominate here (90 %: the odds know no normals), so most picks
        # find nothing and it takes many runs to average (standard error 1 %)
        got = np.mean([dl.irradiance(p, n, n, 4, np.random.default_rng(s),
                                     one_light=True)[:, 1] for s in range(4000)], axis=0)
    else:
        got = np.mean([dl._far(p, n, n, 64, np.random.default_rng(s), cell,
                               np.zeros(m, np.int64), np.zeros(m))[:, 1] for s in range(100)],
                      axis=0)
        # a point that looks at its cell's two brightest far lamps one by one: the
        # group, from the rest of them, gives the rest of their light
        skip = np.full(m, 2)
        top = grid.far_order[cell, :2].T  # (2, m)
        assert not np.take_along_axis(near, top, axis=0).any()
        rest = np.mean([dl._far(p, n, n, 64, np.random.default_rng(s), cell, skip,
                                np.zeros(m))[:, 1] for s in range(100)], axis=0)
        alone = np.take_along_axis(lamp, top, axis=0).sum(axis=0)
        assert 0.01 * want.mean() < rest.mean() < 0.95 * want.mean()
        assert (rest + alone).mean() == pytest.approx(want.mean(), rel=0.02)
    assert want.mean() > 0
    assert got.mean() == pytest.approx(want.mean(), rel=0.03 if one_light else 0.02)


def test_many_lamps_keep_the_grid_small():
    """600 lamps in a cube-shaped scene: the cells coarsen so that the (cells, lights)
    tables stay within MAX_ENTRIES; each cell's far odds still add up to one."""
    rng = np.random.default_rng(0)
    lights = [PointLight(rng.uniform(-5, 5, 3), np.full(3, rng.uniform(1, 10)))
              for _ in range(600)]
    grid = LightGrid.of(lights, rng.uniform(-5, 5, (1000, 3)))
    cells = int(np.prod(grid.shape))
    assert cells * len(lights) <= light_grid.MAX_ENTRIES
    assert cells >= 27  # coarser, not one cell
    has_far = grid.far_bound > 0
    assert has_far.mean() > 0.5
    np.testing.assert_allclose(grid.far_odds[has_far].sum(axis=1), 1.0)


@pytest.mark.parametrize("one_light", [False, True])
def test_points_no_lamp_reaches_get_no_light_not_nan(one_light):
    """Two spots turned up into the sky and one down: the floor's cells away from the
    one turned down have no lamp to look at, and their points get 0 (picking from
    nothing once gave NaN there); under the one turned down the light is what it gives."""
    v, t = grid_quad([(-10, -10, 0), (10, -10, 0), (10, 10, 0), (-10, 10, 0)], 16)
    up, down = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
    half = np.radians(30)
    lights = [SpotLight(np.array([x, 0.0, 3.0]), d, np.full(3, 50.0), np.cos(half))
              for x, d in ((-6.0, up), (6.0, up), (0.0, down))]
    grid = LightGrid.of(lights, v)
    assert grid is not None and not grid.near.any(axis=0).all()  # some cells look at none
    engine = make_engine(v[t].astype(np.float32), 1)
    empty = no_emitters()
    dl = DirectLight(engine, empty, lights, 1e-5, grid=grid)
    rng = np.random.default_rng(1)
    near_spot = rng.uniform(-2, 2, (400, 2))  # half of them under the spot turned down
    p = np.c_[np.r_[rng.uniform(-9.5, 9.5, (400, 2)), near_spot], np.zeros(800)]
    n = np.tile(up, (800, 1))
    e = np.mean([dl.irradiance(p, n, n, 4, np.random.default_rng(s), one_light=one_light)
                 for s in range(40)], axis=0)
    assert np.isfinite(e).all()
    r = np.hypot(p[:, 0], p[:, 1]) / 3.0  # tan of the angle off the spot turned down
    lit, dark = r < np.tan(0.8 * half), r > np.tan(1.1 * half)
    assert lit.sum() > 20
    want = unshadowed(lights[2], p[lit], n[lit])  # (grey: luminance = each channel)
    assert e[lit, 0].mean() == pytest.approx(want.mean(), rel=0.05)
    assert (e[dark] == 0).all()
    off = np.flatnonzero(np.abs(p[:, 1]) > 3)  # cells with no lamp in or next to them
    assert not grid.near[:, grid.cell_of(p[off])].any()
    alone = dl.irradiance(p[off], n[off], n[off], 4, rng, one_light=one_light)
    assert (alone == 0).all()  # (no point of the call has a lamp to look at)
