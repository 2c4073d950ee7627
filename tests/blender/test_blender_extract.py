"""Scene extraction, object scope and material response, on small scenes built with bpy."""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
bmesh = pytest.importorskip("bmesh")

from mathutils import Matrix  # noqa: E402

from radiosity_addon.blender import extract, images, materials, scope  # noqa: E402
from radiosity_addon.blender.extract import extract_scene, flush_edit_mode  # noqa: E402
from radiosity_addon.core.errors import BakeInputError  # noqa: E402
from radiosity_addon.core.scene import SceneInput  # noqa: E402


@pytest.fixture(autouse=True)
def clean():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


def _ctx():
    return bpy.context


def _extract(objects=None, **kw):
    ctx = _ctx()
    if objects is None:
        objects = scope.collect_objects(ctx, ctx.view_layer, "VISIBLE")
    return extract_scene(ctx.evaluated_depsgraph_get(), objects, **kw)


def _mesh_object(name, verts, faces, location=(0, 0, 0), collection=None):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    obj = bpy.data.objects.new(name, me)
    obj.location = location
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def _cube(name="Cube", **kw):
    bpy.ops.mesh.primitive_cube_add(**kw)
    obj = bpy.context.active_object
    obj.name = name
    return obj


def _material(name, kind="PRINCIPLED"):
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    node = nt.nodes.new({"PRINCIPLED": "ShaderNodeBsdfPrincipled",
                         "DIFFUSE": "ShaderNodeBsdfDiffuse",
                         "EMISSION": "ShaderNodeEmission"}[kind])
    nt.links.new(node.outputs[0], out.inputs["Surface"])
    return mat, node


def _tri_normals(scene):
    v = scene.vertices[scene.triangles]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True), v.mean(axis=1)


# --- geometry -----------------------------------------------------------------------


def test_subsurf_cube_gives_evaluated_triangles_and_needs_copy():
    cube = _cube()
    cube.modifiers.new("Subsurf", "SUBSURF").levels = 2
    ex = _extract()
    assert len(ex.scene.triangles) == 6 * 16 * 2
    (t,) = ex.targets
    assert t.needs_copy and "topology" in t.copy_reason
    assert any("baked copies" in w.text for w in ex.warnings)
    cube.modifiers.clear()
    ex = _extract()
    assert len(ex.scene.triangles) == 12
    assert not ex.targets[0].needs_copy


def test_deforming_modifier_stays_in_place_with_deformed_positions():
    cube = _cube()
    mod = cube.modifiers.new("Deform", "SIMPLE_DEFORM")
    mod.deform_method = "TWIST"
    mod.angle = 1.0
    ex = _extract()
    assert not ex.targets[0].needs_copy  # same corners, only moved
    rest = np.array([v.co[:] for v in cube.data.vertices])
    assert not np.allclose(np.sort(ex.scene.vertices, axis=0), np.sort(rest, axis=0))


def test_corner_map_points_at_the_right_loops():
    cube = _cube(location=(1, 2, 3), rotation=(0.3, 0.2, 0.1))
    cube.scale = (1, 2, 0.5)
    ex = _extract()
    t = ex.targets[0]
    me = cube.data
    loop_vert = np.array([lp.vertex_index for lp in me.loops])
    co = np.array([v.co[:] for v in me.vertices])
    m = np.array(cube.matrix_world)
    world = co @ m[:3, :3].T + m[:3, 3]
    got = world[loop_vert[t.loops]]  # position of the vertex of each mapped loop
    np.testing.assert_allclose(got, ex.scene.vertices[ex.scene.triangles[t.triangles()]],
                               atol=1e-5)


