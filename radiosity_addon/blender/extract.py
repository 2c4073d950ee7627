"""Evaluated Blender scene -> core ``SceneInput`` plus the bookkeeping to write results back.

Geometry comes from the depsgraph (modifiers, geometry nodes, instances) in world space.
Every mesh occurrence (an object, a linked duplicate, an instance) becomes one ``Target``
owning a contiguous run of core triangles; for each core corner it remembers the corner
(loop) index of the evaluated mesh, so ``corner_radiance`` can be written to a
corner-domain attribute without any search.  All per-triangle work is numpy.

Where a result cannot be stored on the original mesh (instances, meshes shared by several
occurrences, topology-changing modifiers, non-mesh objects, library data) the target is
flagged ``needs_copy`` and the writer makes a baked copy instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.errors import BakeInputError
from ..core.scene import SceneInput
from . import material_bake
from .lights import convert_light
from .materials import MAX_REFLECTANCE, material_response, plain_response
from .report import COPY, GEOMETRY, MATERIAL, SHARED, SKIPPED, BakeWarning, warn
from .scope import MESH_TYPES
from .world import world_light

# Per-object switches: ``obj.radiosity.<attr>`` (PropertyGroup, if the UI registers one)
# wins over the ID property ``obj["radiosity_<attr>"]``; both default to the value here.
FLAG_DEFAULTS = {
    "casts_shadows": True,  # OCCLUDER
    "contributes_light": True,  # REFLECTS
    "receives_bake": True,  # gets the result written
    "two_sided": None,  # None = automatic: open meshes are two-sided, closed ones not
}
_DEGENERATE_REL = 1e-10  # |cross| / longest_edge² below this is a zero-area triangle


def object_flag(obj, name: str):
    """Value of a per-object radiosity switch (see ``FLAG_DEFAULTS``)."""
    group = getattr(obj, "radiosity", None)
    if group is not None and hasattr(group, name):
        value = getattr(group, name)
        if isinstance(value, str):  # enum style: 'AUTO' / 'ON' / 'OFF'
            return {"ON": True, "OFF": False}.get(value.upper(), FLAG_DEFAULTS[name])
        return value
    try:
        value = obj.get("radiosity_" + name, FLAG_DEFAULTS[name])
    except TypeError:  # ID without IDProperties support
        return FLAG_DEFAULTS[name]
    return FLAG_DEFAULTS[name] if value is None else bool(value)


def _key(idblock) -> tuple[str, str | None] | None:
    """Name + library path: how to find an ID again after undo invalidated pointers."""
    if idblock is None:
        return None
    lib = idblock.library
    return (idblock.name, lib.filepath if lib is not None else None)


def resolve(collection, key):
    """Look an ID up in ``bpy.data.<collection>`` by a key from ``_key`` (None if gone)."""
    if key is None:
        return None
    name, lib = key
    if lib is None:
        found = collection.get(name)
        return found if found is not None and found.library is None else None
    return collection.get((name, lib))


@dataclass
class Target:
    """One mesh occurrence in the bake and where its core triangles live.

    ``loops[i, k]`` is the evaluated-mesh corner index of corner k of core triangle
    ``tri_start + i``.  When ``needs_copy`` is False the evaluated corners are the original
    mesh's corners, so the writer can store values there directly."""

    object_key: tuple  # original object (for instances: the instanced source object)
    mesh_key: tuple | None  # original Mesh datablock, None for curves/text/metaballs
    instancer_key: tuple | None  # object doing the instancing, None for real objects
    matrix_world: np.ndarray  # (4, 4)
    tri_start: int
    tri_count: int
    loops: np.ndarray  # (tri_count, 3) int64
    loop_count: int  # corners of the evaluated mesh
    loop_verts: np.ndarray  # (loop_count,) vertex of each evaluated corner
    tri_slot: np.ndarray  # (tri_count,) material slot index
    tri_smooth: np.ndarray  # (tri_count,) bool, smooth shading of the source face
    material_keys: list  # per slot, key of the material (None for an empty slot)
    receives: bool = True
    needs_copy: bool = False
    copy_reason: str | None = None
    flipped: bool = False  # negative-determinant matrix: winding was reversed
    two_sided: bool = False
    closed: bool = False

    @property
    def object_name(self) -> str:
        return self.object_key[0]

    @property
    def mesh_name(self) -> str | None:
        return self.mesh_key[0] if self.mesh_key else None

    @property
    def is_instance(self) -> bool:
        return self.instancer_key is not None

    @property
    def label(self) -> str:
        """How an artist recognises the occurrence in messages."""
        if self.instancer_key is None:
            return f"'{self.object_name}'"
        return f"'{self.object_name}' (instanced by '{self.instancer_key[0]}')"

    def triangles(self) -> slice:
        return slice(self.tri_start, self.tri_start + self.tri_count)

    def object(self):
        import bpy

        return resolve(bpy.data.objects, self.object_key)

    def mesh(self):
        import bpy

        return resolve(bpy.data.meshes, self.mesh_key)

    def instancer(self):
        import bpy

        return resolve(bpy.data.objects, self.instancer_key)


