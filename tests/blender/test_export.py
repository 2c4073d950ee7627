"""File ▸ Export ▸ Radiosity Bake glTF (.glb), end to end: bake a small scene, export it,
read the .glb back with the standard library and numpy, and compare COLOR_0 with what the
bake attribute holds, for each way of storing light above 1. Also: only what holds the
bake is in the file, and the scene is exactly as before afterwards, failure or not."""

from __future__ import annotations

import json
import os
import struct
import typing

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from test_operators import ATTR, assert_same_state, make_scene, mesh_state  # noqa: E402

import radiosity_addon  # noqa: E402
from radiosity_addon.blender import copies, export  # noqa: E402

RGBM_RANGE = 8.0
# Up to Blender 4.5 reading a registered PointerProperty (obj.radiosity) stores its group
# among the custom properties; that is the add-on's own settings, not the user's data.
REGISTERED = ("radiosity",)


@pytest.fixture(scope="module", autouse=True)
def addon():
    radiosity_addon.register()
    yield radiosity_addon
    radiosity_addon.unregister()
    # bpy 4.2 as a module segfaults at process exit once the glTF exporter has been
    # imported (any export, ours or not): typing's cache of generic aliases keeps the
    # exporter's classes alive past Blender's own shutdown. It is only a cache: empty it.
    for clear in getattr(typing, "_cleanups", ()):
        clear()


# --- reading a .glb ---------------------------------------------------------------------

COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
# componentType -> (numpy type, normalised step: the value of one integer unit)
COMPONENT_TYPES = {5126: ("<f4", 0.0), 5121: ("u1", 1 / 255), 5123: ("<u2", 1 / 65535)}


def read_glb(path):
    """(JSON document, BIN chunk) of a binary glTF 2.0 file."""
    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    chunks, offset = [], 12
    while offset < length:
        size, kind = struct.unpack_from("<I4s", data, offset)
        chunks.append((kind, data[offset + 8:offset + 8 + size]))
        offset += 8 + size
    assert offset == length
    assert chunks[0][0] == b"JSON"
    gltf = json.loads(chunks[0][1])
    binary = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == b"BIN\x00" else b""
    if gltf.get("buffers"):
        assert len(binary) >= gltf["buffers"][0]["byteLength"]
    return gltf, binary


def read_accessor(gltf, binary, index):
    """(values as float64 (count, width), step): normalised integers are turned into
    0…1; ``step`` is one integer unit (0.0 for floats)."""
    acc = gltf["accessors"][index]
    view = gltf["bufferViews"][acc["bufferView"]]
    assert view.get("buffer", 0) == 0
    dtype, step = COMPONENT_TYPES[acc["componentType"]]
    assert bool(acc.get("normalized", False)) == (step > 0)
    width = COMPONENTS[acc["type"]]
    item = np.dtype(dtype).itemsize
    stride = view.get("byteStride", item * width)
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    assert start + stride * (acc["count"] - 1) + item * width <= len(binary)
    raw = np.ndarray((acc["count"], width), dtype=dtype, buffer=binary, offset=start,
                     strides=(stride, item))
    values = raw.astype(np.float64)
    if step:
        values /= float(np.iinfo(raw.dtype).max)
    return values, step


def exported_nodes(path):
    """Node name -> {"extras", "position" (glTF Y-up), "color" (COLOR_0), "step",
    "attributes" (names over its primitives)}."""
    gltf, binary = read_glb(path)
    nodes = {}
    for node in gltf.get("nodes", []):
        if "mesh" not in node:
            continue
        positions, colors, steps, names = [], [], [], set()
        for prim in gltf["meshes"][node["mesh"]]["primitives"]:
            names |= set(prim["attributes"])
            positions.append(read_accessor(gltf, binary, prim["attributes"]["POSITION"])[0])
            assert "COLOR_0" in prim["attributes"], node["name"]
            color, step = read_accessor(gltf, binary, prim["attributes"]["COLOR_0"])
            assert color.shape[1] in (3, 4)
            if color.shape[1] == 3:
                color = np.hstack([color, np.ones((len(color), 1))])
            colors.append(color)
            steps.append(step)
        nodes[node["name"]] = {"extras": node.get("extras", {}),
                               "position": np.vstack(positions), "color": np.vstack(colors),
                               "step": max(steps), "attributes": names}
    return nodes


# --- the Blender side -------------------------------------------------------------------


def baked_corners(obj, name=ATTR):
    """(corner positions in glTF's Y-up local space, the attribute per corner, linear)."""
    me = obj.data
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    lv = np.empty(len(me.loops), np.int64)
    me.loops.foreach_get("vertex_index", lv)
    p = co.reshape(-1, 3)[lv]
    yup = np.stack([p[:, 0], p[:, 2], -p[:, 1]], axis=1)
    a = me.color_attributes[name]
    values = np.empty(len(a.data) * 4, np.float32)
    a.data.foreach_get("color", values)
    values = values.reshape(-1, 4).astype(np.float64)
    if a.domain == "POINT":
        values = values[lv]
    return yup, values


