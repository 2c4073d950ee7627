"""The add-on inside bpy: registration, properties, bake/clear operators, the bake session
(modal steps, preview, cancel), Edit Mode."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import emission_material  # noqa: E402

import radiosity_addon  # noqa: E402
from radiosity_addon.blender.properties import core_settings, set_core_settings  # noqa: E402
from radiosity_addon.core.settings import BakeSettings  # noqa: E402

ATTR = "RadiosityBake"


FAST = dict(hemicube_resolution=16, light_samples=8, gather_rays=16, max_element_size=0.25,
            refinement_passes=0)


@pytest.fixture(scope="module")
def addon():
    radiosity_addon.register()
    yield radiosity_addon
    radiosity_addon.unregister()


def _diffuse_material(name="Floor", color=(0.8, 0.8, 0.8)):
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    mat.diffuse_color = (*color, 1.0)
    return mat


def make_scene(**settings):
    """Emissive quad facing down 1.5 m above a 4 m floor; world black."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")
    scene.world.color = (0, 0, 0)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=4)
    floor = bpy.context.object
    floor.name = "Floor"
    floor.data.materials.append(_diffuse_material())
    bpy.ops.mesh.primitive_plane_add(size=1, location=(0, 0, 1.5), rotation=(math.pi, 0, 0))
    lamp = bpy.context.object
    lamp.name = "Emitter"
    lamp.data.materials.append(emission_material())
    for key, value in {**FAST, **settings}.items():
        setattr(scene.radiosity, key, value)
    bpy.ops.object.select_all(action="DESELECT")
    floor.select_set(True)
    bpy.context.view_layer.objects.active = floor
    return scene, floor, lamp


_ATTR_LAYOUT = {
    "FLOAT_COLOR": ("color", 4, float), "BYTE_COLOR": ("color", 4, float),
    "FLOAT_VECTOR": ("vector", 3, float), "FLOAT2": ("vector", 2, float),
    "FLOAT": ("value", 1, float), "INT": ("value", 1, np.int32),
    "INT8": ("value", 1, np.int32), "INT32_2D": ("value", 2, np.int32),
    "BOOLEAN": ("value", 1, bool), "QUATERNION": ("value", 4, float),
}


def attr_data(mesh, name):
    a = mesh.attributes[name]
    layout = _ATTR_LAYOUT.get(a.data_type)
    if layout is None:
        return None
    key, width, dtype = layout
    buf = np.empty(len(a.data) * width, dtype)
    a.data.foreach_get(key, buf)
    return buf


def mesh_state(mesh):
    """Everything about a mesh's attributes that a cancelled bake must leave unchanged."""
    colors = mesh.color_attributes
    return {
        "names": [(a.name, a.domain, a.data_type) for a in mesh.attributes],
        "active": mesh.attributes.active.name if mesh.attributes.active else None,
        "active_index": mesh.attributes.active_index,
        "active_color": colors.active_color_name,
        "active_color_index": colors.active_color_index,
        "render_color_index": colors.render_color_index,
        "data": {a.name: attr_data(mesh, a.name) for a in mesh.attributes},
    }


def assert_same_state(before, after):
    assert after["names"] == before["names"]
    for key in ("active", "active_index", "active_color", "active_color_index",
                "render_color_index"):
        assert after[key] == before[key], key
    for name, data in before["data"].items():
        if data is not None:
            np.testing.assert_array_equal(after["data"][name], data, err_msg=name)


def floor_colors(floor, name=ATTR):
    a = floor.data.color_attributes[name]
    buf = np.empty(len(a.data) * 4)
    a.data.foreach_get("color", buf)
    return buf.reshape(-1, 4)


# --- registration -----------------------------------------------------------------------


def _trace():
    from radiosity_addon.blender import operators, panels, properties

    classes = properties.CLASSES + operators.CLASSES + panels.CLASSES
    return {
        "scene_prop": "radiosity" in bpy.types.Scene.bl_rna.properties,
        "object_prop": "radiosity" in bpy.types.Object.bl_rna.properties,
        "scene_attr": hasattr(bpy.types.Scene, "radiosity"),
        "classes": [c.__name__ for c in classes if c.is_registered],
        "types": [n for n in dir(bpy.types) if n.startswith("RADIOSITY_")],
        "cli": radiosity_addon._cli_handle is not None,
    }


