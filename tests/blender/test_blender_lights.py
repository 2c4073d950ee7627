"""Light conversion checked against Cycles itself.

Each case bakes a lone diffuse plane (ρ = 0.8, black world) under one Blender light with
Cycles (Combined pass into a vertex colour attribute) and compares every vertex with
ρ/π·E, where E is computed analytically here from the *converted core light*.  If the
factors in lights.py were off (π, 4, normalisation, direction, cone), this fails.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from in_real_blender import run_in_real_blender

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    cycles_bake,
    diffuse_material,
    emission_material,
    extract_visible,
)

from radiosity_addon.blender import lights  # noqa: E402
from radiosity_addon.blender.node_trees import (  # noqa: E402
    enable_nodes,
    nodes_always_on,
    uses_nodes,
)
from radiosity_addon.blender.world import world_light  # noqa: E402
from radiosity_addon.core.scene import (  # noqa: E402
    AreaLight,
    PointLight,
    SpotLight,
    SunLight,
)

RHO = 0.8
SAMPLES = 512


def _scene(world_strength=0.0, world_color=(1.0, 1.0, 1.0)):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = SAMPLES
    sc.cycles.max_bounces = 1
    sc.cycles.use_denoising = False
    sc.cycles.seed = 1
    world = bpy.data.worlds.new("World")
    if world.node_tree is None:  # Blender < 5 creates worlds without nodes
        world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Strength"].default_value = world_strength
    bg.inputs["Color"].default_value = (*world_color, 1.0)
    sc.world = world
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2.0)
    plane = bpy.context.active_object
    plane.data.materials.append(diffuse_material(RHO))
    return sc, plane


# Light settings that Blender 4.2 lacks (new in 4.3), with the value 4.2 behaves as.
_NEW_IN_43 = {"normalize": True, "exposure": 0.0}


def _add_light(kind, location=(0, 0, 0), rotation=(0, 0, 0), scale=(1, 1, 1), **props):
    data = bpy.data.lights.new("L", kind)
    for k, v in props.items():
        if k in _NEW_IN_43 and not hasattr(data, k):
            if v == _NEW_IN_43[k]:
                continue
            pytest.skip(f"Light.{k} is new in Blender 4.3")
        setattr(data, k, v)
    obj = bpy.data.objects.new("L", data)
    bpy.context.scene.collection.objects.link(obj)
    obj.location, obj.rotation_euler, obj.scale = location, rotation, scale
    bpy.context.view_layer.update()
    return obj


def _cycles_bake(plane):
    """Cycles' outgoing radiance at each plane vertex."""
    me = plane.data
    rgb = cycles_bake(plane, "POINT")
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3) @ np.array(plane.matrix_world)[:3, :3].T
    return rgb.astype(np.float64), co


def _extract(plane):
    return extract_visible()


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def irradiance(light, points, normal=(0.0, 0.0, 1.0)):
    """Reference irradiance (RGB, W/m²) of a core light at ``points`` (no occluders)."""
    points = np.asarray(points, dtype=np.float64)
    normal = np.asarray(normal, dtype=np.float64)
    if isinstance(light, (PointLight, SpotLight)):
        d = light.position - points
        r2 = np.sum(d * d, axis=1)
        r = np.sqrt(r2)
        cos_r = np.clip(d @ normal / r, 0.0, None)
        e = cos_r / r2
        if isinstance(light, SpotLight):
            cos_l = (-d / r[:, None]) @ light.direction
            smooth = (1.0 - light.cos_half_angle) * light.blend
            if smooth > 0:
                e = e * _smoothstep((cos_l - light.cos_half_angle) / smooth)
            else:
                e = e * (cos_l > light.cos_half_angle)
        return e[:, None] * light.intensity[None, :]
    if isinstance(light, SunLight):
        cos = max(float(light.direction @ normal), 0.0)
        return cos * np.tile(light.irradiance, (len(points), 1))
    if isinstance(light, AreaLight):
        n = 160
        g = (np.arange(n) + 0.5) / n - 0.5
        a, b = (x.ravel() for x in np.meshgrid(g, g))
        if light.shape == "DISK":
            keep = a * a + b * b <= 0.25
            a, b = a[keep], b[keep]
        da = light.size_u * light.size_v / (n * n)
        pts = (light.center + np.outer(a * light.size_u, light.axis_u)
               + np.outer(b * light.size_v, light.axis_v))
        out = np.empty(len(points))
        for i, x in enumerate(points):
            d = pts - x
            r2 = np.sum(d * d, axis=1)
            r = np.sqrt(r2)
            cos_r = np.clip(d @ normal / r, 0.0, None)
            cos_l = np.clip(-(d @ light.normal) / r, 0.0, None)
            out[i] = np.sum(cos_r * cos_l / r2) * da
        return out[:, None] * light.radiance[None, :]
    raise TypeError(light)