def assert_matches(node, obj, decode, expected, tolerance, name=ATTR):
    """Every glTF vertex of ``node`` equals, within ``tolerance`` (per value), one corner of
    ``obj`` at the same position, and every corner is met by one vertex there: the vertices
    are matched by exact position (the exporter only swaps axes), then by colour.

    ``decode(color)`` -> (K, 4) what COLOR_0 means; ``expected(values)`` -> (K, 4) what it
    must equal; ``tolerance(color)`` -> (K, 4) allowed difference."""
    positions, values = baked_corners(obj, name)
    gl_pos = node["position"].astype(np.float32)
    keys = np.vstack([gl_pos, positions.astype(np.float32)])
    _, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.ravel()
    g_gl, g_bl = group[:len(gl_pos)], group[len(gl_pos):]
    assert set(g_gl) == set(g_bl), f"{obj.name}: positions differ"
    got, want = decode(node["color"]), expected(values)
    tol = tolerance(node["color"])
    for g in np.unique(g_gl):
        gi, bi = np.flatnonzero(g_gl == g), np.flatnonzero(g_bl == g)
        diff = np.abs(got[gi, None, :] - want[None, bi, :]) - tol[gi, None, :]  # (G, B, 4)
        ok = (diff <= 0).all(axis=2)
        assert ok.any(axis=1).all() and ok.any(axis=0).all(), (
            f"{obj.name} at {gl_pos[gi[0]]}: COLOR_0 {got[gi].round(6).tolist()} vs "
            f"{want[bi].round(6).tolist()}")


def unit_error(step):
    """Largest error of one stored value in 0…1 (half a step, or float32 rounding)."""
    return 0.5 * step + 2.0 ** -22


def check_clamp(node, obj, name=ATTR):
    assert_matches(node, obj, lambda c: c, lambda v: np.clip(v, 0.0, 1.0),
                   lambda c: np.full(c.shape, unit_error(node["step"])), name)


def check_scale(node, obj, factor):
    def decode(c):
        return np.hstack([c[:, :3] * factor, c[:, 3:]])

    def tolerance(c):
        t = np.full(c.shape, unit_error(node["step"]))
        t[:, :3] *= factor
        return t

    assert_matches(node, obj, decode, lambda v: np.clip(v, 0.0, None), tolerance)


def check_rgbm(node, obj):
    a = node["color"][:, 3]
    assert (a >= 1 / 255 - unit_error(node["step"])).all()
    np.testing.assert_allclose(a * 255, np.round(a * 255), atol=255 * unit_error(node["step"]))

    def decode(c):
        return np.hstack([c[:, :3] * c[:, 3:] * RGBM_RANGE, np.ones((len(c), 1))])

    def expected(v):
        return np.hstack([np.clip(v[:, :3], 0.0, RGBM_RANGE), np.ones((len(v), 1))])

    def tolerance(c):
        t = np.zeros(c.shape)
        t[:, :3] = c[:, 3:] * RGBM_RANGE * unit_error(node["step"])
        return t

    assert_matches(node, obj, decode, expected, tolerance)


def scene_state():
    """What an export must leave exactly as it was."""
    vl = bpy.context.view_layer
    objects = {}
    for o in bpy.data.objects:
        props = {}
        for k, v in o.items():
            if k in REGISTERED:
                continue
            props[k] = v.to_dict() if hasattr(v, "to_dict") else (
                v.to_list() if hasattr(v, "to_list") else v)
        objects[o.name] = {"props": props, "selected": o.select_get(view_layer=vl),
                           "hide_viewport": o.hide_viewport, "mode": o.mode}
    meshes = {}
    for m in bpy.data.meshes:
        colors = m.color_attributes
        meshes[m.name] = (mesh_state(m), colors.active_color_name, colors.default_color_name)
    return {"objects": objects, "meshes": meshes,
            "active": vl.objects.active.name if vl.objects.active else None,
            "scene_props": sorted(bpy.context.scene.keys()),
            "materials": sorted(m.name for m in bpy.data.materials),
            "mode": bpy.context.mode}


def assert_scene_same(before, after):
    assert after["objects"] == before["objects"]
    assert after["meshes"].keys() == before["meshes"].keys()
    for name, (state, active, default) in before["meshes"].items():
        a_state, a_active, a_default = after["meshes"][name]
        assert_same_state(state, a_state)
        assert (a_active, a_default) == (active, default), name
    for key in ("active", "scene_props", "materials", "mode"):
        assert after[key] == before[key], key


def baked_scene(**settings):
    """The emitter over the floor, baked; 2 stops up so that the floor has light both
    below and above 1 and the emitter (40) is above the RGBM range."""
    scene, floor, lamp = make_scene(**{"exposure": 2.0, **settings})
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    return scene, floor, lamp


