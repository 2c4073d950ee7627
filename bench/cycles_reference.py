"""Cycles vertex bake of a core SceneInput: the reference Radiosity Bake is held against.

Builds one mesh per material from the core arrays (and its sun lamps), bakes Combined into
a POINT float color attribute (glossy off, 32 diffuse bounces, black world unless the scene
has sky, adaptive sampling and denoising off) and returns linear radiance per input vertex.
Emission is made one-sided (strength × (1 − Backfacing)) like radiosity emitters.
No sample clamping; faces are flat unless the input has (non-flat) corner normals.
"""

from __future__ import annotations

import numpy as np


def _material(bpy, name, rho, emit):
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender < 5 creates materials without nodes
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    diff = nt.nodes.new("ShaderNodeBsdfDiffuse")
    diff.inputs["Color"].default_value = (*rho, 1.0)
    shader = diff
    if max(emit) > 0:
        em = nt.nodes.new("ShaderNodeEmission")
        strength = max(emit)
        em.inputs["Color"].default_value = (*(np.asarray(emit) / strength), 1.0)
        geo = nt.nodes.new("ShaderNodeNewGeometry")
        inv = nt.nodes.new("ShaderNodeMath")
        inv.operation = "MULTIPLY_ADD"  # strength * (1 - backfacing) = -s*bf + s
        inv.inputs[1].default_value = -strength
        inv.inputs[2].default_value = strength
        nt.links.new(geo.outputs["Backfacing"], inv.inputs[0])
        nt.links.new(inv.outputs[0], em.inputs["Strength"])
        add = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(diff.outputs[0], add.inputs[0])
        nt.links.new(em.outputs[0], add.inputs[1])
        shader = add
    nt.links.new(shader.outputs[0], out.inputs["Surface"])
    return mat


def _add_suns(bpy, scene, scene_input) -> None:
    """Sun lamps of the input as Blender suns (strength = irradiance in W/m²; the lamp's
    +Z axis toward the sun, it shines along -Z)."""
    from mathutils import Vector

    from radiosity_addon.core.scene import SunLight

    for k, light in enumerate(getattr(scene_input, "lights", None) or []):
        if not isinstance(light, SunLight):
            raise NotImplementedError(f"reference bake of {type(light).__name__}")
        irr = np.asarray(light.irradiance, float)
        strength = float(irr.max())
        data = bpy.data.lights.new(f"sun{k}", "SUN")
        data.energy = strength
        data.color = tuple(irr / max(strength, 1e-30))
        data.angle = float(light.angle)
        obj = bpy.data.objects.new(f"sun{k}", data)
        obj.rotation_euler = Vector(light.direction).to_track_quat("Z", "Y").to_euler()
        scene.collection.objects.link(obj)


def cycles_vertex_bake(scene_input, samples: int = 1024, seed: int = 0,
                       timing: dict | None = None) -> np.ndarray:
    """(V, 3) Cycles Combined radiance at each vertex of ``scene_input``.

    Vertices must each belong to faces of one material (as the test scenes build them).
    Cycles' POINT value is the mean of its corner values at the vertex.
    ``timing`` (if given) receives ``bake_seconds``: the ``object.bake`` call alone
    (Cycles sync, BVH, path tracing, write-back), without building the mesh here."""
    import time

    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = samples
    sc.cycles.use_adaptive_sampling = False
    sc.cycles.use_denoising = False
    sc.cycles.seed = seed
    sc.cycles.max_bounces = 32
    sc.cycles.diffuse_bounces = 32
    sc.cycles.glossy_bounces = 0
    sc.cycles.transmission_bounces = 0
    sc.cycles.transparent_max_bounces = 0
    sc.cycles.caustics_reflective = False
    sc.cycles.caustics_refractive = False
    # no clamping: Cycles' default clamps indirect samples at 10, which darkens (biases)
    # the reference of a scene lit by a radiance-17 emitter
    sc.cycles.sample_clamp_direct = 0.0
    sc.cycles.sample_clamp_indirect = 0.0
    world = bpy.data.worlds.new("World")
    if world.node_tree is None:  # Blender < 5 creates worlds without nodes
        world.use_nodes = True
    sky = np.asarray(scene_input.sky, float)
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (*sky, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    sc.world = world
    _add_suns(bpy, sc, scene_input)
    v = np.asarray(scene_input.vertices, float)
    t = np.asarray(scene_input.triangles, np.int64)
    mats = np.asarray(scene_input.tri_material)
    mesh = bpy.data.meshes.new("ref")
    mesh.vertices.add(len(v))
    mesh.vertices.foreach_set("co", v.astype(np.float32).reshape(-1))
    mesh.loops.add(t.size)
    mesh.loops.foreach_set("vertex_index", t.reshape(-1).astype(np.int32))
    mesh.polygons.add(len(t))
    mesh.polygons.foreach_set("loop_start", (np.arange(len(t)) * 3).astype(np.int32))
    mesh.polygons.foreach_set("material_index", mats.astype(np.int32))
    mesh.update(calc_edges=True)
    # Shading as in the input: a mesh built through the API is smooth-shaded (no
    # sharp_face attribute), which would average normals across the merged block edges.
    # Without corner normals every face is flat; with them they become custom normals.
    cn = getattr(scene_input, "corner_normals", None)
    e1, e2 = v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]
    fn = np.cross(e1, e2)
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
    flat = cn is None or np.allclose(np.asarray(cn, float), fn[:, None, :], atol=1e-4)
    mesh.polygons.foreach_set("use_smooth", np.full(len(t), not flat, bool))
    if not flat:
        mesh.normals_split_custom_set(np.asarray(cn, float).reshape(-1, 3).tolist())
    for i, (rho, emit) in enumerate(
        zip(scene_input.reflectance, scene_input.emission, strict=True)
    ):
        mesh.materials.append(_material(bpy, f"m{i}", tuple(rho), tuple(emit)))
    obj = bpy.data.objects.new("ref", mesh)
    sc.collection.objects.link(obj)
    attr = mesh.color_attributes.new("ref", "FLOAT_COLOR", "POINT")
    mesh.color_attributes.active_color = attr
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    t0 = time.perf_counter()
    bpy.ops.object.bake(type="COMBINED", target="VERTEX_COLORS")
    if timing is not None:
        timing["bake_seconds"] = time.perf_counter() - t0
    out = np.zeros(len(v) * 4, np.float32)
    mesh.color_attributes["ref"].data.foreach_get("color", out)
    return out.reshape(-1, 4)[:, :3].astype(np.float64)