def _check(plane, tol=0.02, floor=0.05):
    ex = _extract(plane)
    assert len(ex.scene.lights) == 1, ex.warnings
    light = ex.scene.lights[0]
    rho = ex.scene.reflectance[ex.scene.tri_material[0]]
    assert np.allclose(rho, RHO)
    cycles, pts = _cycles_bake(plane)
    pts = pts + np.array(plane.matrix_world)[:3, 3]
    expected = rho / math.pi * irradiance(light, pts)
    big = expected > floor * expected.max()
    assert big.sum() >= 5
    rel = cycles[big] / expected[big]
    assert np.all(np.abs(rel - 1.0) < tol), (light, rel.min(), rel.max())
    small = ~big
    assert np.all(np.abs(cycles[small] - expected[small]) < tol * expected.max() + 1e-4)
    return light, cycles, expected


def test_point_light_intensity_is_power_over_4pi():
    _, plane = _scene()
    _add_light("POINT", location=(0.3, 0.2, 1.5), energy=100.0, shadow_soft_size=0.0,
               color=(1.0, 0.5, 0.25), exposure=0.5)
    light, _, _ = _check(plane)
    assert isinstance(light, PointLight)
    np.testing.assert_allclose(light.intensity,
                               np.array([1, 0.5, 0.25]) * 100 * 2**0.5 / (4 * math.pi))


def test_point_sphere_light_with_radius():
    _, plane = _scene()
    _add_light("POINT", location=(-0.2, 0.1, 0.8), energy=60.0, shadow_soft_size=0.3,
               use_soft_falloff=False)
    light, _, _ = _check(plane)
    assert light.radius == pytest.approx(0.3)


def test_point_light_not_normalized_and_temperature():
    _, plane = _scene()
    _add_light("POINT", location=(0.0, 0.0, 1.2), energy=20.0, shadow_soft_size=0.0,
               normalize=False, use_temperature=True, temperature=3500.0)
    light, _, _ = _check(plane)
    assert light.intensity[0] > light.intensity[2]  # warm


def test_point_light_node_strength_multiplies():
    _, plane = _scene()
    obj = _add_light("POINT", location=(0.0, 0.3, 1.0), energy=10.0, shadow_soft_size=0.0)
    em = enable_nodes(obj.data).nodes["Emission"]
    em.inputs["Strength"].default_value = 3.0
    em.inputs["Color"].default_value = (0.2, 1.0, 0.5, 1.0)
    light, _, _ = _check(plane)
    np.testing.assert_allclose(light.intensity, np.array([0.2, 1, 0.5]) * 30 / (4 * math.pi),
                               rtol=1e-6)


def test_spot_light_cone_and_blend():
    _, plane = _scene()
    _add_light("SPOT", location=(0.3, 0.1, 1.2), rotation=(0.3, 0.0, 0.0), scale=(2, 2, 2),
               energy=200.0, spot_size=math.radians(60), spot_blend=0.5, shadow_soft_size=0.0)
    light, cycles, expected = _check(plane)
    assert isinstance(light, SpotLight)
    assert (expected == 0).any() and (expected > 0).any()  # the cone edge crosses the plane
    assert cycles[expected[:, 0] == 0].max() < 1e-4


