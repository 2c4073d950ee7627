"""Albedo and emission that vary over a surface (per corner, per texture sample): the
same bake as per material where they do not vary, area means where they do."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scenes import cornell_box, grid_quad

from radiosity_addon.core.errors import BakeInputError
from radiosity_addon.core.geometry import uniform_barycentric
from radiosity_addon.core.job import BakeJob, bake
from radiosity_addon.core.mesh import build_elements, lattice, lattice_index
from radiosity_addon.core.prepare import prepare
from radiosity_addon.core.scene import PointLight, SceneInput, SunLight, Texture
from radiosity_addon.core.settings import BakeSettings
from radiosity_addon.core.surface import element_surface

FAST = BakeSettings(max_element_size=0.25, refinement_passes=0, gather_rays=256,
                    light_samples=256, seed=3)


def per_corner(sc: SceneInput) -> tuple[np.ndarray, np.ndarray]:
    """The materials' values, repeated at every corner."""
    rho = np.repeat(sc.reflectance[sc.tri_material][:, None], 3, axis=1)
    emit = np.repeat(sc.emission[sc.tri_material][:, None], 3, axis=1)
    return rho, emit


def test_lattice_index_finds_each_sub_triangle():
    rng = np.random.default_rng(0)
    for k in (1, 2, 3, 7, 16):
        bary, tris = lattice(k)
        corners = bary[tris]  # each sub-triangle in barycentric space
        which = rng.integers(0, len(tris), 2000)
        b = uniform_barycentric(rng.random(2000), rng.random(2000))
        pts = np.einsum("nk,nkc->nc", b, corners[which])
        np.testing.assert_array_equal(lattice_index(pts, np.full(2000, k)), which)


@pytest.mark.parametrize("texture", [False, True])
def test_values_equal_to_the_materials_give_the_same_bake(texture):
    sc = cornell_box(cuts=4)
    rho, emit = per_corner(sc)
    tex = None
    if texture:  # two cuts per triangle, four samples of the material each
        cuts = np.full(len(sc.triangles), 2)
        tex = Texture(cuts, np.repeat(sc.reflectance[sc.tri_material], 4, axis=0),
                      np.repeat(sc.emission[sc.tri_material], 4, axis=0))
    ours = bake(replace(sc, corner_reflectance=rho, corner_emission=emit, texture=tex), FAST)
    plain = bake(sc, FAST)
    np.testing.assert_array_equal(ours.corner_radiance, plain.corner_radiance)
    np.testing.assert_array_equal(ours.element_radiance, plain.element_radiance)


def checker(p: np.ndarray) -> np.ndarray:
    """0/1 checker of 0.125 squares in x and z."""
    return (np.floor(8 * p[..., 0] + 16) + np.floor(8 * p[..., 2] + 16)).astype(np.int64) % 2


def textured(v: np.ndarray, t: np.ndarray, cuts: int, colours: np.ndarray, rng):
    """Corner values and stratified texture samples of ``colours[checker(point)]`` on
    triangles ``t`` of vertices ``v``, each cut ``cuts`` times."""
    bary, sub = lattice(cuts)
    corners = v[t]  # (T, 3, 3)
    sub_corners = np.einsum("spk,tkc->tspc", bary[sub], corners)  # (T, S, 3 corners, 3)
    b = uniform_barycentric(rng.random(sub_corners.shape[:2]), rng.random(sub_corners.shape[:2]))
    pts = np.einsum("tsk,tskc->tsc", b, sub_corners).reshape(-1, 3)
    return colours[checker(corners)], colours[checker(pts)]


def panel_scene(panel_values: str, rng=None):
    """A 2 m floor (ρ 0.5) with a 2 m square panel standing at its back edge, facing it,
    a point lamp between them. ``panel_values``: 'checker' (red/blue 0.25 m squares,
    sampled 16 times per triangle edge), 'mean' (its mean, uniform), 'corners' (the
    checker at the corners only)."""
    fv, ft = grid_quad([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], 8)
    pv, pt = grid_quad([(-1, 1, 0), (1, 1, 0), (1, 1, 2), (-1, 1, 2)], 4)
    v = np.concatenate([fv, pv])
    t = np.concatenate([ft, pt + len(fv)])
    nf = len(ft)
    colours = np.array([[0.8, 0.1, 0.1], [0.1, 0.1, 0.8]])
    mats = np.array([[0.5] * 3, colours.mean(axis=0)])
    sc = SceneInput(v, t, np.r_[np.zeros(nf, np.int64), np.ones(len(pt), np.int64)], mats,
                    np.zeros((2, 3)), lights=[PointLight(np.array([0, 0.4, 1.2]),
                                                         np.array([20.0] * 3))])
    if panel_values == "mean":
        return sc
    rho, emit = per_corner(sc)
    corner, samples = textured(v, pt + len(fv), 16, colours, rng or np.random.default_rng(1))
    rho[nf:] = corner
    cuts = np.r_[np.zeros(nf, np.int64), np.full(len(pt), 16)]
    tex = Texture(cuts, samples, np.zeros_like(samples)) if panel_values == "checker" else None
    return replace(sc, corner_reflectance=rho, corner_emission=emit, texture=tex)


