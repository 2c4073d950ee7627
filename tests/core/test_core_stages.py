"""The pipeline's stages called one by one, each against what it promises."""

import numpy as np
import pytest
from scenes import assemble

from radiosity_addon.core.chunks import Chunks, finish
from radiosity_addon.core.direct import DirectLight, Emitters
from radiosity_addon.core.element_light import Elements, correct, element_direct
from radiosity_addon.core.gather import HitTable, SkyGather, hidden
from radiosity_addon.core.geometry import uniform_barycentric
from radiosity_addon.core.mesh import build_elements
from radiosity_addon.core.prepare import prepare
from radiosity_addon.core.raycast import make_engine
from radiosity_addon.core.scene import PointLight
from radiosity_addon.core.settings import BakeSettings
from radiosity_addon.core.smoothing import smooth_indirect
from radiosity_addon.core.tuning import Tuning

RHO = 0.5


def lit_floor(height: float, seed: int):
    """A 2 × 2 floor of coarse elements with a point light ``height`` above it: the
    element stages run on it, and the exact area mean of every element's direct light."""
    quads = [([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], "white", 1)]
    sc = assemble(quads, {"white": ((RHO,) * 3, (0, 0, 0))})
    sc.lights = [PointLight(np.array([0.13, 0.07, height]), np.ones(3))]
    tuning = Tuning()
    prep = prepare(sc, BakeSettings(max_element_size=0.25, refinement_passes=0), tuning)
    occ = prep.occluders
    mesh = build_elements(prep.corners[occ], prep.groups[occ], prep.element_size,
                          prep.patch_size)
    elements = Elements.of(prep, mesh)
    emitters = Emitters.from_elements(mesh.corners, mesh.normal, mesh.area, elements.emission)
    direct = DirectLight(make_engine(prep.corners[occ]), emitters, prep.scene.lights,
                         tuning.ray_offset)
    gather = SkyGather(mesh, make_engine(mesh.corners), direct, elements.emission,
                       elements.two_sided, prep.scene.sky, tuning.ray_offset, None)
    rng = np.random.default_rng(seed)
    chunks = Chunks(rng, tuning.workers, 2)
    # the exact area mean of ρ E / π over each element: I cos θ / r², by quadrature
    light = prep.scene.lights[0]  # normalised with the scene
    u = np.random.default_rng(99).random((2, 4096))
    x = np.einsum("kc,ecd->ekd", uniform_barycentric(u[0], u[1]), mesh.corners)
    d = light.position - x
    e = light.intensity[0] * d[..., 2] / np.sum(d * d, axis=-1) ** 1.5
    exact = RHO * e.mean(axis=1) / np.pi
    return elements, gather, tuning, chunks, rng, exact


@pytest.mark.parametrize("height", [0.1, 0.2])
def test_element_direct_light_is_exact_at_vertices_and_corrected_to_the_area_mean(height):
    elements, gather, tuning, chunks, rng, exact = lit_floor(height, seed=1)
    mesh = elements.mesh
    light = finish(element_direct(elements, gather, tuning, chunks))
    # at the vertices: the closed form (a point light without a radius is one exact ray)
    lamp = gather.direct.lights[0]
    d = lamp.position - mesh.vertices
    at_v = RHO * lamp.intensity[0] * d[:, 2] / np.sum(d * d, axis=1) ** 1.5 / np.pi
    # (border vertices are nudged a hair into the face)
    np.testing.assert_allclose(light.vertex[:, 0, 0], at_v, rtol=3e-3)
    assert not light.vertex[:, 1].any()  # one-sided: no back
    # the vertex mean misses the curvature of the light across each element ...
    fixed = finish(correct(elements, light, gather, tuning, chunks, rng))
    assert fixed.corrected > 0.9 * len(mesh)
    np.testing.assert_allclose(fixed.element - light.element, fixed.shift)
    a = mesh.area
    total = (fixed.element[:, 0, 0] * a).sum() / (exact * a).sum()
    assert total == pytest.approx(1.0, abs=0.03)  # the power is right
    # ... which the correction takes out: one random point per element is unbiased, so
    # the mean of a few corrections comes close to the exact area mean of every element
    runs = [fixed.element]
    for seed in range(15):
        r = np.random.default_rng(100 + seed)
        runs.append(finish(correct(elements, light, gather, tuning, Chunks(r, 2, 2), r)).element)

    def err(x):
        return np.sqrt(np.mean((x[:, 0, 0] / exact - 1) ** 2))

    assert err(np.mean(runs, axis=0)) < 0.3 * err(light.element), (
        err(np.mean(runs, axis=0)), err(light.element))


def test_correction_leaves_even_elements_alone():
    elements, gather, _, chunks, rng, _ = lit_floor(0.2, seed=2)
    light = finish(element_direct(elements, gather, Tuning(), chunks))
    # vertices within 100 % of each other count as even: nothing to correct
    same = finish(correct(elements, light, gather, Tuning(element_spread=1.0), chunks, rng))
    assert same is light and same.corrected == 0