def test_register_unregister_twice_leaves_no_trace(capfd):
    from radiosity_addon.blender import cli

    radiosity_addon.unregister()  # in case another module left it registered
    clean = _trace()
    assert clean == {"scene_prop": False, "object_prop": False, "scene_attr": False,
                     "classes": [], "types": [], "cli": False}
    for _ in range(2):
        radiosity_addon.register()
        t = _trace()
        assert t["scene_prop"] and t["object_prop"] and t["cli"]
        assert "RADIOSITY_OT_bake" in t["classes"] and "RADIOSITY_PT_render" in t["classes"]
        assert hasattr(bpy.ops.radiosity, "bake")
        radiosity_addon.unregister()
        assert _trace() == clean
    # The CLI command id is free again: registering it does not warn about a duplicate.
    capfd.readouterr()
    handle = bpy.utils.register_cli_command(cli.NAME, lambda argv: 0)
    bpy.utils.unregister_cli_command(handle)
    captured = capfd.readouterr()
    assert "already" not in (captured.err + captured.out).lower()


def test_every_core_setting_has_a_property(addon):
    scene = bpy.data.scenes.new("fresh defaults")  # other tests change the current one
    props = scene.radiosity
    for f in dataclasses.fields(BakeSettings):
        assert hasattr(props, f.name), f"scene.radiosity lacks {f.name}"
    assert core_settings(props) == BakeSettings()  # same defaults as the core

    props.hemicube_resolution = 32
    props.convergence = 0.01
    props.smoothing_passes = 2
    props.crease_angle = math.radians(40)
    s = core_settings(props)
    assert (s.hemicube_resolution, s.convergence, s.smoothing_passes) == (32, 0.01, 2)
    assert s.crease_angle == pytest.approx(math.radians(40), rel=1e-6)
    set_core_settings(props, BakeSettings())
    assert core_settings(props) == BakeSettings()
    bpy.data.scenes.remove(scene)


def test_panel_and_object_properties(addon):
    obj_props = bpy.types.Object.bl_rna.properties["radiosity"].fixed_type
    names = set(obj_props.properties.keys())
    assert {"contributes_light", "casts_shadows", "receives_bake"} <= names
    props = bpy.context.scene.radiosity
    assert props.attribute_name == ATTR
    assert props.output_mode == "ATTRIBUTE" and props.data_type == "FLOAT_COLOR"
    for panel in ("RADIOSITY_PT_render", "RADIOSITY_PT_view3d", "RADIOSITY_PT_object"):
        assert hasattr(bpy.types, panel)
    for sub in ("quality", "meshing", "convergence", "output"):
        assert getattr(bpy.types, f"RADIOSITY_PT_render_{sub}").bl_parent_id == (
            "RADIOSITY_PT_render")


# --- bake operator ----------------------------------------------------------------------


def test_blocking_bake_writes_attribute(addon):
    scene, floor, lamp = make_scene()
    result = bpy.ops.radiosity.bake()
    assert result == {"FINISHED"}
    colors = floor.data.color_attributes
    assert ATTR in colors and colors[ATTR].domain == "CORNER"
    assert colors.active_color_name == ATTR
    assert not any(n.endswith("_preview") for n in floor.data.attributes.keys())
    rgb = floor_colors(floor)[:, :3]
    assert np.isfinite(rgb).all() and rgb.max() > 0
    # lit from above: the floor's centre is brighter than its corners
    assert rgb.max() > 1.5 * rgb.min()


def test_invoke_in_background_runs_to_completion(addon):
    scene, floor, _lamp = make_scene(data_type="BYTE_COLOR")
    assert bpy.app.background
    assert bpy.ops.radiosity.bake("INVOKE_DEFAULT") == {"FINISHED"}
    assert floor.data.color_attributes[ATTR].data_type == "BYTE_COLOR"


def test_bake_error_reports_and_leaves_scene_unchanged(addon):
    scene, floor, lamp = make_scene()
    bpy.data.objects.remove(lamp)
    scene.radiosity.include_world = False
    before = mesh_state(floor.data)
    with pytest.raises(RuntimeError) as info:  # background: an ERROR report raises
        bpy.ops.radiosity.bake()
    assert "Traceback" not in str(info.value)
    assert_same_state(before, mesh_state(floor.data))


def test_nothing_to_bake(addon):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with pytest.raises(RuntimeError, match="(?i)nothing to bake"):
        bpy.ops.radiosity.bake()


