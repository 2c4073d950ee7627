"""Materials as Cycles evaluates them: any node setup gives the albedo and emission
Cycles uses, compared with Cycles' own bakes; the artist's scene is left as it was."""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import cycles_bake, diffuse_material, extract_visible  # noqa: E402
from test_operators import FAST  # noqa: E402

import radiosity_addon  # noqa: E402
from radiosity_addon.blender import material_bake  # noqa: E402
from radiosity_addon.blender.node_trees import enable_nodes  # noqa: E402
from radiosity_addon.blender.session import BakeSession  # noqa: E402

ATTR = "RadiosityBake"
KINDS = ["mix", "ramp", "vertex", "image", "group", "checker"]


@pytest.fixture(scope="module", autouse=True)
def addon():
    radiosity_addon.register()
    yield
    radiosity_addon.unregister()


def principled(name: str):
    """A Principled BSDF material without its specular layer, so that Cycles' path
    tracing reflects only the diffuse part the bake carries."""
    mat = bpy.data.materials.new(name)
    nt = enable_nodes(mat)
    bsdf = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    return mat, nt, bsdf


def image(name: str, px: np.ndarray):
    h, w, _ = px.shape
    img = bpy.data.images.new(name, w, h, float_buffer=True)
    rgba = np.concatenate([px, np.ones((h, w, 1))], axis=2).astype(np.float32)
    img.pixels.foreach_set(rgba.ravel())
    img.pack()
    return img


def quarters():
    """A 4×4 image: one quarter blue, the rest orange."""
    px = np.zeros((4, 4, 3))
    px[:] = (0.7, 0.2, 0.1)
    px[:2, :2] = (0.1, 0.3, 0.8)
    return px


def color_setup(kind: str, nt, socket) -> None:
    """Feed ``socket`` from a node setup of ``kind``."""
    link = nt.links.new
    if kind == "mix":
        n = nt.nodes.new("ShaderNodeMix")
        n.data_type = "RGBA"
        n.inputs["Factor"].default_value = 0.7
        n.inputs["A"].default_value = (0.8, 0.1, 0.1, 1)
        n.inputs["B"].default_value = (0.1, 0.8, 0.2, 1)
        link(n.outputs["Result"], socket)
    elif kind == "ramp":
        n = nt.nodes.new("ShaderNodeValToRGB")
        n.color_ramp.elements[0].color = (0.1, 0.2, 0.9, 1)
        n.color_ramp.elements[1].color = (0.1, 0.8, 0.1, 1)
        n.inputs["Fac"].default_value = 0.3
        link(n.outputs["Color"], socket)
    elif kind == "vertex":
        n = nt.nodes.new("ShaderNodeVertexColor")
        n.layer_name = "Paint"
        link(n.outputs["Color"], socket)
    elif kind in ("image", "group"):
        img = image("tex_" + kind, quarters())
        if kind == "image":
            n = nt.nodes.new("ShaderNodeTexImage")
            n.image = img
            link(n.outputs["Color"], socket)
        else:
            g = bpy.data.node_groups.new("Wrap", "ShaderNodeTree")
            g.interface.new_socket("Color", in_out="OUTPUT", socket_type="NodeSocketColor")
            t = g.nodes.new("ShaderNodeTexImage")
            t.image = img
            g.links.new(t.outputs["Color"], g.nodes.new("NodeGroupOutput").inputs[0])
            n = nt.nodes.new("ShaderNodeGroup")
            n.node_tree = g
            link(n.outputs[0], socket)
    elif kind == "checker":  # Generated coordinates, the default; squares of 0.15 m
        n = nt.nodes.new("ShaderNodeTexChecker")
        n.inputs["Color1"].default_value = (0.8, 0.1, 0.1, 1)
        n.inputs["Color2"].default_value = (0.1, 0.1, 0.8, 1)
        n.inputs["Scale"].default_value = 13.0
        link(n.outputs["Color"], socket)
    else:
        raise ValueError(kind)