@pytest.mark.parametrize("scale", [(-1, 1, 1), (-1, -2, 1.5), (1, 1, -1)])
def test_negative_scale_keeps_outward_fronts_and_corner_map(scale):
    cube = _cube(location=(3, 0, 1), rotation=(0.4, 0.1, 0.7))
    cube.scale = scale
    ex = _extract()
    t = ex.targets[0]
    assert t.flipped == (np.prod(scale) < 0)
    n, centroid = _tri_normals(ex.scene)
    outward = centroid - np.array(cube.matrix_world.translation)
    assert np.all(np.sum(n * outward, axis=1) > 0)
    # Shading normals follow the geometric ones.
    cn = ex.scene.corner_normals
    assert np.all(np.einsum("tkc,tc->tk", cn, n) > 0.99)
    # Corners still name the loops of their vertices.
    me = cube.data
    loop_vert = np.array([lp.vertex_index for lp in me.loops])
    co = np.array([v.co[:] for v in me.vertices])
    m = np.array(cube.matrix_world)
    world = co @ m[:3, :3].T + m[:3, 3]
    np.testing.assert_allclose(world[loop_vert[t.loops]],
                               ex.scene.vertices[ex.scene.triangles], atol=1e-5)


def test_linked_duplicates_and_collection_instances():
    a = _cube("A", location=(0, 0, 0))
    b = bpy.data.objects.new("B", a.data)  # linked duplicate
    bpy.context.scene.collection.objects.link(b)
    b.location = (5, 0, 0)
    props = bpy.data.collections.new("Props")  # not in the scene: only instanced
    c = _mesh_object("C", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)], collection=props)
    c.location = (0, 0, 1)
    props.instance_offset = (1, 0, 0)
    empties = []
    for i, loc in enumerate([(0, 10, 0), (0, -10, 0)]):
        e = bpy.data.objects.new(f"E{i}", None)
        e.instance_type = "COLLECTION"
        e.instance_collection = props
        e.location = loc
        e.rotation_euler = (0, 0, math.pi / 2 * i)
        bpy.context.scene.collection.objects.link(e)
        empties.append(e)
    bpy.context.view_layer.update()

    objs = scope.collect_objects(_ctx(), _ctx().view_layer, "VISIBLE")
    assert {o.name for o in objs} == {"A", "B", "E0", "E1"}
    ex = _extract(objs)
    by = {}
    for t in ex.targets:
        by.setdefault((t.object_name, t.instancer_key and t.instancer_key[0]), []).append(t)
    assert set(by) == {("A", None), ("B", None), ("C", "E0"), ("C", "E1")}
    ta, tb = by[("A", None)][0], by[("B", None)][0]
    assert not ta.needs_copy
    assert tb.needs_copy and "shares mesh" in tb.copy_reason
    for name, obj in (("E0", empties[0]), ("E1", empties[1])):
        (t,) = by[("C", name)]
        assert t.needs_copy and t.is_instance and t.tri_count == 1
        expect = (np.array(obj.matrix_world) @ np.array(Matrix.Translation((-1, 0, 0)))
                  @ np.array(c.matrix_world))
        local = np.array([[0, 0, 0, 1], [1, 0, 0, 1], [0, 1, 0, 1]], dtype=float)
        world = (local @ expect.T)[:, :3]
        got = ex.scene.vertices[ex.scene.triangles[t.tri_start]]
        np.testing.assert_allclose(np.sort(got, axis=0), np.sort(world, axis=0), atol=1e-5)
    # Each cube occurrence sits where its object is.
    for t, loc in ((ta, (0, 0, 0)), (tb, (5, 0, 0))):
        tri = ex.scene.triangles[t.triangles()]
        np.testing.assert_allclose(ex.scene.vertices[tri].reshape(-1, 3).mean(0), loc, atol=1e-5)
    assert len(np.unique(ex.tri_target)) == 4


def test_text_object_is_extracted_and_needs_copy():
    curve = bpy.data.curves.new("T", "FONT")
    curve.body = "Hi"
    obj = bpy.data.objects.new("Text", curve)
    bpy.context.scene.collection.objects.link(obj)
    ex = _extract()
    assert len(ex.scene.triangles) > 4
    assert ex.targets[0].needs_copy and "font" in ex.targets[0].copy_reason


