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


def emission_material(name: str = "Light", strength: float = 10.0):
    """A material that only emits white light of ``strength``."""
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender < 5 creates materials without nodes
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Color"].default_value = (1, 1, 1, 1)
    em.inputs["Strength"].default_value = strength
    nt.links.new(em.outputs[0], out.inputs["Surface"])
    return mat


def floor_and_wall(samples: int):
    """Factory settings, Cycles on the CPU at ``samples`` with 16 bounces, a blue sky, and
    a floor and a wall of different colours that light each other (2 m grids cut 6 × 6):
    (scene, world, floor, wall)."""
    import math

    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = samples
    sc.cycles.max_bounces = sc.cycles.diffuse_bounces = 16
    world = bpy.data.worlds.new("World")
    sc.world = world
    if world.node_tree is None:  # Blender < 5 creates worlds without nodes
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.05, 0.1, 0.2, 1)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2.0)
    floor = bpy.context.object
    floor.data.materials.append(diffuse_material((0.7, 0.5, 0.3)))
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=6, size=2.0,
                                    location=(0, 1, 1), rotation=(math.pi / 2, 0, 0))
    wall = bpy.context.object
    wall.data.materials.append(diffuse_material((0.3, 0.6, 0.4)))
    return sc, world, floor, wall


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