def panel_room(kind: str, emit: bool = False):
    """A white 4 m floor and a 2 m panel standing on it, facing it; an area lamp lights
    the panel (or, with ``emit``, the panel is an Emission shader and lights the floor
    alone). The panel's colour comes from a node setup of ``kind``."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = 256
    sc.cycles.use_denoising = False  # Blender 5 denoises Combined bakes: it blurs corners
    sc.world = None
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=8, y_subdivisions=8, size=4.0)
    floor = bpy.context.object
    floor.name = "Floor"
    floor.data.materials.append(diffuse_material(0.8, "White"))
    # between two rows of floor vertices and off the floor: no vertex sits at its foot,
    # where the bounce would change within a hair
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0, 1.25, 1.25),
                                     rotation=(math.pi / 2, 0, 0))
    panel = bpy.context.object
    panel.name = "Panel"
    if kind == "vertex":
        paint = panel.data.color_attributes.new("Paint", "FLOAT_COLOR", "CORNER")
        rgba = np.tile([0.9, 0.5, 0.1, 1.0], len(panel.data.loops))
        paint.data.foreach_set("color", rgba.astype(np.float32))
    if emit:
        mat = bpy.data.materials.new(kind)
        nt = enable_nodes(mat)
        nt.nodes.clear()
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        em = nt.nodes.new("ShaderNodeEmission")
        em.inputs["Strength"].default_value = 4.0
        nt.links.new(em.outputs[0], out.inputs["Surface"])
        color_setup(kind, nt, em.inputs["Color"])
    else:
        mat, nt, bsdf = principled(kind)
        color_setup(kind, nt, bsdf.inputs["Base Color"])
        # a low sun in front of the panel: it lights the panel face on, the floor at a
        # slant (Cycles converges fast on both)
        sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
        sun.data.energy, sun.data.angle = 3.0, 0.0
        sun.rotation_euler = (math.radians(70), 0, 0)  # toward +y and down
        sc.collection.objects.link(sun)
    panel.data.materials.append(mat)
    for key, value in {**FAST, "light_samples": 64, "gather_rays": 256}.items():
        setattr(sc.radiosity, key, value)
    return sc, floor, panel


def values(obj, name: str = ATTR) -> np.ndarray:
    me = obj.data
    buf = np.empty(len(me.loops) * 4, np.float32)
    me.attributes[name].data.foreach_get("color", buf)
    return buf.reshape(-1, 4)[:, :3]


def tint(rgb: np.ndarray) -> np.ndarray:
    """(R/G, B/G) of the mean colour."""
    m = rgb.reshape(-1, 3).mean(axis=0)
    return np.array([m[0] / m[1], m[2] / m[1]])


@pytest.mark.parametrize("kind", KINDS)
def test_base_color_from_nodes_tints_the_floor_as_in_cycles(kind):
    sc, floor, panel = panel_room(kind)
    sc.radiosity.pass_indirect = True
    summary = BakeSession.from_context(bpy.context).run()
    # the bounce off the panel: its colour is the panel's, far from white
    ours = values(floor, f"{ATTR}_Indirect")
    ref = cycles_bake(floor, "CORNER", "ind", "DIFFUSE", {"INDIRECT", "COLOR"})
    np.testing.assert_allclose(tint(ours), tint(ref), rtol=0.05, err_msg=kind)
    np.testing.assert_allclose(ours.mean(axis=0), ref.mean(axis=0), rtol=0.05, err_msg=kind)
    assert np.abs(np.log(tint(ref))).max() > 0.3
    # and all of the floor's light
    np.testing.assert_allclose(values(floor).mean(axis=0), cycles_bake(floor, "CORNER").mean(0),
                               rtol=0.05, err_msg=kind)
    said = [w.text for w in summary.warnings if w.kind == "material"]
    assert any("Cycles" in t and f"'{kind}'" in t and "'White'" in t for t in said), said


def in_front(obj, y: float) -> np.ndarray:
    """(loops,) corners of ``obj`` on the -y side of ``y`` (world)."""
    me = obj.data
    vi = np.empty(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", vi)
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    return (co.reshape(-1, 3)[vi, 1] + obj.location.y) < y


@pytest.mark.parametrize("kind", ["mix", "image"])
def test_emission_from_nodes_lights_the_floor_as_in_cycles(kind):
    sc, floor, panel = panel_room(kind, emit=True)
    BakeSession.from_context(bpy.context).run()
    # in front of the panel: Cycles' emission leaves the back too, the bake's the front
    front = in_front(floor, 1.25)
    ours, ref = values(floor)[front], cycles_bake(floor, "CORNER")[front]
    np.testing.assert_allclose(ours.mean(axis=0), ref.mean(axis=0), rtol=0.05)
    np.testing.assert_allclose(tint(ours), tint(ref), rtol=0.05)
    # the panel shows its own emission at its corners, as Cycles' Emit bake has it
    np.testing.assert_allclose(values(panel), cycles_bake(panel, "CORNER", "e", "EMIT"),
                               rtol=1e-3, atol=1e-4)


def checker_floor():
    """A floor of black/white checker squares (four to a grid cell's side) in sunlight."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.samples = 64
    sc.cycles.use_denoising = False
    sc.world = None
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2.0)
    floor = bpy.context.object
    mat, nt, bsdf = principled("Checker")
    n = nt.nodes.new("ShaderNodeTexChecker")
    n.inputs["Color1"].default_value = (0.9, 0.9, 0.9, 1)
    n.inputs["Color2"].default_value = (0.05, 0.05, 0.05, 1)
    n.inputs["Scale"].default_value = 7.0
    nt.links.new(n.outputs["Color"], bsdf.inputs["Base Color"])
    floor.data.materials.append(mat)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy, sun.data.angle = 3.0, 0.0
    sc.collection.objects.link(sun)
    for key, value in FAST.items():
        setattr(sc.radiosity, key, value)
    return floor