def test_edit_mode_changes_are_seen_without_leaving_edit_mode():
    cube = _cube()
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(cube.data)
    bm.verts.ensure_lookup_table()
    moved_z = bm.verts[0].co.z + 5.0
    bm.verts[0].co.z = moved_z
    # Topology changes in edit mode too: one more face.
    v = bm.verts.new((0.0, 0.0, 9.0))
    bm.verts.ensure_lookup_table()
    bm.faces.new((bm.verts[0], bm.verts[1], v))
    bmesh.update_edit_mesh(cube.data)
    assert cube.mode == "EDIT"
    ex = _extract([cube])
    assert ex.scene.vertices[:, 2].max() == pytest.approx(9.0)
    assert np.isclose(ex.scene.vertices[:, 2], moved_z).any()
    assert len(ex.scene.triangles) == 13
    assert not ex.targets[0].needs_copy  # the original mesh was flushed
    assert len(cube.data.loops) == ex.targets[0].loop_count
    assert cube.mode == "EDIT"


def test_flush_edit_mode_counts_and_updates_original():
    cube = _cube()
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(cube.data)
    bm.verts.ensure_lookup_table()
    bm.verts[0].co.x = 7.0
    bmesh.update_edit_mesh(cube.data)
    assert max(v.co.x for v in cube.data.vertices) == pytest.approx(1.0)  # stale
    assert flush_edit_mode([cube]) == 1
    assert max(v.co.x for v in cube.data.vertices) == pytest.approx(7.0)


