"""Write bake results back into Blender: corner colour attributes or baked copies.

Writes are all-or-nothing: every array is validated and computed before Blender data is
touched, and an existing attribute of the same name is only replaced once the new one is
complete.  Values are linear radiance (× ``exposure``), what a Cycles Combined bake stores.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.arrays import sum_rows
from ..core.errors import BakeInputError
from .extract import Extraction, Target, _is_read_only, resolve
from .materials import linear_to_srgb

COLOR_TYPES = ("FLOAT_COLOR", "BYTE_COLOR")
COPY_TAG = "radiosity_bake_copy"  # on a copy: the bake (attribute) name
SOURCE_TAG = "radiosity_source"  # on a copy: name of the object it replaces
HIDDEN_TAG = "radiosity_hidden_by"  # on an original we hid: the bake name
PREV_HIDE_TAG = "radiosity_prev_hide"  # on an original we hid: [hide_viewport, hide_render]
_TMP_SUFFIX = ".radiosity_tmp"
_OLD_SUFFIX = ".radiosity_old"
# Longest attribute name Blender stores, in UTF-8 bytes (MAX_CUSTOMDATA_LAYER_NAME is 68 with
# the terminating NUL since 4.0); ``color_attributes.new`` returns None for longer names.
MAX_NAME_BYTES = 67
# Attributes every baked copy has (``_build_mesh``): a colour attribute cannot take these.
COPY_BUILTIN_NAMES = frozenset({"position", "material_index", "sharp_face"})


def fit_name(base: str, suffix: str = "") -> str:
    """``base + suffix``, with ``base`` cut at a character boundary so that the whole fits
    an attribute name (temporary and preview names of a long attribute name)."""
    room = MAX_NAME_BYTES - len(suffix.encode())
    raw = base.encode()
    if len(raw) > room:
        base = raw[:room].decode("utf-8", "ignore")
    return base + suffix


def _check_name(name: str) -> None:
    if not isinstance(name, str) or not name.strip() or name.startswith("."):
        raise BakeInputError(f"Invalid attribute name {name!r}")
    if len(name.encode()) > MAX_NAME_BYTES:
        raise BakeInputError(f"Attribute name {name[:20]!r}… is too long: Blender keeps at "
                             f"most {MAX_NAME_BYTES} bytes")


def _check_storable(values: np.ndarray) -> None:
    """Float32 overflow (enormous emission × exposure) would store inf."""
    if not np.all(np.isfinite(values)):
        raise BakeInputError("The baked light is too bright to store as 32-bit floats "
                             "(enormous emission or exposure): lower the exposure")


def _check_exposure(exposure: float) -> float:
    exposure = float(exposure)
    if not math.isfinite(exposure) or exposure < 0.0:
        raise BakeInputError(f"Exposure must be a finite number ≥ 0, not {exposure}")
    return exposure


def corner_values(target: Target, corner_radiance: np.ndarray, exposure: float = 1.0
                  ) -> np.ndarray:
    """(loop_count, 4) RGBA per evaluated corner of ``target``.

    A corner used by several triangles of an n-gon gets their mean; a corner no kept
    triangle covers (its face was degenerate) takes the mean of the vertex's other corners."""
    n = target.loop_count
    loops = target.loops.reshape(-1)
    vals = np.asarray(corner_radiance[target.triangles()], dtype=np.float64).reshape(-1, 3)
    cnt = np.bincount(loops, minlength=n).astype(np.float64)
    acc = sum_rows(loops, vals, n)
    missing = cnt == 0
    rgb = acc / np.maximum(cnt, 1.0)[:, None]
    if np.any(missing):
        verts = target.loop_verts
        nv = int(verts.max()) + 1 if len(verts) else 0
        have = ~missing
        vcnt = np.bincount(verts[have], minlength=nv).astype(np.float64)
        vacc = sum_rows(verts[have], rgb[have], nv)
        vmean = vacc / np.maximum(vcnt, 1.0)[:, None]
        rgb[missing] = vmean[verts[missing]]
    out = np.ones((n, 4), dtype=np.float32)
    with np.errstate(over="ignore"):  # inf is refused by the writer (_check_storable)
        out[:, :3] = rgb * exposure
    return out


def _edit_loop_count(mesh) -> int:
    import bmesh

    bm = bmesh.from_edit_mesh(mesh)
    return sum(len(f.loops) for f in bm.faces)


def _fill_edit_layer(mesh, layer_name: str, data_type: str, values: np.ndarray) -> None:
    """Edit mode: the BMesh is the truth (Mesh data is overwritten on leaving edit mode),
    and attribute arrays are not accessible, so corners are set through bmesh in mesh
    corner order (faces in order, each from its first loop)."""
    import bmesh

    bm = bmesh.from_edit_mesh(mesh)
    if data_type == "FLOAT_COLOR":
        layer = bm.loops.layers.float_color[layer_name]
        vals = values
    else:  # bmesh byte colours are the stored (sRGB-encoded) values
        layer = bm.loops.layers.color[layer_name]
        vals = values.copy()
        vals[:, :3] = linear_to_srgb(values[:, :3])
    rows = vals.tolist()
    i = 0
    for face in bm.faces:
        for loop in face.loops:
            loop[layer] = rows[i]
            i += 1
    bmesh.update_edit_mesh(mesh, loop_triangles=False, destructive=False)