def test_spot_light_scaled_along_axis_narrows_cone():
    _, plane = _scene()
    _add_light("SPOT", location=(0.0, 0.0, 1.0), scale=(1, 1, 2), energy=100.0,
               spot_size=math.radians(90), spot_blend=0.3, shadow_soft_size=0.0)
    ex = _extract(plane)
    light = ex.scene.lights[0]
    half = math.acos(light.cos_half_angle)
    assert half == pytest.approx(math.atan(math.tan(math.radians(45)) / 2), rel=1e-6)
    cycles, pts = _cycles_bake(plane)
    # Cycles blends in the light's scaled local frame; the core's round cone matches both
    # edges of the blend band exactly and the smoothstep between them approximately.
    unmasked = RHO / math.pi * irradiance(PointLight(light.position, light.intensity), pts)[:, 0]
    att_cycles = cycles[:, 0] / unmasked
    att_core = RHO / math.pi * irradiance(light, pts)[:, 0] / unmasked
    assert np.all(np.abs(att_cycles - att_core) < 0.05)
    assert np.all((att_core == 0) == (att_cycles < 1e-4))
    full = att_core == 1.0
    assert full.sum() >= 5 and np.all(np.abs(att_cycles[full] - 1.0) < 0.01)


@pytest.mark.parametrize("angle,normalize", [(0.0, True), (0.2, True), (0.2, False)])
def test_sun_strength_is_irradiance(angle, normalize):
    _, plane = _scene()
    _add_light("SUN", rotation=(0.5, 0.3, 0.0), energy=3.0, angle=angle, normalize=normalize)
    light, _, _ = _check(plane)
    assert isinstance(light, SunLight)
    assert light.direction[2] > 0  # toward the sun, which shines down on the plane


@pytest.mark.parametrize("shape", ["SQUARE", "RECTANGLE", "DISK", "ELLIPSE"])
def test_area_light_radiance_is_power_over_pi_area(shape):
    _, plane = _scene()
    _add_light("AREA", location=(0.2, 0.1, 1.0), rotation=(0.3, 0.2, 0.1), scale=(1.5, 1.2, 1),
               energy=50.0, shape=shape, size=0.8, size_y=0.4)
    light, _, _ = _check(plane)
    assert isinstance(light, AreaLight)
    area = light.size_u * light.size_v * (math.pi / 4 if light.shape == "DISK" else 1.0)
    np.testing.assert_allclose(light.radiance, 50.0 / (math.pi * area), rtol=1e-6)


def test_area_light_not_normalized_and_mirrored():
    _, plane = _scene()
    # Mirrored in x: cross(x, y) now points down, but Cycles emits along -Z (still down).
    _add_light("AREA", location=(0.0, 0.0, 0.7), scale=(-1.0, 1.0, 1.0), energy=5.0,
               shape="RECTANGLE", size=0.5, size_y=1.0, normalize=False)
    light, _, _ = _check(plane)
    assert light.normal[2] < -0.99
    np.testing.assert_allclose(light.radiance, 5.0 / math.pi, rtol=1e-6)


def test_area_light_facing_away_gives_nothing():
    _, plane = _scene()
    _add_light("AREA", location=(0.0, 0.0, 1.0), rotation=(math.pi, 0.0, 0.0), energy=50.0)
    ex = _extract(plane)
    cycles, pts = _cycles_bake(plane)
    assert ex.scene.lights[0].normal[2] > 0.99
    assert np.abs(cycles).max() < 1e-4
    assert np.abs(irradiance(ex.scene.lights[0], pts)).max() == 0.0


def test_world_sky_is_background_color_times_strength():
    _, plane = _scene(world_strength=0.5, world_color=(1.0, 0.5, 0.2))
    ex = _extract(plane)
    np.testing.assert_allclose(ex.scene.sky, [0.5, 0.25, 0.1], rtol=1e-6)
    cycles, _ = _cycles_bake(plane)
    # A lone plane sees the whole sky hemisphere: E = π·L_sky, so L_out = ρ·L_sky.
    np.testing.assert_allclose(cycles, np.tile(RHO * ex.scene.sky, (len(cycles), 1)),
                               rtol=0.01)


def test_world_without_nodes_and_none():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert np.all(world_light(None)[0] == 0)
    world = bpy.data.worlds.new("W")
    world.color = (0.1, 0.2, 0.3)
    if not uses_nodes(world):  # Blender < 5: a new world has no nodes and shows its colour
        np.testing.assert_allclose(world_light(world)[0], (0.1, 0.2, 0.3), rtol=1e-6)
    enable_nodes(world).nodes.clear()  # no output: Cycles renders black
    assert np.all(world_light(world)[0] == 0)