def test_clear_removes_the_bake(addon):
    scene, floor, _lamp = make_scene()
    floor.data.color_attributes.new("Col", "BYTE_COLOR", "POINT")
    bpy.ops.radiosity.bake()
    assert ATTR in floor.data.color_attributes
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert ATTR not in floor.data.color_attributes
    assert "Col" in floor.data.color_attributes


# --- the session as the modal operator drives it ----------------------------------------


def test_session_steps_preview_and_cancel_restore_exactly(addon):
    from radiosity_addon.blender.session import BakeSession

    scene, floor, lamp = make_scene()
    me = floor.data
    # An earlier bake and a hand-painted attribute, neither active for the viewport.
    rng = np.random.default_rng(1)
    old = me.color_attributes.new(ATTR, "FLOAT_COLOR", "CORNER")
    old.data.foreach_set("color", rng.random(len(old.data) * 4))
    paint = me.color_attributes.new("Paint", "BYTE_COLOR", "POINT")
    paint.data.foreach_set("color", rng.random(len(paint.data) * 4))
    me.color_attributes.active_color = paint
    me.color_attributes.render_color_index = 0
    me.attributes.active = me.attributes["position"]
    before = {m.name: mesh_state(m) for m in (floor.data, lamp.data)}

    session = BakeSession.from_context(bpy.context)
    session.start()
    preview = session.preview_name
    assert preview and preview != ATTR
    done = False
    for _ in range(3):
        done = session.step(0.02)
        session.update_preview()
        assert me.color_attributes.active_color_name == preview
        p = session.progress
        assert 0.0 <= p.fraction <= 1.0 and p.unshot_fraction >= 0.0
        assert "shots" in session.status_text()
        if done:
            break
    assert preview in me.attributes
    session.cancel()
    for mesh in (floor.data, lamp.data):
        assert_same_state(before[mesh.name], mesh_state(mesh))
    assert session.state == "CANCELLED"
    session.cancel()  # idempotent


def test_session_finish_replaces_preview_with_final(addon):
    from radiosity_addon.blender.session import BakeSession

    scene, floor, _lamp = make_scene()
    session = BakeSession.from_context(bpy.context)
    session.start()
    while not session.step(0.05):
        session.update_preview()
    summary = session.finish()
    names = floor.data.attributes.keys()
    assert ATTR in names and session.preview_name not in names
    assert floor.data.color_attributes.active_color_name == ATTR
    assert summary.objects >= 1 and summary.elements > 0 and summary.seconds > 0
    assert "elements" in summary.message()


def test_session_cancel_during_blocking_run(addon):
    from radiosity_addon.blender.session import BakeSession
    from radiosity_addon.core.errors import BakeCancelled

    scene, floor, _lamp = make_scene()
    before = mesh_state(floor.data)
    session = BakeSession.from_context(bpy.context)
    with pytest.raises(BakeCancelled):
        session.run(lambda s: False, budget_seconds=0.01)
    assert_same_state(before, mesh_state(floor.data))


# --- Edit Mode --------------------------------------------------------------------------


def test_bake_in_edit_mode_uses_edits_and_survives(addon):
    import bmesh

    scene, floor, _lamp = make_scene()
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(floor.data)
    bm.verts.ensure_lookup_table()
    for v in bm.verts:  # unflushed edit: the whole floor moves 0.5 m up
        v.co.z += 0.5
    bmesh.update_edit_mesh(floor.data)
    assert floor.mode == "EDIT"

    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert floor.mode == "EDIT" and bpy.context.mode == "EDIT_MESH"
    bpy.ops.object.mode_set(mode="OBJECT")  # leaving Edit Mode must keep the attribute
    assert ATTR in floor.data.color_attributes
    assert len(floor.data.color_attributes[ATTR].data) == len(floor.data.loops)
    z = np.empty(len(floor.data.vertices) * 3)
    floor.data.vertices.foreach_get("co", z)
    assert np.allclose(z.reshape(-1, 3)[:, 2], 0.5)  # the edit itself was kept
    assert floor_colors(floor)[:, :3].max() > 0


def test_session_cancel_in_edit_mode_returns_to_edit_mode(addon):
    from radiosity_addon.blender.session import BakeSession

    scene, floor, _lamp = make_scene()
    before = mesh_state(floor.data)
    bpy.ops.object.mode_set(mode="EDIT")
    session = BakeSession.from_context(bpy.context)
    session.start()
    assert floor.mode == "OBJECT"  # baking happens on the flushed mesh
    session.step(0.02)
    session.update_preview()
    session.cancel()
    assert floor.mode == "EDIT"
    bpy.ops.object.mode_set(mode="OBJECT")
    assert_same_state(before, mesh_state(floor.data))