def awkward_state(floor, lamp):
    """A selection, an active object and attribute state that the export must not keep:
    another colour attribute active, a dangling default colour name, the lamp selected."""
    me = floor.data
    gone = me.color_attributes.new("Gone", "BYTE_COLOR", "CORNER")
    me.color_attributes.default_color_name = gone.name
    me.color_attributes.remove(gone)  # 5.1+: the name stays set
    paint = me.color_attributes.new("Paint", "BYTE_COLOR", "POINT")
    paint.data.foreach_set("color", np.random.default_rng(3).random(len(paint.data) * 4))
    me.color_attributes.active_color_name = "Paint"
    me.attributes.active = me.attributes["position"]
    floor.select_set(False)
    lamp.select_set(True)
    bpy.context.view_layer.objects.active = lamp
    floor[export.SCALE_PROPERTY] = "the user's own"


def run_export(path, **kwargs):
    return bpy.ops.radiosity.export_gltf(filepath=str(path), **kwargs)


def export_fails(path, match, **kwargs):
    with pytest.raises(RuntimeError, match=match) as info:  # background: ERROR raises
        run_export(path, **kwargs)
    msg = str(info.value)
    assert "Traceback" not in msg and 'File "' not in msg, msg
    return msg


# --- the encodings ----------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["CLAMP", "SCALE", "RGBM"])
def test_color_0_is_the_bake_in_each_overbright_mode(mode, tmp_path):
    scene, floor, lamp = baked_scene()
    awkward_state(floor, lamp)
    rgb = np.vstack([baked_corners(o)[1][:, :3] for o in (floor, lamp)])
    assert (rgb < 1).any() and ((rgb > 1) & (rgb < RGBM_RANGE)).any()
    assert (rgb > RGBM_RANGE).any()
    before = scene_state()
    path = tmp_path / "scene.glb"
    assert run_export(path, overbright=mode) == {"FINISHED"}
    assert_scene_same(before, scene_state())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.glb"]
    umask = os.umask(0o022)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # like any new file

    nodes = exported_nodes(path)
    assert set(nodes) == {"Floor", "Emitter"}
    for node in nodes.values():
        assert node["step"] <= 1 / 255  # at least 8 bits per channel
        assert "COLOR_1" not in node["attributes"]  # only the bake: not "Paint"
    if mode == "SCALE":
        factors = {n["extras"][export.SCALE_PROPERTY] for n in nodes.values()}
        assert len(factors) == 1
        (factor,) = factors
        assert factor == pytest.approx(rgb.max(), rel=1e-6)  # the brightest becomes 1
        assert max(n["color"][:, :3].max() for n in nodes.values()) == pytest.approx(
            1.0, abs=unit_error(nodes["Floor"]["step"]))
    else:
        assert all(export.SCALE_PROPERTY not in n["extras"] for n in nodes.values())
    for obj in (floor, lamp):
        node = nodes[obj.name]
        if mode == "CLAMP":
            check_clamp(node, obj)
        elif mode == "SCALE":
            check_scale(node, obj, factor)
        else:
            check_rgbm(node, obj)


def test_byte_color_bake_ships_its_linear_values(tmp_path):
    """A byte bake is sRGB-encoded inside Blender; COLOR_0 is linear, what .color reads
    (CLAMP exports the attribute itself: nothing is out of range)."""
    scene, floor, lamp = baked_scene(data_type="BYTE_COLOR")
    assert floor.data.color_attributes[ATTR].data_type == "BYTE_COLOR"
    values = baked_corners(floor)[1]
    assert 0.05 < values[:, :3].min() and values[:, :3].max() <= 1.0
    for mode in ("CLAMP", "SCALE"):
        before = scene_state()
        path = tmp_path / f"{mode}.glb"
        assert run_export(path, overbright=mode) == {"FINISHED"}
        assert_scene_same(before, scene_state())
        nodes = exported_nodes(path)
        if mode == "CLAMP":
            check_clamp(nodes["Floor"], floor)
        else:
            check_scale(nodes["Floor"], floor, nodes["Floor"]["extras"][export.SCALE_PROPERTY])