def floor_indirect(res, nf: int) -> np.ndarray:
    return res.corner_passes["indirect"][:nf].reshape(-1, 3).mean(axis=0)


def test_a_checker_bounces_its_mean_colour():
    nf = 128
    checked = bake(panel_scene("checker"), FAST)
    uniform = bake(panel_scene("mean"), FAST)
    got, want = floor_indirect(checked, nf), floor_indirect(uniform, nf)
    np.testing.assert_allclose(got, want, rtol=0.03)
    # the panel's own corners show the checker's colour there (all on red squares),
    # not its mean
    panel = checked.corner_radiance[nf:].reshape(-1, 3)
    assert (panel[:, 0] > 4 * panel[:, 2]).all()


def test_corner_values_alone_alias_a_checker():
    # the panel's corners all fall on the same colour of the checker: without samples
    # inside the triangles the bounce has that colour (what the samples are there for)
    nf = 128
    aliased = floor_indirect(bake(panel_scene("corners"), FAST), nf)
    want = floor_indirect(bake(panel_scene("mean"), FAST), nf)
    assert abs(aliased[0] / aliased[2] - want[0] / want[2]) > 0.5


def test_corners_take_their_own_albedo_times_the_light():
    # a floor of a vertex-colour gradient under a sun: each corner is its albedo times
    # the albedo-free light, and that light is the same as under a uniform albedo
    v, t = grid_quad([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], 6)
    sun = SunLight(np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0]),
                   np.array([3.0] * 3))
    sc = SceneInput(v, t, np.zeros(len(t), np.int64), np.array([[0.5] * 3]),
                    np.zeros((1, 3)), lights=[sun])
    x = v[t][..., 0]
    rho = np.stack([0.2 + 0.35 * (x + 1), np.full_like(x, 0.3), 0.9 - 0.35 * (x + 1)], -1)
    emit = np.zeros_like(rho)
    emit[..., 1] = 0.05 * (x + 1)
    res = bake(replace(sc, corner_reflectance=rho, corner_emission=emit), FAST)
    light = res.corner_passes["light"]
    # (the passes are float32)
    np.testing.assert_allclose(res.corner_radiance, emit + rho * light, rtol=1e-6)
    plain = bake(sc, FAST).corner_passes["light"]
    np.testing.assert_allclose(light, plain, rtol=0.01)


def test_a_textured_emitter_lights_like_its_mean():
    # an emitting panel: light stripes (radiance 10) on half its area light the floor as
    # a uniform panel of radiance 5 does, and its own corners show the stripes
    fv, ft = grid_quad([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], 8)
    pv, pt = grid_quad([(-1, 1, 0), (1, 1, 0), (1, 1, 2), (-1, 1, 2)], 2)
    v = np.concatenate([fv, pv])
    t = np.concatenate([ft, pt + len(fv)])
    nf = len(ft)
    # the panel faces +y (away from the floor) as built: turn its triangles round
    t[nf:] = t[nf:, ::-1]
    mats = np.array([[0.5] * 3, [0.0] * 3])
    sc = SceneInput(v, t, np.r_[np.zeros(nf, np.int64), np.ones(len(pt), np.int64)],
                    mats, np.array([[0.0] * 3, [5.0] * 3]))
    rho, emit = per_corner(sc)
    stripes = np.array([[0.0] * 3, [10.0] * 3])
    corner, samples = textured(v, t[nf:], 16, stripes, np.random.default_rng(2))
    emit[nf:] = corner
    cuts = np.r_[np.zeros(nf, np.int64), np.full(len(pt), 16)]
    tex = Texture(cuts, np.zeros_like(samples), samples)
    striped = bake(replace(sc, corner_reflectance=rho, corner_emission=emit, texture=tex),
                   FAST)
    uniform = bake(sc, FAST)
    np.testing.assert_allclose(striped.corner_radiance[:nf].mean(axis=(0, 1)),
                               uniform.corner_radiance[:nf].mean(axis=(0, 1)), rtol=0.03)
    np.testing.assert_array_equal(striped.corner_radiance[nf:], corner)