# --- output modes, scope, re-baking -----------------------------------------------------


def test_baked_copies_then_rebake_then_clear(addon):
    scene, floor, lamp = make_scene(output_mode="COPIES")
    floor_state = mesh_state(floor.data)
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    coll = bpy.data.collections[scene.radiosity.copies_collection]
    copies = list(coll.objects)
    assert copies and all(ATTR in o.data.color_attributes for o in copies)
    assert_same_state(floor_state, mesh_state(floor.data))  # originals untouched...
    assert floor.hide_viewport  # ...but hidden behind their copies
    floor_copy = next(o for o in copies if o.get("radiosity_source") == "Floor")
    assert list(floor_copy.data.materials) == list(floor.data.materials)  # its own
    scene.radiosity.preview_material = True  # opt-in: an emission preview material
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    copies = list(bpy.data.collections[scene.radiosity.copies_collection].objects)
    floor_copy = next(o for o in copies if o.get("radiosity_source") == "Floor")
    slot = floor_copy.material_slots[0]
    assert slot.link == "OBJECT" and slot.material.name.startswith("RadiosityBake Preview")
    # on top of its own: the mesh (what exporters read) and the original keep theirs
    assert list(floor_copy.data.materials) == list(floor.data.materials)
    assert not floor.data.materials[0].name.startswith("RadiosityBake")

    # Baking again uses the originals (not the copies) and replaces the copies.
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    again = list(bpy.data.collections[scene.radiosity.copies_collection].objects)
    assert len(again) == len(copies)
    assert {o.get("radiosity_source") for o in again} == {"Floor", "Emitter"}  # no copies
    assert len([o for o in bpy.data.objects if o.get("radiosity_bake_copy")]) == len(copies)

    # An attribute bake replaces the copies and shows the originals again.
    scene.radiosity.output_mode = "ATTRIBUTE"
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert not floor.hide_viewport
    assert ATTR in floor.data.color_attributes
    assert not [o for o in bpy.data.objects if o.get("radiosity_bake_copy")]

    scene.radiosity.output_mode = "COPIES"
    bpy.ops.radiosity.bake()
    assert bpy.ops.radiosity.clear() == {"FINISHED"}
    assert not [o for o in bpy.data.objects if o.get("radiosity_bake_copy")]
    assert not floor.hide_viewport and not floor.hide_render


def test_selected_scope_bakes_only_selection_in_the_light_of_the_scene(addon):
    scene, floor, lamp = make_scene()
    # A blocker between the lamp and the floor's centre; not selected, so not baked,
    # but it must still cast its shadow.
    bpy.ops.mesh.primitive_plane_add(size=0.6, location=(0, 0, 0.75))
    blocker = bpy.context.object
    blocker.name = "Blocker"
    bpy.ops.object.select_all(action="DESELECT")
    floor.select_set(True)
    bpy.context.view_layer.objects.active = floor
    scene.radiosity.scope = "SELECTED"
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    assert ATTR in floor.data.color_attributes
    assert ATTR not in blocker.data.color_attributes
    assert ATTR not in lamp.data.color_attributes
    # The floor straight under the blocker is darker than the floor beside it.
    me = floor.data
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    loop_v = np.empty(len(me.loops), np.int64)
    me.loops.foreach_get("vertex_index", loop_v)
    r = np.linalg.norm(co[loop_v, :2], axis=1)
    lum = floor_colors(floor)[:, :3].mean(axis=1)
    centre, ring = lum[r < 0.1].mean(), lum[(r > 0.6) & (r < 0.8)].mean()
    assert centre < ring


def test_exposure_is_in_stops(addon):
    scene, floor, _lamp = make_scene()
    bpy.ops.radiosity.bake()
    base = floor_colors(floor)[:, :3].copy()
    scene.radiosity.exposure = 1.0
    bpy.ops.radiosity.bake()
    np.testing.assert_allclose(floor_colors(floor)[:, :3], 2.0 * base, rtol=1e-4, atol=1e-6)


# --- the real interactive operator in a real Blender (Xvfb) ------------------------------

