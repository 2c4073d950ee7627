"""Light groups: a layer per Cycles light group (<Attribute>_LG_<group>, and _LG_ for light
in no group) that add up to the bake exactly, each like Cycles' bake of the scene lit by
that group alone; Relight mixes them into the output; without groups nothing changes; a
cancelled or failed bake leaves no layer behind."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import cycles_bake, emission_material, floor_and_wall  # noqa: E402

import radiosity_addon  # noqa: E402
from radiosity_addon.blender import attributes, relight  # noqa: E402
from radiosity_addon.blender.session import BakeSession  # noqa: E402
from radiosity_addon.core.errors import BakeCancelled  # noqa: E402

ATTR = "RadiosityBake"
GROUPS = ("Key", "Glow", "Sky", "Empty")  # the view layer's; Empty has no member
LAYERS = {g: f"{ATTR}_LG_{g}" for g in (*GROUPS, "")}


@pytest.fixture(scope="module", autouse=True)
def addon():
    radiosity_addon.register()
    yield
    radiosity_addon.unregister()


def room(groups: bool = True):
    """A floor and a wall lit by an area lamp (group Key), a glowing cube (Glow), a blue
    sky (Sky) and a point lamp whose group the view layer does not list (no group)."""
    sc, world, floor, wall = floor_and_wall(samples=1024)  # a small mesh light is noisy
    world.lightgroup = "Sky"
    # a closed emitter: Cycles' mesh emission is two-sided, the core's front-only
    bpy.ops.mesh.primitive_cube_add(size=0.3, location=(0.4, 0.4, 0.3))
    cube = bpy.context.object
    cube.data.materials.append(emission_material("Glow", 8.0))
    cube.lightgroup = "Glow"
    key = bpy.data.objects.new("Key", bpy.data.lights.new("Key", "AREA"))
    key.data.energy, key.data.size = 30.0, 0.5
    key.location, key.rotation_euler = (0, -0.3, 1.2), (0.6, 0, 0)
    key.lightgroup = "Key"
    point = bpy.data.objects.new("Point", bpy.data.lights.new("Point", "POINT"))
    point.data.energy = 20.0
    point.location = (-0.5, 0.2, 0.8)
    point.lightgroup = "Missing"  # not in the view layer: no group, as in Cycles
    for obj in (key, point):
        sc.collection.objects.link(obj)
    for name in GROUPS if groups else ():
        bpy.context.view_layer.lightgroups.add(name=name)
    sc.radiosity.light_groups = True
    return sc, floor, wall, cube


def values(obj, name) -> np.ndarray:
    me = obj.data
    buf = np.empty(len(me.loops) * 4, np.float32)
    me.attributes[name].data.foreach_get("color", buf)
    return buf.reshape(-1, 4)[:, :3]


def layer_sum(obj) -> np.ndarray:
    """Σ layers as Relight adds them: float64 sums of the float32 layers, stored as float32."""
    return np.sum([values(obj, n).astype(np.float64) for n in LAYERS.values()],
                  axis=0).astype(np.float32)


def lit_by(group: str):
    """Turn every source outside ``group`` off (lamps hidden from renders, emission and
    sky at 0); returns a function that turns them back on."""
    sc = bpy.context.scene
    bg = sc.world.node_tree.nodes["Background"].inputs["Strength"]
    em = bpy.data.materials["Glow"].node_tree.nodes["Emission"].inputs["Strength"]
    saved = [(bg, bg.default_value), (em, em.default_value)]
    if group != "Sky":
        bg.default_value = 0.0
    if group != "Glow":
        em.default_value = 0.0
    lamps = {"Key": "Key", "": "Point"}
    for g, name in lamps.items():
        obj = bpy.data.objects[name]
        saved.append((obj, obj.hide_render))
        obj.hide_render = g != group

    def restore():
        for owner, value in saved:
            if isinstance(value, bool):
                owner.hide_render = value
            else:
                owner.default_value = value
    return restore


def assert_like_cycles(ours, ref, what, mean_tol=0.04, corner_tol=0.1):
    np.testing.assert_allclose(ours.mean(axis=0), ref.mean(axis=0), rtol=mean_tol,
                               err_msg=what)
    big = ref > 0.2 * ref.max()
    rel = np.abs(ours[big] / ref[big] - 1.0)
    assert np.percentile(rel, 90) < corner_tol, (what, np.percentile(rel, 90))


def group_attrs(obj) -> set:
    return {a.name for a in obj.data.attributes if "_LG_" in a.name}


def test_layers_add_up_to_the_bake_and_match_cycles_per_group():
    sc, floor, wall, cube = room()
    summary = BakeSession.from_context(bpy.context).run()
    assert summary.stats["light_group_solves"] == 4  # Empty has no light: no solve
    for obj in (floor, wall, cube):
        assert group_attrs(obj) == set(LAYERS.values())
        # (a) the bake is the layers' sum, exactly
        np.testing.assert_array_equal(values(obj, ATTR), layer_sum(obj))
    assert not values(floor, LAYERS["Empty"]).any()
    assert [g.group for g in sc.radiosity.relight_groups] == [*GROUPS, ""]
    # (b) each layer is Cycles' bake of the scene lit by that group alone
    for group in ("Key", "Glow", "Sky", ""):
        restore = lit_by(group)
        try:
            for obj in (floor, wall):
                # (floor and wall are diffuse and emit nothing: Combined = Diffuse
                # Direct + Indirect + Color, the bake test_passes matches)
                ref = cycles_bake(obj, "CORNER", name=f"cycles_{group}", kind="DIFFUSE",
                                  pass_filter={"DIRECT", "INDIRECT", "COLOR"})
                assert_like_cycles(values(obj, LAYERS[group]), ref, f"{obj.name} {group!r}")
        finally:
            restore()


def test_relight_mixes_the_layers_and_reset_restores_the_bake():
    sc, floor, wall, cube = room()
    BakeSession.from_context(bpy.context).run()
    baked = {o.name: values(o, ATTR) for o in (floor, wall, cube)}
    layers = {o.name: {g: values(o, n) for g, n in LAYERS.items()} for o in (floor, wall)}
    groups = {g.group: g for g in sc.radiosity.relight_groups}
    groups["Key"].strength = 0.0  # exactly that layer gone
    for obj in (floor, wall):
        want = baked[obj.name] - layers[obj.name]["Key"]
        np.testing.assert_allclose(values(obj, ATTR), want, rtol=1e-5, atol=1e-6)
    groups["Key"].strength = 1.0
    groups["Sky"].tint = (1.0, 0.5, 0.0)  # channels scaled
    for obj in (floor, wall):
        sky = layers[obj.name]["Sky"]
        want = baked[obj.name] - sky * np.array([0.0, 0.5, 1.0])
        np.testing.assert_allclose(values(obj, ATTR), want, rtol=1e-5, atol=1e-6)
    groups["Glow"].strength = 3.0
    assert bpy.ops.radiosity.relight_reset() == {"FINISHED"}
    assert all(g.strength == 1.0 and tuple(g.tint) == (1, 1, 1)
               for g in sc.radiosity.relight_groups)
    for obj in (floor, wall, cube):
        np.testing.assert_array_equal(values(obj, ATTR), baked[obj.name])


def test_without_light_groups_in_the_view_layer_nothing_changes():
    sc, floor, wall, cube = room(groups=False)  # (the objects still name groups)
    summary = BakeSession.from_context(bpy.context).run()
    with_option = {o.name: values(o, ATTR) for o in (floor, wall)}
    assert not group_attrs(floor) and not group_attrs(wall)
    assert any("no light groups" in w.text for w in summary.warnings)
    assert not sc.radiosity.relight_groups
    sc.radiosity.light_groups = False
    BakeSession.from_context(bpy.context).run()
    for obj in (floor, wall):  # same seed, same solve: the same bake
        np.testing.assert_array_equal(values(obj, ATTR), with_option[obj.name])


def _attribute_names():
    return {o.name: sorted(a.name for a in o.data.attributes)
            for o in bpy.data.objects if o.type == "MESH"}


def test_cancel_and_failure_leave_no_layers_behind(monkeypatch):
    sc, floor, wall, cube = room()
    before = _attribute_names()
    session = BakeSession.from_context(bpy.context)
    fractions = []

    def stop_in_second_group(s):
        fractions.append(s.progress.fraction)
        return len(s._solved) < 2

    with pytest.raises(BakeCancelled):
        session.run(progress_callback=stop_in_second_group)
    assert fractions == sorted(fractions) and fractions[-1] < 1.0  # monotonic
    assert _attribute_names() == before
    assert not sc.radiosity.relight_groups

    write = attributes.write_corner_colors

    def fail_on_the_last_layer(*args, name, **kwargs):
        if name == LAYERS[""]:
            raise RuntimeError("disk full")
        return write(*args, name=name, **kwargs)

    monkeypatch.setattr(attributes, "write_corner_colors", fail_on_the_last_layer)
    with pytest.raises(RuntimeError, match="disk full"):
        BakeSession.from_context(bpy.context).run()
    assert _attribute_names() == before
    assert not sc.radiosity.relight_groups
    assert relight.apply(sc) == []


def test_command_line_flag_sets_the_option():
    from radiosity_addon.blender import cli

    sc = bpy.context.scene
    for flag, want in (("--light-groups", True), ("--no-light-groups", False)):
        cli.apply_overrides(sc.radiosity, cli.build_parser().parse_args([flag, "a.blend"]))
        assert sc.radiosity.light_groups is want
