"""Direct light at vertices against closed forms."""

from dataclasses import replace

import numpy as np
import pytest
from scenes import counting_engine, grid_quad, no_emitters, uv_sphere

from radiosity_addon.core.job import bake
from radiosity_addon.core.scene import AreaLight, PointLight, SceneInput, SpotLight, SunLight
from radiosity_addon.core.settings import BakeSettings

RHO = 0.8


def floor(size=2.0, cuts=8, extra=None):
    v, t = grid_quad(
        [
            (-size / 2, -size / 2, 0),
            (size / 2, -size / 2, 0),
            (size / 2, size / 2, 0),
            (-size / 2, size / 2, 0),
        ],
        cuts,
    )
    return SceneInput(v, t, np.zeros(len(t), np.int64), np.array([[RHO] * 3]), np.zeros((1, 3)))


def vertex_values(sc, res):
    out = np.zeros((len(sc.vertices), 3))
    out[sc.triangles.reshape(-1)] = res.corner_radiance.reshape(-1, 3)
    return out


def test_point_light_inverse_square_cosine():
    sc = floor()
    p = np.array([0.3, -0.2, 1.0])
    sc.lights = [PointLight(p, np.array([5.0, 2.0, 1.0]))]
    res = bake(sc, BakeSettings(max_element_size=0.5))
    d = p - sc.vertices
    r = np.linalg.norm(d, axis=1)
    want = RHO / np.pi * ((d[:, 2] / r) / r**2)[:, None] * np.array([[5.0, 2.0, 1.0]])
    assert np.allclose(vertex_values(sc, res), want, rtol=2e-3)


def test_spot_light_cone():
    sc = floor(cuts=16)
    light = SpotLight(
        np.array([0, 0, 1.0]),
        np.array([0, 0, -1.0]),
        np.array([3.0] * 3),
        cos_half_angle=np.cos(np.radians(20)),
        blend=0.0,
    )
    sc.lights = [light]
    got = vertex_values(sc, bake(sc, BakeSettings(max_element_size=0.5)))[:, 0]
    d = light.position - sc.vertices
    r = np.linalg.norm(d, axis=1)
    inside = (d[:, 2] / r) > np.cos(np.radians(20))
    want = np.where(inside, RHO / np.pi * 3.0 * (d[:, 2] / r) / r**2, 0.0)
    assert inside.sum() > 5 and (~inside).sum() > 5
    assert np.allclose(got, want, rtol=2e-3, atol=1e-12)


def test_sun_lambert_and_shadow():
    sc = floor()
    # a small blocker plate above the middle, facing down and up
    v, t = grid_quad([(-0.2, -0.2, 0.5), (-0.2, 0.2, 0.5), (0.2, 0.2, 0.5), (0.2, -0.2, 0.5)], 1)
    sc.vertices = np.concatenate([sc.vertices, v])
    sc.triangles = np.concatenate([sc.triangles, t + len(sc.vertices) - len(v)])
    sc.tri_material = np.zeros(len(sc.triangles), np.int64)
    sun = np.array([0.0, 0.0, 1.0])
    sc.lights = [SunLight(sun, np.array([4.0, 4.0, 4.0]))]
    res = bake(sc, BakeSettings(max_element_size=0.5))
    vals = vertex_values(sc, res)[:81, 0]
    xy = sc.vertices[:81, :2]
    shadow = (np.abs(xy) < 0.19).all(axis=1)
    lit = (np.abs(xy) > 0.21).any(axis=1)
    direct = RHO / np.pi * 4.0
    # lit: direct plus a little light bounced off the plate's underside (which sees the floor)
    assert np.all(vals[lit] >= direct * (1 - 1e-9))
    assert np.all(vals[shadow] < 0.2 * direct)


def rect_corner_ff(a, b, c):
    """Differential area to a parallel rectangle a×b at height c, corner above it."""
    x, y = a / c, b / c
    return (
        x / np.sqrt(1 + x * x) * np.arctan(y / np.sqrt(1 + x * x))
        + y / np.sqrt(1 + y * y) * np.arctan(x / np.sqrt(1 + y * y))
    ) / (2 * np.pi)