@pytest.mark.parametrize("mode", ["CLAMP", "SCALE", "RGBM"])
def test_material_reading_the_bake_by_name_still_gets_the_encoding(mode, tmp_path):
    """A Color Attribute node that reads the bake by name into Base Color makes the
    exporter of 4.2-5.0 take that attribute whatever 'ACTIVE' says; COLOR_0 must still be
    the encoded values."""
    scene, floor, lamp = baked_scene()
    nt = floor.data.materials[0].node_tree
    bsdf = next(n for n in nt.nodes if n.type == "BSDF_PRINCIPLED")
    node = nt.nodes.new("ShaderNodeVertexColor")
    node.layer_name = ATTR
    nt.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    before = scene_state()
    path = tmp_path / "named.glb"
    if mode == "RGBM" and not export.has_name_mode(export.exporter_properties()):
        # 4.2 drops COLOR_0's alpha for an opaque material that reads it by name, and
        # RGBM's multiplier is there: refused, as the written file shows.
        export_fails(path, "leaves out COLOR_0's alpha", overbright=mode)
        assert_scene_same(before, scene_state())
        assert not list(tmp_path.iterdir())
        return
    assert run_export(path, overbright=mode) == {"FINISHED"}
    assert_scene_same(before, scene_state())
    nodes = exported_nodes(path)
    for obj in (floor, lamp):
        if mode == "CLAMP":
            check_clamp(nodes[obj.name], obj)
        elif mode == "SCALE":
            check_scale(nodes[obj.name], obj, nodes[obj.name]["extras"][export.SCALE_PROPERTY])
        else:
            check_rgbm(nodes[obj.name], obj)


def test_several_materials_and_an_empty_slot_all_carry_the_bake(tmp_path):
    """One primitive per material in glTF: each must carry the bake, also the faces of an
    empty material slot and of a material that does not use colour attributes."""
    scene, floor, lamp = baked_scene()
    me = floor.data
    me.materials.append(bpy.data.materials.new("Plain"))
    me.materials.append(None)
    slots = np.arange(len(me.polygons), dtype=np.int32) % 3
    me.polygons.foreach_set("material_index", slots)
    me.update()
    before = scene_state()
    for mode in ("SCALE", "RGBM"):
        path = tmp_path / f"{mode}.glb"
        assert run_export(path, overbright=mode) == {"FINISHED"}
        assert_scene_same(before, scene_state())
        gltf, _binary = read_glb(path)
        (mesh,) = [m for m in gltf["meshes"] if m["name"] == me.name]
        assert len(mesh["primitives"]) == 3
        node = exported_nodes(path)["Floor"]
        if mode == "SCALE":
            check_scale(node, floor, node["extras"][export.SCALE_PROPERTY])
        else:
            check_rgbm(node, floor)


def test_materials_reading_two_attributes_by_name(tmp_path):
    """Where the exporter can be told the attribute by name this exports fine; where it
    cannot (4.2) it is refused with a message, nothing written, scene unchanged."""
    scene, floor, lamp = baked_scene()
    me = floor.data
    me.color_attributes.new("Paint", "BYTE_COLOR", "CORNER")
    nt = me.materials[0].node_tree
    bsdf = next(n for n in nt.nodes if n.type == "BSDF_PRINCIPLED")
    for name, socket in ((ATTR, "Base Color"), ("Paint", "Emission Color")):
        node = nt.nodes.new("ShaderNodeVertexColor")
        node.layer_name = name
        if socket in bsdf.inputs:
            nt.links.new(node.outputs["Color"], bsdf.inputs[socket])
    before = scene_state()
    path = tmp_path / "two.glb"
    if export.has_name_mode(export.exporter_properties()):
        assert run_export(path, overbright="RGBM") == {"FINISHED"}
        check_rgbm(exported_nodes(path)["Floor"], floor)
    else:
        export_fails(path, "several color attributes", overbright="RGBM")
        assert not path.exists()
    assert_scene_same(before, scene_state())


def test_encoders_round_trip():
    rng = np.random.default_rng(0)
    rgba = np.ones((1000, 4))
    rgba[:, :3] = rng.random((1000, 3)) ** 3 * 12.0
    rgba[:3, :3] = [[0, 0, 0], [8, 8, 8], [1e-4, 0, 0]]
    enc = export.encode_rgbm(rgba)
    assert enc.min() >= 0.0 and enc.max() <= 1.0
    assert np.allclose(enc[:, 3] * 255, np.round(enc[:, 3] * 255), atol=1e-4)
    # 8-bit storage of the encoded rgb: error at most half a step of a·8.
    q = np.round(enc * 255) / 255
    err = np.abs(export.decode_rgbm(q) - np.minimum(rgba[:, :3], RGBM_RANGE))
    assert (err <= q[:, 3:] * RGBM_RANGE * (0.5 / 255) + 1e-6).all()
    factor = export.scale_factor([rgba[:500], rgba[500:]])
    assert factor == rgba[:, :3].max()
    scaled = export.encode_scale(rgba, factor)
    np.testing.assert_allclose(scaled[:, :3] * factor, rgba[:, :3], rtol=1e-6, atol=1e-6)
    assert export.scale_factor([np.zeros((4, 4))]) == 1.0
    np.testing.assert_array_equal(export.encode_clamp(rgba),
                                  np.clip(rgba, 0, 1).astype(np.float32))


# --- what goes in the file --------------------------------------------------------------