def test_nan_coordinates_raise_naming_the_object():
    obj = _mesh_object("Broken", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    obj.data.vertices[1].co = (float("nan"), 0.0, 0.0)
    with pytest.raises(BakeInputError, match="Broken"):
        _extract()


def test_meshes_without_faces_are_skipped_with_warning():
    _mesh_object("Dots", [(0, 0, 0), (1, 0, 0)], [])
    _mesh_object("Tri", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    ex = _extract()
    assert [t.object_name for t in ex.targets] == ["Tri"]
    assert any("Dots" in w.text and "no faces" in w.text for w in ex.warnings)
    bpy.data.objects.remove(bpy.data.objects["Tri"])
    with pytest.raises(BakeInputError, match="Nothing to bake"):
        _extract()


def test_zero_area_triangles_are_dropped():
    verts = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (2, 0, 0), (3, 0, 0), (4, 0, 0)]
    _mesh_object("M", verts, [(0, 1, 2), (3, 4, 5)])
    ex = _extract()
    assert len(ex.scene.triangles) == 1
    t = ex.targets[0]
    assert t.tri_count == 1 and t.loops.tolist() == [[0, 1, 2]]


def test_object_flags_and_two_sided():
    plane = _mesh_object("Plane", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [(0, 1, 2, 3)])
    cube = _cube(location=(0, 0, 3))
    ex = _extract()
    flags = {t.object_name: ex.scene.tri_flags[t.tri_start] for t in ex.targets}
    full = SceneInput.OCCLUDER | SceneInput.REFLECTS
    assert flags["Plane"] == full | SceneInput.TWO_SIDED  # open: Cycles lights both sides
    assert flags["Cube"] == full  # closed: the back is never seen
    plane["radiosity_casts_shadows"] = False
    cube["radiosity_contributes_light"] = False
    cube["radiosity_receives_bake"] = False
    cube["radiosity_two_sided"] = True
    ex = _extract()
    got = {t.object_name: (ex.scene.tri_flags[t.tri_start], t.receives) for t in ex.targets}
    assert got["Plane"] == (SceneInput.REFLECTS | SceneInput.TWO_SIDED, True)
    assert got["Cube"] == (SceneInput.OCCLUDER | SceneInput.TWO_SIDED, False)
    assert [t.object_name for t in ex.receiving_targets()] == ["Plane"]


def test_cycles_ray_visibility_and_receivers_argument():
    plane = _mesh_object("Plane", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    cube = _cube(location=(0, 0, 3))
    cube.visible_shadow = False
    ex = _extract(receivers=[plane])
    t = {t.object_name: t for t in ex.targets}
    assert not ex.scene.tri_flags[t["Cube"].tri_start] & SceneInput.OCCLUDER
    assert t["Plane"].receives and not t["Cube"].receives


def test_property_group_flags_win_over_id_properties():
    class Settings(bpy.types.PropertyGroup):
        casts_shadows: bpy.props.BoolProperty(default=True)
        two_sided: bpy.props.EnumProperty(
            items=[("AUTO", "Auto", ""), ("ON", "On", ""), ("OFF", "Off", "")], default="AUTO")

    bpy.utils.register_class(Settings)
    bpy.types.Object.radiosity = bpy.props.PointerProperty(type=Settings)
    try:
        plane = _mesh_object("Plane", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
        plane["radiosity_casts_shadows"] = True
        plane.radiosity.casts_shadows = False
        plane.radiosity.two_sided = "OFF"
        assert extract.object_flag(plane, "casts_shadows") is False
        assert extract.object_flag(plane, "two_sided") is False
        ex = _extract()
        assert ex.scene.tri_flags[0] == SceneInput.REFLECTS
    finally:
        del bpy.types.Object.radiosity
        bpy.utils.unregister_class(Settings)


# --- scope --------------------------------------------------------------------------


def test_scope_selected_visible_collection():
    sc = bpy.context.scene
    vl = bpy.context.view_layer
    _cube("A")
    b = _cube("B", location=(3, 0, 0))
    hidden = _cube("Hidden", location=(6, 0, 0))
    hidden.hide_set(True)
    norender = _cube("NoRender", location=(9, 0, 0))
    norender.hide_render = True
    coll = bpy.data.collections.new("Off")
    sc.collection.children.link(coll)
    in_off = _mesh_object("InOff", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)],
                          collection=coll)
    coll.hide_render = True
    light = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    sc.collection.objects.link(light)
    curve = bpy.data.objects.new("Curve", bpy.data.curves.new("Curve", "CURVE"))
    sc.collection.objects.link(curve)

    for o in vl.objects:
        o.select_set(o.name in ("A", "Lamp"))
    assert [o.name for o in scope.collect_objects(bpy.context, vl, "SELECTED")] == ["A"]
    visible = {o.name for o in scope.collect_objects(sc, vl, "VISIBLE")}
    assert visible == {"A", "B", "Curve"}
    got = {o.name for o in scope.collect_objects(bpy.context, vl, "COLLECTION", coll)}
    assert got == {"InOff"}
    assert in_off.name in {o.name for o in scope.collect_objects(sc, None, "COLLECTION", coll)}
    with pytest.raises(ValueError):
        scope.collect_objects(sc, vl, "COLLECTION")
    with pytest.raises(ValueError):
        scope.collect_objects(sc, vl, "EVERYTHING")
    assert b in scope.collect_objects(sc, vl, "VISIBLE")


# --- materials ----------------------------------------------------------------------


def test_principled_base_color_metallic_and_emission():
    mat, node = _material("P")
    node.inputs["Base Color"].default_value = (0.2, 0.4, 0.6, 1.0)
    node.inputs["Metallic"].default_value = 0.5
    node.inputs["Emission Color"].default_value = (1.0, 0.5, 0.0, 1.0)
    node.inputs["Emission Strength"].default_value = 2.0
    refl, em, note = materials.material_response(mat)
    np.testing.assert_allclose(refl, [0.1, 0.2, 0.3], rtol=1e-6)
    np.testing.assert_allclose(em, [2.0, 1.0, 0.0], rtol=1e-6)
    assert note is None


def test_diffuse_and_emission_shaders():
    mat, node = _material("D", "DIFFUSE")
    node.inputs["Color"].default_value = (0.3, 0.5, 0.7, 1.0)
    refl, em, note = materials.material_response(mat)
    np.testing.assert_allclose(refl, [0.3, 0.5, 0.7], rtol=1e-6)
    assert np.all(em == 0) and note is None
    mat, node = _material("E", "EMISSION")
    node.inputs["Color"].default_value = (1.0, 0.8, 0.6, 1.0)
    node.inputs["Strength"].default_value = 5.0
    refl, em, note = materials.material_response(mat)
    assert np.all(refl == 0)
    np.testing.assert_allclose(em, [5.0, 4.0, 3.0], rtol=1e-6)


def test_mix_of_diffuse_and_emission():
    mat = bpy.data.materials.new("Mix")
    if mat.node_tree is None:
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    mix = nt.nodes.new("ShaderNodeMixShader")
    diff = nt.nodes.new("ShaderNodeBsdfDiffuse")
    emit = nt.nodes.new("ShaderNodeEmission")
    diff.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    emit.inputs["Strength"].default_value = 4.0
    mix.inputs[0].default_value = 0.25
    nt.links.new(diff.outputs[0], mix.inputs[1])
    nt.links.new(emit.outputs[0], mix.inputs[2])
    nt.links.new(mix.outputs[0], out.inputs["Surface"])
    refl, em, note = materials.material_response(mat)
    np.testing.assert_allclose(refl, 0.375)
    np.testing.assert_allclose(em, 1.0)
    assert note is None


def test_no_material_and_empty_slot_are_grey():
    refl, em, note = materials.material_response(None)
    np.testing.assert_allclose(refl, 0.8)
    assert np.all(em == 0) and note is None
    obj = _mesh_object("Slot", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    obj.data.materials.append(None)
    bare = _mesh_object("Bare", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)],
                        location=(3, 0, 0))
    ex = _extract()
    assert len(obj.material_slots) == 1 and not bare.material_slots
    np.testing.assert_allclose(ex.scene.reflectance[ex.scene.tri_material], 0.8)