def test_emitting_square_matches_the_rectangle_form_factor():
    # a 1×1 emitting square 0.5 above the centre of a large floor, facing down
    sc = floor(size=4.0, cuts=8)
    v, t = grid_quad([(-0.5, -0.5, 0.5), (-0.5, 0.5, 0.5), (0.5, 0.5, 0.5), (0.5, -0.5, 0.5)], 2)
    n0 = len(sc.vertices)
    sc.vertices = np.concatenate([sc.vertices, v])
    sc.triangles = np.concatenate([sc.triangles, t + n0])
    sc.tri_material = np.concatenate([np.zeros(128, np.int64), np.ones(len(t), np.int64)])
    sc.reflectance = np.array([[RHO] * 3, [0.0] * 3])
    sc.emission = np.array([[0.0] * 3, [10.0] * 3])
    # σ ≈ 0.15 % per vertex at these counts (0.7 % at 256 + 512): the 1 % bound is 6σ
    # (every point all its rays: the noise is that of the counts, not of a threshold)
    res = bake(sc, BakeSettings(max_element_size=0.5, light_samples=1024, gather_rays=1024,
                                seed=2, noise_threshold=0))
    centre = int(np.argmin(np.linalg.norm(sc.vertices[:n0], axis=1)))
    got = vertex_values(sc, res)[centre, 0]
    # the emitter is black (ρ = 0): nothing bounces back; floor sees only the square
    want = RHO * 10.0 * 4 * rect_corner_ff(0.5, 0.5, 0.5)
    assert got == pytest.approx(want, rel=0.01)


def test_area_light_is_a_rectangle_emitter():
    sc = floor(size=4.0, cuts=8)
    sc.lights = [
        AreaLight(
            np.array([0, 0, 0.5]),
            np.array([0, 0, -1.0]),
            np.array([1.0, 0, 0]),
            np.array([0, 1.0, 0]),
            1.0,
            1.0,
            np.array([10.0] * 3),
        )
    ]
    # σ ≈ 0.15 % per vertex at these counts (0.7 % at 256 + 512): the 1 % bound is 6σ
    # (every point all its rays: the noise is that of the counts, not of a threshold)
    res = bake(sc, BakeSettings(max_element_size=0.5, light_samples=1024, gather_rays=1024,
                                seed=2, noise_threshold=0))
    centre = int(np.argmin(np.linalg.norm(sc.vertices, axis=1)))
    want = RHO * 10.0 * 4 * rect_corner_ff(0.5, 0.5, 0.5)
    assert vertex_values(sc, res)[centre, 0] == pytest.approx(want, rel=0.01)


def test_uniform_sky_on_an_open_plane():
    sc = floor()
    sc.sky = np.array([0.5, 0.6, 0.7])
    res = bake(sc, BakeSettings(max_element_size=0.5))
    assert np.allclose(res.corner_radiance, RHO * sc.sky, rtol=1e-9)


@pytest.mark.parametrize("tilt_deg", [30.0, 60.0])
def test_sky_on_a_plane_whose_shading_normal_tilts(tilt_deg):
    # Corner normals tilted by θ from the true one: the cosine lobe about the shading
    # normal reaches below the surface, where nothing is gathered. The share of the lobe
    # above the surface is (1 + cos θ) / 2, so L = ρ · L_sky · (1 + cos θ) / 2.
    sc = floor()
    sc.sky = np.array([1.0, 1.0, 1.0])
    th = np.radians(tilt_deg)
    n = np.array([np.sin(th), 0.0, np.cos(th)])
    sc.corner_normals = np.broadcast_to(n, (len(sc.triangles), 3, 3)).copy()
    res = bake(sc, BakeSettings(max_element_size=0.5, gather_rays=4096, seed=1))
    want = RHO * (1.0 + np.cos(th)) / 2.0
    assert res.corner_radiance[..., 0].mean() == pytest.approx(want, rel=0.01)