def test_checker_floor_corners_follow_the_texture():
    floor = checker_floor()
    BakeSession.from_context(bpy.context).run()
    ours, ref = values(floor)[:, 0], cycles_bake(floor, "CORNER")[:, 0]
    assert ours.max() > 5 * ours.min()  # not one flat average
    # each corner has Cycles' colour there (but for corners right on a square's edge)
    close = np.abs(ours - ref) <= 0.03 * ref.max()
    assert close.mean() > 0.9, close.mean()


def test_corner_albedo_is_cycles_diffuse_color_in_every_space():
    """Object coordinates and normals, Generated ones (the default of procedural
    textures, on a scaled and a mirrored object, and inside a node group), world
    positions, Object Info, images, vertex colours: the corner albedo is Cycles' own
    Diffuse Color bake of that corner."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.samples = 1

    def ball(name, loc, scale=(1, 1, 1)):
        bpy.ops.mesh.primitive_uv_sphere_add(segments=12, ring_count=6, location=loc,
                                             rotation=(0.3, 0.2, 0.1))
        o = bpy.context.object
        o.name, o.scale = name, scale
        mat, nt, bsdf = principled(name)
        socket = bsdf.inputs["Base Color"]
        if name in ("object", "world"):
            n = nt.nodes.new("ShaderNodeTexChecker")
            n.inputs["Scale"].default_value = 3.0
            if name == "object":
                src = nt.nodes.new("ShaderNodeTexCoord").outputs["Object"]
            else:
                src = nt.nodes.new("ShaderNodeNewGeometry").outputs["Position"]
            nt.links.new(src, n.inputs["Vector"])
            nt.links.new(n.outputs["Color"], socket)
        elif name == "grouped":  # a checker of Generated coordinates inside a group
            g = bpy.data.node_groups.new("Checkered", "ShaderNodeTree")
            g.interface.new_socket("Color", in_out="OUTPUT", socket_type="NodeSocketColor")
            n = g.nodes.new("ShaderNodeTexChecker")
            n.inputs["Scale"].default_value = 3.0
            g.links.new(n.outputs["Color"], g.nodes.new("NodeGroupOutput").inputs[0])
            node = nt.nodes.new("ShaderNodeGroup")
            node.node_tree = g
            nt.links.new(node.outputs[0], socket)
        elif name == "normal":  # the object-space normal, mapped into [0, 1]
            m = nt.nodes.new("ShaderNodeVectorMath")
            m.operation = "MULTIPLY_ADD"
            m.inputs[1].default_value = m.inputs[2].default_value = (0.5, 0.5, 0.5)
            nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Normal"], m.inputs[0])
            nt.links.new(m.outputs[0], socket)
        elif name == "info":
            nt.links.new(nt.nodes.new("ShaderNodeObjectInfo").outputs["Color"], socket)
            o.color = (0.2, 0.5, 0.7, 1)
        elif name == "vertex":
            paint = o.data.color_attributes.new("Paint", "FLOAT_COLOR", "POINT")
            rgba = np.random.default_rng(0).random(len(o.data.vertices) * 4)
            paint.data.foreach_set("color", rgba.astype(np.float32))
            color_setup("vertex", nt, socket)
        else:
            color_setup(name.rstrip("2m"), nt, socket)
        o.data.materials.append(mat)
        return o

    balls = [ball("checker", (0, 0, 0)), ball("checker2", (3, 0, 0), (1.5, 0.5, 1)),
             ball("checkerm", (6, 0, 0), (-1, 1, 1)), ball("object", (0, 3, 0), (1, 2, 1)),
             ball("info", (3, 3, 0)), ball("world", (6, 3, 0)), ball("image", (0, 6, 0)),
             ball("vertex", (3, 6, 0)), ball("ramp", (6, 6, 0)),
             ball("grouped", (0, 9, 0), (1, 1, 2)), ball("normal", (3, 9, 0), (1, 2, 1))]
    ex = extract_visible()
    assert len(ex.targets) == len(balls)
    for t in ex.targets:
        obj = bpy.data.objects[t.object_name]
        ref = cycles_bake(obj, "CORNER", kind="DIFFUSE", pass_filter={"COLOR"})
        ours = np.zeros_like(ref)
        ours[t.loops.reshape(-1)] = ex.scene.corner_reflectance[t.triangles()].reshape(-1, 3)
        err = np.abs(ours - ref).max(axis=1)
        # a checker's colour is undecided on a square's edge, where some vertices sit
        assert np.mean(err < 1e-3) > 0.9, (t.object_name, np.mean(err < 1e-3))
        assert np.ptp(ref) > 0.2 or t.object_name in ("info", "ramp"), t.object_name
    # the copies that read those coordinates from attributes are gone again
    assert not [m for m in bpy.data.materials if m.name not in {b.name for b in balls}]
    assert [g.name for g in bpy.data.node_groups] == ["Checkered"]


def snapshot():
    """What of the artist's file the material evaluation could touch."""
    sc = bpy.context.scene
    vl = bpy.context.view_layer
    bake = sc.render.bake
    ids = {k: sorted(x.name for x in getattr(bpy.data, k))
           for k in ("scenes", "objects", "meshes", "materials", "images", "node_groups",
                     "worlds", "cameras", "lights", "collections")}
    return {
        "engine": sc.render.engine,
        "samples": sc.cycles.samples,
        "bake": (bake.target, bake.margin, bake.use_selected_to_active, bake.use_clear),
        "bake_type": sc.cycles.bake_type,
        "selected": sorted(o.name for o in vl.objects if o.select_get()),
        "active": vl.objects.active.name if vl.objects.active else None,
        "ids": ids,
        "attributes": {m.name: sorted(a.name for a in m.attributes) for m in bpy.data.meshes},
        "active_color": {m.name: m.color_attributes.active_color_name for m in bpy.data.meshes},
        "users": {m.name: m.users for m in bpy.data.materials},
    }


