"""Bad and awkward input, end to end: degenerate geometry, extreme scales, flipped and
mirrored normals, odd materials, missing or excessive light, attribute clashes, hidden and
library data, cancel and failures at any moment, and the command line with broken files.

Every case must either bake or fail with one clear message (operator report / CLI stderr +
exit code, never a traceback), and a failed or cancelled bake must leave meshes, attributes,
visibility and input files exactly as they were."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
bmesh = pytest.importorskip("bmesh")

from blender_helpers import emission_material  # noqa: E402
from test_operators import (  # noqa: E402  (shared scene helpers)
    ATTR,
    FAST,
    assert_same_state,
    attr_data,
    floor_colors,
    make_scene,
    mesh_state,
)

import radiosity_addon  # noqa: E402
from radiosity_addon.blender.node_trees import enable_nodes  # noqa: E402
from radiosity_addon.core.errors import BakeInputError  # noqa: E402
from radiosity_addon.core.job import BakeJob  # noqa: E402
from radiosity_addon.core.settings import BakeSettings  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
CLI_FAST = ["--hemicube-resolution", "16", "--light-samples", "8", "--gather-rays", "16",
            "--max-element-size", "0.5", "--refinement-passes", "0"]


@pytest.fixture(scope="module", autouse=True)
def addon():
    radiosity_addon.register()
    yield radiosity_addon
    radiosity_addon.unregister()


# --- helpers ----------------------------------------------------------------------------


def mesh_object(name, verts, faces, location=(0, 0, 0), edges=()):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, list(edges), faces)
    me.update()
    obj = bpy.data.objects.new(name, me)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def colors(obj, name=ATTR):
    return floor_colors(obj, name)[:, :3]


def corner_positions(obj):
    """World position of every corner of ``obj`` (same order as a corner attribute)."""
    me = obj.data
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    lv = np.empty(len(me.loops), np.int64)
    me.loops.foreach_get("vertex_index", lv)
    m = np.array(obj.matrix_world)
    return co.reshape(-1, 3)[lv] @ m[:3, :3].T + m[:3, 3]


def vertex_co(mesh):
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    return co


# Up to Blender 4.5 reading a registered PointerProperty (obj.radiosity) stores its group
# among the custom properties; that is the add-on's own settings, not the user's data.
REGISTERED = ("radiosity",)


def scene_state():
    """Everything a failed or cancelled bake must leave as it was."""
    vl = bpy.context.view_layer
    vl.update()  # matrices of objects moved since the last evaluation
    objects = {}
    for o in bpy.data.objects:
        try:
            hidden = o.hide_get(view_layer=vl)
        except RuntimeError:  # not in this view layer
            hidden = None
        objects[o.name] = {
            "type": o.type, "data": o.data.name if o.data else None, "mode": o.mode,
            "hide_viewport": o.hide_viewport, "hide_render": o.hide_render, "hide": hidden,
            "props": {k: (list(v) if hasattr(v, "__len__") and not isinstance(v, str) else v)
                      for k, v in o.items() if k not in REGISTERED},
            "matrix": repr([list(r) for r in o.matrix_world]),  # NaN == NaN as text
            "materials": [s.material.name if s.material else None for s in o.material_slots],
        }
    meshes = {m.name: (mesh_state(m), vertex_co(m), len(m.loops), len(m.polygons))
              for m in bpy.data.meshes if not m.is_editmode}
    return {
        "objects": objects,
        "meshes": meshes,
        "collections": sorted(c.name for c in bpy.data.collections),
        "materials": sorted(m.name for m in bpy.data.materials),
        "active": vl.objects.active.name if vl.objects.active else None,
        "mode": bpy.context.mode,
    }


def assert_scene_same(before, after):
    assert after["objects"] == before["objects"]
    assert after["meshes"].keys() == before["meshes"].keys()
    for name, (state, co, loops, polys) in before["meshes"].items():
        a_state, a_co, a_loops, a_polys = after["meshes"][name]
        assert (a_loops, a_polys) == (loops, polys), name
        np.testing.assert_array_equal(a_co, co, err_msg=name)
        assert_same_state(state, a_state)
    for key in ("collections", "materials", "active", "mode"):
        assert after[key] == before[key], key


def bake_fails(match=None):
    """Run the operator expecting an ERROR report (it raises in background); returns the
    message."""
    with pytest.raises(RuntimeError) as info:
        bpy.ops.radiosity.bake()
    msg = str(info.value)
    assert "Traceback" not in msg and "File \"" not in msg, msg
    if match is not None:
        assert match.lower() in msg.lower(), msg
    return msg


def bake_ok(capfd=None):
    """Run the operator expecting success; returns the printed reports (with capfd)."""
    if capfd is not None:
        capfd.readouterr()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    if capfd is not None:
        out = capfd.readouterr()
        return out.out + out.err
    return ""


def reverse_faces(mesh):
    bm = bmesh.new()
    bm.from_mesh(mesh)
    bmesh.ops.reverse_faces(bm, faces=bm.faces)
    bm.to_mesh(mesh)
    bm.free()
    mesh.update()


def paint(mesh, name, data_type="BYTE_COLOR", domain="POINT", seed=0):
    attr = mesh.color_attributes.new(name, data_type, domain)
    attr.data.foreach_set("color", np.random.default_rng(seed).random(len(attr.data) * 4))
    return attr


# --- degenerate geometry ----------------------------------------------------------------


def test_degenerate_geometry_bakes_and_keeps_the_meshes(capfd):
    scene, floor, lamp = make_scene(include_world=False)
    ring = [(0.3 * math.cos(a), 0.3 * math.sin(a), 0.8)
            for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)]
    objs = {
        "Zero": mesh_object("Zero", [(0, 0, 0.2), (1, 0, 0.2), (2, 0, 0.2)], [(0, 1, 2)]),
        "Sliver": mesh_object("Sliver", [(0, 0, 0.3), (1, 0, 0.3), (0.5, 1e-7, 0.3)],
                              [(0, 1, 2)]),
        "Dup": mesh_object("Dup", [(0, 0, .4), (1, 0, .4), (1, 1, .4), (0, 1, .4)],
                           [(0, 1, 2, 3), (0, 1, 2, 3)]),
        "NonManifold": mesh_object(  # three faces on one edge
            "NonManifold", [(0, 0, .6), (1, 0, .6), (0, 1, .6), (0, -1, .6), (0, 0, 1.2)],
            [(0, 1, 2), (0, 1, 3), (0, 1, 4)]),
        "Loose": mesh_object("Loose", [(0, 0, .7), (1, 0, .7), (1, 1, .7), (5, 5, 5)],
                             [(0, 1, 2)]),
        "Ngon": mesh_object("Ngon", ring, [tuple(range(12))]),
        # a good quad plus a zero-area face sharing a vertex with it
        "Mixed": mesh_object("Mixed", [(-1, -1, .5), (-.5, -1, .5), (-.5, -.5, .5),
                                       (-1, -.5, .5), (0, -1, .5)], [(0, 1, 2, 3), (0, 1, 4)]),
        "Points": mesh_object("Points", [(0, 0, 1), (1, 0, 1)], []),
        "Wire": mesh_object("Wire", [(0, 0, 1), (1, 0, 1), (1, 1, 1)], [],
                            edges=[(0, 1), (1, 2)]),
    }
    before = {n: (vertex_co(o.data), len(o.data.loops)) for n, o in objs.items()}
    out = bake_ok(capfd)
    for name in ("Zero", "Points", "Wire"):  # nothing to write: skipped, and said so
        assert name in out, out
        assert ATTR not in objs[name].data.attributes
    for name in ("Sliver", "Dup", "NonManifold", "Loose", "Ngon", "Mixed"):
        me = objs[name].data
        assert ATTR in me.color_attributes, name
        c = colors(objs[name])
        assert len(c) == len(me.loops) and np.isfinite(c).all() and c.min() >= 0, name
    for name, (co, loops) in before.items():
        np.testing.assert_array_equal(vertex_co(objs[name].data), co, err_msg=name)
        assert len(objs[name].data.loops) == loops
    # duplicate faces are one surface: both get the same light; the n-gon is lit
    dup = colors(objs["Dup"])
    np.testing.assert_allclose(dup[:4], dup[4:], rtol=1e-6)
    assert colors(objs["Ngon"]).min() > 0
    # the zero-area face of Mixed takes the values of the real corners at its vertices
    mixed = colors(objs["Mixed"])
    np.testing.assert_allclose(mixed[4:6], mixed[0:2], rtol=1e-6)


def test_only_meshes_without_faces_is_nothing_to_bake():
    scene, floor, lamp = make_scene()
    for obj in (floor, lamp):
        bpy.data.objects.remove(obj)
    mesh_object("Points", [(0, 0, 1), (1, 0, 1)], [])
    mesh_object("Wire", [(0, 0, 0), (1, 0, 0)], [], edges=[(0, 1)])
    light = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    scene.collection.objects.link(light)
    before = scene_state()
    bake_fails("no faces")
    assert_scene_same(before, scene_state())


@pytest.mark.parametrize("kind", ["nan", "inf", "-inf", "transform"])
def test_non_finite_coordinates_are_refused_with_the_object_name(kind):
    scene, floor, lamp = make_scene()
    paint(floor.data, ATTR, "FLOAT_COLOR", "CORNER")
    bad = float(kind) if kind != "transform" else 0.0
    obj = mesh_object("Broken Thing", [(0, 0, 0.5), (1, 0, 0.5), (bad, 1, 0.5)], [(0, 1, 2)])
    if kind == "transform":
        obj.location = (float("nan"), 0, 0)
    before = scene_state()
    msg = bake_fails("Broken Thing")
    assert "nan" in msg.lower() or "non-finite" in msg.lower()
    assert_scene_same(before, scene_state())


def test_core_refuses_non_finite_and_degenerate_input():
    from scenes import closed_box

    sc = closed_box(cuts=1)
    sc.vertices = sc.vertices.copy()
    sc.vertices[3, 1] = np.nan
    with pytest.raises(BakeInputError, match="non-finite"):
        BakeJob(sc)
    sc = closed_box(cuts=1)
    sc.vertices = np.zeros_like(sc.vertices)  # everything at one point
    with pytest.raises(BakeInputError):
        BakeJob(sc)
    sc = closed_box(cuts=1)
    sc.vertices = sc.vertices * np.array([1.0, 1.0, 0.0])  # flat: the x and y faces collapse
    sc.triangles, sc.tri_material = sc.triangles[4:], sc.tri_material[4:]  # keep those
    sc.sky = np.ones(3)
    with pytest.raises(BakeInputError, match="zero area"):
        BakeJob(sc)


def test_core_degenerate_triangles_take_their_vertices_values():
    from scenes import closed_box

    sc = closed_box(cuts=2, rho=0.5, emission=1.0)
    v0, v1 = sc.triangles[0, 0], sc.triangles[0, 1]
    extra = np.array([[v0, v1, v1], [v0, v0, v0]])  # a sliver and a point
    sc.triangles = np.concatenate([sc.triangles, extra])
    sc.tri_material = np.concatenate([sc.tri_material, [0, 0]])
    settings = BakeSettings(max_element_size=0.5, gather_rays=32, light_samples=16,
                            refinement_passes=0)
    job = BakeJob(sc, settings)
    while not job.step(1.0):
        pass
    res = job.result()
    assert np.isfinite(res.corner_radiance).all()
    np.testing.assert_allclose(res.corner_radiance[-2:], 2.0, rtol=0.05)  # E / (1 - ρ)


# --- scale ------------------------------------------------------------------------------


def _scaled_bake(s, light):
    """The make_scene picture (plus a shadow-casting cube) scaled by ``s``: a scene
    4·s across."""
    scene, floor, lamp = make_scene(max_element_size=0.25 * s)
    for obj in (floor, lamp):
        obj.location = obj.location * s
        obj.scale = (s, s, s)
    if light == "point":
        bpy.data.objects.remove(lamp)
        data = bpy.data.lights.new("Point", "POINT")
        data.energy = 100.0 * s * s  # same irradiance at s × the distance
        data.shadow_soft_size = 0.1 * s
        point = bpy.data.objects.new("Point", data)
        point.location = (0.3 * s, 0.2 * s, 1.5 * s)
        scene.collection.objects.link(point)
    bpy.ops.mesh.primitive_cube_add(size=0.5 * s, location=(0.5 * s, 0, 0.5 * s))
    bake_ok()
    return colors(floor).copy()


@pytest.mark.parametrize("light", ["emissive mesh", "point"])
def test_millimetre_and_ten_kilometre_scenes_bake_the_same_picture(light):
    ref = _scaled_bake(1.0, light)
    assert ref.max() > 2 * ref.min() > 0  # a real picture: light fall-off and a shadow
    for s in (2.5e-4, 2500.0):  # 1 mm and 10 km across
        got = _scaled_bake(s, light)
        np.testing.assert_allclose(got, ref, rtol=1e-3, atol=1e-3 * ref.max(),
                                   err_msg=f"scale {s}")


# --- normals, mirroring, thin walls, coincident faces ----------------------------------

QUALITY = dict(light_samples=48, gather_rays=48, hemicube_resolution=24)


def _cube_over_floor(kind):
    scene, floor, lamp = make_scene(include_world=False, **QUALITY)
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0.5, 0, 0.5))
    cube = bpy.context.object
    cube.name = "Cube"
    if kind == "mirrored":
        floor.scale = (-1, 1, 1)
        cube.scale = (1, -1, 1)
    elif kind == "flipped floor":
        reverse_faces(floor.data)
    elif kind == "inside-out cube":
        reverse_faces(cube.data)
    return floor, cube


def _region_means(obj):
    """Mean light per coarse region of the floor: rings around the lamp and the shadow."""
    p = corner_positions(obj)
    c = colors(obj).mean(axis=1)
    r = np.linalg.norm(p[:, :2], axis=1)
    shadow = (np.abs(p[:, 0] - 0.7) < 0.3) & (np.abs(p[:, 1]) < 0.3)
    return np.array([c[(r < 0.8) & ~shadow].mean(), c[(r > 1.2) & ~shadow].mean(),
                     c[shadow].mean()])


def test_negative_scale_bakes_like_positive_scale():
    # the shadow under the cube is lit by bounces only: enough gather rays that its mean
    # is not decided by sampling noise (at 48 rays two seeds differ by 2×)
    floor, cube = _cube_over_floor("plain")
    bpy.context.scene.radiosity.gather_rays = 384
    bake_ok()
    ref_floor, ref_cube = _region_means(floor), colors(cube)
    floor, cube = _cube_over_floor("mirrored")
    bpy.context.scene.radiosity.gather_rays = 384
    bake_ok()
    got = _region_means(floor)
    assert np.all(np.abs(got - ref_floor) <= np.array([0.1, 0.1, 0.25]) * ref_floor), (
        got, ref_floor)
    # the cube's faces still face outwards: its lit top is as bright as before
    top = corner_positions(cube)[:, 2] > 0.7
    assert colors(cube)[top].mean() == pytest.approx(ref_cube[top].mean(), rel=0.1)
    assert colors(cube)[top].mean() > 0.1


def test_flipped_open_plane_is_two_sided(capfd):
    floor, cube = _cube_over_floor("plain")
    bake_ok()
    bottom = corner_positions(cube)[:, 2] < 0.3
    ref = colors(cube)[bottom].mean()
    floor, cube = _cube_over_floor("flipped floor")
    bake_ok()
    # its back still reflects light: the cube's bottom sees the same floor bounce
    assert colors(cube)[bottom].mean() == pytest.approx(ref, rel=0.15)
    # the attribute holds the side the normals face (down into the black void)
    assert colors(floor).max() < 1e-3 * ref + 1e-6


def test_inside_out_closed_mesh_is_warned_about(capfd):
    floor, cube = _cube_over_floor("inside-out cube")
    out = bake_ok(capfd)
    assert "Cube" in out and "inward" in out, out
    means = _region_means(floor)
    assert means[2] < 0.8 * means[0]  # still casts its shadow


@pytest.mark.parametrize("facing", ["dark side", "lit side"])
def test_two_sided_thin_wall_does_not_leak(facing):
    scene, floor, lamp = make_scene(include_world=False)
    lamp.location = (-1, 0, 1.0)
    lamp.scale = (0.8, 0.8, 1)
    sign = 1 if facing == "dark side" else -1
    bpy.ops.mesh.primitive_plane_add(size=1, location=(0, 0, 1.5),
                                     rotation=(0, sign * math.pi / 2, 0))
    wall = bpy.context.object
    wall.scale = (3, 4.2, 1)  # 3 m high, across the whole floor, a single face
    bake_ok()
    c = colors(floor).mean(axis=1)
    x = corner_positions(floor)[:, 0]
    lit, dark = c[x < -0.3].mean(), c[x > 0.3].mean()
    assert lit > 0.1 and dark < 0.01 * lit
    w = colors(wall).mean()
    if facing == "dark side":
        assert w < 0.01 * lit  # the attribute stores the front side
    else:
        assert w > 0.01 * lit


@pytest.mark.parametrize("flipped", [False, True])
def test_coincident_faces_do_not_shadow_each_other(flipped):
    settings = dict(include_world=False, light_samples=32, gather_rays=32)
    scene, floor, lamp = make_scene(**settings)
    bake_ok()
    p = corner_positions(floor)
    under = (np.abs(p[:, 0] - 0.5) < 0.45) & (np.abs(p[:, 1] - 0.5) < 0.45)
    ref = colors(floor)[under].mean()
    scene, floor, lamp = make_scene(**settings)
    bpy.ops.mesh.primitive_plane_add(size=1, location=(0.5, 0.5, 0),
                                     rotation=(math.pi if flipped else 0, 0, 0))
    decal = bpy.context.object  # exactly on the floor (z-fighting)
    bake_ok()
    assert colors(floor)[under].mean() == pytest.approx(ref, rel=0.2)
    d = colors(decal)
    assert np.isfinite(d).all()
    if flipped:  # its front is pressed onto the floor
        assert d.mean() < 0.05 * ref
    else:
        assert d.mean() == pytest.approx(ref, rel=0.2)


# --- materials --------------------------------------------------------------------------


def _principled(name, color=None):
    mat = bpy.data.materials.new(name)
    bsdf = next(n for n in enable_nodes(mat).nodes if n.type == "BSDF_PRINCIPLED")
    if color is not None:
        bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    return mat, bsdf


def test_material_edge_cases(capfd):
    scene, floor, lamp = make_scene(include_world=False, light_samples=32, gather_rays=32)

    def plane(name, loc, *mats):
        bpy.ops.mesh.primitive_plane_add(size=0.5, location=loc)
        obj = bpy.context.object
        obj.name = name
        for m in mats:
            obj.data.materials.append(m)
        return obj

    nomat = plane("NoMat", (-1.5, -1.5, 0.01))
    empty = plane("EmptySlots", (-1.5, 1.5, 0.01), None, None)
    group_mat = bpy.data.materials.new("GroupMat")
    nt = enable_nodes(group_mat)
    ng = bpy.data.node_groups.new("Group Of Nodes", "ShaderNodeTree")
    ng.interface.new_socket("Shader", in_out="OUTPUT", socket_type="NodeSocketShader")
    diffuse = ng.nodes.new("ShaderNodeBsdfDiffuse")
    ng.links.new(diffuse.outputs[0], ng.nodes.new("NodeGroupOutput").inputs[0])
    node = nt.nodes.new("ShaderNodeGroup")
    node.node_tree = ng
    out = next(n for n in nt.nodes if n.type == "OUTPUT_MATERIAL")
    nt.links.new(node.outputs[0], out.inputs["Surface"])
    group_mat.diffuse_color = (0.2, 0.3, 0.4, 1)
    group = plane("Grouped", (1.5, 1.5, 0.01), group_mat)
    noise_mat, bsdf = _principled("NoiseMat")
    noise = noise_mat.node_tree.nodes.new("ShaderNodeTexNoise")
    noise_mat.node_tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])
    linked = plane("Linked", (1.5, -1.5, 0.01), noise_mat)
    bright = plane("Bright", (0, 1.5, 0.01), _principled("TooBright", (1.5, 1.0, 2.0))[0])
    neg = plane("Negative", (0, -1.5, 0.01), emission_material("NegativeLight", -50.0))
    nan = plane("NaNLight", (-1.5, 0, 0.01), emission_material("NaNLight", float("nan")))

    report = bake_ok(capfd)
    for needle in ("GroupMat", "NoiseMat", "TooBright", "clamped", "NegativeLight",
                   "negative emission"):
        assert needle in report, report
    for obj in (nomat, empty, group, linked, bright, neg, nan):
        c = colors(obj)
        assert np.isfinite(c).all() and c.min() >= 0, obj.name
    # no material and empty slots are Cycles' default grey (0.8): alike at mirrored spots
    assert colors(empty).mean() == pytest.approx(colors(nomat).mean(), rel=0.15)
    # a node group is evaluated by Cycles: the grey of the Diffuse BSDF in it, not the
    # viewport colour (under white light: its ratios)
    g = colors(group).mean(axis=0)
    np.testing.assert_allclose(g / g[2], [1.0, 1.0, 1.0], rtol=0.05)
    # reflectance is clamped below 1 (white), negative emission is none
    b = colors(bright).mean(axis=0)
    np.testing.assert_allclose(b / b[2], 1.0, rtol=0.02)
    assert colors(neg).max() < 1e-6 and colors(nan).max() < 1.0


def test_enormous_emission_bakes_finite_or_fails_clearly():
    scene, floor, lamp = make_scene()
    em = next(n for n in lamp.data.materials[0].node_tree.nodes if n.type == "EMISSION")
    em.inputs["Strength"].default_value = 1e37
    bake_ok()
    c = colors(floor)
    assert np.isfinite(c).all() and c.max() > 1e34
    # +40 stops on top overflows a float: refused, the first bake stays
    before = scene_state()
    scene.radiosity.exposure = 40.0
    bake_fails("exposure")
    assert_scene_same(before, scene_state())
    scene.radiosity.output_mode = "COPIES"
    bake_fails("exposure")
    assert_scene_same(before, scene_state())


# --- light: none, everywhere, one object -------------------------------------------------


def test_nothing_emits_is_a_clear_message():
    scene, floor, lamp = make_scene(include_world=False)
    em = next(n for n in lamp.data.materials[0].node_tree.nodes if n.type == "EMISSION")
    em.inputs["Strength"].default_value = 0.0
    off = bpy.data.objects.new("Off", bpy.data.lights.new("Off", "POINT"))
    off.data.energy = 0.0
    scene.collection.objects.link(off)
    hidden = bpy.data.objects.new("Hidden", bpy.data.lights.new("Hidden", "POINT"))
    hidden.hide_render = True
    scene.collection.objects.link(hidden)
    before = scene_state()
    bake_fails("Nothing emits light")
    assert_scene_same(before, scene_state())


@pytest.mark.parametrize("how", ["radiosity switch", "ray visibility"])
def test_nothing_casts_shadows_is_a_clear_message(how):
    scene, floor, lamp = make_scene()
    for obj in (floor, lamp):
        if how == "radiosity switch":
            obj.radiosity.casts_shadows = False
        else:
            obj.visible_shadow = False
    before = scene_state()
    msg = bake_fails("casts shadows")
    assert "ValueError" not in msg
    assert_scene_same(before, scene_state())


def test_everything_emits():
    scene, floor, lamp = make_scene(include_world=False)
    floor.data.materials[0] = emission_material("Glow", 3.0)
    bake_ok()
    np.testing.assert_allclose(colors(floor), 3.0, rtol=1e-6)
    np.testing.assert_allclose(colors(lamp), 10.0, rtol=1e-6)


@pytest.mark.parametrize("kind", ["emissive", "point light", "triangle"])
def test_a_single_object(kind):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for key, value in FAST.items():
        setattr(bpy.context.scene.radiosity, key, value)
    if kind == "triangle":
        obj = mesh_object("Tri", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    else:
        bpy.ops.mesh.primitive_grid_add(x_subdivisions=4, y_subdivisions=4, size=2)
        obj = bpy.context.object
    if kind == "point light":
        light = bpy.data.objects.new("P", bpy.data.lights.new("P", "POINT"))
        light.data.energy = 100.0
        light.location = (0, 0, 1)
        bpy.context.scene.collection.objects.link(light)
    else:
        obj.data.materials.append(emission_material("Glow", 2.0))
    bake_ok()
    c = colors(obj)
    assert np.isfinite(c).all()
    if kind == "point light":
        r = np.linalg.norm(corner_positions(obj)[:, :2], axis=1)
        assert c[r < 0.1].mean() > 2 * c[r > 1.3].mean() > 0
    else:
        np.testing.assert_allclose(c, 2.0, rtol=1e-6)


# --- attributes -------------------------------------------------------------------------


def test_existing_output_attribute_is_replaced_only_on_success():
    scene, floor, lamp = make_scene()
    me = floor.data
    paint(me, ATTR, "BYTE_COLOR", "POINT", seed=1)  # same name, other domain and type
    paint(me, "Paint", "FLOAT_COLOR", "CORNER", seed=2)
    weight = me.attributes.new("weight", "FLOAT", "POINT")
    weight.data.foreach_set("value", np.arange(len(weight.data), dtype=float))
    me.color_attributes.active_color = me.color_attributes["Paint"]
    bad = mesh_object("NaN", [(0, 0, 1), (1, 0, 1), (float("nan"), 1, 1)], [(0, 1, 2)])
    before = scene_state()
    bake_fails("NaN")
    assert_scene_same(before, scene_state())

    bpy.data.objects.remove(bad)
    others = {n: attr_data(me, n) for n in ("Paint", "weight", "position", "UVMap")}
    bake_ok()
    a = me.attributes[ATTR]
    assert (a.domain, a.data_type) == ("CORNER", "FLOAT_COLOR")
    assert me.color_attributes.active_color_name == ATTR
    for name, data in others.items():
        np.testing.assert_array_equal(attr_data(me, name), data, err_msg=name)


@pytest.mark.parametrize("taken", ["weight", "position", "UVMap"])
def test_output_name_taken_by_a_non_color_attribute_fails_before_the_solve(taken, monkeypatch):
    scene, floor, lamp = make_scene()
    if taken == "weight":
        floor.data.attributes.new("weight", "FLOAT", "POINT")
    scene.radiosity.attribute_name = taken
    steps = []
    real = BakeJob.step
    monkeypatch.setattr(BakeJob, "step", lambda self, b=0.1: steps.append(1) or real(self, b))
    before = scene_state()
    bake_fails(taken)
    assert_scene_same(before, scene_state())
    assert not steps, "the name clash should be found before solving"


def test_many_color_attributes():
    """Blender has no limit on generic color attributes (the legacy 8-layer limit of
    vertex_colors/MCol is gone): a mesh with 64 of them bakes a 65th."""
    scene, floor, lamp = make_scene()
    me = floor.data
    for i in range(64):
        paint(me, f"Col{i:02d}", "BYTE_COLOR" if i % 2 else "FLOAT_COLOR", "CORNER", seed=i)
    data = {a.name: attr_data(me, a.name) for a in me.color_attributes}
    bake_ok()
    assert len(me.color_attributes) == 65
    for name, d in data.items():
        np.testing.assert_array_equal(attr_data(me, name), d, err_msg=name)


@pytest.mark.parametrize("name", ["N" * 63, "Lümière_" + "é" * 26, "a.b c"])
def test_long_and_unicode_attribute_names(name):
    from radiosity_addon.blender.session import BakeSession

    scene, floor, lamp = make_scene()
    scene.radiosity.attribute_name = name
    name = scene.radiosity.attribute_name  # as the property stores it
    before = scene_state()
    session = BakeSession.from_context(bpy.context)
    session.start()
    session.step(0.01)
    session.update_preview()  # the live preview needs a name that fits too
    assert session.preview_name in floor.data.attributes
    session.cancel()
    assert_scene_same(before, scene_state())
    bake_ok()
    assert name in floor.data.color_attributes
    assert set(floor.data.attributes.keys()) == set(before["meshes"][floor.data.name][0][
        "data"]) | {name}  # no temporary or preview attribute left behind


def test_attribute_name_too_long_for_blender_is_refused_up_front():
    from radiosity_addon.blender.session import BakeOptions, BakeSession

    scene, floor, lamp = make_scene()
    before = scene_state()
    session = BakeSession(scene, bpy.context.view_layer, options=BakeOptions(
        attribute_name="x" * 80))
    with pytest.raises(BakeInputError, match="(?i)too long"):
        session.start()
    assert_scene_same(before, scene_state())


def test_failure_in_edit_mode_stays_in_edit_mode_with_the_edits():
    scene, floor, lamp = make_scene()
    mesh_object("NaN", [(0, 0, 1), (1, 0, 1), (float("inf"), 1, 1)], [(0, 1, 2)])
    bpy.context.view_layer.objects.active = floor
    floor.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(floor.data)
    for v in bm.verts:
        v.co.z += 0.25
    bmesh.update_edit_mesh(floor.data)
    bake_fails("NaN")
    assert floor.mode == "EDIT" and bpy.context.mode == "EDIT_MESH"
    bpy.ops.object.mode_set(mode="OBJECT")
    assert np.allclose(vertex_co(floor.data).reshape(-1, 3)[:, 2], 0.25)
    assert ATTR not in floor.data.attributes


@pytest.mark.parametrize("kinds, blocks", [
    (("hide_render", "excluded", "collection hidden"), False),
    (("hide_set", "hide_viewport"), True),
])
def test_hidden_and_disabled_objects_are_left_out_and_untouched(kinds, blocks):
    """Objects a render leaves out neither receive nor block; objects only hidden in the
    viewport do not receive either, but still cast their shadows, as in Cycles
    (test_render_visibility.py holds that against Cycles). Neither is changed."""
    scene, floor, lamp = make_scene()
    bake_ok()
    ref = colors(floor).copy()

    scene, floor, lamp = make_scene()
    blockers = []
    for i, how in enumerate(kinds):
        bpy.ops.mesh.primitive_plane_add(size=0.8, location=(0.2 * i - 0.4, 0, 0.7))
        obj = bpy.context.object
        obj.name = f"Blocker {how}"
        blockers.append(obj)
        if how == "hide_set":
            obj.hide_set(True)
        elif how == "hide_viewport":
            obj.hide_viewport = True
        elif how == "hide_render":
            obj.hide_render = True
        else:
            coll = bpy.data.collections.new(how)
            scene.collection.children.link(coll)
            scene.collection.objects.unlink(obj)
            coll.objects.link(obj)
            layer = bpy.context.view_layer.layer_collection.children[coll.name]
            if how == "excluded":
                layer.exclude = True
            else:
                coll.hide_render = True
    before = scene_state()
    bake_ok()
    after = scene_state()
    if blocks:  # their shadows darken the floor
        assert colors(floor).sum() < 0.97 * ref.sum()
    else:  # same light as without them (same seed, same input)
        np.testing.assert_allclose(colors(floor), ref, rtol=1e-6)
    for obj in blockers:
        assert after["objects"][obj.name] == before["objects"][obj.name], obj.name
        assert ATTR not in obj.data.attributes


def _library_file(path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=4)
    bpy.context.object.name = "LibFloor"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))


@pytest.mark.parametrize("mode", ["ATTRIBUTE", "COPIES"])
def test_linked_library_mesh_is_baked_into_a_copy(tmp_path, mode, capfd):
    lib = tmp_path / "library.blend"
    _library_file(lib)
    digest = hashlib.sha256(lib.read_bytes()).hexdigest()
    scene, floor, lamp = make_scene(output_mode=mode)
    bpy.data.objects.remove(floor)
    with bpy.data.libraries.load(str(lib), link=True) as (_src, dst):
        dst.objects = ["LibFloor"]
    linked = dst.objects[0]
    scene.collection.objects.link(linked)
    assert linked.library is not None and linked.data.library is not None
    out = bake_ok(capfd)
    assert "library" in out, out
    copies = [o for o in bpy.data.objects if o.get("radiosity_source") == "LibFloor"]
    assert len(copies) == 1 and ATTR in copies[0].data.color_attributes
    c = colors(copies[0])
    assert np.isfinite(c).all() and c.max() > 0
    assert ATTR not in linked.data.attributes  # library data is read-only
    # baking again replaces the copy (and does not bake the copy itself)
    bake_ok()
    assert len([o for o in bpy.data.objects if o.get("radiosity_source") == "LibFloor"]) == 1
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "main.blend"))
    assert hashlib.sha256(lib.read_bytes()).hexdigest() == digest


# --- cancel and failures at any moment ---------------------------------------------------


def _scene_with_history():
    """A scene with an earlier bake of every kind: a painted attribute, an old bake of the
    output name, and baked copies (hiding their original)."""
    scene, floor, lamp = make_scene(max_element_size=0.1, gather_rays=64)
    paint(floor.data, "Paint", seed=3)
    bpy.ops.mesh.primitive_cube_add(size=0.4, location=(0.6, 0.6, 0.3))
    cube = bpy.context.object
    cube.name = "Cube"
    scene.radiosity.scope = "SELECTED"
    scene.radiosity.output_mode = "COPIES"
    bpy.ops.object.select_all(action="DESELECT")
    cube.select_set(True)
    bake_ok()  # Cube is hidden behind its copy now
    assert cube.hide_viewport
    scene.radiosity.scope = "VISIBLE"
    scene.radiosity.output_mode = "ATTRIBUTE"
    paint(floor.data, ATTR, "FLOAT_COLOR", "CORNER", seed=4)
    floor.data.color_attributes.active_color = floor.data.color_attributes["Paint"]
    return scene, floor


@pytest.mark.parametrize("k", [0, 1, 2, 4, 8])
@pytest.mark.parametrize("mode", ["ATTRIBUTE", "COPIES"])
def test_cancel_after_k_steps_leaves_the_scene_as_it_was(k, mode):
    from radiosity_addon.blender.session import BakeSession

    scene, floor = _scene_with_history()
    scene.radiosity.output_mode = mode
    before = scene_state()
    session = BakeSession.from_context(bpy.context)
    session.start()
    for _ in range(k):
        assert not session.step(0.002), "bake finished before it could be cancelled"
        session.update_preview()
    session.cancel()
    assert_scene_same(before, scene_state())


@pytest.mark.parametrize("k", [1, 3])
@pytest.mark.parametrize("mode", ["ATTRIBUTE", "COPIES"])
def test_exception_inside_the_solve_is_reported_and_changes_nothing(k, mode, monkeypatch):
    scene, floor = _scene_with_history()
    scene.radiosity.output_mode = mode
    real = BakeJob.step
    calls = []

    def step(self, budget=0.1):
        calls.append(1)
        if len(calls) == k:
            raise RuntimeError("solver exploded midway")
        return real(self, 0.002)

    monkeypatch.setattr(BakeJob, "step", step)
    before = scene_state()
    msg = bake_fails("solver exploded midway")
    assert "RuntimeError" in msg
    assert_scene_same(before, scene_state())


@pytest.mark.parametrize("mode, fail_at", [("ATTRIBUTE", 1), ("COPIES", 2)])
def test_failure_while_writing_the_result_changes_nothing(mode, fail_at, monkeypatch):
    """The attribute on Floor and the copy of its linked duplicate are written one after the
    other: when the copy fails, Floor's old bake must come back."""
    from radiosity_addon.blender import copies

    scene, floor = _scene_with_history()
    scene.radiosity.output_mode = mode
    twin = floor.copy()
    twin.name = "Twin"
    twin.location = (5, 0, 0)
    scene.collection.objects.link(twin)
    built = []

    def flaky(real):  # the copies' meshes (refined, or the object's own) fail in turn
        def build(*args, **kwargs):
            built.append(1)
            if len(built) == fail_at:
                raise RuntimeError("out of memory while building")
            return real(*args, **kwargs)

        return build

    monkeypatch.setattr(copies, "_build_mesh", flaky(copies._build_mesh))
    monkeypatch.setattr(copies, "_source_mesh", flaky(copies._source_mesh))
    before = scene_state()
    bake_fails("out of memory while building")
    assert_scene_same(before, scene_state())