def test_elements_average_the_samples_they_cover():
    # one triangle, texture cut 4 times; elements on the same lattice hold exactly their
    # sub-triangle's sample, coarser ones the mean of the samples inside them
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    t = np.array([[0, 1, 2]])
    values = np.random.default_rng(4).random((16, 3)) * 0.9
    sc = SceneInput(v, t, np.zeros(1, np.int64), np.array([[0.5] * 3]), np.ones((1, 3)),
                    corner_reflectance=np.full((1, 3, 3), 0.5), corner_emission=np.ones((1, 3, 3)),
                    texture=Texture(np.array([4]), values, np.zeros((16, 3))))
    prep = prepare(sc, BakeSettings())
    tri = prep.corners[prep.occluders]
    longest = np.linalg.norm(tri[0, 2] - tri[0, 1])
    fine = build_elements(tri, np.zeros(1, np.int64), 1.01 * longest / 4, 1.0)
    assert len(fine) == 16
    rho, emit = element_surface(prep, fine)
    centre = np.einsum("ekc->ec", fine.corners) / 3
    bary, sub = lattice(4)
    # each element is the sub-triangle whose centroid is its own
    sub_centre = np.einsum("sk,kc->sc", bary[sub].mean(axis=1), tri[0])
    match = np.argmin(np.linalg.norm(centre[:, None] - sub_centre[None], axis=2), axis=1)
    np.testing.assert_allclose(rho, values[match], rtol=1e-12)
    np.testing.assert_array_equal(emit, 0.0)
    whole = build_elements(tri, np.zeros(1, np.int64), 10.0, 10.0)
    rho, _ = element_surface(prep, whole)
    np.testing.assert_allclose(rho[0], values.mean(axis=0), rtol=1e-12)


def test_corners_that_differ_keep_samples_of_their_own():
    # two triangles sharing an edge: one sample per vertex where their corners agree,
    # two at the shared vertices where they do not
    v = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    t = np.array([[0, 1, 2], [0, 2, 3]])
    sc = SceneInput(v, t, np.zeros(2, np.int64), np.array([[0.5] * 3]), np.zeros((2, 3))[:1],
                    lights=[SunLight(np.array([0, 0, 1.0]), np.array([1.0] * 3))])
    rho = np.full((2, 3, 3), 0.5)
    same = prepare(replace(sc, corner_reflectance=rho, corner_emission=0 * rho), FAST)
    rho[1] = 0.2
    split = prepare(replace(sc, corner_reflectance=rho, corner_emission=0 * rho), FAST)
    assert len(same.samples) == 4 and len(split.samples) == 6
    np.testing.assert_array_equal(split.samples.reflectance[split.corner_sample][..., 0],
                                  rho[..., 0])


@pytest.mark.parametrize("bad", ["emission missing", "shape", "nan", "texture rows",
                                 "texture alone"])
def test_bad_surface_values_are_refused(bad):
    sc = cornell_box(cuts=2)
    rho, emit = per_corner(sc)
    n = len(sc.triangles)
    tex = None
    if bad == "emission missing":
        emit = None
    elif bad == "shape":
        rho = rho[:, :2]
    elif bad == "nan":
        rho[3, 1, 2] = np.nan
    elif bad == "texture rows":
        tex = Texture(np.ones(n, np.int64), np.zeros((n - 1, 3)), np.zeros((n - 1, 3)))
    else:
        rho = emit = None
        tex = Texture(np.zeros(n, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(BakeInputError):
        BakeJob(replace(sc, corner_reflectance=rho, corner_emission=emit, texture=tex), FAST)


def test_a_texture_does_not_refine_the_mesh():
    # refinement follows the light's jumps, not the albedo's: a checker panel is cut as
    # the same panel in its mean colour is
    settings = replace(FAST, refinement_passes=2)
    jobs = []
    for values in ("checker", "mean"):
        job = BakeJob(panel_scene(values), settings)
        while not job.step(1.0):
            pass
        jobs.append(len(job.elements.mesh))
    # (the checker's albedo jumps would add 11 %; what is left is sampling)
    assert abs(jobs[0] / jobs[1] - 1.0) < 0.02 and jobs[1] > 4000  # refined from 800