def folded_plane(angle_deg):
    """Two unit quads meeting at x = 0, the second tilted by ``angle_deg`` (negative: a
    convex fold, so the faces do not light each other)."""
    a = np.radians(angle_deg)
    v = np.array(
        [
            [-1, 0, 0],
            [0, 0, 0],
            [0, 1, 0],
            [-1, 1, 0],
            [np.cos(a), 0, np.sin(a)],
            [np.cos(a), 1, np.sin(a)],
        ],
        float,
    )
    t = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])
    sc = SceneInput(v, t, np.zeros(4, np.int64), np.array([[RHO] * 3]), np.zeros((1, 3)))
    sc.lights = [SunLight(np.array([-0.6, 0.0, 0.8]), np.array([3.0] * 3))]
    return sc


@pytest.mark.parametrize("fold, shared", [(-20, True), (-60, False)])
def test_crease_angle_decides_shared_vertex_values(fold, shared):
    sc = folded_plane(fold)
    res = bake(sc, BakeSettings(crease_angle=np.radians(30), max_element_size=0.5))
    # vertex 1 (on the fold) as seen from the flat face and from the tilted face
    flat = res.corner_radiance[0, 1, 0]
    tilted = res.corner_radiance[2, 0, 0]
    assert (abs(flat - tilted) < 1e-12) == shared
    if not shared:  # each side keeps its own Lambert value
        assert flat == pytest.approx(RHO / np.pi * 3.0 * 0.8, rel=1e-3)


def test_element_output_gathers_at_the_refined_vertices():
    # baked copies carry the element mesh: with element_output its vertices get the same
    # exact evaluation as the input corners (here: analytic point light, nothing bounces)
    from radiosity_addon.core.job import BakeJob

    sc = floor(cuts=2)
    p = np.array([0.3, -0.2, 1.0])
    sc.lights = [PointLight(p, np.array([5.0, 2.0, 1.0]))]
    job = BakeJob(sc, BakeSettings(max_element_size=0.2, noise_threshold=0),
                  element_output=True)
    while not job.step(1.0):
        pass
    res = job.result()
    assert len(res.element_vertices) > 4 * len(sc.vertices)  # refined, not the input
    d = p - res.element_vertices
    r = np.linalg.norm(d, axis=1)
    want = RHO / np.pi * ((d[:, 2] / r) / r**2)[:, None] * np.array([[5.0, 2.0, 1.0]])
    assert np.allclose(res.element_vertex_radiance, want, rtol=2e-3)
    # the gather really ran at every refined vertex (and does not without the option)
    assert res.stats["element_gather_rays"] >= 512 * len(res.element_vertices)
    plain = BakeJob(sc, BakeSettings(max_element_size=0.2))
    while not plain.step(1.0):
        pass
    assert "element_gather_rays" not in plain.result().stats
    # only the vertices of marked triangles (those a baked copy shows) are gathered again
    mask = np.zeros(len(sc.triangles), bool)
    mask[:2] = True
    part = BakeJob(sc, BakeSettings(max_element_size=0.2), element_output=mask)
    progress = []
    while not part.step(0.01):
        progress.append(part.progress.fraction)
    got = part.result()
    src = got.element_source
    at = np.unique(got.element_triangles[np.isin(src, [0, 1])].reshape(-1))
    assert got.stats["element_gather_points"] == len(at) < len(got.element_vertices) / 2
    np.testing.assert_allclose(got.element_vertex_radiance[at], want[at], rtol=2e-3)
    np.testing.assert_array_equal(  # the rest: the element solution, as without copies
        np.delete(got.element_vertex_radiance, at, axis=0),
        np.delete(plain.result().element_vertex_radiance, at, axis=0))
    assert progress == sorted(progress)  # the progress bar only moves forward


def light_past_an_edge(light, h, x, seed):
    """Irradiance from ``light`` at receivers (x, 0, 0) facing up, under a half-plane
    x < 0 at height h (nothing else in the scene), 4096 samples each."""
    from radiosity_addon.core.direct import DirectLight
    from radiosity_addon.core.raycast import make_engine

    blocker = np.array(
        [[[-50, -50, h], [0, -50, h], [0, 50, h]], [[-50, -50, h], [0, 50, h], [-50, 50, h]]]
    )
    direct = DirectLight(make_engine(blocker), no_emitters(), [light], 1e-6)
    p = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    up = np.tile([0.0, 0.0, 1.0], (len(x), 1))
    return direct.irradiance(p, up, up, 4096, np.random.default_rng(seed))[:, 0]