def _write_tmp(mesh, tmp: str, data_type: str, values: np.ndarray) -> None:
    """Fill a fresh CORNER attribute ``tmp`` with ``values`` (linear RGBA per corner)."""
    stale = mesh.attributes.get(tmp)
    if stale is not None:
        mesh.attributes.remove(stale)
    attr = mesh.color_attributes.new(tmp, data_type, "CORNER")
    if attr is None:
        raise BakeInputError(f"Blender refused to add attribute {tmp!r} to mesh '{mesh.name}'")
    if mesh.is_editmode:
        _fill_edit_layer(mesh, tmp, data_type, values)
    else:
        # ``color`` is linear for both types: Blender encodes BYTE_COLOR to sRGB itself.
        attr.data.foreach_set("color", values.ravel())


def _make_active(mesh, name: str) -> None:
    ca = mesh.color_attributes
    ca.active_color_name = name
    if hasattr(ca, "default_color_name"):
        ca.default_color_name = name  # the render colour
    else:
        ca.render_color_index = [a.name for a in ca].index(name)


def write_corner_colors(extraction: Extraction, corner_radiance, *, name: str,
                        data_type: str = "FLOAT_COLOR", exposure: float = 1.0,
                        warnings: list[str] | None = None,
                        backups: list | None = None) -> list[str]:
    """Store ``corner_radiance`` (T, 3, 3) as a CORNER colour attribute ``name`` on every
    receiving target that can hold it in place; returns the names of the meshes written.

    FLOAT_COLOR keeps linear values as they are.  BYTE_COLOR is written through the
    attribute's linear ``color`` property, so Blender stores the sRGB encoding and both
    types display alike (values clip to [0, 1]; lower ``exposure`` to fit).
    The attribute becomes the active and the render colour.  Targets that need baked
    copies, and library meshes, are skipped with a warning (in ``warnings``, default the
    extraction's); a mesh shared by several targets is written once.

    With a ``backups`` list, a replaced attribute is kept under a backup name and
    ``(mesh, backup_name or None)`` is appended per written mesh, so that the caller can
    still ``rollback_backups`` (a later step failed) or ``commit_backups``."""
    warn = extraction.warnings if warnings is None else warnings
    _check_name(name)
    if data_type not in COLOR_TYPES:
        raise BakeInputError(f"data_type must be one of {COLOR_TYPES}, not {data_type!r}")
    exposure = _check_exposure(exposure)
    cr = np.asarray(corner_radiance, dtype=np.float64)
    t_count = len(extraction.scene.triangles)
    if cr.shape != (t_count, 3, 3):
        raise BakeInputError(f"corner_radiance has shape {cr.shape}, expected {(t_count, 3, 3)}")
    if not np.all(np.isfinite(cr)):
        raise BakeInputError("corner_radiance contains NaN or infinite values")

    # 1. Validate and compute everything.
    plans = []
    seen = set()
    for t in extraction.targets:
        if not t.receives:
            continue
        if t.needs_copy:
            warn.append(f"{t.label} not written in place: {t.copy_reason} (needs a baked copy)")
            continue
        if t.mesh_key in seen:
            continue
        mesh = t.mesh()
        if mesh is None:
            raise BakeInputError(f"The mesh of {t.label} no longer exists; bake again")
        if _is_read_only(mesh):
            warn.append(f"Mesh '{mesh.name}' is linked from a library (read-only): skipped")
            continue
        nloops = _edit_loop_count(mesh) if mesh.is_editmode else len(mesh.loops)
        if nloops != t.loop_count:
            raise BakeInputError(f"Mesh '{mesh.name}' changed since the bake started; "
                                 "bake again")
        old = mesh.attributes.get(name)
        if old is not None and old.data_type not in COLOR_TYPES:
            raise BakeInputError(f"Mesh '{mesh.name}' already has a non-colour attribute "
                                 f"'{name}'; choose another name")
        seen.add(t.mesh_key)
        values = corner_values(t, cr, exposure)
        _check_storable(values)
        plans.append((mesh, values))

    # 2. Write into temporary attributes; on any failure remove them all.
    tmp = fit_name(name, _TMP_SUFFIX)
    written = []
    try:
        for mesh, values in plans:
            written.append(mesh)
            _write_tmp(mesh, tmp, data_type, values)
    except Exception:
        for mesh in written:
            stale = mesh.attributes.get(tmp)
            if stale is not None:
                mesh.attributes.remove(stale)
        raise

    # 3. Swap in: only now is an existing attribute replaced.
    for mesh in written:
        old = mesh.attributes.get(name)
        if old is not None and backups is not None:
            backup = fit_name(name, _OLD_SUFFIX)
            stale = mesh.attributes.get(backup)
            if stale is not None:
                mesh.attributes.remove(stale)
            old.name = backup
            backups.append((mesh, backup))
        elif old is not None:
            mesh.attributes.remove(old)
        elif backups is not None:
            backups.append((mesh, None))
        mesh.attributes[tmp].name = name
        _make_active(mesh, name)
        if not mesh.is_editmode:
            mesh.update()
    return [m.name for m in written]


