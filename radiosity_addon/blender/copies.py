"""Baked copies: new objects holding the refined element mesh and its light, for what
cannot hold a result in place (instances, shared meshes, topology-changing modifiers) or
when Output is Baked Copies. The originals are hidden, not deleted, and come back when
the copies are cleared.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import BakeInputError
from . import report, viewport
from .attributes import COLOR_TYPES, check_exposure, check_name, check_storable, corner_values
from .extract import Extraction, is_read_only, resolve

COPY_TAG = "radiosity_bake_copy"  # on a copy: the bake (attribute) name
SOURCE_TAG = "radiosity_source"  # on a copy: name of the object it replaces
HIDDEN_TAG = "radiosity_hidden_by"  # on an original we hid: the bake name
PREV_HIDE_TAG = "radiosity_prev_hide"  # on an original we hid: [hide_viewport, hide_render]
COPY_BUILTIN_NAMES = frozenset({"position", "material_index", "sharp_face"})


def _check_result(extraction: Extraction, result) -> tuple:
    ev = np.asarray(result.element_vertices, dtype=np.float64)
    et = np.asarray(result.element_triangles)
    es = np.asarray(result.element_source)
    er = np.asarray(result.element_vertex_radiance, dtype=np.float64)
    t_count = len(extraction.scene.triangles)
    if ev.ndim != 2 or ev.shape[1] != 3 or er.shape != ev.shape:
        raise BakeInputError("element_vertices / element_vertex_radiance must both be (N, 3)")
    if et.ndim != 2 or et.shape[1] != 3 or es.shape != (len(et),):
        raise BakeInputError("element_triangles must be (E, 3) and element_source (E,)")
    if len(et) and (et.min() < 0 or et.max() >= len(ev)):
        raise BakeInputError("element_triangles index outside element_vertices")
    if len(es) and (es.min() < 0 or es.max() >= t_count):
        raise BakeInputError("element_source index outside the input triangles")
    if not (np.all(np.isfinite(ev)) and np.all(np.isfinite(er))):
        raise BakeInputError("element mesh contains NaN or infinite values")
    return ev, et.astype(np.int64), es.astype(np.int64), er


def _build_mesh(mesh_name, co, tris, slots, smooth, colors, attr_name, materials):
    import bpy

    me = bpy.data.meshes.new(mesh_name)
    me.vertices.add(len(co))
    me.vertices.foreach_set("co", co.astype(np.float32).ravel())
    me.loops.add(3 * len(tris))
    me.loops.foreach_set("vertex_index", tris.astype(np.int32).ravel())
    me.polygons.add(len(tris))
    me.polygons.foreach_set("loop_start", np.arange(0, 3 * len(tris), 3, dtype=np.int32))
    me.polygons.foreach_set("loop_total", np.full(len(tris), 3, dtype=np.int32))
    me.polygons.foreach_set("material_index", slots.astype(np.int32))
    me.polygons.foreach_set("use_smooth", smooth.astype(bool))
    me.update(calc_edges=True)
    for mat in materials:
        me.materials.append(mat)
    rgba = np.ones((len(co), 4), dtype=np.float32)
    rgba[:, :3] = colors
    return _with_bake(me, attr_name, "POINT", rgba)


def _with_bake(me, name: str, domain: str, rgba: np.ndarray):
    """``me`` (a new copy's mesh) with the bake as its active FLOAT_COLOR attribute
    ``name`` on ``domain``; the mesh is removed if Blender refuses the name."""
    import bpy

    attr = me.color_attributes.new(name, "FLOAT_COLOR", domain)
    if attr is None:
        bpy.data.meshes.remove(me)
        raise BakeInputError(f"Attribute name {name!r} is taken by Blender itself; "
                             "choose another name")
    attr.data.foreach_set("color", rgba.ravel())
    viewport.set_active_color(me, name)
    return me


def _hide_original(obj, name: str, warn: list) -> None:
    if obj.library is not None or getattr(obj, "override_library", None) is not None:
        report.warn(warn, report.LIBRARY, obj.name,
                    f"'{obj.name}' is linked from a library and cannot be hidden: hide it "
                    "(or its collection) to see only the baked copy")
        return
    if obj.get(HIDDEN_TAG) is None:
        obj[PREV_HIDE_TAG] = [int(obj.hide_viewport), int(obj.hide_render)]
    obj[HIDDEN_TAG] = name
    obj.hide_viewport = True
    obj.hide_render = True


def _unhide_original(obj) -> None:
    prev = obj.get(PREV_HIDE_TAG)
    if prev is not None and len(prev) == 2:
        obj.hide_viewport, obj.hide_render = bool(prev[0]), bool(prev[1])
    else:
        obj.hide_viewport = obj.hide_render = False
    for tag in (HIDDEN_TAG, PREV_HIDE_TAG):
        if tag in obj:
            del obj[tag]


def _remove_copy(obj) -> None:
    import bpy

    mesh = obj.data
    bpy.data.objects.remove(obj)
    if mesh is not None and mesh.users == 0:
        bpy.data.meshes.remove(mesh)


def _source_mesh(t, corner_radiance, exposure: float, name: str, depsgraph):
    """A copy of the evaluated mesh of occurrence ``t`` (its faces, UV maps, materials and
    attributes, modifiers applied) with the bake as a CORNER attribute ``name``; None when
    that mesh is not the one the bake saw (an instance made inside a node tree)."""
    import bpy

    src = resolve(bpy.data.objects, t.object_key)
    if src is None:
        return None
    me = bpy.data.meshes.new_from_object(src.evaluated_get(depsgraph),
                                         preserve_all_data_layers=True, depsgraph=depsgraph)
    if len(me.loops) != t.loop_count:
        bpy.data.meshes.remove(me)
        return None
    for attr in [a for a in me.attributes if a.name == name]:
        me.attributes.remove(attr)
    return _with_bake(me, name, "CORNER", corner_values(t, corner_radiance, exposure))


def _carry_over(obj, src) -> None:
    """The source's parent (placement kept) and custom properties onto its copy."""
    matrix = obj.matrix_world.copy()
    if src.parent is not None:
        obj.parent = src.parent
        obj.parent_type = src.parent_type
        obj.matrix_world = matrix
    for key in src.keys():
        if key not in (COPY_TAG, SOURCE_TAG, HIDDEN_TAG, PREV_HIDE_TAG, "radiosity",
                       "_RNA_UI") and key not in obj:
            try:
                obj[key] = src[key]
            except (TypeError, ValueError):
                pass  # a property type Blender will not copy this way


def write_baked_copies(extraction: Extraction, result, *, name: str,
                       collection_name: str = "Radiosity Bake", exposure: float = 1.0,
                       only_needs_copy: bool = False, scene=None,
                       warnings: list[str] | None = None, topology: str = "REFINED") -> list:
    """New objects carrying the bake of the occurrences that receive it.

    ``topology`` REFINED: the refined element mesh with a POINT colour attribute ``name``
    (its finer detail, new faces); SOURCE: the occurrence's own evaluated mesh (faces, UV
    maps, materials, attributes) with a CORNER attribute, or the refined mesh where that
    cannot be matched. One copy per receiving target (``only_needs_copy``: those that
    cannot be written in place). A copy has its source's world matrix, parent and custom
    properties. The replaced originals (the instancer, for instances) are hidden in
    viewport and render, never deleted; ``clear_bake`` restores them. Copies of a previous
    bake with the same name are replaced (and their names reused). Returns the new
    objects."""
    import bpy
    from mathutils import Matrix

    warn = extraction.warnings if warnings is None else warnings
    check_name(name)
    exposure = check_exposure(exposure)
    ev, et, es, er = _check_result(extraction, result)
    elem_target = extraction.tri_target[es] if len(es) else np.zeros(0, np.int64)
    order = np.argsort(elem_target, kind="stable")
    bounds = np.searchsorted(elem_target[order], np.arange(len(extraction.targets) + 1))

    # 1. Compute all copies.
    plans = []
    for i, t in enumerate(extraction.targets):
        if not t.receives or (only_needs_copy and not t.needs_copy):
            continue
        sel = order[bounds[i]:bounds[i + 1]]
        if len(sel) == 0:
            report.warn(warn, report.COPY, t.object_name,
                        f"{t.label}: the result has no elements, no copy made")
            continue
        tris = et[sel]
        used, inverse = np.unique(tris, return_inverse=True)
        tris = inverse.reshape(-1, 3)
        m = t.matrix_world
        try:
            inv = np.linalg.inv(m)
        except np.linalg.LinAlgError:  # flattened (scale 0): the copy lives in world space
            inv = m = np.eye(4)
            report.warn(warn, report.COPY, t.object_name,
                        f"{t.label} has a flat (singular) transform: its copy is made in "
                        "world space")
        else:
            if t.flipped:  # mirrored matrix: local winding is the reverse of world winding
                tris = tris[:, [0, 2, 1]]
        local = ev[used] @ inv[:3, :3].T + inv[:3, 3]
        local_tri = es[sel] - t.tri_start
        rgb = er[used] * exposure
        with np.errstate(over="ignore"):
            check_storable(rgb.astype(np.float32))
        plans.append((t, m, local, tris, t.tri_slot[local_tri], t.tri_smooth[local_tri], rgb))

    # 2. Create them (all or none), then replace the old ones.
    scene = scene or bpy.context.scene
    coll = bpy.data.collections.get(collection_name)
    new_coll = coll is None or coll.library is not None
    if new_coll:
        coll = bpy.data.collections.new(collection_name)
    if coll.name not in scene.collection.children and coll is not scene.collection:
        try:
            scene.collection.children.link(coll)
        except RuntimeError:
            pass  # already linked deeper in the hierarchy
    replaced = {(t.instancer_key or t.object_key)[0] for t, *_ in plans}
    old = [o for o in bpy.data.objects if o.get(COPY_TAG) == name
           and o.get(SOURCE_TAG) in replaced]

    copies = []
    # once: linking each new copy would make every later call evaluate the scene again
    depsgraph = bpy.context.evaluated_depsgraph_get() if topology == "SOURCE" else None
    try:
        for t, m, local, tris, slots, smooth, colors in plans:
            base = f"{t.object_name}_{name}"
            me = None
            # (a flat transform cannot place the object's mesh: the refined one, in world
            # space, stands in)
            if topology == "SOURCE" and abs(np.linalg.det(t.matrix_world[:3, :3])) > 1e-12:
                me = _source_mesh(t, result.corner_radiance, exposure, name, depsgraph)
                if me is None:
                    report.warn(warn, report.COPY, t.object_name,
                                f"{t.label}: its mesh is made inside a node tree; the "
                                "copy holds the refined mesh instead")
                else:
                    me.name = base
            if me is None:
                mats = [None if k is None else resolve(bpy.data.materials, k)
                        for k in t.material_keys]
                me = _build_mesh(base, local, tris, slots, smooth, colors, name, mats)
            obj = bpy.data.objects.new(base, me)
            copies.append(obj)
            obj.matrix_world = Matrix(m.tolist())
            src = resolve(bpy.data.objects, t.instancer_key or t.object_key)
            if src is not None and t.instancer_key is None:
                _carry_over(obj, src)
            obj[COPY_TAG] = name
            obj[SOURCE_TAG] = (t.instancer_key or t.object_key)[0]
            coll.objects.link(obj)
            # also where the source is, so that what exports or hides a collection of
            # the scene's takes the copy along (the instancer's, for an instance)
            for c in (src.users_collection if src is not None else ()):
                if c is not coll and c.library is None and obj.name not in c.objects:
                    c.objects.link(obj)
    except BaseException:
        for obj in copies:
            _remove_copy(obj)
        if new_coll and not coll.objects and not coll.children:
            bpy.data.collections.remove(coll)
        raise
    for obj in old:
        _remove_copy(obj)
    for obj, (t, *_rest) in zip(copies, plans, strict=True):
        base = f"{t.object_name}_{name}"
        if obj.name != base and bpy.data.objects.get(base) is None:
            obj.name = base  # made while the old copy still had the name
        if obj.data.name != base and bpy.data.meshes.get(base) is None:
            obj.data.name = base

    in_place = set()
    if only_needs_copy:
        in_place = {t.object_key for t in extraction.targets if t.receives and not t.needs_copy}
    to_hide = {}
    for t, *_rest in plans:
        source_key = t.instancer_key or t.object_key
        if source_key in in_place:
            report.warn(warn, report.COPY, source_key[0],
                        f"'{source_key[0]}' stays visible because part of it is baked in "
                        f"place; the copy of {t.label} may show twice")
            continue
        to_hide[source_key] = resolve(bpy.data.objects, source_key)
    for obj in to_hide.values():
        if obj is not None:
            _hide_original(obj, name, warn)
    return copies


def clear_bake(objects, name: str) -> int:
    """Undo a bake called ``name`` on ``objects`` (None = every object in the file).

    Removes the colour attribute from their meshes and deletes baked copies that belong to
    them (given directly, or copies whose source is among them), then restores the
    visibility of originals we hid.  Returns how many attributes and copies were removed."""
    import bpy

    objs = list(bpy.data.objects) if objects is None else [o for o in objects if o is not None]
    names = {o.name for o in objs}
    removed = 0
    sources = set()
    for copy in [o for o in bpy.data.objects if o.get(COPY_TAG) == name]:
        if objects is None or copy.name in names or copy.get(SOURCE_TAG) in names:
            sources.add(copy.get(SOURCE_TAG))
            names.discard(copy.name)
            _remove_copy(copy)
            removed += 1
    remaining = {o.get(SOURCE_TAG) for o in bpy.data.objects if o.get(COPY_TAG) == name}
    for obj in bpy.data.objects:
        if obj.get(HIDDEN_TAG) == name and (obj.name in sources or obj.name in names):
            if obj.name not in remaining:
                _unhide_original(obj)
    done = set()
    for obj in bpy.data.objects:
        if obj.name not in names or obj.type != "MESH" or obj.data is None:
            continue
        mesh = obj.data
        if mesh.session_uid in done or is_read_only(mesh):
            continue
        done.add(mesh.session_uid)
        attr = mesh.attributes.get(name)
        if attr is not None and attr.data_type in COLOR_TYPES:
            mesh.attributes.remove(attr)
            removed += 1
    return removed