MODAL_SCRIPT = r'''
import json, math, os, sys, time
repo, out, scenario = sys.argv[sys.argv.index("--") + 1:][:3]
sys.path.insert(0, repo)
import bpy
import radiosity_addon
radiosity_addon.register()
from radiosity_addon.blender.operators import RADIOSITY_OT_bake

bpy.context.preferences.view.show_splash = False
for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
scene = bpy.context.scene
scene.world.color = (0, 0, 0)
bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=4)
floor = bpy.context.object
floor_name = floor.name
bpy.ops.mesh.primitive_plane_add(size=1, location=(0, 0, 1.5), rotation=(math.pi, 0, 0))
lamp = bpy.context.object
mat = bpy.data.materials.new("Light")
if mat.node_tree is None:
    mat.use_nodes = True
nt = mat.node_tree
nt.nodes.clear()
em = nt.nodes.new("ShaderNodeEmission")
em.inputs["Strength"].default_value = 10
o = nt.nodes.new("ShaderNodeOutputMaterial")
nt.links.new(em.outputs[0], o.inputs[0])
lamp.data.materials.append(mat)
me = floor.data
me.color_attributes.new("Paint", "BYTE_COLOR", "POINT")
bpy.ops.ed.undo_push(message="scene built")
p = scene.radiosity
if scenario == "cancel":  # slow enough to be cancelled mid-way
    p.hemicube_resolution, p.gather_rays, p.light_samples = 128, 4096, 256
    p.max_element_size, p.convergence = 0.05, 1e-6
else:
    p.hemicube_resolution, p.gather_rays, p.light_samples = 16, 16, 8
    p.max_element_size = 0.25


def view3d():
    win = bpy.context.window_manager.windows[0]
    area = next(a for a in win.screen.areas if a.type == "VIEW_3D")
    return win, area, next(r for r in area.regions if r.type == "WINDOW")


def state():
    sh = view3d()[1].spaces.active.shading
    return {"attrs": sorted(me.attributes.keys()),
            "active_color": me.color_attributes.active_color_name,
            "render": me.color_attributes.render_color_index,
            "shading": [sh.type, sh.color_type, sh.light],
            "running": RADIOSITY_OT_bake._running,
            "status": bpy.context.workspace.name}


log = {"events": []}
t0 = [0.0]
sent = [False]


def start():
    log["before"] = state()
    win, area, region = view3d()
    with bpy.context.temp_override(window=win, area=area, region=region):
        log["invoke"] = sorted(bpy.ops.radiosity.bake("INVOKE_DEFAULT"))
    log["after_invoke"] = state()
    t0[0] = time.time()
    bpy.app.timers.register(watch, first_interval=0.2)


def watch():
    s = state()
    log["events"].append(s)
    if scenario == "cancel" and not sent[0] and any(a.endswith("_preview") for a in s["attrs"]):
        sent[0] = True
        log["at_cancel"] = s
        win = bpy.context.window_manager.windows[0]
        win.event_simulate(type="ESC", value="PRESS")
        win.event_simulate(type="ESC", value="RELEASE")
        return 0.5
    if not s["running"] or time.time() - t0[0] > 120:
        log["final"] = s
        if scenario == "finish":  # one undo step takes the whole bake back
            win, area, region = view3d()
            with bpy.context.temp_override(window=win, area=area, region=region):
                bpy.ops.ed.undo()
            global me
            me = bpy.data.objects[floor_name].data
            log["after_undo"] = state()
        with open(out, "w") as f:
            json.dump(log, f)
        bpy.ops.wm.quit_blender()
        return None
    return 0.2


bpy.app.timers.register(start, first_interval=1.0)
'''