def commit_backups(backups: list) -> None:
    """Drop the attributes ``write_corner_colors(..., backups=...)`` kept."""
    while backups:
        mesh, backup = backups.pop()
        old = mesh.attributes.get(backup) if backup is not None else None
        if old is not None:
            mesh.attributes.remove(old)


def rollback_backups(backups: list, name: str) -> None:
    """Undo ``write_corner_colors(..., backups=...)``: remove the new attribute ``name`` and
    give the kept one its name (and place) back."""
    while backups:
        mesh, backup = backups.pop()
        new = mesh.attributes.get(name)
        if new is not None:
            mesh.attributes.remove(new)
        old = mesh.attributes.get(backup) if backup is not None else None
        if old is not None:
            old.name = name
        if not mesh.is_editmode:
            mesh.update()


# ---------------------------------------------------------------------------------------
# Baked copies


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
    attr = me.color_attributes.new(attr_name, "FLOAT_COLOR", "POINT")
    if attr is None:
        bpy.data.meshes.remove(me)
        raise BakeInputError(f"Attribute name {attr_name!r} is taken by Blender itself; "
                             "choose another name")
    rgba = np.ones((len(co), 4), dtype=np.float32)
    rgba[:, :3] = colors
    attr.data.foreach_set("color", rgba.ravel())
    _make_active(me, attr_name)
    return me


def _hide_original(obj, name: str, warn: list[str]) -> None:
    if obj.library is not None or getattr(obj, "override_library", None) is not None:
        warn.append(f"'{obj.name}' is linked from a library and cannot be hidden: hide it "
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


def write_baked_copies(extraction: Extraction, result, *, name: str,
                       collection_name: str = "Radiosity Bake", exposure: float = 1.0,
                       only_needs_copy: bool = False, scene=None,
                       warnings: list[str] | None = None) -> list:
    """New objects carrying the refined element mesh with a POINT colour attribute ``name``.

    One copy per receiving target (object occurrence; ``only_needs_copy`` limits it to the
    targets that cannot be written in place).  A copy stays in its source's local space
    with the source's world matrix, so it follows the same placement; materials and smooth
    shading are carried over.  The replaced originals (the instancer, for instances) are
    hidden in viewport and render, never deleted; ``clear_bake`` restores them.  Copies of
    a previous bake with the same name are replaced.  Returns the new objects."""
    import bpy
    from mathutils import Matrix

    warn = extraction.warnings if warnings is None else warnings
    _check_name(name)
    exposure = _check_exposure(exposure)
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
            warn.append(f"{t.label}: the result has no elements, no copy made")
            continue
        tris = et[sel]
        used, inverse = np.unique(tris, return_inverse=True)
        tris = inverse.reshape(-1, 3)
        m = t.matrix_world
        try:
            inv = np.linalg.inv(m)
        except np.linalg.LinAlgError:  # flattened (scale 0): the copy lives in world space
            inv = m = np.eye(4)
            warn.append(f"{t.label} has a flat (singular) transform: its copy is made in "
                        "world space")
        else:
            if t.flipped:  # mirrored matrix: local winding is the reverse of world winding
                tris = tris[:, [0, 2, 1]]
        local = ev[used] @ inv[:3, :3].T + inv[:3, 3]
        local_tri = es[sel] - t.tri_start
        rgb = er[used] * exposure
        with np.errstate(over="ignore"):
            _check_storable(rgb.astype(np.float32))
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
    try:
        for t, m, local, tris, slots, smooth, colors in plans:
            mats = [None if k is None else resolve(bpy.data.materials, k)
                    for k in t.material_keys]
            base = f"{t.object_name}_{name}"
            me = _build_mesh(base, local, tris, slots, smooth, colors, name, mats)
            obj = bpy.data.objects.new(base, me)
            copies.append(obj)
            obj.matrix_world = Matrix(m.tolist())
            obj[COPY_TAG] = name
            obj[SOURCE_TAG] = (t.instancer_key or t.object_key)[0]
            coll.objects.link(obj)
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
            warn.append(f"'{source_key[0]}' stays visible because part of it is baked in "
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
        if mesh.session_uid in done or _is_read_only(mesh):
            continue
        done.add(mesh.session_uid)
        attr = mesh.attributes.get(name)
        if attr is not None and attr.data_type in COLOR_TYPES:
            mesh.attributes.remove(attr)
            removed += 1
    return removed