def test_soft_sun_penumbra_is_the_visible_part_of_its_disk():
    """A sun of angular diameter α straight overhead, a half-plane x < 0 at height h over
    the receivers: at x the light through the edge is the part of the sun's disk (radius
    r = tan(α/2) in the tangent plane) with offset a ≥ -x/h, a circular segment."""
    alpha, h = 0.2, 1.0
    r = np.tan(alpha / 2)
    sun = SunLight(np.array([0.0, 0.0, 1.0]), np.array([1.0, 1.0, 1.0]), angle=alpha)
    x = np.linspace(-1.5 * r * h, 1.5 * r * h, 61)
    e = light_past_an_edge(sun, h, x, 3)
    open_sky = light_past_an_edge(sun, -h, x, 4)  # the half-plane below the receivers
    c = np.clip(-x / h, -r, r)
    segment = (r * r * np.arccos(c / r) - c * np.sqrt(r * r - c * c)) / (np.pi * r * r)
    # cos over the cone varies by < 0.5 %; 1024 stratified directions per point
    np.testing.assert_allclose(e / open_sky, segment, atol=0.01)
    assert e[0] == 0.0 and e[-1] == pytest.approx(open_sky[-1])


def test_area_light_behind_an_edge_is_its_visible_part():
    """A 1×1 area light at height H over receivers, a half-plane x < 0 at H/2 between
    them: from (x, 0, 0) the light shows its part X ≥ -x, whose irradiance is π L F with F
    the rectangle form factor (signed sums of the corner formula)."""
    H, L = 1.0, 2.0
    light = AreaLight(
        np.array([0, 0, H]), np.array([0, 0, -1.0]), np.array([1.0, 0, 0]),
        np.array([0, 1.0, 0]), 1.0, 1.0, np.array([L] * 3),
    )
    x = np.linspace(-0.7, 0.7, 29)
    e = light_past_an_edge(light, H / 2, x, 5)

    def g(a, b):  # signed corner form factor: the kernel integrated from (0, 0) to (a, b)
        return np.sign(a) * np.sign(b) * rect_corner_ff(np.abs(a), np.abs(b), H)

    x0 = np.clip(-x, -0.5, 0.5) - x  # visible X ∈ [max(-0.5, -x), 0.5], relative to x
    x1 = 0.5 - x
    f = g(x1, 0.5) - g(x0, 0.5) - g(x1, -0.5) + g(x0, -0.5)
    np.testing.assert_allclose(e, np.pi * L * f, atol=0.01 * np.pi * L * f.max())
    assert e[0] == 0.0 and f[-1] > 0.1


@pytest.mark.parametrize("smooth", [True, False])
def test_point_light_on_a_uv_sphere_reaches_every_vertex_that_faces_it(smooth):
    """A closed sphere under a point light: nothing shadows its lit side and nothing
    bounces onto it (convex), so each vertex's value is ρ I cos / (π r²) with its own
    normal. The vertices round a pole have lopsided fans (thin pole triangles on one side,
    quads on the other); they once sat under the surface and came out black."""
    v, t, unit = uv_sphere(radius=0.5)
    cn = unit[t] if smooth else None
    sc = SceneInput(v, t, np.zeros(len(t), np.int64), np.array([[RHO] * 3]), np.zeros((1, 3)),
                    corner_normals=cn)
    p = np.array([0.2, -0.1, 2.0])
    sc.lights = [PointLight(p, np.array([5.0, 2.0, 1.0]))]
    # flat faces blend into one value a vertex only with a crease angle above their ~11°
    res = bake(sc, BakeSettings(max_element_size=0.1, crease_angle=np.radians(30)))
    # each vertex's normal as the bake shades it: radial (smooth) or its faces' mean
    c = v[t]
    fn = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    n = np.zeros_like(v)
    np.add.at(n, t.reshape(-1), np.repeat(fn, 3, axis=0))
    n = unit if smooth else n / np.linalg.norm(n, axis=1, keepdims=True)
    d = p - v
    r = np.linalg.norm(d, axis=1)
    cos = np.einsum("ij,ij->i", n, d) / r
    lit = cos > 0.3  # clear of the terminator, where the faces themselves shadow
    want = RHO / np.pi * (cos / r**2)[:, None] * np.array([[5.0, 2.0, 1.0]])
    got = vertex_values(sc, res)
    assert lit.sum() > 100 and v[lit, 2].max() == 0.5  # the pole and its ring are in
    assert np.allclose(got[lit], want[lit], rtol=5e-3)