@dataclass
class Extraction:
    """What the core needs (``scene``) and what the writers need (``targets``)."""

    scene: SceneInput
    targets: list[Target]
    warnings: list[BakeWarning] = field(default_factory=list)
    tri_target: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def receiving_targets(self) -> list[Target]:
        return [t for t in self.targets if t.receives]


def flush_edit_mode(objects) -> int:
    """Copy edit-mode changes into the original meshes (``update_from_editmode``).

    In edit mode the original ``Mesh`` lags behind the BMesh being edited, so corner
    indices could not be matched and written values would be lost.  Call this before
    taking the depsgraph; returns how many objects were flushed."""
    n = 0
    for obj in objects:
        if obj.type == "MESH" and obj.data is not None and obj.data.is_editmode:
            obj.update_from_editmode()
            n += 1
    return n


@dataclass
class _MeshData:
    """Local-space arrays of one evaluated mesh (shared by all its instances)."""

    co: np.ndarray  # (V, 3)
    tri_verts: np.ndarray  # (T, 3)
    tri_loops: np.ndarray  # (T, 3)
    tri_mat: np.ndarray  # (T,)
    tri_poly: np.ndarray  # (T,)
    tri_smooth: np.ndarray  # (T,)
    corner_normals: np.ndarray | None  # (L, 3)
    loop_verts: np.ndarray  # (L,)
    poly_count: int
    closed: bool


def _get(coll, attr, n, dtype, width=1):
    buf = np.empty(n * width, dtype=dtype)
    if n:
        coll.foreach_get(attr, buf)
    return buf.reshape(-1, width) if width > 1 else buf


def _read_mesh(mesh) -> _MeshData:
    nv, nl, npoly = len(mesh.vertices), len(mesh.loops), len(mesh.polygons)
    co = _get(mesh.vertices, "co", nv, np.float32, 3).astype(np.float64)
    lt = mesh.loop_triangles
    nt = len(lt)
    tri_verts = _get(lt, "vertices", nt, np.int32, 3).astype(np.int64)
    tri_loops = _get(lt, "loops", nt, np.int32, 3).astype(np.int64)
    tri_mat = _get(lt, "material_index", nt, np.int32)
    tri_poly = _get(lt, "polygon_index", nt, np.int32)
    smooth = _get(mesh.polygons, "use_smooth", npoly, bool)
    tri_smooth = smooth[tri_poly] if npoly else np.zeros(nt, bool)
    try:
        cn = _get(mesh.corner_normals, "vector", nl, np.float32, 3).astype(np.float64)
    except (AttributeError, RuntimeError):
        cn = None
    loop_verts = _get(mesh.loops, "vertex_index", nl, np.int32)
    edge_of_loop = _get(mesh.loops, "edge_index", nl, np.int32)
    ne = len(mesh.edges)
    closed = bool(ne) and bool(np.all(np.bincount(edge_of_loop, minlength=ne) == 2))
    return _MeshData(co, tri_verts, tri_loops, tri_mat, tri_poly, tri_smooth, cn, loop_verts,
                     npoly, closed)


def _same_topology(orig_mesh, data: _MeshData) -> bool:
    """Do the evaluated corners correspond 1:1 to the original mesh's corners?"""
    if len(orig_mesh.loops) != len(data.loop_verts) or len(orig_mesh.polygons) != data.poly_count:
        return False
    if len(orig_mesh.vertices) != len(data.co):
        return False
    lv = _get(orig_mesh.loops, "vertex_index", len(orig_mesh.loops), np.int32)
    return bool(np.array_equal(lv, data.loop_verts))