def test_only_the_bake_holders_are_exported(tmp_path):
    """A linked duplicate of the baked floor shares its mesh, so it gets a baked copy and
    is hidden: the copy is exported, the duplicate never (even when shown again), and
    neither is a mesh without the bake."""
    scene, floor, lamp = make_scene(exposure=2.0)
    twin = floor.copy()
    twin.name = "Twin"
    twin.location = (5, 0, 0)
    scene.collection.objects.link(twin)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    (copy,) = [o for o in bpy.data.objects if o.get(copies.COPY_TAG) == ATTR]
    assert copy.get(copies.SOURCE_TAG) == "Twin" and twin.get(copies.HIDDEN_TAG) == ATTR
    assert twin.data == floor.data and ATTR in twin.data.color_attributes
    assert copy.data.color_attributes[ATTR].domain == "CORNER"  # the object's own mesh
    bpy.ops.mesh.primitive_cube_add(location=(0, 5, 1))
    bystander = bpy.context.object
    bystander.name = "Bystander"
    bystander.data.color_attributes.new("Col", "FLOAT_COLOR", "CORNER")
    for shown in (False, True):
        twin.hide_viewport = not shown
        before = scene_state()
        path = tmp_path / f"shown_{shown}.glb"
        assert run_export(path, overbright="SCALE") == {"FINISHED"}
        assert_scene_same(before, scene_state())
        nodes = exported_nodes(path)
        assert set(nodes) == {"Floor", "Emitter", copy.name}
        factor = nodes[copy.name]["extras"][export.SCALE_PROPERTY]
        for obj in (floor, lamp, copy):
            check_scale(nodes[obj.name], obj, factor)
    lamp.hide_set(True)  # hidden by the user: left out (it cannot be selected)
    before = scene_state()
    path = tmp_path / "lamp_hidden.glb"
    assert run_export(path, overbright="CLAMP") == {"FINISHED"}
    assert_scene_same(before, scene_state())
    assert set(exported_nodes(path)) == {"Floor", copy.name}


def test_baked_copies_mode_exports_the_copies_only(tmp_path):
    scene, floor, lamp = baked_scene(output_mode="COPIES")
    made = {o.name: o for o in bpy.data.objects if o.get(copies.COPY_TAG) == ATTR}
    assert len(made) == 2 and floor.hide_viewport
    floor.hide_viewport = False  # shown again by hand: still the original, not the bake
    floor.data.color_attributes.new(ATTR, "FLOAT_COLOR", "CORNER")  # even with the name
    before = scene_state()
    path = tmp_path / "copies.glb"
    assert run_export(path, overbright="RGBM") == {"FINISHED"}
    assert_scene_same(before, scene_state())
    nodes = exported_nodes(path)
    assert set(nodes) == set(made)
    for name, obj in made.items():
        check_rgbm(nodes[name], obj)


def test_attribute_option_picks_the_bake(tmp_path):
    scene, floor, lamp = baked_scene(attribute_name="GI")
    path = tmp_path / "gi.glb"
    assert run_export(path, overbright="CLAMP") == {"FINISHED"}  # the scene's name
    assert set(exported_nodes(path)) == {"Floor", "Emitter"}
    scene.radiosity.attribute_name = ATTR  # the option overrides the scene's name
    assert run_export(path, attribute="GI", overbright="CLAMP") == {"FINISHED"}
    nodes = exported_nodes(path)
    for obj in (floor, lamp):
        check_clamp(nodes[obj.name], obj, "GI")
    export_fails(path, "(?i)nothing to export")  # no "RadiosityBake" anywhere


def test_export_from_edit_mode_returns_to_edit_mode(tmp_path):
    scene, floor, lamp = baked_scene()
    bpy.context.view_layer.objects.active = floor
    floor.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    path = tmp_path / "edit.glb"
    assert run_export(path, overbright="CLAMP") == {"FINISHED"}
    assert floor.mode == "EDIT" and bpy.context.mode == "EDIT_MESH"
    bpy.ops.object.mode_set(mode="OBJECT")
    check_clamp(exported_nodes(path)["Floor"], floor)


# --- errors -------------------------------------------------------------------------------


def test_nothing_holds_the_bake(tmp_path):
    make_scene()
    path = tmp_path / "none.glb"
    before = scene_state()
    export_fails(path, "(?i)nothing to export")
    assert not path.exists() and not list(tmp_path.iterdir())
    assert_scene_same(before, scene_state())
    baked_scene()
    export_fails(path, "(?i)nothing to export", attribute="NoSuchBake")
    assert not list(tmp_path.iterdir())