@pytest.mark.blender_binary
@pytest.mark.parametrize("scenario", ["finish", "cancel"])
def test_modal_bake_in_real_blender(real_blender, tmp_path, scenario):
    import json
    import os
    import subprocess

    script = tmp_path / "modal.py"
    script.write_text(MODAL_SCRIPT)
    out = tmp_path / "log.json"
    repo = str(__import__("pathlib").Path(__file__).resolve().parents[2])
    env = dict(os.environ, TMPDIR=str(tmp_path))
    proc = subprocess.run(
        [str(real_blender), "--xvfb", "blender", "--factory-startup", "--enable-event-simulate",
         "--python", str(script), "--", repo, str(out), scenario],
        capture_output=True, text=True, timeout=300, env=env,
    )
    assert out.is_file(), proc.stdout[-3000:] + proc.stderr[-3000:]
    log = json.loads(out.read_text())
    before, final = log["before"], log["final"]
    assert log["invoke"] == ["RUNNING_MODAL"]
    assert log["after_invoke"]["running"]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    if scenario == "finish":
        assert "RadiosityBake" in final["attrs"]
        assert not any(a.endswith("_preview") for a in final["attrs"])
        assert final["active_color"] == "RadiosityBake"
        assert final["shading"][1:] == ["VERTEX", "FLAT"] or final["shading"][1] == "ATTRIBUTE"
        assert "Radiosity baked" in proc.stdout
        undone = log["after_undo"]
        assert undone["attrs"] == before["attrs"], undone
        assert undone["active_color"] == before["active_color"]
    else:
        assert "at_cancel" in log, "no preview appeared before the bake ended"
        assert log["at_cancel"]["active_color"].endswith("_preview")
        for key in ("attrs", "active_color", "render", "shading"):
            assert final[key] == before[key], key
        assert not final["running"]


def test_attribute_rebake_with_linked_duplicate_keeps_one_copy(addon):
    scene, floor, _lamp = make_scene()
    twin = floor.copy()  # shares floor's mesh: it can only get a baked copy
    twin.name = "Twin"
    twin.location = (5, 0, 0)
    scene.collection.objects.link(twin)
    for _ in range(2):
        assert bpy.ops.radiosity.bake() == {"FINISHED"}
        copies = [o for o in bpy.data.objects if o.get("radiosity_bake_copy")]
        assert [o.get("radiosity_source") for o in copies] == ["Twin"]
        assert twin.hide_viewport and not floor.hide_viewport
        assert ATTR in floor.data.color_attributes


def test_summary_carries_structured_warnings_and_stats(addon):
    """The warnings reach scripts as items (kind, subject, text) and the core's figures
    with them; a twin that shares the floor's mesh is baked as a copy without a leftover
    'not written in place' warning."""
    import json

    from radiosity_addon.blender import report
    from radiosity_addon.blender.session import BakeSession

    scene, floor, _lamp = make_scene()
    me = bpy.data.meshes.new("Dots")
    me.from_pydata([(0, 0, 0), (1, 0, 0)], [], [])
    scene.collection.objects.link(bpy.data.objects.new("Dots", me))
    twin = floor.copy()
    twin.name = "Twin"
    twin.location = (5, 0, 0)
    scene.collection.objects.link(twin)
    summary = BakeSession.from_context(bpy.context).run()
    kinds = sorted({w.kind for w in summary.warnings})
    assert kinds == [report.COPY, report.SKIPPED], summary.warnings
    (skipped,) = [w for w in summary.warnings if w.kind == report.SKIPPED]
    assert skipped.subject == "Dots" and "no faces" in str(skipped)
    assert not any("not written in place" in w.text for w in summary.warnings)
    data = json.loads(json.dumps(summary.as_dict()))
    assert {"kind": "skipped", "subject": "Dots", "text": skipped.text} in data["warnings"]
    assert data["stats"]["rays"] > 0 and data["stats"]["elements"] == summary.elements
    # the twin's copy is its own mesh with the corner values: no second gather at all
    assert "element_gather_points" not in data["stats"]
    assert floor.data.name in data["written"] and f"Twin_{ATTR}" in data["written"]


def test_status_bar_shows_percentage_and_time_left(addon):
    from radiosity_addon.blender.session import BakeSession

    make_scene(gather_rays=64, light_samples=16)
    # a dense floor: its final gather runs in many chunks
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=70, y_subdivisions=70, size=3,
                                    location=(0, 0, 0.01))
    session = BakeSession.from_context(bpy.context)
    session.start()
    seen = []
    while not session.step(0.01):
        p = session.progress
        seen.append((p.stage, p.fraction, p.remaining, session.status_text()))
    session.finish()
    fractions = [f for _, f, _, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] > 0.7
    gathering = [(r, text) for stage, _, r, text in seen if stage == "gathering" and r]
    assert gathering, seen  # the longest stage says how long it still needs
    assert all(r > 0 and "left" in text and "%" in text for r, text in gathering)


