"""Showing a baked color attribute: Solid-mode shading, active attributes, preview material."""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy

from .node_trees import enable_nodes

PREVIEW_MATERIAL_PREFIX = "RadiosityBake Preview"


def attribute_color_type() -> str:
    """Solid-mode color type that shows the active color attribute ('VERTEX' up to 5.x)."""
    items = bpy.types.View3DShading.bl_rna.properties["color_type"].enum_items
    return "ATTRIBUTE" if "ATTRIBUTE" in items else "VERTEX"


def view3d_spaces(window_manager=None):
    """Every 3D viewport space of every open window (none in a plain background run)."""
    window_manager = window_manager or bpy.context.window_manager
    seen = set()
    for window in window_manager.windows:
        screen = window.screen
        if screen is None:
            continue
        for area in screen.areas:
            if area.type != "VIEW_3D":
                continue
            for space in area.spaces:
                if space.type == "VIEW_3D" and space.as_pointer() not in seen:
                    seen.add(space.as_pointer())
                    yield area, space


def saved_view3d_spaces():
    """3D viewport spaces of every screen in the file (what a saved .blend opens with)."""
    for screen in bpy.data.screens:
        for area in screen.areas:
            for space in area.spaces:
                if space.type == "VIEW_3D":
                    yield area, space


def tag_redraw(window_manager=None) -> None:
    for area, _space in view3d_spaces(window_manager):
        area.tag_redraw()


@dataclass
class ShadingSnapshot:
    """Shading of the 3D views before a bake, to put back on cancel."""

    spaces: list = field(default_factory=list)  # (space, type, color_type, light)

    @classmethod
    def take(cls, spaces) -> ShadingSnapshot:
        snap = cls()
        for _area, space in spaces:
            sh = space.shading
            snap.spaces.append((space, sh.type, sh.color_type, sh.light))
        return snap

    def restore(self) -> None:
        for space, type_, color_type, light in self.spaces:
            try:
                sh = space.shading
                sh.type = type_
                sh.color_type = color_type
                sh.light = light
            except ReferenceError:  # the area was closed meanwhile
                pass


def show_attribute_in_spaces(spaces) -> None:
    """Solid mode, flat lighting, color from the active color attribute."""
    color_type = attribute_color_type()
    for _area, space in spaces:
        sh = space.shading
        if sh.type != "SOLID":
            sh.type = "SOLID"
        sh.color_type = color_type
        sh.light = "FLAT"


def show_attribute(context=None, *, include_saved_screens=False) -> None:
    """Make the open 3D views (and optionally every screen saved in the file) show the
    active color attribute unlit."""
    context = context or bpy.context
    show_attribute_in_spaces(list(view3d_spaces(context.window_manager)))
    if include_saved_screens:
        show_attribute_in_spaces(list(saved_view3d_spaces()))
    # Workbench render (F12 with Workbench) and new viewports use the scene's shading.
    scene_shading = context.scene.display.shading
    scene_shading.color_type = attribute_color_type()
    scene_shading.light = "FLAT"


def set_active_color(mesh, name: str, *, render: bool = True) -> bool:
    """Make ``name`` the active (shown) and, with ``render``, the default (render) colour
    attribute; False if the mesh has no colour attribute of that name."""
    colors = mesh.color_attributes
    if colors.get(name) is None:
        return False
    colors.active_color_name = name
    if render:
        colors.default_color_name = name
    return True


@dataclass
class MeshAttributeState:
    """Which attributes a mesh has and which are active, to compare or restore.

    The active and default (render) colours are kept as the names Blender stores: from
    5.1 on a name stays set after its attribute is removed (and may be ``''``), so
    restoring means writing back the same strings, not looking attributes up."""

    names: tuple
    active_name: str | None
    active_color_name: str
    default_color_name: str

    @classmethod
    def take(cls, mesh) -> MeshAttributeState:
        attrs = mesh.attributes
        colors = mesh.color_attributes
        active = attrs.active
        return cls(
            names=tuple(a.name for a in attrs),
            active_name=active.name if active is not None else None,
            active_color_name=colors.active_color_name,
            default_color_name=colors.default_color_name,
        )

    def restore(self, mesh) -> None:
        attrs = mesh.attributes
        colors = mesh.color_attributes
        colors.active_color_name = self.active_color_name
        colors.default_color_name = self.default_color_name
        if self.active_name is not None and attrs.get(self.active_name) is not None:
            attrs.active = attrs[self.active_name]


def ensure_preview_material(attribute_name: str):
    """A material that shows ``attribute_name`` as emission (so lighting is not applied
    twice in Material Preview / Rendered mode). Reused when it already exists."""
    name = f"{PREVIEW_MATERIAL_PREFIX} ({attribute_name})"
    mat = bpy.data.materials.get(name)
    if mat is not None and mat.library is None:
        return mat
    mat = bpy.data.materials.new(name)
    nt = enable_nodes(mat)
    nt.nodes.clear()
    attr = nt.nodes.new("ShaderNodeVertexColor")
    attr.layer_name = attribute_name
    attr.location = (-400, 0)
    emission = nt.nodes.new("ShaderNodeEmission")
    emission.location = (-150, 0)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (100, 0)
    nt.links.new(attr.outputs["Color"], emission.inputs["Color"])
    nt.links.new(emission.outputs["Emission"], out.inputs["Surface"])
    return mat


def assign_preview_material(objects, attribute_name: str) -> None:
    """Show ``objects`` (baked copies) with the preview material, on top of their own:
    every slot is linked to the object and holds the preview, while the mesh keeps its
    materials (what exporters read; linking the slots back to Data shows them again)."""
    mat = ensure_preview_material(attribute_name)
    for obj in objects:
        if obj.type != "MESH":
            continue
        if not obj.material_slots:
            obj.data.materials.append(None)
        for slot in obj.material_slots:
            slot.link = "OBJECT"
            slot.material = mat