def test_hit_table_rows_and_hidden_points():
    h = HitTable(3)
    assert (h.sky, h.nothing, h.size) == (6, 7, 8)
    assert h.row(np.array([2]), np.array([1]))[0] == 5 and h.side(np.array([5]))[0] == 1
    rows = np.array([[1, 3, 7], [1, 3, 0], [1, 3, 6], [5, 5, 5]])
    direct = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [1, 0, 0]], float)
    # all backs (or nothing) and no direct light: hidden; a front or the sky: seen
    assert h.backs_only(rows).tolist() == [True, False, False, True]
    assert hidden(h.backs_only(rows), direct).tolist() == [True, False, False, False]
    assert h.per_side(np.arange(12.0).reshape(3, 2, 2))[[0, 5, 6, 7]].tolist() == [
        [0, 1], [10, 11], [0, 0], [0, 0]]


def _grid(n: int):
    """Samples on an n × n grid of unit spacing and its edges."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    pos = np.column_stack([i.ravel(), j.ravel(), np.zeros(n * n)]).astype(float)
    idx = np.arange(n * n).reshape(n, n)
    edges = np.concatenate([np.column_stack([idx[:-1].ravel(), idx[1:].ravel()]),
                            np.column_stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()])])
    return pos, edges


def test_bounce_smoothing_keeps_smooth_light_and_pools_noise():
    pos, edges = _grid(30)
    far = np.full(len(pos), 100.0)  # what every sample sees is far away: pool widely
    flat = np.tile([0.2, 0.3, 0.4], (len(pos), 1))
    np.testing.assert_allclose(smooth_indirect(flat, far, pos, edges, 0.1, 3), flat)
    ramp = flat * (1.0 + 0.01 * pos[:, :1])  # linear light stays linear away from borders
    inner = (pos[:, :2].min(axis=1) >= 3) & (pos[:, :2].max(axis=1) <= 26)
    got = smooth_indirect(ramp, far, pos, edges, 0.1, 3)
    np.testing.assert_allclose(got[inner], ramp[inner], rtol=1e-9)
    noisy = flat * np.random.default_rng(0).lognormal(0.0, 0.2, (len(pos), 1))
    got = smooth_indirect(noisy, far, pos, edges, 0.1, 3)
    assert got[:, 0].std() < 0.5 * noisy[:, 0].std()
    assert got.mean(axis=0) == pytest.approx(noisy.mean(axis=0), rel=0.02)


def test_bounce_smoothing_stops_where_what_is_seen_is_close():
    pos, edges = _grid(10)
    near = np.full(len(pos), 5.0)  # reach 0.1 × 5 = half a spacing: no neighbour in it
    noisy = np.random.default_rng(1).random((len(pos), 3))
    np.testing.assert_array_equal(smooth_indirect(noisy, near, pos, edges, 0.1, 4), noisy)


def test_the_job_runs_the_correction_unless_tuned_off():
    from radiosity_addon.core.job import BakeJob

    quads = [([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], "white", 1)]
    sc = assemble(quads, {"white": ((RHO,) * 3, (0, 0, 0))})
    sc.lights = [PointLight(np.array([0.13, 0.07, 0.1]), np.ones(3))]
    fast = BakeSettings(max_element_size=0.25, refinement_passes=0, gather_rays=16,
                        light_samples=16)
    shifts = []
    for tuning in (Tuning(), Tuning(element_correction=False)):
        job = BakeJob(sc, fast, tuning=tuning)
        while not job.step(1.0):
            pass
        shifts.append(np.abs(job.light.shift).sum())
        assert (job.stats.get("corrected_elements", 0) > 0) == tuning.element_correction
    assert shifts[0] > 0 and shifts[1] == 0


def test_passes_add_up_and_light_is_without_albedo():
    """emission + direct + indirect = the combined value at every corner; the light pass
    is what reaches the surface (the combined value without emission, over albedo); the
    direct pass is the direct light alone (analytic here: a sun, nothing above)."""
    from scenes import cornell_box

    from radiosity_addon.core.job import bake
    from radiosity_addon.core.scene import SunLight

    sc = cornell_box(cuts=2)
    sc.lights = [SunLight(np.array([0.0, 0.0, 1.0]), np.array([2.0, 2.0, 2.0]))]
    sc.sky = np.array([0.1, 0.2, 0.3])
    res = bake(sc, BakeSettings(max_element_size=0.2, gather_rays=64, light_samples=16))
    p = res.corner_passes
    rho = np.asarray(sc.reflectance)[sc.tri_material][:, None, :]
    emit = np.asarray(sc.emission)[sc.tri_material][:, None, :]
    # (the passes are float32, as the attributes that hold them)
    assert all(v.dtype == np.float32 for v in p.values())
    np.testing.assert_allclose(emit + p["direct"] + p["indirect"], res.corner_radiance,
                               rtol=1e-6, atol=1e-9)
    lit = rho > 0
    np.testing.assert_allclose((p["light"] * rho)[np.broadcast_to(lit, p["light"].shape)],
                               (res.corner_radiance - emit)[np.broadcast_to(
                                   lit, p["light"].shape)], rtol=1e-6, atol=1e-9)
    assert (p["indirect"] >= 0).all() and p["indirect"].sum() > 0.05 * p["direct"].sum()
    assert "ao" not in p


def test_ambient_occlusion_under_a_ceiling_is_the_closed_form():
    """Under an (effectively infinite) plane at height h, a cosine-weighted ray meets it
    within distance D exactly when cos θ > h / D: the open share is (h / D)²."""
    from radiosity_addon.core.job import bake

    h, size = 0.2, 40.0
    quads = [([(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], "white", 4),
             ([(-size, -size, h), (-size, size, h), (size, size, h), (size, -size, h)],
              "light", 1)]
    sc = assemble(quads, {"white": ((RHO,) * 3, (0, 0, 0)), "light": ((0, 0, 0), (1, 1, 1))})
    for distance in (0.1, 0.4, 1.0):
        res = bake(sc, BakeSettings(max_element_size=2.0, refinement_passes=0, gather_rays=8,
                                    light_samples=4, ao_distance=distance, ao_rays=1024))
        floor = res.corner_passes["ao"][: len(sc.triangles) - 2, :, 0]
        want = 1.0 if distance <= h else (h / distance) ** 2
        assert floor.mean() == pytest.approx(want, abs=0.01), distance


def test_a_big_level_is_not_refused_for_its_triangles():
    """Every input triangle is at least one element: the automatic budget grows with the
    scene (twice its triangles past 100,000), so 250,000 triangles prepare by default; an
    explicit budget below the triangle count says so instead of blaming the element size."""
    from scenes import grid_quad

    from radiosity_addon.core.errors import BakeInputError

    v, t = grid_quad([(0, 0, 0), (10, 0, 0), (10, 10, 0), (0, 10, 0)], 354)
    sc = assemble([([(0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)], "light", 1)],
                  {"light": ((0, 0, 0), (1, 1, 1))})
    sc.vertices = np.concatenate([v, sc.vertices])
    sc.triangles = np.concatenate([t, sc.triangles + len(v)])
    sc.tri_material = np.zeros(len(sc.triangles), np.int64)
    sc.reflectance, sc.emission = np.array([[0.5] * 3]), np.array([[1.0] * 3])
    assert len(sc.triangles) > 250_000
    prep = prepare(sc, BakeSettings())
    assert prep.element_budget == 2 * len(sc.triangles)
    with pytest.raises(BakeInputError, match=r"has [\d,]+ triangles.*budget of 100,000"):
        prepare(sc, BakeSettings(element_budget=100_000))


def test_a_close_look_at_a_shadow_edge_across_a_coarse_element_is_exact():
    # A small plate faces down 0.1 m over a floor of 2 m elements, right above the edge
    # of a black roof's shadow (a sun straight above): the floor element it looks at is
    # lit at one corner and dark at the others, so its interpolated light is a ramp where
    # the plate sees a step. Its close gather hits take their direct light exactly
    # (gather.SHORT_HIT): within 3 % of a path tracer at each corner. Measured: 0.5 %;
    # interpolating those hits instead gives -73 %.
    from pathtrace import outgoing_radiance

    from radiosity_addon.core.job import bake
    from radiosity_addon.core.scene import SceneInput, SunLight

    def down(x0, x1, y0, y1, z):  # a horizontal quad facing -z (its reverse faces +z)
        return [(x0, y0, z), (x0, y1, z), (x1, y1, z), (x1, y0, z)]

    edge, size = 0.3, 0.02
    sc = assemble([(down(edge - size, edge + size, -size, size, 0.1), "white", 1),  # plate
                   (down(-2, 2, -2, 2, 0.0)[::-1], "white", 1),  # the floor, facing up
                   (down(-2.5, edge, -2.5, 2.5, 1.5), "black", 1)],  # the roof
                  {"white": ((RHO,) * 3, (0, 0, 0)), "black": ((0, 0, 0), (0, 0, 0))})
    sc.tri_flags = np.full(len(sc.triangles), SceneInput.OCCLUDER | SceneInput.REFLECTS
                           | SceneInput.TWO_SIDED, np.uint8)
    sc.tri_flags[:2] = SceneInput.OCCLUDER | SceneInput.REFLECTS  # the plate: its lower face
    sc.lights = [SunLight(direction=np.array([0.0, 0.0, 1.0]), irradiance=np.full(3, 3.0))]
    res = bake(sc, BakeSettings(max_element_size=2.0, refinement_passes=0, light_samples=64,
                                seed=1))
    corners = sc.triangles[:2].reshape(-1)
    ours = np.array([res.corner_radiance[:2].reshape(-1, 3)[corners == i, 0].mean()
                     for i in range(4)])
    ref = outgoing_radiance(sc, sc.vertices[:4], np.tile([0.0, 0.0, -1.0], (4, 1)),
                            paths=20_000, seed=2)[:, 0]
    assert np.all(np.abs(ours / ref - 1.0) < 0.03)