def is_read_only(idblock) -> bool:
    return idblock.library is not None or getattr(idblock, "override_library", None) is not None


class _Builder:
    """Accumulates occurrences; all arrays are concatenated once at the end."""

    def __init__(self):
        self.vertices: list[np.ndarray] = []
        self.triangles: list[np.ndarray] = []
        self.materials: list[np.ndarray] = []
        self.flags: list[np.ndarray] = []
        self.normals: list[np.ndarray] = []
        self.targets: list[Target] = []
        self.nv = 0
        self.nt = 0
        self.mat_index: dict = {}
        self.reflectance: list[np.ndarray] = []
        self.emission: list[np.ndarray] = []
        self.warnings: list[BakeWarning] = []
        self.target_data: list[tuple] = []  # (source object, original mesh, _MeshData)
        self.originals: list = []  # per material index: the original material (or None)
        self.scans: list = []  # per material index: material_bake.MaterialScan, or None
        self.fallback_notes: dict = {}  # index -> note of the one-colour reading
        self.units: list = []  # material_bake.Unit: triangles Cycles evaluates
        self.shared: dict = {}  # occurrences of a mesh that share an evaluation
        self.copies: list = []  # (core triangles, core triangles they copy)
        self.attributes: dict = {}  # mesh pointer -> material_bake.MeshAttributes
        self.digests: dict = {}  # mesh pointer -> material_bake.digest of its content

    def material(self, mat, evaluate: bool = True) -> int:
        """Index of ``mat`` in the material table. Plain values are read here; anything
        else Cycles evaluates later (``evaluate``), with its one-colour reading
        (material_response) kept for where it cannot."""
        key = None if mat is None else _key(mat.original)
        idx = self.mat_index.get(key)
        if idx is None:
            orig = None if mat is None else mat.original
            idx = len(self.reflectance)
            plain = plain_response(orig) if evaluate else None
            found = None
            if plain is None:
                refl, em, note = material_response(orig)
                if evaluate:
                    found = material_bake.scan(orig)
                    if note:
                        self.fallback_notes[idx] = note
                elif note:
                    warn(self.warnings, MATERIAL, orig.name, note)
            else:
                refl, em, note = plain
                if note:
                    warn(self.warnings, MATERIAL, "" if orig is None else orig.name, note)
            self.mat_index[key] = idx
            self.reflectance.append(refl)
            self.emission.append(em)
            self.originals.append(orig)
            self.scans.append(found)
        return idx

    def add_units(self, src_obj, ptr, keep, tri_mats, data, attrs, tv, tl, world, matrix,
                  flipped) -> None:
        """The occurrence's triangles whose materials Cycles evaluates, one unit per
        space; occurrences of one mesh (or of equal meshes) share a unit where the
        material does not read world positions."""
        core = self.nt + np.arange(len(tv))
        spaces = np.array([s.space if s is not None else "" for s in self.scans], object)
        space_of = spaces[tri_mats]
        digest = None
        for space in np.unique(space_of[space_of != ""]):
            sel = np.flatnonzero(space_of == space)
            shareable = space != material_bake.WORLD
            if shareable and digest is None:
                # by content, not by datablock: copies of a mesh (Shift+D) would otherwise
                # lie on one another in object space, which Cycles' bake is very slow at
                digest = self.digests.get(ptr) if ptr is not None else None
                if digest is None:
                    digest = material_bake.digest(data.co, data.tri_verts, data.tri_loops,
                                                  data.tri_poly, attrs)
                    if ptr is not None:
                        self.digests[ptr] = digest
            key = (digest, space, src_obj.session_uid if space == material_bake.OWN else None)
            if shareable:
                seen = self.shared.get(key)
                if seen is not None and np.array_equal(seen[0], keep) and np.array_equal(
                        seen[1], tri_mats):
                    self.copies.append((core[sel], seen[2][sel]))
                    continue
                self.shared.setdefault(key, (keep, tri_mats, core))
            local = data.co[tv[sel]]
            own = space == material_bake.OWN
            values = material_bake.corner_values(attrs, tv[sel], tl[sel],
                                                 data.tri_poly[keep][sel])
            redirect = set().union(*(self.scans[m].redirect for m in np.unique(tri_mats[sel])))
            if material_bake.GENERATED in redirect:
                values[material_bake.GENERATED] = (
                    "FLOAT_VECTOR", material_bake.generated_coordinates(local, attrs.texspace))
            if material_bake.OBJECT in redirect:
                values[material_bake.OBJECT] = ("FLOAT_VECTOR", local)
            if material_bake.OBJECT_NORMAL in redirect:
                values[material_bake.OBJECT_NORMAL] = ("FLOAT_VECTOR", _local_normals(
                    data, local, tl[sel], flipped))
            self.units.append(material_bake.Unit(
                tris=core[sel], world=world[tv[sel]], corners=local if own else world[tv[sel]],
                material=tri_mats[sel],
                values={k: (kind, v.astype(np.float32)) for k, (kind, v) in values.items()},
                flipped=flipped, space=str(space),
                owner=src_obj if space == material_bake.OWN else None,
                matrix=matrix, texspace=attrs.texspace,
            ))