@pytest.mark.parametrize("fail", [None, "_bake_scene", "_interpolated_attributes"])
def test_the_scene_is_left_as_it_was(fail, monkeypatch):
    """Render engine, bake settings, selection, attributes, datablocks: as they were,
    also where the evaluation fails in Cycles' bake or half-way through its mesh."""
    sc, floor, panel = panel_room("checker")
    sc.render.engine = "BLENDER_EEVEE_NEXT" if bpy.app.version < (5, 0) else "BLENDER_EEVEE"
    sc.render.bake.target = "IMAGE_TEXTURES"
    sc.render.bake.margin = 7
    sc.cycles.bake_type = "AO"
    for o in bpy.context.view_layer.objects:
        o.select_set(o is floor)
    bpy.context.view_layer.objects.active = panel
    if fail:
        def broken(*_args, **_kw):
            raise RuntimeError("no Cycles today")
        monkeypatch.setattr(material_bake, fail, broken)
    before = snapshot()
    ex = extract_visible()
    after = snapshot()
    assert after == before
    said = [w.text for w in ex.warnings if w.kind == "material"]
    if fail:  # the bake goes on with one colour per material, and says why
        assert ex.scene.corner_reflectance is None
        assert any("could not evaluate" in t and "no Cycles today" in t for t in said), said
    else:
        assert ex.scene.corner_reflectance is not None and ex.scene.texture is not None