def test_flattened_object_with_a_singular_transform_bakes(capfd):
    scene, floor = _scene_with_history()
    twin = floor.copy()  # shares Floor's mesh: needs a baked copy
    twin.name = "Twin (flat)"
    twin.location = (5, 0, 0)
    twin.scale = (1, 1, 0)  # a horizontal grid stays a grid, but the matrix is singular
    scene.collection.objects.link(twin)
    out = bake_ok(capfd)
    assert "Twin (flat)" in out and "singular" in out, out
    copy = next(o for o in bpy.data.objects if o.get("radiosity_source") == "Twin (flat)")
    c = colors(copy)
    assert np.isfinite(c).all() and c.max() > 0
    x = corner_positions(copy)[:, 0]
    assert x.min() > 2.9 and x.max() < 7.1  # where the flat twin is


def test_element_budget_is_refused_before_the_solve_with_the_figure():
    from scenes import cornell_box

    with pytest.raises(BakeInputError, match=r"about [\d,]+ elements.*budget of 5,000"):
        BakeJob(cornell_box(), BakeSettings(max_element_size=0.01, element_budget=5000))
    scene, floor, lamp = make_scene(element_budget=100, max_element_size=0.05)
    paint(floor.data, ATTR, "FLOAT_COLOR", "CORNER")
    before = scene_state()
    msg = bake_fails("budget of 100")
    assert any(ch.isdigit() for ch in msg.split("budget")[0]), msg  # the estimate itself
    assert_scene_same(before, scene_state())