def test_failing_exporter_restores_everything_and_leaves_no_file(tmp_path, monkeypatch):
    scene, floor, lamp = baked_scene()
    awkward_state(floor, lamp)
    path = tmp_path / "out.glb"
    path.write_bytes(b"the previous export")
    seen = {}

    def failing_exporter(**options):  # half a file, then the exporter's own error
        with open(options["filepath"], "wb") as f:
            f.write(b"glTF partial")
        seen["selected"] = sorted(o.name for o in bpy.context.selected_objects)
        seen["render"] = [(o.name, o.data.color_attributes.default_color_name)
                          for o in (floor, lamp)]
        seen["scale"] = floor.get(export.SCALE_PROPERTY)
        raise RuntimeError("Error: Python: Traceback (most recent call last):\n"
                           '  File "exporter.py", line 1, in export\n'
                           "OSError: injected failure\n")

    monkeypatch.setattr(export, "_run_exporter", failing_exporter)
    before = scene_state()
    msg = export_fails(path, "injected failure", overbright="SCALE")
    assert "glTF export failed" in msg
    assert_scene_same(before, scene_state())
    assert path.read_bytes() == b"the previous export"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.glb"]
    # It failed with the export fully set up: only the holders selected, the encoded
    # attribute the default colour, the factor on the objects.
    assert seen["selected"] == ["Emitter", "Floor"]
    assert all(name != ATTR and name.startswith(ATTR) for _o, name in seen["render"])
    assert isinstance(seen["scale"], float) and seen["scale"] > 1


def test_bad_path_and_bad_values_are_messages(tmp_path):
    scene, floor, lamp = baked_scene()
    before = scene_state()
    export_fails(tmp_path / "missing" / "out.glb", "does not exist")
    assert not (tmp_path / "missing").exists()
    with pytest.raises(RuntimeError, match="(?i)no file name"):
        bpy.ops.radiosity.export_gltf(filepath="")
    assert_scene_same(before, scene_state())
    me = floor.data
    values = np.ones(len(me.loops) * 4, np.float32)
    values[5] = np.nan
    me.color_attributes[ATTR].data.foreach_set("color", values)
    before = scene_state()
    export_fails(tmp_path / "nan.glb", "NaN or infinite")
    assert_scene_same(before, scene_state())
    assert not list(tmp_path.iterdir())


# --- registration -------------------------------------------------------------------------


def test_menu_entry_comes_and_goes_with_the_add_on():
    menu = bpy.types.TOPBAR_MT_file_export
    assert export.menu_func in menu._dyn_ui_initialize()

    class Layout:  # what the entry draws: both operators, by their labels
        def __init__(self):
            self.drawn = []

        def operator(self, idname, text=""):
            self.drawn.append((idname, text))

    entry = type("Entry", (), {"layout": Layout()})()
    export.menu_func(entry, bpy.context)
    assert entry.layout.drawn == [("radiosity.export_gltf", "Radiosity Bake glTF (.glb)"),
                                  ("radiosity.export_fbx", "Radiosity Bake FBX (.fbx)")]
    assert export.RADIOSITY_OT_export_gltf.bl_label == "Radiosity Bake glTF (.glb)"
    assert export.RADIOSITY_OT_export_fbx.bl_label == "Radiosity Bake FBX (.fbx)"
    for op in (bpy.ops.radiosity.export_gltf, bpy.ops.radiosity.export_fbx):
        props = op.get_rna_type().properties
        assert props["overbright"].default == "SCALE"
        assert [i.identifier for i in props["overbright"].enum_items] == [
            "CLAMP", "SCALE", "RGBM"]
        assert "attribute" in props
    radiosity_addon.unregister()
    try:
        assert export.menu_func not in menu._dyn_ui_initialize()
        assert not hasattr(bpy.types, "RADIOSITY_OT_export_gltf")
        assert not hasattr(bpy.types, "RADIOSITY_OT_export_fbx")
    finally:
        radiosity_addon.register()
    assert menu._dyn_ui_initialize().count(export.menu_func) == 1


# --- FBX ----------------------------------------------------------------------------------
# The FBX path is lossless: the exporter writes the float32 colours (LINEAR) as doubles and
# the importer (LINEAR: a float attribute) reads them back into float32, so the first layer
# holds the encoded values bit for bit, and decoding them costs only float32 rounding.
FBX_REL = 1e-6  # relative error of a decoded value (a few float32 ulps)


def run_fbx_export(path, **kwargs):
    return bpy.ops.radiosity.export_fbx(filepath=str(path), **kwargs)


def fbx_export_fails(path, match, **kwargs):
    with pytest.raises(RuntimeError, match=match) as info:
        run_fbx_export(path, **kwargs)
    msg = str(info.value)
    assert "Traceback" not in msg and 'File "' not in msg, msg
    return msg


def corners(obj, name):
    """(corner positions in the mesh's own space, the colour attribute ``name`` per corner,
    linear float64)."""
    me = obj.data
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    lv = np.empty(len(me.loops), np.int64)
    me.loops.foreach_get("vertex_index", lv)
    a = me.color_attributes[name]
    values = np.empty(len(a.data) * 4, np.float32)
    a.data.foreach_get("color", values)
    values = values.reshape(-1, 4).astype(np.float64)
    if a.domain == "POINT":
        values = values[lv]
    return co.reshape(-1, 3)[lv].astype(np.float64), values


