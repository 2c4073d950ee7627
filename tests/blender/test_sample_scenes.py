"""Checks on the committed sample scenes (sample_blends/*.blend) with bpy."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

SAMPLES = Path(__file__).resolve().parents[2] / "sample_blends"
NAMES = ("cornell_box", "window_room", "lights_showcase", "instances_modifiers", "hdri_courtyard")
CUTS = 16


def load(name):
    path = SAMPLES / f"{name}.blend"
    assert path.is_file(), f"missing {path}; build it with sample_blends/build_samples.py"
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.context.scene


def world_verts(obj):
    me = obj.data
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    m = np.array(obj.matrix_world)
    return co @ m[:3, :3].T + m[:3, 3]


def world_polys(obj):
    """(centres, unit normals) of the polygons, world space."""
    me = obj.data
    n = len(me.polygons)
    c = np.empty(n * 3)
    nr = np.empty(n * 3)
    me.polygons.foreach_get("center", c)
    me.polygons.foreach_get("normal", nr)
    m = np.array(obj.matrix_world)
    c = c.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
    nr = nr.reshape(-1, 3) @ np.linalg.inv(m[:3, :3])
    nr /= np.linalg.norm(nr, axis=1, keepdims=True)
    return c, nr


def node_of(mat, kind):
    return next(n for n in mat.node_tree.nodes if n.type == kind)


def mesh_objects(scene):
    return [o for o in scene.objects if o.type == "MESH"]


def load_builder():
    spec = importlib.util.spec_from_file_location("build_samples", SAMPLES / "build_samples.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# --------------------------------------------------------------------------- all files


@pytest.mark.parametrize("name", NAMES)
def test_file_is_small_saved_by_the_oldest_blender_and_cycles(name):
    path = SAMPLES / f"{name}.blend"
    assert path.stat().st_size < 1_000_000
    scene = load(name)
    # saved by the oldest supported Blender, so that every supported one opens them
    assert tuple(bpy.data.version[:2]) == (4, 2), "commit files saved by bpy 4.2 LTS"
    assert scene.render.engine == "CYCLES"
    assert scene.camera is not None and scene.camera.type == "CAMERA"
    assert scene.render.resolution_x == scene.render.resolution_y
    assert scene.world is not None
    assert scene["radiosity_sample"] == name


# --------------------------------------------------------------------------- cornell box

WALLS = ("floor", "ceiling", "back_wall", "left_wall", "right_wall")
CORNELL_OBJECTS = set(WALLS) | {"short_block", "tall_block", "light"}


@pytest.fixture()
def cornell():
    return load("cornell_box")


def test_cornell_objects_and_dimensions(cornell):
    objs = {o.name: o for o in mesh_objects(cornell)}
    assert set(objs) == CORNELL_OBJECTS
    pts = np.concatenate([world_verts(o) for o in objs.values()])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert np.allclose(lo, [0.0, -0.5592, 0.0], atol=1e-6)
    assert np.allclose(hi, [0.556, 0.0, 0.5488], atol=1e-6)
    assert hi[0] - lo[0] == pytest.approx(0.556, abs=1e-6)  # width
    assert hi[2] - lo[2] == pytest.approx(0.5488, abs=1e-6)  # height (z up)


def test_cornell_normals(cornell):
    centre = np.array([0.278, -0.2796, 0.2744])
    for name in WALLS:
        c, n = world_polys(cornell.objects[name])
        assert np.all(np.einsum("ij,ij->i", n, centre - c) > 0), name
    for name in ("short_block", "tall_block"):
        obj = cornell.objects[name]
        v = world_verts(obj)
        mid = 0.5 * (v.min(axis=0) + v.max(axis=0))
        c, n = world_polys(obj)
        assert np.all(np.einsum("ij,ij->i", n, c - mid) > 0), name  # convex: outward


def test_cornell_light_below_ceiling_facing_down(cornell):
    ceiling_z = world_verts(cornell.objects["ceiling"])[:, 2].max()
    v = world_verts(cornell.objects["light"])
    assert np.all(v[:, 2] < ceiling_z - 1e-4) and np.all(v[:, 2] > ceiling_z - 2e-3)
    assert np.allclose(v.min(axis=0)[[0, 1]], [0.213, -0.332], atol=1e-6)
    assert np.allclose(v.max(axis=0)[[0, 1]], [0.343, -0.227], atol=1e-6)
    _, n = world_polys(cornell.objects["light"])
    assert np.allclose(n, [0.0, 0.0, -1.0], atol=1e-6)


def test_cornell_vertex_counts(cornell):
    assert cornell["cuts"] == CUTS
    single = (CUTS + 1) ** 2  # one quad cut into CUTS x CUTS
    # A block: 4 sides as a closed band (shared edges merged) + the top's inner vertices.
    block = 4 * CUTS * (CUTS + 1) + (CUTS - 1) ** 2
    counts = {o.name: len(o.data.vertices) for o in mesh_objects(cornell)}
    for name in (*WALLS, "light"):
        assert counts[name] == single, name
    assert counts["short_block"] == counts["tall_block"] == block
    assert sum(counts.values()) == 6 * single + 2 * block == 4360
    for o in mesh_objects(cornell):
        assert all(len(p.vertices) == 4 for p in o.data.polygons)


def test_cornell_materials(cornell):
    want = {"white": (0.725, 0.71, 0.68), "red": (0.63, 0.065, 0.05), "green": (0.14, 0.45, 0.091)}
    for name, rgb in want.items():
        bsdf = node_of(bpy.data.materials[name], "BSDF_PRINCIPLED")
        assert tuple(bsdf.inputs["Base Color"].default_value)[:3] == pytest.approx(rgb, abs=1e-6)
        assert bsdf.inputs["Roughness"].default_value == pytest.approx(1.0)
        assert bsdf.inputs["Metallic"].default_value == pytest.approx(0.0)
        assert bsdf.inputs["Specular IOR Level"].default_value == pytest.approx(0.0)
    slot = {o.name: o.material_slots[0].material.name for o in mesh_objects(cornell)}
    assert slot["left_wall"] == "red" and slot["right_wall"] == "green"
    assert slot["light"] == "light"
    assert all(slot[n] == "white" for n in CORNELL_OBJECTS - {"left_wall", "right_wall", "light"})
    em = node_of(bpy.data.materials["light"], "EMISSION")
    radiance = np.array(em.inputs["Color"].default_value[:3]) * em.inputs["Strength"].default_value
    assert np.allclose(radiance, [17.0, 12.0, 4.0], atol=1e-4)
    bg = node_of(cornell.world, "BACKGROUND")
    assert np.allclose(
        np.array(bg.inputs["Color"].default_value[:3]) * bg.inputs["Strength"].default_value, 0
    )


def test_cornell_camera_red_left_green_right(cornell):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    cam = cornell.camera
    assert np.allclose(cam.matrix_world.translation, [0.278, 0.8, 0.273], atol=1e-6)
    assert cam.data.lens == pytest.approx(35.0)
    assert cam.data.sensor_width == pytest.approx(25.0)
    view = np.array(cam.matrix_world.to_3x3() @ Vector((0, 0, -1)))
    up = np.array(cam.matrix_world.to_3x3() @ Vector((0, 1, 0)))
    assert np.allclose(view, [0, -1, 0], atol=1e-6) and np.allclose(up, [0, 0, 1], atol=1e-6)

    def screen_x(name):
        c = Vector(world_verts(cornell.objects[name]).mean(axis=0))
        return world_to_camera_view(cornell, cam, c).x

    assert screen_x("left_wall") < 0.2 and screen_x("right_wall") > 0.8
    assert screen_x("tall_block") < 0.5 < screen_x("short_block")


def test_cornell_rebuild_matches_committed_file():
    load("cornell_box")
    committed = {o.name: world_verts(o) for o in mesh_objects(bpy.context.scene)}
    builder = load_builder()
    builder.build("cornell_box", cuts=CUTS)
    rebuilt = {o.name: world_verts(o) for o in mesh_objects(bpy.context.scene)}
    assert set(rebuilt) == set(committed)
    for name, v in committed.items():
        assert rebuilt[name].shape == v.shape, name
        assert np.allclose(rebuilt[name], v, atol=1e-7, rtol=0), name


# --------------------------------------------------------------------------- window room


def test_window_room_sun_sky_and_hole():
    scene = load("window_room")
    suns = [o for o in scene.objects if o.type == "LIGHT" and o.data.type == "SUN"]
    assert len(suns) == 1
    sun = suns[0].data
    assert 3.0 <= sun.energy <= 5.0 and sun.angle < math.radians(2)
    bg = node_of(scene.world, "BACKGROUND")
    assert tuple(bg.inputs["Color"].default_value)[:3] == pytest.approx((0.4, 0.5, 0.7))

    wall = scene.objects["wall_window"]
    v = world_verts(wall)
    ext = v.max(axis=0) - v.min(axis=0)
    assert ext[0] == pytest.approx(0.0, abs=1e-9)  # planar wall at x = 0
    rect = ext[1] * ext[2]
    area = sum(p.area for p in wall.data.polygons)
    y0, y1, z0, z1 = wall["window_opening_m"]
    assert area < rect - 1.0
    assert area == pytest.approx(rect - (y1 - y0) * (z1 - z0), rel=1e-6)

    # All room surfaces face the inside of the room; the sun shines into it through +x.
    allv = np.concatenate(
        [
            world_verts(scene.objects[n])
            for n in ("floor", "ceiling", "wall_window", "wall_east", "wall_north", "wall_south")
        ]
    )
    centre = 0.5 * (allv.min(axis=0) + allv.max(axis=0))
    for name in ("floor", "ceiling", "wall_window", "wall_east", "wall_north", "wall_south"):
        c, n = world_polys(scene.objects[name])
        assert np.all(np.einsum("ij,ij->i", n, centre - c) > 0), name
    travel = np.array(suns[0].matrix_world.to_3x3()) @ np.array([0, 0, -1.0])
    assert travel[0] > 0.3 and travel[2] < 0
    cam = scene.camera.matrix_world.translation
    assert np.all(np.array(cam) > allv.min(axis=0)) and np.all(np.array(cam) < allv.max(axis=0))


# --------------------------------------------------------------------------- lights showcase


def test_lights_showcase_lights():
    scene = load("lights_showcase")
    kinds = {o.data.type: o.data for o in scene.objects if o.type == "LIGHT"}
    assert {"POINT", "SPOT", "AREA"} <= set(kinds)
    spot = kinds["SPOT"]
    assert spot.spot_size == pytest.approx(math.radians(45.0))
    assert spot.spot_blend == pytest.approx(0.3)
    assert kinds["AREA"].shape in {"RECTANGLE", "DISK", "SQUARE", "ELLIPSE"}
    for mat in bpy.data.materials:
        assert not any(n.type == "EMISSION" for n in mat.node_tree.nodes), mat.name
        bsdf = node_of(mat, "BSDF_PRINCIPLED")
        assert bsdf.inputs["Emission Strength"].default_value == 0.0 or tuple(
            bsdf.inputs["Emission Color"].default_value
        )[:3] == (0, 0, 0)
    bg = node_of(scene.world, "BACKGROUND")
    assert bg.inputs["Strength"].default_value == 0 or tuple(bg.inputs["Color"].default_value)[
        :3
    ] == (0, 0, 0)


# --------------------------------------------------------------------------- instances


def test_instances_and_modifiers():
    scene = load("instances_modifiers")
    meshes = mesh_objects(scene)
    deps = bpy.context.evaluated_depsgraph_get()
    total = instanced = 0
    for inst in deps.object_instances:  # items are only valid during the iteration
        total += 1
        instanced += inst.is_instance
    assert total > len(meshes)
    assert instanced >= 2 * 2 + 9  # prop_set (2 objects) twice + 9 geometry-nodes spheres

    mods = {m.type for o in meshes for m in o.modifiers}
    assert {"SUBSURF", "ARRAY", "BEVEL", "NODES"} <= mods
    shared = [me for me in bpy.data.meshes if sum(o.data == me for o in meshes) >= 2]
    assert shared, "no linked duplicates"
    empties = [
        o for o in scene.objects if o.instance_type == "COLLECTION" and o.instance_collection
    ]
    assert len(empties) >= 1
    assert any(o.matrix_world.determinant() < 0 for o in meshes)
    assert any(
        len({p.material_index for p in o.data.polygons}) == 2 and len(o.material_slots) == 2
        for o in meshes
    )
    assert any(len(o.material_slots) == 0 for o in meshes)
    assert any(o.type == "LIGHT" and o.data.type == "POINT" for o in scene.objects)
    emissive = [
        o
        for o in meshes
        if o.material_slots
        and o.material_slots[0].material
        and any(n.type == "EMISSION" for n in o.material_slots[0].material.node_tree.nodes)
    ]
    assert emissive


# --------------------------------------------------------------------------- HDRI courtyard


def test_hdri_courtyard_sky_is_a_packed_environment_with_its_sun():
    from radiosity_addon.blender import extract, scope
    from radiosity_addon.core.environment import split_suns

    scene = load("hdri_courtyard")
    assert not [o for o in scene.objects if o.type == "LIGHT"]  # the sky is the only light
    tex = node_of(scene.world, "TEX_ENVIRONMENT")
    assert tex.image.packed_file is not None and tex.image.is_float
    assert tuple(tex.image.size) == load_builder().SKY_SIZE
    ctx = bpy.context
    ex = extract.extract_scene(
        ctx.evaluated_depsgraph_get(), scope.collect_objects(ctx, ctx.view_layer, "VISIBLE")
    )
    assert ex.warnings == [] and ex.scene.environment is not None
    _, suns = split_suns(ex.scene.environment)
    assert len(suns) == 1
    spec = load_builder().SKY_SUN
    el, az = math.radians(spec["elevation"]), math.radians(spec["azimuth"])
    want = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    assert math.degrees(math.acos(min(1.0, suns[0].direction @ want))) < 0.5
    # the sun spot's pixels hold its irradiance (half floats: 0.1 %), in its colour
    np.testing.assert_allclose(
        suns[0].irradiance, spec["irradiance"] * np.array([1, 0.95, 0.85]), rtol=0.01
    )