def test_point_light_on_the_rim_of_a_smooth_hexagonal_tube():
    """An open six-sided tube, smooth shaded: its rim vertices are borders, nudged into
    their faces. On so coarse a curve the nudge toward the faces' centres cuts under the
    neighbouring faces, and the rim came out black; lifted back above them, each lit
    vertex is ρ I cos / (π r²) with its radial normal (nothing shadows or bounces)."""
    seg, rings = 6, 4
    phi = 2 * np.pi * np.arange(seg) / seg
    z = np.linspace(0.0, 1.0, rings)
    radial = np.tile(np.stack([np.cos(phi), np.sin(phi), np.zeros(seg)], -1), (rings, 1))
    v = 0.5 * radial + np.repeat(z, seg)[:, None] * np.array([0.0, 0.0, 1.0])
    idx = np.arange(len(v)).reshape(rings, seg)
    a, b = idx[:-1], np.roll(idx, -1, axis=1)[:-1]
    c, d = np.roll(idx, -1, axis=1)[1:], idx[1:]
    t = np.concatenate([np.stack(q, -1).reshape(-1, 3) for q in ((a, b, c), (a, c, d))])
    sc = SceneInput(v, t, np.zeros(len(t), np.int64), np.array([[RHO] * 3]), np.zeros((1, 3)),
                    corner_normals=radial[t])
    p = np.array([3.0, 0.5, 0.5])
    sc.lights = [PointLight(p, np.array([5.0, 2.0, 1.0]))]
    res = bake(sc, BakeSettings(max_element_size=0.1))
    d = p - v
    r = np.linalg.norm(d, axis=1)
    cos = np.einsum("ij,ij->i", radial, d) / r
    rim = (cos > 0.3) & ((v[:, 2] == 0.0) | (v[:, 2] == 1.0))
    want = RHO / np.pi * (cos / r**2)[:, None] * np.array([[5.0, 2.0, 1.0]])
    assert rim.sum() >= 4
    assert np.allclose(vertex_values(sc, res)[rim], want[rim], rtol=2e-3)


def _pillar(sides: int = 16, smooth: bool = False):
    """An open cylinder of ``sides`` flat facets (radius 0.2, height 1) under a low sun:
    flat-shaded (face normals) or smooth (radial corner normals)."""
    a = 2 * np.pi * np.arange(sides) / sides
    ring = np.column_stack([0.2 * np.cos(a), 0.2 * np.sin(a), np.zeros(sides)])
    v = np.concatenate([ring, ring + [0, 0, 1.0]])
    i = np.arange(sides)
    j = (i + 1) % sides
    t = np.concatenate([np.column_stack([i, j, j + sides]), np.column_stack([i, j + sides,
                                                                             i + sides])])
    sc = SceneInput(v, t, np.zeros(len(t), np.int64), np.array([[RHO] * 3]), np.zeros((1, 3)))
    if smooth:
        radial = v[t].copy()
        radial[..., 2] = 0.0
        sc.corner_normals = radial / np.linalg.norm(radial, axis=-1, keepdims=True)
    sun = np.array([1.0, 0.3, 0.2])
    sc.lights = [SunLight(sun / np.linalg.norm(sun), np.array([3.0] * 3))]
    return sc