# --- command line -----------------------------------------------------------------------

SCENE_SCRIPT = """
import math, sys
import bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.world = bpy.data.worlds.new("World")
bpy.ops.mesh.primitive_grid_add(x_subdivisions=4, y_subdivisions=4, size=4)
bpy.context.object.name = "Floor"
bpy.ops.mesh.primitive_plane_add(size=1, location=(0, 0, 1.5), rotation=(math.pi, 0, 0))
mat = bpy.data.materials.new("Light")
if mat.node_tree is None:  # Blender < 5 creates materials without nodes
    mat.use_nodes = True
nt = mat.node_tree
nt.nodes.clear()
em = nt.nodes.new("ShaderNodeEmission")
em.inputs["Strength"].default_value = 10.0
nt.links.new(em.outputs[0], nt.nodes.new("ShaderNodeOutputMaterial").inputs[0])
bpy.context.object.data.materials.append(mat)
scene.collection.children.link(bpy.data.collections.new("Stuff"))
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[1])
"""


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("RADIOSITY_DEBUG", None)
    return env


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "radiosity_addon", "bake", *map(str, args)],
                          capture_output=True, text=True, timeout=300, env=_env(), cwd=REPO)


def assert_clean_error(proc, *needles, code=1):
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert errors, proc.stderr
    for needle in needles:
        assert needle.lower() in proc.stderr.lower(), proc.stderr


def sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def good_blend(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "good.blend"
    proc = subprocess.run([sys.executable, "-c", SCENE_SCRIPT, str(path)], capture_output=True,
                          text=True, timeout=300, env=_env(), cwd=REPO)
    assert proc.returncode == 0 and path.is_file(), proc.stderr
    return path


def test_cli_refuses_missing_corrupt_and_foreign_files(good_blend, tmp_path):
    real = good_blend.read_bytes()
    rng = np.random.default_rng(7)
    files = {
        "missing.blend": None,
        "random.blend": rng.bytes(4096),
        "magic_then_noise.blend": b"BLENDER-v405" + rng.bytes(4096),
        "gzip_noise.blend": b"\x1f\x8b" + rng.bytes(4096),
        "truncated.blend": real[: len(real) // 3],
        "empty.blend": b"",
        "picture.png": b"\x89PNG\r\n\x1a\n" + rng.bytes(256),
    }
    out = tmp_path / "out"
    out.mkdir()
    for name, data in files.items():
        path = tmp_path / name
        if data is not None:
            path.write_bytes(data)
        proc = run_cli(path, "-o", out / "baked.blend", *CLI_FAST)
        assert_clean_error(proc, name)
        if data is not None:
            assert path.read_bytes() == data, name  # input untouched
    assert list(out.iterdir()) == []  # no output, no temp file


def test_cli_unwritable_output(good_blend, tmp_path):
    before = sha(good_blend)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        if os.access(locked, os.W_OK):  # root ignores permissions
            pytest.skip("running as root: a read-only directory is writable")
        proc = run_cli(good_blend, "-o", locked / "out.blend", *CLI_FAST)
        assert_clean_error(proc, "cannot write")
    finally:
        locked.chmod(0o755)
    assert sha(good_blend) == before


def test_cli_unwritable_output_as_root_too(good_blend, tmp_path):
    before = sha(good_blend)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for target in (blocker / "out.blend", "/proc/self/out.blend",
                   tmp_path / "no" / "such" / "dir.blend"):
        assert_clean_error(run_cli(good_blend, "-o", target, *CLI_FAST), "cannot write")
    assert sha(good_blend) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_cli_conflicting_options(good_blend, tmp_path):
    src = tmp_path / "in.blend"
    src.write_bytes(good_blend.read_bytes())
    before = sha(src)
    link = tmp_path / "alias.blend"
    link.symlink_to(src)
    # the output is the input (directly, through a symlink, through a relative path)
    for out in (src, link, Path(os.path.relpath(src, REPO))):
        assert_clean_error(run_cli(src, "-o", out, *CLI_FAST), "overwrite")
    # --collection means "bake this collection": another --scope contradicts it
    proc = run_cli(src, "-o", tmp_path / "o.blend", "--collection", "Stuff",
                   "--scope", "visible", *CLI_FAST)
    assert_clean_error(proc, "--collection", "--scope", code=2)
    # names Blender cannot store, found before any bake
    for bad, code in (("x" * 80, 2), (".hidden", 2), ("y" * 65, 1)):
        proc = run_cli(src, "-o", tmp_path / "o.blend", "--attribute-name", bad, *CLI_FAST)
        assert_clean_error(proc, "attribute", code=code)
        assert "shots" not in proc.stdout  # refused before baking
    assert sha(src) == before
    assert not (tmp_path / "o.blend").exists()


def test_cli_element_budget_message(good_blend, tmp_path):
    proc = run_cli(good_blend, "-o", tmp_path / "o.blend", "--element-budget", "50",
                   "--max-element-size", "0.05", "-q")
    assert_clean_error(proc, "budget of 50", "elements")
    assert not (tmp_path / "o.blend").exists()
