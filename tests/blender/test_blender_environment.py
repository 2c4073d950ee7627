"""An equirectangular Environment Texture on the world: extraction against the image,
bakes against closed forms and against Cycles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from in_real_blender import run_in_real_blender

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    cycles_bake,
    diffuse_material,
    extract_visible,
    physical_sky_type,
)

from radiosity_addon.blender.attributes import write_corner_colors  # noqa: E402
from radiosity_addon.blender.world import ENVIRONMENT_MAX_PIXELS  # noqa: E402
from radiosity_addon.core.environment import EnvironmentMap  # noqa: E402
from radiosity_addon.core.job import bake  # noqa: E402
from radiosity_addon.core.scene import SunLight  # noqa: E402
from radiosity_addon.core.settings import BakeSettings  # noqa: E402

RHO = 0.8
H, W = 128, 256
FACES = {"+X": (1, 0, 0), "-X": (-1, 0, 0), "+Y": (0, 1, 0), "-Y": (0, -1, 0),
         "+Z": (0, 0, 1), "-Z": (0, 0, -1)}


def octant_map(h=H, w=W) -> np.ndarray:
    """(H, W, 3) radiance: each channel 1.0 on one side of a world axis, 0.2 on the other
    (R: x > 0, G: y > 0, B: z > 0). A face looking along an axis sees that channel's
    bright half whole and the other two channels half bright: closed forms."""
    d = EnvironmentMap(np.zeros((h, w, 3), np.float32)).directions()
    return (0.2 + 0.8 * (d > 0)).astype(np.float32)


def closed_form(normal) -> np.ndarray:
    """ρ/π ∫ L cos dΩ for an octant map seen by a face looking along ± an axis."""
    n = np.asarray(normal, float)
    return RHO * np.where(n > 0, 1.0, np.where(n < 0, 0.2, 0.6))


def _world_with_image(pixels: np.ndarray, strength=1.0, rotation=None, vector_type="POINT"):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = 256
    sc.cycles.max_bounces = 1
    sc.cycles.use_denoising = False
    sc.cycles.seed = 1
    h, w, _ = pixels.shape
    img = bpy.data.images.new("env", w, h, float_buffer=True, alpha=False)
    rgba = np.concatenate([pixels, np.ones((h, w, 1), np.float32)], axis=2)
    img.pixels.foreach_set(rgba.reshape(-1))
    world = bpy.data.worlds.new("World")
    if world.node_tree is None:
        world.use_nodes = True
    nt = world.node_tree
    bg = nt.nodes["Background"]
    bg.inputs["Strength"].default_value = strength
    tex = nt.nodes.new("ShaderNodeTexEnvironment")
    tex.image = img
    tex.interpolation = "Closest"  # the core looks up the nearest pixel
    nt.links.new(tex.outputs["Color"], bg.inputs["Color"])
    if rotation is not None:
        coord = nt.nodes.new("ShaderNodeTexCoord")
        mapping = nt.nodes.new("ShaderNodeMapping")
        mapping.vector_type = vector_type
        mapping.inputs["Rotation"].default_value = rotation
        nt.links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
        nt.links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    sc.world = world
    return sc, img


def _cube():
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    cube = bpy.context.active_object
    cube.data.materials.append(diffuse_material(RHO))
    return cube


def _extract():
    return extract_visible()


def _per_face(obj, rgb) -> dict[str, np.ndarray]:
    """Mean of per-corner colours ``rgb`` over each cube face, by its normal."""
    out = {}
    for poly in obj.data.polygons:
        key = next(k for k, n in FACES.items() if np.dot(poly.normal, n) > 0.99)
        out[key] = rgb[list(poly.loop_indices)].mean(axis=0)
    return out


def _cycles(obj) -> dict[str, np.ndarray]:
    return _per_face(obj, cycles_bake(obj, "CORNER"))


def _ours(obj) -> dict[str, np.ndarray]:
    ex = _extract()
    # every point all its rays: this checks the world's light, the faces that see only
    # the dim lower sky are within a few per cent of their noise (adaptive sampling has
    # its own tests, tests/core/test_core_adaptive.py)
    res = bake(ex.scene, BakeSettings(seed=1, gather_rays=2048, noise_threshold=0))
    write_corner_colors(ex, res.corner_radiance, name="RB")
    buf = np.empty(len(obj.data.loops) * 4, np.float32)
    obj.data.attributes["RB"].data.foreach_get("color", buf)
    return _per_face(obj, buf.reshape(-1, 4)[:, :3])


def test_extraction_keeps_the_image_pixels_times_strength():
    pixels = octant_map()
    _world_with_image(pixels, strength=2.5)
    _cube()
    ex = _extract()
    env = ex.scene.environment
    assert env is not None and np.all(ex.scene.sky == 0)
    np.testing.assert_allclose(env.radiance, 2.5 * pixels, rtol=1e-6)
    np.testing.assert_array_equal(env.rotation, np.eye(3))
    assert not [w for w in ex.warnings if "World" in w.text]


def test_cube_faces_match_the_closed_form_and_cycles():
    _world_with_image(octant_map())
    cube = _cube()
    ours, cycles = _ours(cube), _cycles(cube)
    for key, n in FACES.items():
        want = closed_form(n)
        np.testing.assert_allclose(ours[key], want, rtol=0.02, err_msg=f"ours {key}")
        np.testing.assert_allclose(cycles[key], want, rtol=0.03, err_msg=f"Cycles {key}")


@pytest.mark.parametrize("vector_type", ["POINT", "TEXTURE"])
def test_mapping_rotation_turns_the_environment_as_cycles_does(vector_type):
    _world_with_image(octant_map(), rotation=(0, 0, math.radians(90)), vector_type=vector_type)
    cube = _cube()
    ex = _extract()
    assert not np.allclose(ex.scene.environment.rotation, np.eye(3))
    ours, cycles = _ours(cube), _cycles(cube)
    for key in ("+X", "-X", "+Y", "-Y"):
        np.testing.assert_allclose(ours[key], cycles[key], rtol=0.03, err_msg=key)
    # turned a quarter about Z: the ±X faces now see the G split, the ±Y faces the R one
    assert abs(ours["+X"][1] - ours["-X"][1]) > 0.5 and abs(ours["+X"][0] - ours["-X"][0]) < 0.05


def test_mapping_rotation_about_several_axes_composes_as_cycles_does():
    # Euler XYZ (Rz Ry Rx): a turn about X then Z, not a quarter turn: every face sees
    # a mix of the map's halves, and all six must agree with Cycles
    _world_with_image(octant_map(), rotation=(math.radians(35), math.radians(-20),
                                              math.radians(60)))
    cube = _cube()
    ours, cycles = _ours(cube), _cycles(cube)
    for key in FACES:
        np.testing.assert_allclose(ours[key], cycles[key], rtol=0.03, err_msg=key)
    assert np.ptp([ours[k][0] for k in FACES]) > 0.2  # the faces do differ


def test_a_big_unsaved_image_is_read_whole_and_averaged_down():
    # more pixels than are kept, and never saved: a copy of it would be blank
    pixels = octant_map(h=1200, w=2400)
    pixels[pixels.shape[0] // 2 + 100 : pixels.shape[0] // 2 + 140, 300:380] = 400.0
    _world_with_image(pixels)
    _cube()
    env = _extract().scene.environment
    assert env.radiance.shape[0] * env.radiance.shape[1] <= ENVIRONMENT_MAX_PIXELS
    full = EnvironmentMap(pixels)
    np.testing.assert_allclose(env.mean(), full.mean(), rtol=0.01)


def test_sun_in_the_environment_matches_cycles():
    # a 1.5° spot 25 000× the sky, 50° above the horizon toward +X +Y: taken out as a sun
    h, w = 512, 1024
    d = EnvironmentMap(np.zeros((h, w, 3), np.float32)).directions()
    el, az = math.radians(50), math.radians(30)
    s = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    spot = d @ s >= math.cos(math.radians(1.5))
    pixels = np.where(spot[..., None], 5000.0, 0.2).astype(np.float32) * np.float32([1, 0.9, 0.8])
    _world_with_image(pixels)
    cube = _cube()
    ex = _extract()
    assert len(ex.scene.lights) == 0  # the core splits the sun out itself
    ours, cycles = _ours(cube), _cycles(cube)
    for key in ("+X", "+Y", "+Z"):  # the faces the sun reaches
        np.testing.assert_allclose(ours[key], cycles[key], rtol=0.03, err_msg=key)
    for key in ("-X", "-Y", "-Z"):  # the sun out of sight: the uniform 0.2 sky alone
        np.testing.assert_allclose(ours[key], RHO * 0.2 * np.array([1, 0.9, 0.8]), rtol=0.01)


def _faces_match_cycles(cube, rtol=0.03):
    ours, cycles = _ours(cube), _cycles(cube)
    for key in FACES:
        np.testing.assert_allclose(ours[key], cycles[key], rtol=rtol, err_msg=key)
    return ours


def test_the_world_probe_renders_the_map_in_the_core_s_mapping():
    pixels = octant_map()
    _world_with_image(pixels)
    from radiosity_addon.blender.world_probe import render_world

    counts = {k: len(getattr(bpy.data, k)) for k in ("scenes", "objects", "cameras", "images")}
    rendered = render_world(bpy.context.scene.world, size=(W, H), samples=16)
    # the same pixels where a pixel is not cut by an octant's edge
    assert np.median(np.abs(rendered - pixels)) < 1e-3
    assert np.abs(rendered - pixels).mean() < 0.01
    # and it leaves nothing behind
    assert counts == {k: len(getattr(bpy.data, k)) for k in counts}


def test_mirror_ball_is_rendered_and_matches_cycles():
    _world_with_image(octant_map())
    bpy.context.scene.world.node_tree.nodes["Environment Texture"].projection = "MIRROR_BALL"
    cube = _cube()
    ex = _extract()
    assert ex.scene.environment is not None and any("Cycles render" in w.text for w in ex.warnings)
    _faces_match_cycles(cube)


def test_mapping_with_a_location_is_rendered_and_matches_cycles():
    _world_with_image(octant_map(), rotation=(0, 0, math.radians(90)))
    nodes = bpy.context.scene.world.node_tree.nodes
    nodes["Mapping"].inputs["Location"].default_value = (0.0, 0.0, 0.5)
    cube = _cube()
    assert any("Mapping node" in w.text for w in _extract().warnings)
    _faces_match_cycles(cube)


@pytest.mark.parametrize("physical", [True, False])
def test_sky_texture_is_rendered_and_matches_cycles(physical):
    _world_with_image(octant_map())
    nt = bpy.context.scene.world.node_tree
    sky = nt.nodes.new("ShaderNodeTexSky")
    sky.sky_type = physical_sky_type(sky) if physical else "HOSEK_WILKIE"
    if physical:
        sky.sun_elevation, sky.sun_rotation = math.radians(35), math.radians(30)
    nt.nodes["Background"].inputs["Strength"].default_value = 0.2 if physical else 1.0
    nt.links.new(sky.outputs["Color"], nt.nodes["Background"].inputs["Color"])
    cube = _cube()
    ex = _extract()
    suns = [light for light in ex.scene.lights if isinstance(light, SunLight)]
    assert len(suns) == (1 if physical else 0)  # the sun disc, measured close up, as a lamp
    if not physical:
        ours = _faces_match_cycles(cube, rtol=0.03)
        assert ours["+Z"].max() > 0.01  # it does light the cube
        return
    # Cycles spends its samples on the sun: the faces that see only the sky stay noisy
    # (measured: -X 0.316 at 2048 samples, 0.308 at 4096; ours 0.292, and 0.293 from a
    # panorama 16× finer). The faces the sun reaches are the check of the sun lamp.
    bpy.context.scene.cycles.samples = 4096
    ours, cycles = _ours(cube), _cycles(cube)
    for key in FACES:
        tol = 0.02 if key in ("+X", "+Y", "+Z") else 0.08
        np.testing.assert_allclose(ours[key], cycles[key], rtol=tol, err_msg=key)


def test_muted_nodes_are_read_as_cycles_reads_them():
    _world_with_image(octant_map(), rotation=(0, 0, math.radians(90)))
    nodes = bpy.context.scene.world.node_tree.nodes
    nodes["Mapping"].mute = True  # passes the Generated coordinate through: unrotated
    cube = _cube()
    ex = _extract()
    np.testing.assert_array_equal(ex.scene.environment.rotation, np.eye(3))
    assert not [w for w in ex.warnings if "World" in w.text]
    nodes["Environment Texture"].mute = True  # whatever Cycles makes of that: rendered
    assert any("muted" in w.text for w in _extract().warnings)
    _faces_match_cycles(cube)


_IN_REAL_BLENDER = """\
import test_blender_environment as T
T.test_extraction_keeps_the_image_pixels_times_strength()
for vector_type in ("POINT", "TEXTURE"):
    T._world_with_image(T.octant_map(), rotation=(0, 0, math.radians(90)),
                        vector_type=vector_type)
    cube = T._cube()
    env = T._extract().scene.environment
    cycles = T._cycles(cube)
    for key, n in T.FACES.items():
        # Cycles agrees with the closed form for the map turned the way we turn it
        seen = np.round(env.rotation @ np.array(n, float))  # a quarter turn: axes
        np.testing.assert_allclose(cycles[key], T.closed_form(seen), rtol=0.03,
                                   err_msg=vector_type + key)
    print("OK", vector_type, flush=True)
