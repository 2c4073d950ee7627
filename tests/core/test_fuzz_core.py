"""Fuzzing the core with random small scenes (hypothesis): boxes and quads with random
reflectances below 1, lit by emissive quads, a point light and/or the sky, with random
per-triangle flags. Every bake must be finite and non-negative, stay under the energy
bound of the input, and repeat exactly for the same seed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scenes import grid_quad

from radiosity_addon.core.job import BakeJob
from radiosity_addon.core.scene import PointLight, SceneInput
from radiosity_addon.core.settings import BakeSettings

FUZZ = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

coord = st.floats(-1.0, 1.0, allow_nan=False)
size = st.floats(0.2, 1.5, allow_nan=False)
albedo = st.tuples(*[st.floats(0.0, 0.95, allow_nan=False)] * 3)
radiance = st.tuples(*[st.floats(0.0, 10.0, allow_nan=False)] * 3)


def _quad(axis: int, center, su: float, sv: float, facing: int):
    """Axis-aligned rectangle with normal ±axis (counter-clockwise seen from the front)."""
    u, v = [(1, 2), (2, 0), (0, 1)][axis]
    c = np.asarray(center, float)
    du, dv = np.zeros(3), np.zeros(3)
    du[u], dv[v] = su / 2, sv / 2
    q = [c - du - dv, c + du - dv, c + du + dv, c - du + dv]
    return q if facing > 0 else q[::-1]


def _box(center, sizes):
    """The six outward faces of an axis-aligned box."""
    c = np.asarray(center, float)
    h = np.asarray(sizes, float) / 2
    faces = []
    for axis in range(3):
        u, v = [(1, 2), (2, 0), (0, 1)][axis]
        for facing in (1, -1):
            fc = c.copy()
            fc[axis] += facing * h[axis]
            faces.append(_quad(axis, fc, 2 * h[u], 2 * h[v], facing))
    return faces


@st.composite
def scenes(draw):
    parts = []  # (quad corners, reflectance, emission)
    for _ in range(draw(st.integers(0, 2))):
        center = draw(st.tuples(coord, coord, coord))
        sizes = draw(st.tuples(size, size, size))
        rho = draw(albedo)
        parts += [(q, rho, (0.0, 0.0, 0.0)) for q in _box(center, sizes)]
    for _ in range(draw(st.integers(1, 3))):
        q = _quad(draw(st.integers(0, 2)), draw(st.tuples(coord, coord, coord)), draw(size),
                  draw(size), draw(st.sampled_from([1, -1])))
        parts.append((q, draw(albedo), (0.0, 0.0, 0.0)))
    lighting = draw(st.sampled_from(["emitters", "point", "both", "sky"]))
    if lighting in ("emitters", "both"):
        for _ in range(draw(st.integers(1, 2))):
            q = _quad(draw(st.integers(0, 2)), draw(st.tuples(coord, coord, coord)),
                      draw(size), draw(size), draw(st.sampled_from([1, -1])))
            em = draw(radiance)
            em = (em[0] + 0.5, em[1], em[2])  # never all black
            parts.append((q, draw(albedo), em))
    cuts = draw(st.integers(1, 2))
    verts, tris, mats = [], [], []
    for k, (q, _rho, _em) in enumerate(parts):
        v, t = grid_quad(q, cuts)
        tris.append(t + sum(len(x) for x in verts))
        verts.append(v)
        mats.append(np.full(len(t), k))
    tris = np.concatenate(tris)
    flags = np.array(draw(st.lists(st.sampled_from([3, 3, 3, 7, 1, 5, 2]), min_size=len(parts),
                                   max_size=len(parts))), np.uint8)
    flags[0] |= SceneInput.OCCLUDER  # none at all is a known core failure (test below)
    scene = SceneInput(
        vertices=np.concatenate(verts),
        triangles=tris,
        tri_material=np.concatenate(mats),
        reflectance=np.array([p[1] for p in parts], float),
        emission=np.array([p[2] for p in parts], float),
        tri_flags=flags[np.concatenate(mats)],
    )
    if lighting in ("point", "both"):
        pos = np.array(draw(st.tuples(coord, coord, coord))) * 1.5
        scene.lights = [PointLight(pos, np.array(draw(radiance)) + 0.1)]
    if lighting == "sky" or draw(st.booleans()):
        scene.sky = np.array(draw(radiance)) * 0.2 + (0.05 if lighting == "sky" else 0.0)
    return scene


def _min_distance_lower_bound(p, scene) -> float:
    """A lower bound of the distance from ``p`` to every triangle: the larger of the
    distances to its plane and to its bounding box (each never exceeds the true one)."""
    c = scene.vertices[scene.triangles]
    n = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    plane = np.abs(np.einsum("ij,ij->i", p - c[:, 0], n))
    lo, hi = c.min(axis=1), c.max(axis=1)
    box = np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=1)
    return float(np.maximum(plane, box).min())


def radiance_bound(scene) -> float:
    """Most radiance any surface can have: L ≤ Le + ρ(π·M + E_point)/π with M the largest
    radiance arriving, so M ≤ (Le_max + ρ_max·E_point/π) / (1 - ρ_max)."""
    rho = float(np.max(scene.reflectance))
    le = max(float(np.max(scene.emission)), float(np.max(scene.sky)))
    e_point = 0.0
    for light in scene.lights:
        d = _min_distance_lower_bound(np.asarray(light.position, float), scene)
        e_point += float(np.max(light.intensity)) / max(d, 1e-9) ** 2
    return (le + rho * e_point / np.pi) / (1.0 - rho)


def _settings(scene, seed):
    v = scene.vertices
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    return BakeSettings(max_element_size=diag / 6, hemicube_resolution=16, gather_rays=32,
                        light_samples=16, refinement_passes=1, seed=seed)


def _bake(scene, st):
    job = BakeJob(scene, st)
    try:
        while not job.step(5.0):
            pass
        return job.result()
    finally:
        job.close()


@FUZZ
@given(scene=scenes(), seed=st.integers(0, 2**16))
def test_random_scenes_bake_finite_bounded_and_repeatable(scene, seed):
    st_ = _settings(scene, seed)
    res = _bake(scene, st_)
    for name in ("corner_radiance", "element_radiance", "element_vertex_radiance"):
        arr = getattr(res, name)
        assert np.all(np.isfinite(arr)), name
        assert arr.min() >= 0.0, (name, arr.min())
    assert res.corner_radiance.shape == (len(scene.triangles), 3, 3)
    bound = radiance_bound(scene)
    assert res.corner_radiance.mean() <= bound, (res.corner_radiance.mean(), bound)
    assert res.element_radiance.mean() <= bound, (res.element_radiance.mean(), bound)
    # no fireflies far beyond what physics allows anywhere (Monte Carlo slack)
    for name in ("corner_radiance", "element_radiance", "element_vertex_radiance"):
        assert getattr(res, name).max() <= 1.5 * bound, (name, getattr(res, name).max(), bound)
    again = _bake(scene, st_)
    np.testing.assert_array_equal(again.corner_radiance, res.corner_radiance)
    np.testing.assert_array_equal(again.element_radiance, res.element_radiance)


def test_radiance_bound_holds_for_the_white_furnace():
    """The bound is tight where it should be: a closed box of ρ and E everywhere has
    L = E / (1 - ρ) exactly."""
    from scenes import closed_box

    sc = closed_box(cuts=2, rho=0.5, emission=1.0)
    assert radiance_bound(sc) == pytest.approx(2.0)
    res = _bake(sc, BakeSettings(max_element_size=0.5, gather_rays=64, light_samples=16,
                                 refinement_passes=0))
    assert res.corner_radiance.mean() == pytest.approx(2.0, rel=0.02)


@pytest.mark.parametrize("flags", [0, SceneInput.REFLECTS, SceneInput.TWO_SIDED])
def test_no_occluding_triangle_is_a_bake_input_error(flags):
    from scenes import closed_box

    from radiosity_addon.core.errors import BakeInputError

    sc = closed_box(cuts=1, rho=0.5, emission=1.0)
    sc.tri_flags = np.full(len(sc.triangles), flags, np.uint8)
    with pytest.raises(BakeInputError):
        _bake(sc, BakeSettings(max_element_size=0.5, gather_rays=16, light_samples=8))