def test_a_needed_copy_keeps_what_a_pipeline_needs(addon):
    """A linked duplicate cannot hold its own bake in place: its copy is its own mesh
    (quads, UV map, materials), with its parent and custom properties, the bake as a
    corner attribute; Copy Mesh: Refined Mesh gives the element mesh instead."""
    scene, floor, _lamp = make_scene()
    rig = bpy.data.objects.new("Rig", None)
    scene.collection.objects.link(rig)
    twin = floor.copy()
    twin.name = "Twin"
    twin.location = (5, 0, 0)
    twin["asset_id"] = 42
    scene.collection.objects.link(twin)
    twin.parent = rig
    bpy.context.view_layer.update()
    where = twin.matrix_world.copy()
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    (copy,) = [o for o in bpy.data.objects if o.get("radiosity_source") == "Twin"]
    me = copy.data
    assert len(me.polygons) == len(twin.data.polygons) and me.polygons[0].loop_total == 4
    assert [uv.name for uv in me.uv_layers] == [uv.name for uv in twin.data.uv_layers] != []
    assert list(me.materials) == list(twin.data.materials)
    assert copy.parent == rig and copy["asset_id"] == 42
    assert set(twin.users_collection) <= set(copy.users_collection)  # where its source is
    assert np.allclose(np.array(copy.matrix_world), np.array(where))
    assert me.color_attributes[ATTR].domain == "CORNER"
    assert me.color_attributes.active_color_name == ATTR
    # the same light as the floor would get there: the twin stands in the open, lit
    vals = np.empty(len(me.loops) * 4, np.float32)
    me.attributes[ATTR].data.foreach_get("color", vals)
    assert vals.reshape(-1, 4)[:, :3].max() > 0
    scene.radiosity.copies_topology = "REFINED"
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    (copy,) = [o for o in bpy.data.objects if o.get("radiosity_source") == "Twin"]
    assert copy.data.color_attributes[ATTR].domain == "POINT"
    assert len(copy.data.polygons) > 2 * len(twin.data.polygons)  # the element mesh


def test_apply_modifiers_then_bake_puts_the_light_in_place(addon):
    scene, floor, lamp = make_scene()
    sub = floor.modifiers.new("Subdivision", "SUBSURF")
    sub.levels = sub.render_levels = 1
    twin = lamp.copy()  # shares the emitter's mesh: keeps its modifier, gets a copy
    twin.name = "Twin lamp"
    twin.location = (3, 0, 1.5)
    scene.collection.objects.link(twin)
    twin.modifiers.new("Subdivision", "SUBSURF").levels = 1
    bpy.context.view_layer.update()
    loops = len(floor.evaluated_get(bpy.context.evaluated_depsgraph_get()).data.loops)
    assert loops > len(floor.data.loops)
    assert bpy.ops.radiosity.apply_and_bake() == {"FINISHED"}
    assert not floor.modifiers and len(floor.data.loops) == loops  # applied
    assert ATTR in floor.data.color_attributes  # the light is in the floor itself
    copies = [o.get("radiosity_source") for o in bpy.data.objects if o.get("radiosity_bake_copy")]
    assert "Floor" not in copies and "Twin lamp" in copies
    assert twin.modifiers  # shared mesh: left as it was


def test_without_embree_the_report_says_the_bake_was_slow(addon):
    """Where no embreex wheel exists, Blender's BVH casts the rays one at a time: the bake
    still works and its report says why it took long."""
    from radiosity_addon.blender import report
    from radiosity_addon.blender.session import BakeSession
    from radiosity_addon.core.raycast import BVHEngine

    make_scene(light_samples=2, gather_rays=4, hemicube_resolution=8, convergence=0.05)
    summary = BakeSession.from_context(
        bpy.context, engine_factory=lambda corners, threads, indexed=None: BVHEngine(corners)
    ).run()
    assert summary.stats["ray_engine"] == BVHEngine.name
    (slow,) = [w for w in summary.warnings if w.kind == report.ENGINE]
    assert "Embree" in slow.text and "slower" in slow.text
    plain = BakeSession.from_context(bpy.context).run()
    assert not [w for w in plain.warnings if w.kind == report.ENGINE]


def test_the_operator_leaves_its_summary_for_scripts(addon):
    import json

    scene, floor, _lamp = make_scene()
    assert "radiosity_last_bake" not in scene
    assert bpy.ops.radiosity.bake() == {"FINISHED"}
    done = json.loads(scene["radiosity_last_bake"])
    assert done["attribute_name"] == ATTR and floor.data.name in done["written"]
    assert done["stats"]["rays"] > 0 and isinstance(done["warnings"], list)