T.test_the_world_probe_renders_the_map_in_the_core_s_mapping()
# The real Blender's Nishita sky: rendered, its sun disc measured close up as one lamp
T._world_with_image(T.octant_map())
nt = bpy.context.scene.world.node_tree
sky = nt.nodes.new("ShaderNodeTexSky")
sky.sky_type = T.physical_sky_type(sky)
sky.sun_elevation = math.radians(35)
nt.links.new(sky.outputs["Color"], nt.nodes["Background"].inputs["Color"])
T._cube()
ex = T._extract()
suns = ex.scene.lights
assert ex.scene.environment is not None and len(suns) == 1, suns
assert abs(math.degrees(suns[0].angle) - math.degrees(sky.sun_size)) < 0.15, suns
assert abs(math.degrees(math.asin(suns[0].direction[2])) - 35) < 0.3, suns
"""


@pytest.mark.blender_binary
def test_environment_extraction_matches_cycles_in_real_blender(real_blender, tmp_path):
    run_in_real_blender(real_blender, tmp_path, _IN_REAL_BLENDER)


def _total_light(ex) -> np.ndarray:
    """∫ L dΩ of what the extraction hands the core: its map plus its sun lamps."""
    env = ex.scene.environment
    return 4 * np.pi * env.mean() + sum((s.irradiance for s in ex.scene.lights), np.zeros(3))


@pytest.mark.parametrize("radius_deg", [1.0, 12.0])
def test_a_rendered_world_keeps_the_light_of_a_sun_and_of_a_wide_glow(radius_deg):
    # the image's own light against what the render path (forced by a Mapping location
    # too small to move anything) extracts: a wide bright cap must not be counted once
    # per close-up
    h, w = 256, 512
    d = EnvironmentMap(np.zeros((h, w, 3), np.float32)).directions()
    s = np.array([0.3, 0.4, np.sqrt(1 - 0.25)])
    pixels = np.where((d @ s >= math.cos(math.radians(radius_deg)))[..., None],
                      2000.0 if radius_deg < 5 else 100.0, 0.3).astype(np.float32) * np.ones(3,
                                                                                      np.float32)
    _world_with_image(pixels, rotation=(0.0, 0.0, 0.0))
    bpy.context.scene.world.node_tree.nodes["Mapping"].inputs["Location"].default_value = (
        0.0, 0.0, 1e-5)
    _cube()
    ex = _extract()
    assert any("Cycles render" in w.text for w in ex.warnings)
    want = 4 * np.pi * EnvironmentMap(pixels).mean()
    np.testing.assert_allclose(_total_light(ex), want, rtol=0.03)


def test_a_world_hidden_from_the_camera_still_lights():
    pixels = octant_map()
    _world_with_image(pixels, rotation=(0.0, 0.0, 0.0))
    world = bpy.context.scene.world
    world.node_tree.nodes["Mapping"].inputs["Location"].default_value = (0.0, 0.0, 1e-5)
    world.cycles_visibility.camera = False  # a common way to hide an HDRI behind a scene
    _cube()
    ex = _extract()
    np.testing.assert_allclose(_total_light(ex), 4 * np.pi * EnvironmentMap(pixels).mean(),
                               rtol=0.02)
    assert world.cycles_visibility.camera is False  # the artist's world is untouched


def test_light_path_is_read_as_a_diffuse_bounce():
    # "Is Camera Ray": a dim backdrop for the camera, strength 5 for the light
    pixels = octant_map()
    _world_with_image(pixels)
    nt = bpy.context.scene.world.node_tree
    path = nt.nodes.new("ShaderNodeLightPath")
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "FLOAT"
    mix.inputs["A"].default_value, mix.inputs["B"].default_value = 5.0, 0.05
    nt.links.new(path.outputs["Is Camera Ray"], mix.inputs["Factor"])
    nt.links.new(mix.outputs["Result"], nt.nodes["Background"].inputs["Strength"])
    cube = _cube()
    ex = _extract()
    assert any("Light Path" in w.text for w in ex.warnings)
    np.testing.assert_allclose(_total_light(ex), 5 * 4 * np.pi * EnvironmentMap(pixels).mean(),
                               rtol=0.02)
    _faces_match_cycles(cube)  # Cycles' bake sees diffuse rays too


def test_a_missing_image_falls_back_to_the_world_colour_not_magenta():
    _world_with_image(octant_map())
    world = bpy.context.scene.world
    world.color = (0.1, 0.2, 0.3)
    world.node_tree.nodes["Environment Texture"].image = None
    _cube()
    ex = _extract()
    assert ex.scene.environment is None
    np.testing.assert_allclose(ex.scene.sky, [0.1, 0.2, 0.3], rtol=1e-6)
    assert any("without pixels" in w.text for w in ex.warnings)