@pytest.mark.parametrize("duplicate", ["linked", "copied"])
def test_copies_of_a_mesh_share_one_evaluation(duplicate):
    # linked duplicates share a mesh; copies (Shift+D) have equal ones, which would lie
    # on one another in object space: either way one plane is evaluated for four
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.engine = "CYCLES"
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    first = bpy.context.object
    mat, nt, bsdf = principled("Checker")
    color_setup("checker", nt, bsdf.inputs["Base Color"])
    first.data.materials.append(mat)
    twins = [first]
    for i in range(1, 4):
        o = first.copy()
        if duplicate == "copied":
            o.data = first.data.copy()
        o.location = (3 * i, 0, 0)
        bpy.context.scene.collection.objects.link(o)
        twins.append(o)
    calls = []
    real = material_bake.evaluate

    def counted(units, *args, **kw):
        calls.append(sum(len(u.tris) for u in units))
        return real(units, *args, **kw)

    import radiosity_addon.blender.extract as extract

    mp = pytest.MonkeyPatch()
    mp.setattr(extract.material_bake, "evaluate", counted)
    try:
        ex = extract_visible()
    finally:
        mp.undo()
    assert calls == [2]  # one plane's two triangles, for the four of them
    rho = ex.scene.corner_reflectance
    for t in ex.targets[1:]:
        np.testing.assert_array_equal(rho[t.triangles()], rho[ex.targets[0].triangles()])
    tex = ex.scene.texture
    assert (tex.cuts > 0).all() and len(tex.reflectance) == 4 * (tex.cuts[:2] ** 2).sum()


_IN_REAL_BLENDER = """
import pytest
pytest.fixture = deco  # (the stub has marks only)
import radiosity_addon
import test_material_bake as T
radiosity_addon.register()
T.test_corner_albedo_is_cycles_diffuse_color_in_every_space()
for kind in ("image", "checker"):
    T.test_base_color_from_nodes_tints_the_floor_as_in_cycles(kind)
T.test_emission_from_nodes_lights_the_floor_as_in_cycles("mix")
T.test_the_scene_is_left_as_it_was(None, None)
print("OK materials", flush=True)
"""


@pytest.mark.blender_binary
def test_materials_are_evaluated_in_real_blender(real_blender, tmp_path):
    """The Cycles of a real Blender program (not a bpy module) bakes in the temporary
    scene as well."""
    from in_real_blender import run_in_real_blender

    assert "OK materials" in run_in_real_blender(real_blender, tmp_path, _IN_REAL_BLENDER)
