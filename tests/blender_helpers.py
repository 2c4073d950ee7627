"""bpy helpers the Blender-layer tests share (import only where bpy is available)."""

from __future__ import annotations

import bpy
import numpy as np

from radiosity_addon.blender import extract, scope


def diffuse_material(rho, name: str = "Diffuse"):
    """A material that is a Diffuse BSDF of reflectance ``rho`` (a float or RGB)."""
    rgb = (rho, rho, rho) if np.isscalar(rho) else tuple(rho)
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender < 5 creates materials without nodes
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    diff = nt.nodes.new("ShaderNodeBsdfDiffuse")
    diff.inputs["Color"].default_value = (*rgb, 1.0)
    nt.links.new(diff.outputs[0], out.inputs["Surface"])
    return mat


def extract_visible():
    """The core input for every visible object of the current view layer."""
    ctx = bpy.context
    objs = scope.collect_objects(ctx, ctx.view_layer, "VISIBLE")
    return extract.extract_scene(ctx.evaluated_depsgraph_get(), objs)


def cycles_bake(obj, domain: str, name: str = "cycles", kind: str = "COMBINED",
                pass_filter: set | None = None) -> np.ndarray:
    """Cycles' bake of ``kind`` (Combined by default; DIFFUSE with ``pass_filter`` such as
    {'DIRECT', 'INDIRECT'}, AO, ...) of ``obj`` into a new float colour attribute on
    ``domain`` ('POINT' or 'CORNER'): its (N, 3) values."""
    me = obj.data
    attr = me.color_attributes.new(name, "FLOAT_COLOR", domain)
    me.color_attributes.active_color = attr
    for o in bpy.context.view_layer.objects:
        o.select_set(o == obj)
    bpy.context.view_layer.objects.active = obj
    extra = {} if pass_filter is None else {"pass_filter": set(pass_filter)}
    # Blender 5 denoises a Combined bake by default, which blurs corner values together
    cy = bpy.context.scene.cycles
    denoise, cy.use_denoising = cy.use_denoising, False
    try:
        assert bpy.ops.object.bake(type=kind, target="VERTEX_COLORS", **extra) == {"FINISHED"}
    finally:
        cy.use_denoising = denoise
    n = len(me.vertices if domain == "POINT" else me.loops)
    buf = np.empty(n * 4, dtype=np.float32)
    me.attributes[name].data.foreach_get("color", buf)
    return buf.reshape(-1, 4)[:, :3]


def physical_sky_type(sky_node) -> str:
    """The physical sky with a sun disc: 'NISHITA' up to Blender 4.5, from 5.0 on
    'MULTIPLE_SCATTERING' (single scattering is the other half of the old Nishita)."""
    kinds = [i.identifier for i in sky_node.bl_rna.properties["sky_type"].enum_items]
    return "NISHITA" if "NISHITA" in kinds else "MULTIPLE_SCATTERING"
