"""Radiosity panels: Properties ▸ Render, the 3D View sidebar tab "Radiosity", and the
per-object options in Properties ▸ Object."""

from __future__ import annotations

import bpy

from . import relight
from .operators import RADIOSITY_OT_bake


def _props(context):
    return getattr(context.scene, "radiosity", None)


def draw_main(layout, context) -> None:
    props = _props(context)
    layout.use_property_split = True
    layout.use_property_decorate = False

    col = layout.column(align=True)
    row = col.row(align=True)
    row.scale_y = 1.4
    if RADIOSITY_OT_bake._running:
        row.enabled = False
        row.operator("radiosity.bake", text="Baking… (Esc to cancel)", icon="TIME")
    else:
        row.operator("radiosity.bake", text="Bake Radiosity", icon="LIGHT_SUN")
    col.operator("radiosity.clear", text="Clear Bake", icon="TRASH")
    col.operator("radiosity.apply_and_bake", text="Apply Modifiers, then Bake",
                 icon="MODIFIER")

    layout.separator()
    col = layout.column()
    col.prop(props, "scope")
    if props.scope == "COLLECTION":
        col.prop(props, "collection")
    col = layout.column(heading="Light From")
    col.prop(props, "include_lights")
    col.prop(props, "include_world")


def draw_quality(layout, context) -> None:
    props = _props(context)
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.prop(props, "hemicube_resolution", text="Hemicube")
    col.prop(props, "light_samples")
    col.prop(props, "gather_rays")
    col.prop(props, "noise_threshold")
    col.prop(props, "smoothing_passes")
    col.prop(props, "smoothing_radius")
    col = layout.column()
    col.prop(props, "seed")
    col.prop(props, "threads")


def draw_meshing(layout, context) -> None:
    props = _props(context)
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column(align=True)
    col.prop(props, "max_element_size")
    col.prop(props, "max_patch_size")
    col.prop(props, "min_element_size", text="Min Size")
    col = layout.column()
    col.prop(props, "refinement_passes")
    sub = col.column()
    sub.active = props.refinement_passes > 0
    sub.prop(props, "adaptive_threshold", text="Threshold")
    col.prop(props, "element_budget")
    col.prop(props, "crease_angle")


def draw_convergence(layout, context) -> None:
    props = _props(context)
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.prop(props, "convergence")
    col.prop(props, "max_shots")
    col.prop(props, "time_limit")


def draw_output(layout, context) -> None:
    props = _props(context)
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.prop(props, "output_mode")
    col.prop(props, "attribute_name")
    sub = col.column()
    sub.active = props.output_mode == "ATTRIBUTE"
    sub.prop(props, "data_type")
    if props.data_type == "BYTE_COLOR":
        sub.prop(props, "byte_dither")
    col.prop(props, "exposure")
    col.prop(props, "copies_topology")
    if props.output_mode == "COPIES":
        col.prop(props, "copies_collection", text="Collection")
        col.prop(props, "preview_material")
    col = layout.column(heading="Passes")
    col.active = props.output_mode == "ATTRIBUTE"
    for name in ("pass_light", "pass_direct", "pass_indirect", "pass_rays", "pass_ao"):
        col.prop(props, name)
    col.prop(props, "light_groups")
    sub = col.column()
    sub.active = props.pass_ao
    sub.prop(props, "ao_distance")
    sub.prop(props, "ao_rays")


class _RadiosityPanel:
    @classmethod
    def poll(cls, context):
        return _props(context) is not None


def _sub_draw(self, context):
    self.draw_settings(self.layout, context)


def _make_panels(prefix: str, **location) -> list:
    """Main panel + Quality, Meshing, Convergence, Output, Relight sub-panels at one
    location."""
    main_id = f"RADIOSITY_PT_{prefix}"

    def main_draw(self, context):
        draw_main(self.layout, context)

    classes = [type(main_id, (_RadiosityPanel, bpy.types.Panel), {
        "bl_idname": main_id, "bl_label": "Radiosity Bake", "draw": main_draw, **location,
    })]
    for key, label, fn in (
        ("quality", "Quality", draw_quality),
        ("meshing", "Meshing", draw_meshing),
        ("convergence", "Convergence", draw_convergence),
        ("output", "Output", draw_output),
        ("relight", "Relight", relight.draw),
    ):
        attrs = {
            "bl_idname": f"{main_id}_{key}", "bl_label": label, "bl_parent_id": main_id,
            "draw": _sub_draw, "draw_settings": staticmethod(fn), **location,
        }
        if key in {"meshing", "convergence"}:
            attrs["bl_options"] = {"DEFAULT_CLOSED"}
        classes.append(type(f"{main_id}_{key}", (_RadiosityPanel, bpy.types.Panel), attrs))
    return classes


class RADIOSITY_PT_object(bpy.types.Panel):
    bl_idname = "RADIOSITY_PT_object"
    bl_label = "Radiosity"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        obj = context.object
        return obj is not None and getattr(obj, "radiosity", None) is not None and (
            obj.type in {"MESH", "LIGHT", "CURVE", "SURFACE", "META", "FONT"}
        )

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        settings = context.object.radiosity
        col = layout.column()
        col.prop(settings, "contributes_light")
        if context.object.type != "LIGHT":
            col.prop(settings, "casts_shadows")
            col.prop(settings, "receives_bake")
            col.prop(settings, "two_sided")


CLASSES = tuple(
    _make_panels("render", bl_space_type="PROPERTIES", bl_region_type="WINDOW",
                 bl_context="render")
    + _make_panels("view3d", bl_space_type="VIEW_3D", bl_region_type="UI",
                   bl_category="Radiosity")
    + [RADIOSITY_PT_object]
)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister() -> None:
    for cls in reversed(CLASSES):
        if cls.is_registered:
            bpy.utils.unregister_class(cls)