def import_fbx(path):
    """Object name -> {"position", "color" (colour layer 0 per corner), "layers" (names in
    file order), "props" (custom properties)} of the meshes of ``path``, imported into an
    empty file with linear float colours."""
    import addon_utils

    bpy.ops.wm.read_factory_settings(use_empty=True)
    if not _has_op("fbx"):  # the bundled add-on is off in the bpy module
        addon_utils.enable("io_scene_fbx", default_set=False)
    assert bpy.ops.import_scene.fbx(filepath=str(path), colors_type="LINEAR",
                                    use_custom_props=True) == {"FINISHED"}
    out = {}
    for obj in bpy.data.objects:
        assert obj.type == "MESH", obj.name  # nothing but the meshes is exported
        layers = [a.name for a in obj.data.color_attributes]
        assert layers, obj.name
        position, color = corners(obj, layers[0])
        out[obj.name] = {"position": position, "color": color, "layers": layers,
                         "props": {k: obj[k] for k in obj.keys() if k not in REGISTERED}}
    return out


def _has_op(name):
    try:
        getattr(bpy.ops.import_scene, name).get_rna_type()
    except Exception:  # noqa: BLE001 - not registered
        return False
    return True


def check_fbx(got, expected, mode, factor=1.0):
    """``got`` (one object of ``import_fbx``) is ``expected`` ((positions, values) of the
    bake) encoded with ``mode``: the same corners in the same order, the colour equal to
    the encoding bit for bit and, decoded, to the bake within FBX_REL."""
    position, values = expected
    assert got["position"].shape == position.shape
    np.testing.assert_allclose(got["position"], position, atol=1e-6)
    color = got["color"]
    if mode == "CLAMP":
        encoded, decoded = export.encode_clamp(values), color
        want = np.clip(values, 0.0, 1.0)
    elif mode == "SCALE":
        encoded = export.encode_scale(values, factor)
        decoded = np.hstack([color[:, :3] * factor, color[:, 3:]])
        want = np.clip(values, 0.0, None)
    else:
        encoded = export.encode_rgbm(values)
        decoded = color[:, :3] * color[:, 3:] * RGBM_RANGE
        want = np.clip(values[:, :3], 0.0, RGBM_RANGE)
        a = color[:, 3]
        assert (a >= 1 / 255 - 1e-7).all()
        np.testing.assert_allclose(a * 255, np.round(a * 255), atol=1e-4)
    np.testing.assert_array_equal(color.astype(np.float32), encoded)
    np.testing.assert_allclose(decoded, want, rtol=FBX_REL, atol=1e-7)


@pytest.mark.parametrize("mode", ["CLAMP", "SCALE", "RGBM"])
def test_fbx_first_color_layer_is_the_bake_in_each_overbright_mode(mode, tmp_path):
    scene, floor, lamp = baked_scene()
    awkward_state(floor, lamp)
    expected = {o.name: corners(o, ATTR) for o in (floor, lamp)}
    rgb = np.vstack([v[:, :3] for _p, v in expected.values()])
    assert (rgb < 1).any() and ((rgb > 1) & (rgb < RGBM_RANGE)).any()
    assert (rgb > RGBM_RANGE).any()
    before = scene_state()
    path = tmp_path / "scene.fbx"
    assert run_fbx_export(path, overbright=mode) == {"FINISHED"}
    assert_scene_same(before, scene_state())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.fbx"]
    umask = os.umask(0o022)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask

    got = import_fbx(path)
    assert set(got) == {"Floor", "Emitter"}
    for obj in got.values():
        assert obj["layers"][0] == ATTR  # the bake's own name, first
    assert "Paint" in got["Floor"]["layers"]  # the exporter ships every colour attribute
    factor = 1.0
    if mode == "SCALE":
        factors = {o["props"][export.SCALE_PROPERTY] for o in got.values()}
        assert len(factors) == 1
        (factor,) = factors
        assert factor == pytest.approx(rgb.max(), rel=1e-6)
        assert max(o["color"][:, :3].max() for o in got.values()) == 1.0
    else:
        assert all(export.SCALE_PROPERTY not in o["props"] for o in got.values())
    for obj_name, values in expected.items():
        check_fbx(got[obj_name], values, mode, factor)


def test_fbx_byte_color_bake_ships_its_linear_values(tmp_path):
    """CLAMP with nothing out of range exports the byte attribute itself: its linear
    values (what .color reads), not the sRGB bytes Blender stores."""
    scene, floor, lamp = baked_scene(data_type="BYTE_COLOR")
    expected = corners(floor, ATTR)
    assert 0.05 < expected[1][:, :3].min() and expected[1][:, :3].max() <= 1.0
    before = scene_state()
    path = tmp_path / "byte.fbx"
    assert run_fbx_export(path, overbright="CLAMP") == {"FINISHED"}
    assert_scene_same(before, scene_state())
    got = import_fbx(path)
    assert got["Floor"]["layers"] == [ATTR]
    check_fbx(got["Floor"], expected, "CLAMP")