def test_node_group_falls_back_to_viewport_color_with_note():
    mat = bpy.data.materials.new("Grouped")
    if mat.node_tree is None:
        mat.use_nodes = True
    mat.diffuse_color = (0.1, 0.6, 0.2, 1.0)
    group = bpy.data.node_groups.new("G", "ShaderNodeTree")
    group.interface.new_socket("Shader", in_out="OUTPUT", socket_type="NodeSocketShader")
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    gnode = nt.nodes.new("ShaderNodeGroup")
    gnode.node_tree = group
    nt.links.new(gnode.outputs[0], out.inputs["Surface"])
    refl, em, note = materials.material_response(mat)
    np.testing.assert_allclose(refl, [0.1, 0.6, 0.2], rtol=1e-6)
    assert note is not None and "Grouped" in note and "viewport" in note


def test_image_texture_average_is_linear():
    img = bpy.data.images.new("Tex", 2, 1)
    img.colorspace_settings.name = "sRGB"
    img.pixels.foreach_set(np.array([1.0, 0.5, 0.0, 1.0, 0.0, 0.5, 1.0, 1.0], np.float32))
    mat, node = _material("Textured")
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = img
    mat.node_tree.links.new(tex.outputs["Color"], node.inputs["Base Color"])
    refl, _em, note = materials.material_response(mat)
    px = np.array([[1.0, 0.5, 0.0], [0.0, 0.5, 1.0]])
    stored = np.round(px * 255) / 255  # byte image
    expect = images.srgb_to_linear(stored).mean(axis=0)
    np.testing.assert_allclose(refl, np.minimum(expect, materials.MAX_REFLECTANCE), atol=1e-4)
    assert refl[1] < 0.5  # the average of the linear values, not of the sRGB ones


def test_reflectance_clamp_and_negative_emission_are_noted():
    mat, node = _material("Hot")
    node.inputs["Base Color"].default_value = (1.0, 0.5, 0.5, 1.0)
    node.inputs["Emission Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    node.inputs["Emission Strength"].default_value = -1.0
    refl, em, note = materials.material_response(mat)
    assert refl.max() == pytest.approx(materials.MAX_REFLECTANCE)
    assert np.all(em == 0)
    assert "Hot" in note and "clamped" in note and "negative emission" in note


def test_materials_are_shared_in_the_scene_table():
    mat, node = _material("Shared", "DIFFUSE")
    node.inputs["Color"].default_value = (0.5, 0.25, 0.125, 1.0)
    for i in range(3):
        o = _mesh_object(f"O{i}", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)],
                         location=(2 * i, 0, 0))
        o.data.materials.append(mat)
    ex = _extract()
    assert len(ex.scene.reflectance) == 1
    np.testing.assert_allclose(ex.scene.reflectance[0], [0.5, 0.25, 0.125])