@pytest.mark.parametrize("smooth", [False, True])
def test_corners_follow_the_mesh_shading_by_default(smooth):
    """A flat-shaded 16-sided pillar stays faceted (each corner its own face's Lambert
    value, as Blender shows it and Cycles bakes it); shaded smooth, corners at a vertex
    share one value, that of the smooth normal."""
    sc = _pillar(smooth=smooth)
    res = bake(sc, BakeSettings(max_element_size=0.5, light_samples=4, gather_rays=16))
    sun = sc.lights[0].direction
    c = sc.vertices[sc.triangles]
    face = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    face /= np.linalg.norm(face, axis=1, keepdims=True)
    nrm = sc.corner_normals if smooth else np.repeat(face[:, None], 3, axis=1)
    want = RHO / np.pi * 3.0 * np.maximum(nrm @ sun, 0.0)  # (T, 3): nothing else lights it
    lit = want > 0.05 * want.max()
    # (self-shadowing inside the open pillar and its small bounce stay out of the bound)
    got = res.corner_radiance[..., 0]
    np.testing.assert_allclose(got[lit], want[lit], rtol=0.03)
    v0 = sc.triangles[:, 0]  # each facet's first corner is shared with the facet before it
    prev = np.roll(np.arange(16), 1)
    left = got[:16, 0]  # facet k at its vertex k
    right_of_prev = got[prev, 1]  # facet k-1 at the same vertex (its corner 1 is vertex k)
    assert np.array_equal(v0[:16], sc.triangles[prev, 1])
    both = lit[:16, 0] & lit[prev, 1]
    assert both.sum() >= 4
    if smooth:
        np.testing.assert_array_equal(left[both], right_of_prev[both])
    else:
        assert np.all(np.abs(left[both] / right_of_prev[both] - 1) > 0.02)


def test_many_lamps_share_the_shadow_rays_without_bias():
    """Eight lamps over a floor, each lighting mostly the part under it: shared in
    proportion to what each gives, a point's shadow rays go to the lamps that light it,
    so the bake casts far fewer rays for about the same noise, and no bias."""
    from radiosity_addon.core.tuning import Tuning

    sc = floor(size=4.0, cuts=24)
    rng = np.random.default_rng(5)
    sc.lights = [PointLight(np.array([x, y, 0.4]), np.array([1.0, 1.0, 1.0]), radius=0.05)
                 for x, y in rng.uniform(-1.6, 1.6, (8, 2))]
    quick = BakeSettings(max_element_size=0.5, refinement_passes=0, gather_rays=16,
                         light_samples=32, hemicube_resolution=16,
                         noise_threshold=0)  # every point all its rays: sharing alone
    ref = bake(sc, replace(quick, light_samples=2048), tuning=Tuning(share_light_samples=False))
    want = ref.corner_radiance[..., 0]
    from radiosity_addon.core.raycast import EmbreeEngine

    shadow_rays = []

    class Counted(EmbreeEngine):  # shadow rays are the occlusion queries
        def occluded(self, origins, dirs, tfar):
            shadow_rays.append(int(np.count_nonzero(tfar > 0)))
            return super().occluded(origins, dirs, tfar)

    got = {}
    for share in (False, True):
        shadow_rays.clear()
        runs = [bake(sc, replace(quick, seed=s), tuning=Tuning(share_light_samples=share),
                     engine_factory=Counted) for s in range(3)]
        rays = sum(shadow_rays) / len(runs)
        err = np.sqrt(np.mean([np.mean((r.corner_radiance[..., 0] / want - 1) ** 2)
                               for r in runs]))
        bias = np.mean([r.corner_radiance[..., 0] for r in runs], axis=0).mean() / want.mean()
        got[share] = rays, err, bias
    (rays_all, err_all, bias_all), (rays_shared, err_shared, bias_shared) = got[False], got[True]
    assert rays_shared < 0.5 * rays_all, got
    assert err_shared < 1.2 * err_all, got
    assert abs(bias_shared - 1) < 0.01 and abs(bias_all - 1) < 0.01, got