def test_fbx_exports_only_the_bake_holders(tmp_path):
    """Baked copies: the copies go, not the hidden originals (even shown again and with the
    attribute's name), nor a mesh without the bake, nor the camera or lights."""
    scene, floor, lamp = baked_scene(output_mode="COPIES")
    made = {o.name: o for o in bpy.data.objects if o.get(copies.COPY_TAG) == ATTR}
    assert len(made) == 2
    floor.hide_viewport = False
    floor.data.color_attributes.new(ATTR, "FLOAT_COLOR", "CORNER")
    bpy.ops.mesh.primitive_cube_add(location=(0, 5, 1))
    bpy.context.object.data.color_attributes.new("Col", "FLOAT_COLOR", "CORNER")
    bpy.ops.object.light_add(type="POINT", location=(0, 0, 3))
    bpy.ops.object.camera_add(location=(0, -5, 2))
    for obj in bpy.context.view_layer.objects:
        obj.select_set(True)
    expected = {name: corners(o, ATTR) for name, o in made.items()}
    before = scene_state()
    path = tmp_path / "copies.fbx"
    assert run_fbx_export(path, overbright="RGBM") == {"FINISHED"}
    assert_scene_same(before, scene_state())
    got = import_fbx(path)
    assert set(got) == set(made)
    for name, values in expected.items():
        check_fbx(got[name], values, "RGBM")


def test_fbx_failing_exporter_restores_everything_and_leaves_no_file(tmp_path, monkeypatch):
    scene, floor, lamp = baked_scene()
    awkward_state(floor, lamp)
    path = tmp_path / "out.fbx"
    path.write_bytes(b"the previous export")
    seen = {}

    def failing_exporter(**options):
        with open(options["filepath"], "wb") as f:
            f.write(b"Kaydara FBX Binary  partial")
        seen["options"] = options
        seen["selected"] = sorted(o.name for o in bpy.context.selected_objects)
        seen["first"] = floor.data.color_attributes.active_color_name
        seen["scale"] = floor.get(export.SCALE_PROPERTY)
        raise RuntimeError("Error: Python: Traceback (most recent call last):\n"
                           '  File "export_fbx_bin.py", line 1, in save\n'
                           "OSError: injected failure\n")

    monkeypatch.setattr(export, "_run_fbx_exporter", failing_exporter)
    before = scene_state()
    msg = fbx_export_fails(path, "injected failure", overbright="SCALE")
    assert "FBX export failed" in msg
    assert_scene_same(before, scene_state())
    assert path.read_bytes() == b"the previous export"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.fbx"]
    assert seen["selected"] == ["Emitter", "Floor"]
    assert seen["first"] == ATTR  # the encoded values under the bake's name, active
    assert isinstance(seen["scale"], float) and seen["scale"] > 1
    options = seen["options"]
    assert options["colors_type"] == "LINEAR" and options["use_custom_props"] is True
    assert options["prioritize_active_color"] is True and options["use_selection"] is True


def test_fbx_wrong_first_layer_is_refused(tmp_path, monkeypatch):
    """The written file is checked: an exporter that puts another colour attribute first
    (here: told not to prioritise the active one) is an error, and nothing is written."""
    scene, floor, lamp = baked_scene()
    real = export._run_fbx_exporter
    monkeypatch.setattr(export, "_run_fbx_exporter",
                        lambda **o: real(**{**o, "prioritize_active_color": False}))
    before = scene_state()
    path = tmp_path / "wrong.fbx"
    fbx_export_fails(path, "did not write the bake as the first color layer",
                     overbright="SCALE")
    assert_scene_same(before, scene_state())
    assert not list(tmp_path.iterdir())


def test_fbx_exporter_without_linear_colors_is_refused(tmp_path, monkeypatch):
    """All supported versions have colors_type='LINEAR'; one without it cannot carry the
    linear bake (sRGB or none) and is refused before the scene is touched."""
    scene, floor, lamp = baked_scene()
    real = export.fbx_exporter_properties
    monkeypatch.setattr(export, "fbx_exporter_properties",
                        lambda: {k: v for k, v in real().items() if k != "colors_type"})
    before = scene_state()
    path = tmp_path / "old.fbx"
    fbx_export_fails(path, "cannot write linear vertex colors")
    assert_scene_same(before, scene_state())
    assert not list(tmp_path.iterdir())
    monkeypatch.undo()
    fbx_export_fails(path, "(?i)nothing to export", attribute="NoSuchBake")
    fbx_export_fails(tmp_path / "missing" / "out.fbx", "does not exist")
    assert not list(tmp_path.iterdir())