def _local_normals(data: _MeshData, local: np.ndarray, tri_loops: np.ndarray,
                   flipped: bool) -> np.ndarray:
    """(n, 3, 3) object-space shading normals at the corners (a Texture Coordinate
    node's Normal): the mesh's corner normals, or its faces' (corners in core order)."""
    if data.corner_normals is not None:
        return data.corner_normals[tri_loops]
    n = np.cross(local[:, 1] - local[:, 0], local[:, 2] - local[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    return np.repeat((-n if flipped else n)[:, None], 3, axis=1)


def _occurrence_flags(objs) -> dict:
    """Switches of an occurrence: all of the source object and its instancer must allow it.
    Cycles ray visibility counts too (no shadow rays -> no occluder, no diffuse rays -> no
    inter-reflection)."""
    out = {"casts_shadows": True, "contributes_light": True, "receives_bake": True,
           "two_sided": None}
    for obj in objs:
        if obj is None:
            continue
        for name in ("casts_shadows", "contributes_light", "receives_bake"):
            out[name] = out[name] and bool(object_flag(obj, name))
        ts = object_flag(obj, "two_sided")
        if ts is not None and out["two_sided"] is None:
            out["two_sided"] = bool(ts)
        out["casts_shadows"] = out["casts_shadows"] and getattr(obj, "visible_shadow", True)
        out["contributes_light"] = out["contributes_light"] and getattr(
            obj, "visible_diffuse", True)
    return out


def extract_scene(depsgraph, objects, *, include_lights: bool = True,
                  include_world: bool = True, receivers=None,
                  evaluate_materials: bool = True) -> Extraction:
    """Build the core input from ``objects`` (originals, e.g. from ``collect_objects``).

    Every occurrence of those objects in ``depsgraph.object_instances`` is included, also
    instances they create (collection instances, particles, geometry-nodes instances).
    ``receivers`` (default: all of ``objects``) limits which occurrences get results; the
    per-object switch ``receives_bake`` can turn receiving off too.  Lights are taken
    from the whole depsgraph (a light need not be in the bake scope to shine on it).
    Edit-mode meshes are flushed first (see ``flush_edit_mode``).
    Materials that are not plain values are evaluated by Cycles over their surfaces
    (material_bake); ``evaluate_materials=False`` reads them as one colour each.
    Raises BakeInputError for non-finite geometry, naming the object."""
    objects = list(objects)
    flush_edit_mode(objects)
    wanted = {o.session_uid for o in objects}
    receiving = wanted if receivers is None else {o.session_uid for o in receivers}
    b = _Builder()
    lights = []
    cache: dict[int, _MeshData] = {}
    seen_names: set[str] = set()
    inward_seen: set[str] = set()

    for inst in depsgraph.object_instances:
        ob = inst.object
        otype = ob.type
        if otype == "LIGHT":
            if include_lights:
                src = ob.original
                par = inst.parent.original if inst.is_instance and inst.parent else None
                if not src.hide_render and not (par is not None and par.hide_render):
                    light = convert_light(ob, ob.data, inst.matrix_world, b.warnings)
                    if light is not None:
                        lights.append(light)
            continue
        if otype not in MESH_TYPES:
            continue
        if inst.is_instance:
            parent = inst.parent
            if parent is None or parent.original.session_uid not in wanted:
                continue
            instancer = parent.original
        else:
            if ob.original.session_uid not in wanted:
                continue
            if ob.is_instancer and not ob.show_instancer_for_render:
                continue
            instancer = None
        src_obj = ob.original
        label = src_obj.name if instancer is None else f"{src_obj.name} (in {instancer.name})"
        matrix = np.array(inst.matrix_world, dtype=np.float64)

        # Evaluated mesh. Edit-mode meshes must go through to_mesh(): their evaluated
        # data is an edit-mesh wrapper without corner arrays.
        temp_owner = None
        if otype == "MESH" and not ob.data.is_editmode:
            mesh = ob.data
        else:
            try:
                mesh = ob.to_mesh()
            except RuntimeError:
                mesh = None
            temp_owner = ob
        attrs = ptr = None
        try:
            if mesh is None:
                data = None
            elif temp_owner is None:
                ptr = mesh.as_pointer()
                data = cache.get(ptr)
                if data is None:
                    data = cache[ptr] = _read_mesh(mesh)
            else:
                data = _read_mesh(mesh)
            slots = [s.material for s in ob.material_slots] or [None]
            mat_ids = np.array([b.material(m, evaluate_materials) for m in slots], np.int64)
            if data is not None and any(b.scans[i] is not None for i in mat_ids):
                # read while a converted mesh still exists (to_mesh_clear below)
                attrs = b.attributes.get(ptr) if ptr is not None else None
                if attrs is None:
                    attrs = material_bake.read_attributes(mesh)
                    if ptr is not None:
                        b.attributes[ptr] = attrs
        finally:
            if temp_owner is not None:
                temp_owner.to_mesh_clear()

        if data is None or len(data.tri_verts) == 0:
            if label not in seen_names:
                warn(b.warnings, SKIPPED, label, f"Object '{label}' has no faces and was skipped")
            seen_names.add(label)
            continue
        if not (np.all(np.isfinite(matrix)) and np.all(np.isfinite(data.co))):
            raise BakeInputError(f"Object '{label}' has non-finite (NaN/inf) coordinates or "
                                 "transform; fix the object or its modifiers before baking")

        # World space; a mirroring matrix turns counter-clockwise into clockwise, so the
        # corner order is swapped to keep the front (Blender's normal side) the front.
        m3 = matrix[:3, :3]
        world = data.co @ m3.T + matrix[:3, 3]
        flipped = bool(np.linalg.det(m3) < 0.0)
        order = [0, 2, 1] if flipped else [0, 1, 2]
        tv = data.tri_verts[:, order]
        tl = data.tri_loops[:, order]

        p0, p1, p2 = world[tv[:, 0]], world[tv[:, 1]], world[tv[:, 2]]
        cross = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
        longest = np.max(np.stack([np.sum((p1 - p0) ** 2, 1), np.sum((p2 - p1) ** 2, 1),
                                   np.sum((p0 - p2) ** 2, 1)]), axis=0)
        keep = cross > _DEGENERATE_REL * longest
        if not np.all(np.isfinite(cross)):
            raise BakeInputError(f"Object '{label}' has triangles too large to compute")
        if not np.any(keep):
            warn(b.warnings, SKIPPED, label,
                 f"Object '{label}' has only zero-area faces and was skipped")
            continue
        tv, tl = tv[keep], tl[keep]
        nt = len(tv)

        slot = np.clip(data.tri_mat[keep].astype(np.int64), 0, len(slots) - 1)
        if attrs is not None:
            b.add_units(src_obj, ptr, keep, mat_ids[slot], data, attrs, tv, tl, world, matrix,
                        flipped)

        flags_in = _occurrence_flags([src_obj, instancer])
        bits = 0
        if flags_in["casts_shadows"]:
            bits |= SceneInput.OCCLUDER
        if flags_in["contributes_light"]:
            bits |= SceneInput.REFLECTS
        two_sided = (not data.closed) if flags_in["two_sided"] is None else flags_in["two_sided"]
        if two_sided:
            bits |= SceneInput.TWO_SIDED

        if data.corner_normals is not None:
            # Normals transform with the cofactor matrix (det · M⁻ᵀ), which exists for a
            # flattened (scale 0) object too; the sign keeps Blender's normal side.
            cof = np.stack([np.cross(m3[:, 1], m3[:, 2]), np.cross(m3[:, 2], m3[:, 0]),
                            np.cross(m3[:, 0], m3[:, 1])], axis=1)
            nmat = -cof if flipped else cof
            n = data.corner_normals[tl] @ nmat.T
            length = np.linalg.norm(n, axis=2, keepdims=True)
            face_n = np.cross(p1 - p0, p2 - p0)[keep][:, None, :]
            n = np.where(length > 1e-12 * np.maximum(np.linalg.norm(nmat), 1e-300), n, face_n)
            n /= np.maximum(np.linalg.norm(n, axis=2, keepdims=True), 1e-30)
        else:
            n = None
        if data.closed and not two_sided and label not in inward_seen:
            inward_seen.add(label)
            q = world[tv] - world.mean(axis=0)
            volume = np.einsum("ij,ij->i", q[:, 0], np.cross(q[:, 1], q[:, 2])).sum() / 6.0
            if volume < -1e-6 * float(np.ptp(world, axis=0).max()) ** 3:
                warn(
                    b.warnings, GEOMETRY, label,
                    f"Object '{label}' is closed with its normals pointing inward: only its "
                    "inside takes part (right for a room; for a solid object recalculate the "
                    "normals outside, or make it Two-Sided)")

        b.vertices.append(world)
        b.triangles.append(tv + b.nv)
        b.materials.append(mat_ids[slot])
        b.flags.append(np.full(nt, bits, dtype=np.uint8))
        b.normals.append(n)
        orig_mesh = src_obj.data if src_obj.type == "MESH" else None
        b.targets.append(Target(
            object_key=_key(src_obj),
            mesh_key=_key(orig_mesh),
            instancer_key=_key(instancer),
            matrix_world=matrix,
            tri_start=b.nt,
            tri_count=nt,
            loops=tl,
            loop_count=len(data.loop_verts),
            loop_verts=data.loop_verts,
            tri_slot=slot,
            tri_smooth=data.tri_smooth[keep],
            material_keys=[None if m is None else _key(m.original) for m in slots],
            receives=bool(flags_in["receives_bake"]) and (
                (instancer or src_obj).session_uid in receiving),
            flipped=flipped,
            two_sided=bool(two_sided),
            closed=data.closed,
        ))
        b.target_data.append((src_obj, orig_mesh, data))
        b.nv += len(world)
        b.nt += nt

    _assign_write_modes(b)

    if b.nt == 0:
        raise BakeInputError("Nothing to bake: no faces in the chosen objects")
    sky, environment = np.zeros(3), None
    if include_world:
        sky, environment, world_suns = world_light(depsgraph.scene.world, b.warnings)
        lights = list(lights) + world_suns
    normals = b.normals
    corner_normals = None if any(n is None for n in normals) else np.concatenate(normals)
    tri_material = np.concatenate(b.materials).astype(np.int64)
    vertices = np.concatenate(b.vertices)
    surface = _evaluate_materials(b, depsgraph.scene, vertices, tri_material)
    scene = SceneInput(
        vertices=vertices,
        triangles=np.concatenate(b.triangles).astype(np.int64),
        tri_material=tri_material,
        reflectance=np.array(b.reflectance, dtype=np.float64).reshape(-1, 3),
        emission=np.array(b.emission, dtype=np.float64).reshape(-1, 3),
        tri_flags=np.concatenate(b.flags),
        corner_normals=corner_normals,
        lights=lights,
        sky=sky,
        environment=environment,
        **surface,
    )
    tri_target = np.repeat(np.arange(len(b.targets), dtype=np.int64),
                           [t.tri_count for t in b.targets])
    return Extraction(scene=scene, targets=b.targets, warnings=b.warnings, tri_target=tri_target)


def _names(materials: list, most: int = 6) -> str:
    shown = ", ".join(f"'{m.name}'" for m in materials[:most])
    return shown + (f" and {len(materials) - most} more" if len(materials) > most else "")


def _evaluate_materials(b: _Builder, scene, vertices: np.ndarray, tri_material) -> dict:
    """SceneInput's per-corner and texture values from Cycles (empty where every
    material is plain values), and the report of what was read how. Where Cycles
    fails, the materials keep their one-colour reading and the report says why."""
    if not b.units:
        return {}
    cyc = [i for i, s in enumerate(b.scans) if s is not None]
    mats = [b.originals[i] for i in cyc]
    direct = [m for i, m in enumerate(b.originals) if b.scans[i] is None and m is not None]
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0
    world = np.concatenate([u.world for u in b.units])
    spacing = material_bake.spacing_for(
        diagonal, lambda s: material_bake.cuts_for(world, s), len(world))
    osl = bool(getattr(getattr(scene, "cycles", None), "shading_system", False))
    try:
        ev = material_bake.evaluate(b.units, b.originals, b.scans, spacing, osl)
    except Exception as exc:  # noqa: BLE001 - the bake goes on with one colour each
        warn(b.warnings, MATERIAL, "",
             f"Cycles could not evaluate {_names(mats)} ({exc}): they bake with one colour "
             "each, an image's average or the viewport colour")
        for i, note in b.fallback_notes.items():
            warn(b.warnings, MATERIAL, b.originals[i].name, note)
        return {}
    for i in cyc:
        m, s = b.originals[i], b.scans[i]
        notes = list(s.notes)
        if ev.brightest[i] >= 1.0:
            notes.append(f"albedo up to {ev.brightest[i]:.3f} clamped to {MAX_REFLECTANCE}")
        if notes:
            warn(b.warnings, MATERIAL, m.name, f"Material '{m.name}': " + "; ".join(notes))
    copies = ((np.concatenate([c[0] for c in b.copies]), np.concatenate([c[1] for c in b.copies]))
              if b.copies else (np.zeros(0, np.int64), np.zeros(0, np.int64)))
    rho = np.array(b.reflectance, float).reshape(-1, 3)[tri_material]
    emit = np.array(b.emission, float).reshape(-1, 3)[tri_material]
    corner_rho, corner_emit, texture = material_bake.scene_texture(
        len(tri_material), rho, emit, ev, copies)
    text = (f"Evaluated by Cycles over their surfaces ({ev.points:,} points, "
            f"{ev.seconds:.1f} s): {_names(mats)}")
    if direct:
        text += f"; read from their plain values: {_names(direct)}"
    warn(b.warnings, MATERIAL, "", text)
    return {"corner_reflectance": corner_rho, "corner_emission": corner_emit,
            "texture": texture}


def _assign_write_modes(b: _Builder) -> None:
    """Decide per receiving occurrence whether results go onto the original mesh.

    One mesh can hold one bake: of several receiving occurrences sharing a mesh (linked
    duplicates), the first by object name keeps it in place and the others need baked
    copies.  Instances always need copies (their source mesh is shared by definition)."""
    owners: dict[tuple, list[int]] = {}
    for i, (t, (src_obj, orig_mesh, data)) in enumerate(zip(b.targets, b.target_data, strict=True)):
        if not t.receives:
            continue
        reason = None
        if t.is_instance:
            reason = "it is an instance"
        elif orig_mesh is None:
            reason = f"it is a {src_obj.type.lower()} object, not a mesh"
        elif is_read_only(orig_mesh) or is_read_only(src_obj):
            reason = "its mesh is linked from a library (read-only)"
        elif not _same_topology(orig_mesh, data):
            reason = "its modifiers change the topology"
        if reason is not None:
            t.needs_copy, t.copy_reason = True, reason
        else:
            owners.setdefault(t.mesh_key, []).append(i)
    for mesh_key, idx in owners.items():
        idx.sort(key=lambda i: b.targets[i].object_name)
        first = b.targets[idx[0]]
        for i in idx[1:]:
            t = b.targets[i]
            t.needs_copy = True
            t.copy_reason = f"it shares mesh '{mesh_key[0]}' with {first.label}, which keeps it"
        orig_mesh = b.target_data[idx[0]][1]
        users = orig_mesh.users - int(orig_mesh.use_fake_user)
        if users > len(idx):
            warn(b.warnings, SHARED, mesh_key[0],
                 f"Mesh '{mesh_key[0]}' is also used by objects outside the bake; "
                 "they will show this bake too")
    copies = [t for t in b.targets if t.needs_copy]
    if copies:
        shown = ", ".join(f"{t.label} ({t.copy_reason})" for t in copies[:5])
        more = f" and {len(copies) - 5} more" if len(copies) > 5 else ""
        hint = ("; Apply Modifiers, then Bake puts the light into those with modifiers"
                if any(t.copy_reason == "its modifiers change the topology" for t in copies)
                else "")
        warn(b.warnings, COPY, "",
             f"{len(copies)} occurrence(s) need baked copies: {shown}{more}{hint}")
    b.target_data.clear()