def test_lamps_that_cannot_reach_a_point_or_are_far_cost_next_to_nothing():
    """One lamp over a floor, 40 under it (they cannot reach it) and 40 a kilometre away
    (a ten-thousandth of its light each): the far ones take a shadow ray now and then,
    their light scaled up by the odds, the ones below none; the light is the same."""
    from radiosity_addon.core.direct import DirectLight, Emitters

    sc = floor(size=2.0, cuts=8)
    near = PointLight(np.array([0.0, 0.0, 1.0]), np.array([10.0, 10.0, 10.0]), radius=0.1)
    below = [PointLight(np.array([x, 0.0, -1.0]), np.array([10.0, 10.0, 10.0]))
             for x in np.linspace(-1, 1, 40)]
    far = [PointLight(np.array([1000.0, y, 5.0]), np.array([2e5, 2e5, 2e5]))
           for y in np.linspace(-50, 50, 40)]
    corners = sc.vertices[sc.triangles]
    counted = []
    empty = Emitters.from_elements(corners, np.tile([0.0, 0.0, 1.0], (len(corners), 1)),
                                   np.ones(len(corners)), np.zeros((len(corners), 3)))
    p = np.column_stack([np.linspace(-0.9, 0.9, 500), np.zeros(500), np.full(500, 1e-4)])
    up = np.tile([0.0, 0.0, 1.0], (500, 1))
    e = {}
    for lights in ([near], [near, *below, *far]):
        counted.clear()
        dl = DirectLight(counting_engine(corners, counted), empty, lights, 1e-5)
        e[len(lights)] = (np.mean([dl.irradiance(p, up, up, 64, np.random.default_rng(s))
                                   for s in range(20)], axis=0), sum(counted) / 20)
    (one, rays_one), (many, rays_many) = e[1], e[81]
    d = np.array([x.position for x in far])[None] - p[:, None]  # (points, lamps, 3)
    r = np.linalg.norm(d, axis=2)
    far_light = (2e5 * d[..., 2] / r**3).sum(axis=1)  # I cos / r², 0.4 % of the near lamp's
    assert rays_many < rays_one + 0.1 * 500 * 40, e  # not a ray per lamp per point
    assert np.allclose(many[:, 0], one[:, 0], rtol=0.02), e
    assert np.mean(many[:, 0] - one[:, 0]) == pytest.approx(far_light.mean(), rel=0.05)


def test_one_light_per_point_is_unbiased():
    """Inside a gather (hits re-evaluated exactly) each point samples one light source,
    picked by what each would give it: on average the same light as sampling them all,
    including a lamp the pick's estimate gives nothing (a spot aimed away)."""
    from radiosity_addon.core.direct import DirectLight
    from radiosity_addon.core.raycast import make_engine

    sc = floor(size=4.0, cuts=8)
    blocker, bt = grid_quad([(-0.3, -0.3, 0.5), (-0.3, 0.3, 0.5), (0.3, 0.3, 0.5),
                             (0.3, -0.3, 0.5)], 1)
    tris = np.concatenate([sc.vertices[sc.triangles], blocker[bt]])
    engine = make_engine(tris.astype(np.float32), 2)
    lights = [
        SunLight(np.array([0.3, 0.1, 1.0]) / np.linalg.norm([0.3, 0.1, 1.0]),
                 np.array([2.0, 2.0, 2.0]), angle=0.1),
        PointLight(np.array([1.0, 0.5, 0.8]), np.array([3.0, 1.0, 1.0]), radius=0.1),
        AreaLight(np.array([-1.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0]),
                  np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), 0.5, 0.5,
                  np.array([1.0, 2.0, 4.0])),
        SpotLight(np.array([0.0, -1.0, 0.6]), np.array([0.0, 0.0, -1.0]),
                  np.array([2.0, 2.0, 0.5]), np.cos(np.radians(20)), 0.2),
    ]
    empty = no_emitters()
    dl = DirectLight(engine, empty, lights, 1e-5)
    rng = np.random.default_rng(1)
    p = np.c_[rng.uniform(-1.8, 1.8, (400, 2)), np.zeros(400)]
    n = np.tile([0.0, 0.0, 1.0], (400, 1))
    want = dl.irradiance(p, n, n, 4096, rng)
    got = np.mean([dl.irradiance(p, n, n, 8, rng, one_light=True) for _ in range(200)],
                  axis=0)
    assert got.sum(axis=0) == pytest.approx(want.sum(axis=0), rel=0.01)
    lit = want[:, 0] > 0.1 * want[:, 0].max()
    assert np.median(np.abs(got[lit, 0] / want[lit, 0] - 1)) < 0.05