def test_lights_that_do_not_light_are_dropped():
    _, plane = _scene()
    _add_light("POINT", location=(0, 0, 1), energy=0.0)
    hidden = _add_light("POINT", location=(0, 0, 1), energy=10.0)
    hidden.hide_render = True
    nodiff = _add_light("POINT", location=(0, 0, 1), energy=10.0)
    nodiff.visible_diffuse = False
    portal = _add_light("AREA", location=(0, 0, 1), energy=10.0)
    portal.data.cycles.is_portal = True
    warnings = []
    neg = _add_light("SUN", energy=-1.0)
    assert lights.convert_light(neg, neg.data, neg.matrix_world, warnings) is None
    assert any("negative" in w.text for w in warnings)
    ex = _extract(plane)
    assert ex.scene.lights == []


def test_point_soft_falloff_convention():
    """Default point lights (use_soft_falloff) are not spheres in Cycles: they give
    E = I·cosθ / (d² + r²).  The core's PointLight has no such mode yet; this pins the
    formula it would need and bounds the error of treating it as a sphere."""
    _, plane = _scene()
    _add_light("POINT", location=(0.3, 0.2, 0.9), energy=100.0, shadow_soft_size=0.3)
    ex = _extract(plane)
    light = ex.scene.lights[0]
    cycles, pts = _cycles_bake(plane)
    d = light.position - pts
    r2 = np.sum(d * d, axis=1)
    cos_r = d[:, 2] / np.sqrt(r2)
    soft = RHO / math.pi * light.intensity[0] * cos_r / (r2 + light.radius**2)
    np.testing.assert_allclose(cycles[:, 0], soft, rtol=0.01)
    sphere = RHO / math.pi * irradiance(light, pts)[:, 0]
    assert np.max(sphere / cycles[:, 0]) < 1 + 1.2 * light.radius**2 / np.min(r2)


# The same comparison inside the real Blenders (4.3.2 and 5.2.2): Cycles' light units
# must not have changed between versions.
_IN_REAL_BLENDER = """\
import test_blender_lights as T
cases = [
    ("POINT", dict(location=(0.3, 0.2, 1.5), energy=100.0, shadow_soft_size=0.0)),
    ("POINT", dict(location=(-0.2, 0.1, 0.8), energy=60.0, shadow_soft_size=0.3,
                   use_soft_falloff=False)),
    ("SPOT", dict(location=(0.3, 0.1, 1.2), rotation=(0.3, 0, 0), energy=200.0,
                  spot_size=math.radians(60), spot_blend=0.5, shadow_soft_size=0.0)),
    ("SUN", dict(rotation=(0.5, 0.3, 0.0), energy=3.0, angle=0.2)),
    ("AREA", dict(location=(0.2, 0.1, 1.0), rotation=(0.3, 0.2, 0.1), scale=(1.5, 1.2, 1),
                  energy=50.0, shape="RECTANGLE", size=0.8, size_y=0.4)),
    ("AREA", dict(location=(0.2, 0.1, 1.0), energy=50.0, shape="DISK", size=0.8)),
]
for kind, props in cases:
    _, plane = T._scene()
    T._add_light(kind, **props)
    T._check(plane)
    print("OK", kind, flush=True)
"""


@pytest.mark.blender_binary
def test_conversions_match_cycles_in_real_blender(real_blender, tmp_path):
    run_in_real_blender(real_blender, tmp_path, _IN_REAL_BLENDER)


