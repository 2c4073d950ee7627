"""Writing results back: corner colour attributes (float/byte, atomic), baked copies, clear.

The radiance is fake (derived from corner positions), so these tests need no solver.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
bmesh = pytest.importorskip("bmesh")

from radiosity_addon.blender import attributes, scope  # noqa: E402
from radiosity_addon.blender.attributes import write_corner_colors  # noqa: E402
from radiosity_addon.blender.copies import (  # noqa: E402
    COPY_TAG,
    HIDDEN_TAG,
    clear_bake,
    write_baked_copies,
)
from radiosity_addon.blender.extract import extract_scene  # noqa: E402
from radiosity_addon.blender.images import linear_to_srgb, srgb_to_linear  # noqa: E402
from radiosity_addon.core.errors import BakeInputError  # noqa: E402


@pytest.fixture(autouse=True)
def clean():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


def _extract(objects=None):
    ctx = bpy.context
    if objects is None:
        objects = scope.collect_objects(ctx, ctx.view_layer, "VISIBLE")
    return extract_scene(ctx.evaluated_depsgraph_get(), objects)


def _cube(name="Cube", location=(0, 0, 0)):
    bpy.ops.mesh.primitive_cube_add(location=location)
    obj = bpy.context.active_object
    obj.name = name
    obj.data.name = name
    return obj


def _plane(name="Plane", location=(0, 0, 0)):
    bpy.ops.mesh.primitive_plane_add(location=location)
    obj = bpy.context.active_object
    obj.name = name
    obj.data.name = name
    return obj


def f(points):
    """Fake radiance: a smooth function of world position, in [0.3, 0.8]."""
    p = np.asarray(points, dtype=np.float64)
    return 0.3 + 0.25 * np.stack([np.sin(p[..., 0]) + 1, np.cos(p[..., 1]) + 1,
                                  np.sin(p[..., 2] + 0.5) + 1], axis=-1)


def fake_corners(ex):
    return f(ex.scene.vertices[ex.scene.triangles])


def loop_world_positions(obj):
    me = obj.data
    lv = np.array([lp.vertex_index for lp in me.loops])
    co = np.array([v.co[:] for v in me.vertices])
    m = np.array(obj.matrix_world)
    return (co @ m[:3, :3].T + m[:3, 3])[lv]


def read(mesh, name, prop="color"):
    attr = mesh.attributes[name]
    buf = np.empty(len(attr.data) * 4, dtype=np.float32)
    attr.data.foreach_get(prop, buf)
    return buf.reshape(-1, 4)


# --- corner colours -------------------------------------------------------------------


def test_float_round_trip_is_exact_and_active():
    cube = _cube(location=(0.3, -0.2, 0.5))
    cube.rotation_euler = (0.2, 0.4, 0.1)
    ex = _extract()
    names = write_corner_colors(ex, fake_corners(ex), name="RB")
    assert names == ["Cube"]
    me = cube.data
    attr = me.attributes["RB"]
    assert (attr.domain, attr.data_type) == ("CORNER", "FLOAT_COLOR")
    got = read(me, "RB")
    expect = f(loop_world_positions(cube)).astype(np.float32)
    np.testing.assert_allclose(got[:, :3], expect, rtol=0, atol=1e-6)
    assert np.all(got[:, 3] == 1.0)
    assert me.color_attributes.active_color_name == "RB"
    ca = me.color_attributes
    assert ca[ca.render_color_index].name == "RB"  # the mesh had no colour: now this one


def test_the_bake_is_shown_but_the_default_colour_stays_the_users():
    """A material's Color Attribute node that names no attribute reads the default colour:
    after a bake it still shows the paint (in Cycles and in an exporter), while the
    viewport shows the bake."""
    cube = _cube()
    me = cube.data
    paint = me.color_attributes.new("Paint", "FLOAT_COLOR", "CORNER")
    paint.data.foreach_set("color", np.tile([0.9, 0.5, 0.1, 1.0], len(me.loops)))
    me.color_attributes.new("Other", "BYTE_COLOR", "POINT")
    me.color_attributes.active_color_name = "Other"
    me.color_attributes.default_color_name = "Paint"
    ex = _extract()
    write_corner_colors(ex, fake_corners(ex), name="RB")
    ca = me.color_attributes
    assert ca.active_color_name == "RB"
    assert ca.default_color_name == "Paint" and ca[ca.render_color_index].name == "Paint"


def test_byte_colors_store_srgb_and_show_like_float():
    cube = _cube()
    ex = _extract()
    corners = fake_corners(ex) * 0.6  # keep within [0, 1]
    write_corner_colors(ex, corners, name="F", data_type="FLOAT_COLOR")
    write_corner_colors(ex, corners, name="B", data_type="BYTE_COLOR")
    me = cube.data
    assert me.attributes["B"].data_type == "BYTE_COLOR"
    expect = 0.6 * f(loop_world_positions(cube))
    srgb = read(me, "B", "color_srgb")[:, :3]
    assert np.all(np.abs(srgb - linear_to_srgb(expect)) <= 1 / 255 + 1e-6)
    linear = read(me, "B", "color")[:, :3]
    quantised = srgb_to_linear(np.round(linear_to_srgb(expect) * 255) / 255)
    np.testing.assert_allclose(linear, quantised, atol=2e-3)
    # The viewport decodes both the same way: bytes = sRGB of the float values.
    floats = read(me, "F")[:, :3]
    assert np.all(np.abs(srgb - linear_to_srgb(floats)) <= 1 / 255 + 1e-6)


def test_byte_colors_clip_and_exposure_scales():
    cube = _cube()
    ex = _extract()
    corners = np.full((len(ex.scene.triangles), 3, 3), 2.0)
    write_corner_colors(ex, corners, name="B", data_type="BYTE_COLOR")
    assert np.allclose(read(cube.data, "B", "color_srgb")[:, :3], 1.0)
    write_corner_colors(ex, corners, name="B", data_type="BYTE_COLOR", exposure=0.25)
    np.testing.assert_allclose(read(cube.data, "B")[:, :3], 0.5, atol=3e-3)
    write_corner_colors(ex, corners, name="F", exposure=0.25)
    np.testing.assert_allclose(read(cube.data, "F")[:, :3], 0.5)


def _snapshot(mesh):
    out = {}
    for a in mesh.attributes:
        if a.name.startswith("."):
            continue
        n = len(a.data)
        prop = {"FLOAT_COLOR": "color", "BYTE_COLOR": "color", "FLOAT2": "vector",
                "FLOAT_VECTOR": "vector", "FLOAT": "value", "INT": "value",
                "BOOLEAN": "value"}.get(a.data_type)
        if prop is None:
            continue
        width = 4 if prop == "color" else (len(a.data[0].vector) if prop == "vector" else 1)
        buf = np.empty(n * width, dtype=np.float64)
        a.data.foreach_get(prop, buf)
        out[a.name] = (a.domain, a.data_type, buf)
    return out


def _assert_same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert a[k][:2] == b[k][:2]
        np.testing.assert_array_equal(a[k][2], b[k][2])


def test_failure_leaves_existing_attribute_and_others_untouched():
    cube = _cube()
    me = cube.data
    old = me.color_attributes.new("RB", "BYTE_COLOR", "POINT")
    old.data.foreach_set("color", np.tile([0.1, 0.2, 0.3, 1.0], len(me.vertices)))
    other = me.color_attributes.new("Other", "FLOAT_COLOR", "CORNER")
    other.data.foreach_set("color", np.random.default_rng(0).random(len(me.loops) * 4))
    me.attributes.new("weight", "FLOAT", "POINT").data.foreach_set(
        "value", np.arange(len(me.vertices), dtype=np.float64))
    me.color_attributes.active_color_name = "Other"
    before = _snapshot(me)
    ex = _extract()
    good = fake_corners(ex)
    with_nan = good.copy()
    with_nan[3, 1, 2] = np.nan
    bad_inputs = [good[:-1], good[..., :2], with_nan, good[:, :, :, None]]
    for bad in bad_inputs:
        with pytest.raises(BakeInputError):
            write_corner_colors(ex, bad, name="RB")
        _assert_same(before, _snapshot(me))
    with pytest.raises(BakeInputError):
        write_corner_colors(ex, good, name="RB", data_type="FLOAT")
    with pytest.raises(BakeInputError, match="non-colour"):
        write_corner_colors(ex, good, name="weight")
    _assert_same(before, _snapshot(me))
    assert me.color_attributes.active_color_name == "Other"
    # Success replaces RB (new domain and type) and nothing else.
    write_corner_colors(ex, good, name="RB")
    after = _snapshot(me)
    assert after["RB"][:2] == ("CORNER", "FLOAT_COLOR")
    del before["RB"], after["RB"]
    _assert_same(before, after)


def test_failure_while_writing_rolls_back_every_mesh(monkeypatch):
    a = _cube("A")
    b = _cube("B", location=(4, 0, 0))
    for obj in (a, b):
        attr = obj.data.color_attributes.new("RB", "FLOAT_COLOR", "CORNER")
        attr.data.foreach_set("color", np.full(len(obj.data.loops) * 4, 0.25))
    before = {o.name: _snapshot(o.data) for o in (a, b)}
    ex = _extract()
    real = attributes._write_tmp
    calls = []

    def flaky(mesh, tmp, data_type, values):
        calls.append(mesh.name)
        if len(calls) == 2:
            real(mesh, tmp, data_type, values)  # half done, then the failure
            raise RuntimeError("disk full")
        real(mesh, tmp, data_type, values)

    monkeypatch.setattr(attributes, "_write_tmp", flaky)
    with pytest.raises(RuntimeError, match="disk full"):
        write_corner_colors(ex, fake_corners(ex), name="RB")
    for o in (a, b):
        _assert_same(before[o.name], _snapshot(o.data))
    monkeypatch.setattr(attributes, "_write_tmp", real)
    assert sorted(write_corner_colors(ex, fake_corners(ex), name="RB")) == ["A", "B"]


def test_ngon_corners_average_and_uncovered_corners_are_filled():
    verts = [(0, 0, 0), (2, 0, 0), (3, 1, 0), (1, 2, 0), (-1, 1, 0)]
    me = bpy.data.meshes.new("N")
    me.from_pydata(verts, [], [(0, 1, 2, 3, 4)])
    obj = bpy.data.objects.new("N", me)
    bpy.context.scene.collection.objects.link(obj)
    ex = _extract()
    t = ex.targets[0]
    assert t.tri_count == 3
    corners = np.zeros((3, 3, 3))
    corners[:, :, 0] = np.arange(3)[:, None]  # each fan triangle its own value
    write_corner_colors(ex, corners, name="RB")
    got = read(me, "RB")[:, 0]
    loops = t.loops
    expect = [np.mean([i for i in range(3) if loop in loops[i]]) for loop in range(5)]
    np.testing.assert_allclose(got, expect, atol=1e-6)


def test_shared_mesh_written_once_and_copies_skipped():
    a = _cube("A")
    b = bpy.data.objects.new("B", a.data)
    bpy.context.scene.collection.objects.link(b)
    b.location = (5, 0, 0)
    s = _cube("S", location=(0, 5, 0))
    s.modifiers.new("Subsurf", "SUBSURF")
    ex = _extract()
    warnings = []
    names = write_corner_colors(ex, fake_corners(ex), name="RB", warnings=warnings)
    assert names == ["A"]  # B shares A's mesh, S needs a copy
    assert "RB" not in s.data.attributes
    assert sum("needs a baked copy" in w.text for w in warnings) == 2
    # A's occurrence (not B's) is what the mesh holds.
    np.testing.assert_allclose(read(a.data, "RB")[:, :3], f(loop_world_positions(a)), atol=1e-6)


def test_library_mesh_is_not_written(tmp_path):
    cube = _cube("LibCube")
    path = str(tmp_path / "lib.blend")
    bpy.data.libraries.write(path, {cube}, fake_user=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(path, link=True) as (_src, dst):
        dst.objects = ["LibCube"]
    obj = dst.objects[0]
    bpy.context.scene.collection.objects.link(obj)
    assert obj.library is not None
    ex = _extract()
    (t,) = ex.targets
    assert t.needs_copy and "library" in t.copy_reason
    warnings = []
    assert write_corner_colors(ex, fake_corners(ex), name="RB", warnings=warnings) == []
    assert "RB" not in obj.data.attributes and warnings
    copies = write_baked_copies(ex, _identity_result(ex), name="RB", warnings=warnings)
    assert len(copies) == 1 and any("cannot be hidden" in w.text for w in warnings)


def test_edit_mode_write_survives_leaving_edit_mode():
    cube = _cube()
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(cube.data)
    bm.verts.ensure_lookup_table()
    bm.verts[0].co.x += 0.5
    bmesh.update_edit_mesh(cube.data)
    ex = _extract()
    corners = fake_corners(ex) * 0.6
    write_corner_colors(ex, corners, name="F")
    write_corner_colors(ex, corners, name="B", data_type="BYTE_COLOR")
    assert cube.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    me = cube.data
    expect = 0.6 * f(loop_world_positions(cube))
    np.testing.assert_allclose(read(me, "F")[:, :3], expect, atol=1e-6)
    assert np.all(np.abs(read(me, "B", "color_srgb")[:, :3] - linear_to_srgb(expect))
                  <= 1 / 255 + 1e-6)
    assert me.color_attributes.active_color_name == "B"


def test_invalid_names_are_refused():
    _cube()
    ex = _extract()
    for bad in ("", ".hidden"):
        with pytest.raises(BakeInputError):
            write_corner_colors(ex, fake_corners(ex), name=bad)


# --- baked copies -----------------------------------------------------------------------


def _identity_result(ex):
    """A 'solver' result whose element mesh is the input triangulation itself."""
    v = ex.scene.vertices
    t = ex.scene.triangles
    return SimpleNamespace(
        corner_radiance=fake_corners(ex),
        element_vertices=v,
        element_triangles=t,
        element_source=np.arange(len(t)),
        element_vertex_radiance=f(v),
        element_radiance=f(v[t].mean(axis=1)),
    )


def _world_verts(obj):
    co = np.array([v.co[:] for v in obj.data.vertices])
    m = np.array(obj.matrix_world)
    return co @ m[:3, :3].T + m[:3, 3]


def test_baked_copies_for_objects_that_need_them_and_clear():
    plane = _plane(location=(0, 0, -2))
    cube = _cube(location=(1, 2, 3))
    cube.rotation_euler = (0.3, 0.2, 0.1)
    cube.scale = (1, -1, 2)  # mirrored
    cube.modifiers.new("Subsurf", "SUBSURF")
    mat = bpy.data.materials.new("M")
    cube.data.materials.append(mat)
    ex = _extract()
    res = _identity_result(ex)
    assert write_corner_colors(ex, res.corner_radiance, name="RB") == ["Plane"]
    copies = write_baked_copies(ex, res, name="RB", only_needs_copy=True)
    (copy,) = copies
    assert copy.users_collection[0].name == "Radiosity Bake"
    np.testing.assert_allclose(np.array(copy.matrix_world), np.array(cube.matrix_world),
                               atol=1e-6)
    t = next(t for t in ex.targets if t.object_name == "Cube")
    assert len(copy.data.polygons) == t.tri_count
    world = _world_verts(copy)
    np.testing.assert_allclose(read(copy.data, "RB")[:, :3], f(world), atol=1e-5)
    assert copy.data.attributes["RB"].domain == "POINT"
    assert copy.data.materials[0] == mat
    # The copy's fronts point outward although the object is mirrored.
    copy_ex = _extract([copy])
    v = copy_ex.scene.vertices[copy_ex.scene.triangles]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    assert np.all(np.sum(n * (v.mean(1) - np.array(cube.matrix_world.translation)), 1) > 0)
    assert cube.hide_viewport and cube.hide_render and not plane.hide_viewport
    # Baking again replaces the copy instead of adding one.
    again = write_baked_copies(ex, res, name="RB", only_needs_copy=True)
    assert len([o for o in bpy.data.objects if o.get(COPY_TAG) == "RB"]) == 1
    assert again[0].name in bpy.data.objects
    # Clearing removes the copy, shows the cube again and removes the plane's attribute.
    assert clear_bake([plane, again[0]], "RB") == 2
    assert not cube.hide_viewport and not cube.hide_render
    assert "RB" not in plane.data.attributes
    assert not [o for o in bpy.data.objects if o.get(COPY_TAG)]
    assert HIDDEN_TAG not in cube


def test_copies_of_instances_hide_the_instancer_and_keep_prior_visibility():
    props = bpy.data.collections.new("Props")
    bpy.ops.mesh.primitive_cube_add()
    src = bpy.context.active_object
    bpy.context.scene.collection.objects.unlink(src)
    props.objects.link(src)
    e = bpy.data.objects.new("E", None)
    e.instance_type = "COLLECTION"
    e.instance_collection = props
    e.location = (0, 10, 0)
    e.hide_render = True  # the artist's own setting, restored by clear_bake
    bpy.context.scene.collection.objects.link(e)
    ex = _extract([e])
    assert len(ex.targets) == 1 and ex.targets[0].is_instance
    copies = write_baked_copies(ex, _identity_result(ex), name="RB")
    assert len(copies) == 1 and e.hide_viewport
    np.testing.assert_allclose(_world_verts(copies[0]).mean(0), (0, 10, 0), atol=1e-6)
    assert clear_bake([e], "RB") == 1
    assert not e.hide_viewport and e.hide_render


def test_write_copies_validates_result():
    _cube()
    ex = _extract()
    res = _identity_result(ex)
    bad = SimpleNamespace(**{**vars(res), "element_source": res.element_source + 1000})
    with pytest.raises(BakeInputError):
        write_baked_copies(ex, bad, name="RB")
    bad = SimpleNamespace(**{**vars(res), "element_vertices": res.element_vertices * np.nan})
    with pytest.raises(BakeInputError):
        write_baked_copies(ex, bad, name="RB")
    assert not [o for o in bpy.data.objects if o.get(COPY_TAG)]


def test_clear_bake_everything():
    a = _cube("A")
    ex = _extract()
    write_corner_colors(ex, fake_corners(ex), name="RB")
    write_baked_copies(ex, _identity_result(ex), name="RB")
    assert a.hide_viewport
    assert clear_bake(None, "RB") == 2
    assert not a.hide_viewport and "RB" not in a.data.attributes


def test_byte_gradients_are_dithered_not_banded():
    """A slow gradient over many vertices, stored in 8 bits: rounding alone makes long
    flat runs (bands) whose error is up to half a step, the same sign for many vertices
    in a row; dithered, every value stays within one step and the error averages out
    over a few neighbours."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=400, y_subdivisions=2, size=1.0)
    strip = bpy.context.object
    ex = _extract()
    x = ex.scene.vertices[ex.scene.triangles][..., 0] + 0.5  # 0 .. 1 along the strip
    srgb_ramp = 0.5 + 0.02 * x  # five 8-bit steps end to end
    corners = np.repeat(srgb_to_linear(srgb_ramp)[..., None], 3, axis=-1)
    write_corner_colors(ex, corners, name="Plain", data_type="BYTE_COLOR")
    write_corner_colors(ex, corners, name="Dith", data_type="BYTE_COLOR", dither=True)
    me = strip.data
    xs = loop_world_positions(strip)[:, 0] + 0.5
    true = 255 * (0.5 + 0.02 * xs)
    order = np.argsort(xs, kind="stable")
    for name, banded in (("Plain", True), ("Dith", False)):
        err = (255 * read(me, name, "color_srgb")[:, 0] - true)[order]
        assert np.abs(err).max() < (0.5 if banded else 1.0) + 0.01
        window = np.convolve(err, np.ones(24) / 24, mode="valid")  # about 8 vertices
        if banded:
            assert np.abs(window).max() > 0.4  # whole runs off by the same amount
        else:
            assert np.abs(window).max() < 0.25 and abs(err.mean()) < 0.05