def test_points_of_one_call_share_a_pattern_with_few_others():
    """A call draws a stratified pattern per POINTS_PER_PATTERN points (at least a few
    dozen): points that share one share its error, and what averages many points of a
    call (a gather over element vertices) keeps it. The mean over a big call of a soft
    sun on an open floor, where only the pattern differs from point to point, is then as
    clean as its patterns are many."""
    from radiosity_addon.core.direct import DirectLight
    from radiosity_addon.core.raycast import make_engine
    from radiosity_addon.core.sampling import POINTS_PER_PATTERN, pattern_count

    assert pattern_count(10, 64) == 10 and pattern_count(1000, 64) == 64
    assert pattern_count(8192, 64) == 8192 // POINTS_PER_PATTERN
    sc = floor(size=4.0, cuts=2)
    engine = make_engine(sc.vertices[sc.triangles].astype(np.float32), 2)
    tilt = np.array([0.0, 0.6, 0.8])
    empty = no_emitters()
    dl = DirectLight(engine, empty, [SunLight(tilt, np.ones(3), angle=np.radians(60))],
                     1e-5)
    m = 8192
    rng = np.random.default_rng(3)
    p = np.c_[rng.uniform(-1.5, 1.5, (m, 2)), np.zeros(m)]
    n = np.tile([0.0, 0.0, 1.0], (m, 1))
    runs = np.array([dl.irradiance(p, n, n, 16, np.random.default_rng(s))[:, 0]
                     for s in range(40)])
    spread = runs.std(axis=1).mean()  # one point's error: its pattern's
    assert spread > 0.01 * runs.mean()
    # each mean over the call has the error of its patterns' mean
    assert runs.mean(axis=1).std() < 1.5 * spread / np.sqrt(m / POINTS_PER_PATTERN)


def test_a_lamp_due_one_ray_takes_it_once_over_the_passes():
    """Adaptive sampling casts a point's shadow rays in passes, each a share of the
    rays. A lamp due one ray at a point would get one in each of the passes (a slice
    holds at least one point of the lamp's pattern); it gets one with the pass's share
    as its odds instead, its light divided by them: one ray over all the passes, and
    the passes' weighted mean still the light."""
    from radiosity_addon.core.direct import DirectLight
    from radiosity_addon.core.strata import Strata
    from radiosity_addon.core.tuning import Tuning

    sc = floor(size=2.0, cuts=4)
    corners = sc.vertices[sc.triangles]
    main = PointLight(np.array([0.0, 0.0, 1.0]), np.array([10.0, 10.0, 10.0]))
    angle = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    # each about 1/2,000 of the main lamp's light on the floor: due one of 1,024 rays
    dim = [PointLight(np.array([30 * np.cos(a), 30 * np.sin(a), 10.0]),
                      np.array([12.0, 12.0, 12.0]), radius=0.1) for a in angle]
    counted = []
    eng = counting_engine(corners, counted)
    empty = no_emitters()
    m = 400
    rng = np.random.default_rng(4)
    p = np.c_[rng.uniform(-0.9, 0.9, (m, 2)), np.full(m, 1e-4)]
    up = np.tile([0.0, 0.0, 1.0], (m, 1))
    bounds = Tuning().adaptive_passes
    got = {}
    for lights in ([main], [main, *dim]):
        dl = DirectLight(eng, empty, lights, 1e-5)
        counted.clear()
        once = [dl.irradiance(p, up, up, 1024, np.random.default_rng(s)) for s in range(5)]
        rays_once = sum(counted) / 5
        counted.clear()
        passed = []
        for s in range(20):
            strata = Strata(s, 0.0, 0.0, np.random.default_rng(s).integers(0, 2**62, m))
            passed.append(sum((b - a) * dl.irradiance(
                p, up, up, 1024, np.random.default_rng(100 + s),
                strata=strata.with_slice(a, b))
                for a, b in zip(bounds[:-1], bounds[1:], strict=True)))
        got[len(lights)] = np.mean(once, axis=0), rays_once, np.mean(passed, axis=0), (
            sum(counted) / 20)
    (one, one_rays, one_passed, one_passed_rays) = got[1]
    (all_, all_rays, all_passed, all_passed_rays) = got[21]
    dim_rays = all_rays - one_rays  # the dim lamps' rays in one call with every ray
    assert dim_rays == 20 * m  # (one per lamp and point)
    assert all_passed_rays - one_passed_rays < 1.2 * dim_rays
    dim_light = all_[:, 0] - one[:, 0]
    assert np.mean(all_passed[:, 0] - one_passed[:, 0]) == pytest.approx(
        dim_light.mean(), rel=0.03)
