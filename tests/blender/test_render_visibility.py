"""What lights and what occludes follows render visibility, as in Cycles: an object hidden
in the viewport still casts its shadow; only Disable in Renders removes it. The scope
('Bake: Visible') chooses who receives."""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import cycles_bake, diffuse_material  # noqa: E402
from test_operators import FAST  # noqa: E402

import radiosity_addon  # noqa: E402
from radiosity_addon.blender.node_trees import enable_nodes  # noqa: E402
from radiosity_addon.blender.session import BakeSession  # noqa: E402

ATTR = "RadiosityBake"


@pytest.fixture(scope="module", autouse=True)
def addon():
    radiosity_addon.register()
    yield
    radiosity_addon.unregister()


def roof_over_floor():
    """A 4 m floor under a roof 1 m up that covers it (in its own collection), a sun
    straight down."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 64
    scene.cycles.device = "CPU"
    scene.world = bpy.data.worlds.new("Black")
    enable_nodes(scene.world).nodes["Background"].inputs["Strength"].default_value = 0.0
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=8, y_subdivisions=8, size=4)
    floor = bpy.context.object
    floor.name = "Floor"
    floor.data.materials.append(diffuse_material(0.5))
    roofs = bpy.data.collections.new("Roofs")
    scene.collection.children.link(roofs)
    bpy.ops.mesh.primitive_plane_add(size=4.5, location=(0, 0, 1))
    roof = bpy.context.object
    roof.name = "Roof"
    roof.data.materials.append(diffuse_material(0.5))
    for c in list(roof.users_collection):
        c.objects.unlink(roof)
    roofs.objects.link(roof)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    sun.data.angle = 0.0
    scene.collection.objects.link(sun)
    for key, value in FAST.items():
        setattr(scene.radiosity, key, value)
    scene.radiosity.light_samples = 16
    return scene, floor, roof


def hide(how: str, roof) -> None:
    vl = bpy.context.view_layer
    if how == "eye":
        roof.hide_set(True)
    elif how == "disable in viewports":
        roof.hide_viewport = True
    elif how == "collection eye":
        vl.layer_collection.children["Roofs"].hide_viewport = True
    elif how == "collection disabled":
        bpy.data.collections["Roofs"].hide_viewport = True
    elif how == "disable in renders":
        roof.hide_render = True
    vl.update()


def visibility(objs):
    vl = bpy.context.view_layer
    lcs = vl.layer_collection.children
    return ([(o.hide_viewport, o.hide_get(), o.hide_render) for o in objs]
            + [(lc.hide_viewport, lc.collection.hide_viewport) for lc in lcs])


@pytest.mark.parametrize("how", ["eye", "disable in viewports", "collection eye",
                                 "collection disabled", "disable in renders"])
def test_hidden_in_the_viewport_still_casts_its_shadow(how):
    def floor_values(floor):
        out = np.empty(len(floor.data.loops) * 4, np.float32)
        floor.data.attributes[ATTR].data.foreach_get("color", out)
        return out.reshape(-1, 4)[:, 0]

    scene, floor, roof = roof_over_floor()
    BakeSession.from_context(bpy.context).run()
    shown = floor_values(floor)
    scene, floor, roof = roof_over_floor()
    hide(how, roof)
    before = visibility([floor, roof])
    summary = BakeSession.from_context(bpy.context).run()
    assert visibility([floor, roof]) == before  # shown for the extraction, hidden again
    assert roof.data.name not in summary.written  # hidden: it does not receive the bake
    ours = floor_values(floor)
    cycles = cycles_bake(floor, "CORNER")[:, 0]
    open_floor = 0.5 / math.pi * 3.0
    if how == "disable in renders":  # the one switch that takes it out, here as in Cycles
        np.testing.assert_allclose(ours, open_floor, rtol=0.01)
        bpy.data.collections["Roofs"].objects.unlink(roof)  # Cycles without the roof at all
        bpy.context.view_layer.update()
        without = cycles_bake(floor, "CORNER", name="without")[:, 0]
        assert cycles.mean() == pytest.approx(without.mean(), rel=0.01)
    else:  # the same bake as with the roof shown, and as dark as Cycles has it
        np.testing.assert_array_equal(ours, shown)
        assert ours.max() < 0.05 * open_floor and cycles.max() < 0.05 * open_floor


@pytest.mark.parametrize("how", ["object", "collection"])
def test_a_holdout_casts_its_shadow_but_is_not_baked(how):
    # Cycles renders a holdout as a hole and bakes it black, while it still shadows and
    # lights the others: the bake leaves it out of the receivers, with a note
    scene, floor, roof = roof_over_floor()
    BakeSession.from_context(bpy.context).run()
    shown = np.empty(len(floor.data.loops) * 4, np.float32)
    floor.data.attributes[ATTR].data.foreach_get("color", shown)
    scene, floor, roof = roof_over_floor()
    if how == "object":
        roof.is_holdout = True
    else:
        bpy.context.view_layer.layer_collection.children["Roofs"].holdout = True
    assert cycles_bake(roof, "CORNER", name="cycles").max() == 0.0  # black in Cycles
    roof.data.color_attributes.remove(roof.data.color_attributes["cycles"])
    summary = BakeSession.from_context(bpy.context).run()
    assert ATTR not in roof.data.color_attributes
    assert any("holdout" in w.text and w.subject == "Roof" for w in summary.warnings)
    ours = np.empty(len(floor.data.loops) * 4, np.float32)
    floor.data.attributes[ATTR].data.foreach_get("color", ours)
    np.testing.assert_array_equal(ours, shown)  # its shadow, as when it is baked too
    cycles = cycles_bake(floor, "CORNER")[:, 0]
    assert cycles.max() < 0.05 * 0.5 / math.pi * 3.0  # Cycles shadows the floor the same