def test_full_bake_matches_cycles_with_interreflection():
    """Extraction → core → write_corner_colors against a Cycles bake with 16 bounces:
    an area light over a floor and a wall that light each other."""
    from radiosity_addon.blender.attributes import write_corner_colors
    from radiosity_addon.core.job import bake
    from radiosity_addon.core.settings import BakeSettings

    sc, floor = _scene()
    sc.cycles.samples = 1024
    sc.cycles.max_bounces = sc.cycles.diffuse_bounces = 16
    floor.data.materials[0].node_tree.nodes["Diffuse BSDF"].inputs["Color"].default_value = (
        0.7, 0.5, 0.3, 1.0)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2.0,
                                    location=(0, 1, 1), rotation=(math.pi / 2, 0, 0))
    wall = bpy.context.active_object
    wall.data.materials.append(floor.data.materials[0])
    _add_light("AREA", location=(0, -0.3, 1.2), rotation=(0.6, 0, 0), energy=30.0, size=0.5)
    ex = _extract(floor)
    result = bake(ex.scene, BakeSettings(seed=1))
    assert sorted(write_corner_colors(ex, result.corner_radiance, name="RB")) == [
        floor.data.name, wall.data.name]
    for obj in (floor, wall):
        me = obj.data
        attr = me.color_attributes.new("cycles", "FLOAT_COLOR", "CORNER")
        me.color_attributes.active_color = attr
        for o in bpy.context.view_layer.objects:
            o.select_set(o == obj)
        bpy.context.view_layer.objects.active = obj
        assert bpy.ops.object.bake(type="COMBINED", target="VERTEX_COLORS") == {"FINISHED"}
        n = len(me.loops)
        ours, ref = np.empty(n * 4, np.float32), np.empty(n * 4, np.float32)
        me.attributes["RB"].data.foreach_get("color", ours)
        me.attributes["cycles"].data.foreach_get("color", ref)
        ours, ref = ours.reshape(-1, 4)[:, :3], ref.reshape(-1, 4)[:, :3]
        np.testing.assert_allclose(ours.mean(axis=0), ref.mean(axis=0), rtol=0.02)
        rel = ours / np.maximum(ref, 1e-6)
        assert np.percentile(np.abs(rel - 1.0), 90) < 0.06, obj.name


def test_light_nodes_count_as_cycles_renders_them():
    """Up to Blender 5.0 a light's node tree counts only with Use Nodes on; from 5.1 it
    always does (the flag is deprecated). ``_check`` holds the light against Cycles."""
    _, plane = _scene()
    obj = _add_light("POINT", location=(0.0, 0.3, 1.0), energy=10.0, shadow_soft_size=0.0)
    enable_nodes(obj.data).nodes["Emission"].inputs["Strength"].default_value = 3.0
    factor = 3.0
    if not nodes_always_on(obj.data):
        obj.data.use_nodes = False  # Cycles then ignores the tree
        factor = 1.0
    light, _, _ = _check(plane)
    np.testing.assert_allclose(light.intensity, factor * 10.0 / (4 * math.pi), rtol=1e-6)


LIGHT_SAMPLES = 256


def _emissive_plane_over_receiver(facing_down: bool):
    from radiosity_addon.core.job import bake
    from radiosity_addon.core.settings import BakeSettings

    _, plane = _scene()
    bpy.ops.mesh.primitive_plane_add(size=0.5, location=(0, 0, 1),
                                     rotation=(math.pi if facing_down else 0.0, 0, 0))
    emitter = bpy.context.active_object
    emitter.data.materials.append(emission_material("Glow", 10.0))
    bpy.context.scene.cycles.samples = 2048  # a small mesh light is noisy in Cycles
    ex = _extract(plane)
    result = bake(ex.scene, BakeSettings(seed=1, light_samples=LIGHT_SAMPLES))
    (target,) = [t for t in ex.targets if t.object_name == plane.name]
    cycles, pts = _cycles_bake(plane)
    ours = np.zeros_like(cycles)
    me = plane.data
    loop_vert = np.array([lp.vertex_index for lp in me.loops])
    ours[loop_vert[target.loops.ravel()]] = result.corner_radiance[target.triangles()].reshape(
        -1, 3)
    return ours, cycles


def _assert_close_to_cycles(ours, cycles):
    """Both are Monte Carlo estimates: the means agree tightly, single vertices loosely."""
    lit = cycles[:, 0] > 0.1 * cycles[:, 0].max()
    np.testing.assert_allclose(ours[lit].mean(axis=0), cycles[lit].mean(axis=0), rtol=0.02)
    rel = np.abs(ours[lit] / cycles[lit] - 1.0)
    assert np.percentile(rel, 90) < 0.05 and rel.max() < 0.12, (rel.max(), np.median(rel))


def test_mesh_emission_matches_cycles():
    ours, cycles = _emissive_plane_over_receiver(facing_down=True)
    _assert_close_to_cycles(ours, cycles)


@pytest.mark.xfail(reason="Cycles' mesh emission is two-sided; the core emits from the front "
                          "only (SceneInput.emission), so an emitter facing away gives 0",
                   strict=False)
def test_mesh_emission_is_two_sided_like_cycles():
    ours, cycles = _emissive_plane_over_receiver(facing_down=False)
    assert cycles.max() > 0.1
    _assert_close_to_cycles(ours, cycles)
