"""The ray engines behind one interface agree with each other and with geometry."""

import numpy as np
import pytest
from scenes import cornell_box

from radiosity_addon.core.raycast import BVHEngine, EmbreeEngine, make_engine


def scene_and_rays(n=400, seed=0):
    sc = cornell_box(cuts=2)
    corners = sc.vertices[sc.triangles]
    rng = np.random.default_rng(seed)
    o = rng.uniform([0.05, 0.05, 0.05], [0.5, 0.5, 0.5], (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return corners, o, d


def test_embree_hits_lie_on_the_triangle_they_name():
    corners, o, d = scene_and_rays()
    hits = EmbreeEngine(corners).intersect(o, d)
    ok = hits.prim >= 0
    assert ok.mean() > 0.6  # the box is open at the front only
    c = corners[hits.prim[ok]]
    p_bary = ((1 - hits.u[ok] - hits.v[ok])[:, None] * c[:, 0] + hits.u[ok, None] * c[:, 1]
              + hits.v[ok, None] * c[:, 2])
    p_ray = o[ok] + d[ok] * hits.t[ok, None]
    assert np.allclose(p_bary, p_ray, atol=1e-5)


def test_first_hit_names_the_triangle_intersect_finds():
    """The ids-only query (shooting) agrees with the full one, misses included, on both
    engines."""
    corners, o, d = scene_and_rays(seed=2)
    engine = EmbreeEngine(corners, threads=2)
    prim = engine.first_hit(o, d)
    assert (prim < 0).any() and (prim >= 0).mean() > 0.6
    assert np.array_equal(prim, engine.intersect(o, d).prim)
    assert len(engine.first_hit(np.zeros((0, 3)), np.zeros((0, 3)))) == 0


def test_indexed_mesh_gives_the_same_hits():
    """Shared vertices + triangles (how the solver builds its engine) are the same
    triangles as the corner soup: same triangle ids, distances and (u, v)."""
    corners, o, d = scene_and_rays(seed=4)
    vertices, inverse = np.unique(corners.reshape(-1, 3), axis=0, return_inverse=True)
    tris = inverse.reshape(-1, 3)
    assert len(vertices) < corners.size // 3  # the box's corners are shared
    a = EmbreeEngine(corners).intersect(o, d)
    b = make_engine(corners, indexed=(vertices, tris)).intersect(o, d)
    assert np.array_equal(a.prim, b.prim)
    assert np.array_equal(a.t, b.t) and np.array_equal(a.u, b.u) and np.array_equal(a.v, b.v)


@pytest.mark.parametrize("kind", ["embree", "bvh"])
def test_intersect_stops_at_tfar(kind):
    """A ray bounded short of its hit misses (0: not cast at all); beyond it, the same hit."""
    if kind == "bvh":
        pytest.importorskip("bpy")
    corners, o, d = scene_and_rays(200, seed=3)
    engine = make_engine(corners, prefer=kind)
    full = engine.intersect(o, d)
    hit = full.prim >= 0
    tfar = np.where(np.arange(len(o)) % 3 == 0, 0.0, np.where(np.arange(len(o)) % 3 == 1,
                                                               full.t * 0.9, full.t * 1.1))
    tfar = np.where(hit, tfar, 0.0)
    before = engine.rays_cast
    bounded = engine.intersect(o, d, tfar)
    assert engine.rays_cast - before == np.count_nonzero(tfar > 0)  # only rays cast count
    reach = hit & (np.arange(len(o)) % 3 == 2)
    assert reach.sum() > 30 and (hit & ~reach).sum() > 60
    assert (bounded.prim[~reach] < 0).all() and np.isinf(bounded.t[~reach]).all()
    assert (bounded.u[~reach] == 0).all()
    assert np.array_equal(bounded.prim[reach], full.prim[reach])
    assert np.allclose(bounded.t[reach], full.t[reach])


def test_embree_misses_and_empty_batches():
    """Escaping rays report no triangle, infinite distance and u = v = 0 (the gather
    weights corners by u, v even on a miss), and a batch with no rays is no error."""
    corners, o, d = scene_and_rays()
    engine = EmbreeEngine(corners, threads=2)
    out = np.full((len(o), 3), 5.0)  # far outside the unit box, pointing away
    hits = engine.intersect(out, np.abs(d) + 0.1)
    assert (hits.prim < 0).all() and np.isinf(hits.t).all()
    assert (hits.u == 0).all() and (hits.v == 0).all()
    empty = engine.intersect(np.zeros((0, 3)), np.zeros((0, 3)))
    assert len(empty.prim) == len(empty.t) == 0
    assert len(engine.occluded(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))) == 0


def test_blender_bvh_fallback_matches_embree():
    pytest.importorskip("bpy")  # mathutils ships inside the bpy module
    corners, o, d = scene_and_rays(200, seed=1)
    a = EmbreeEngine(corners).intersect(o, d)
    b = BVHEngine(corners).intersect(o, d)
    same = a.prim == b.prim
    assert same.mean() > 0.97  # rays through shared edges may pick either neighbour
    assert np.allclose(a.t[same & (a.prim >= 0)], b.t[same & (b.prim >= 0)], atol=1e-5)
    tfar = np.where(np.isfinite(a.t), a.t * 0.5, 10.0)
    assert np.array_equal(EmbreeEngine(corners).occluded(o, d, tfar),
                          BVHEngine(corners).occluded(o, d, tfar))
    assert (b.prim == BVHEngine(corners).first_hit(o, d)).all()
    assert make_engine(corners, prefer="bvh").name == "mathutils-bvh"
