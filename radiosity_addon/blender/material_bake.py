"""Materials as Cycles evaluates them: albedo and emission over their surfaces.

A material that is not plain values (an image or procedural texture, Mix, Color Ramp or
math nodes, vertex colours and other attributes, node groups) is evaluated by Cycles
itself, so no node is interpreted here. Its triangles are copied into a temporary mesh,
each cut into a lattice of sub-triangles (``core.mesh.lattice``, about 1/120 of the
scene across) with one point drawn uniformly inside each (triangles smaller than that
keep their corners alone); every attribute of the source is interpolated onto the
corners and points, and Cycles bakes its Diffuse Color pass (the albedo its diffuse light is
multiplied with: base colour × (1 − metallic) × (1 − transmission) under the specular
layer, for a Principled BSDF) and its Emit pass (emitted radiance, strength included)
into a point colour attribute, at one sample a point (a point's value has no noise: the
bake does not jitter within a colour attribute's corner). The triangle's corners give
the output's albedo, as Cycles' own corner bake multiplies it; the points inside are the
stratified samples an element averages (``core.scene.Texture``).

Cycles' bake pays a fixed time for every object it bakes and reads every object of its
scene again for each one, and it is many times slower where triangles lie on one
another, so triangles go into one temporary object at their world places. A material
that reads Generated coordinates (the default of procedural textures) or Object
coordinates is baked as a temporary copy that reads them from attributes of the
temporary mesh instead, computed from each object's own texture space and local
positions (``scan`` finds what to redirect). Only a material that reads the object
itself (Object Info, its properties) gets an object of its own. Occurrences of a mesh,
or of meshes alike (Shift+D copies), share an evaluation unless their material reads
world positions. Everything lives in a scene of its own, and it and the copies are
removed afterwards, also on failure: the artist's scene, its selection, render engine
and bake settings are never touched.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.geometry import uniform_barycentric
from ..core.mesh import lattice
from ..core.scene import Texture
from .node_trees import all_nodes

NONE, WORLD, OWN = "NONE", "WORLD", "OWN"  # what a material reads of where it is
# attributes the temporary mesh carries for materials redirected to them
GENERATED, OBJECT, OBJECT_NORMAL = ("__radiosity_generated", "__radiosity_object",
                                    "__radiosity_object_normal")
SAMPLES_PER_DIAGONAL = 120  # sample spacing: a sixth of the automatic element size
MAX_CUTS = 128
MAX_POINTS = 4_000_000  # temporary vertices; the spacing widens to stay below
ALBEDO, EMISSION = "__radiosity_albedo", "__radiosity_emission"
RENDER_UV, DEFAULT_COLOR = "__radiosity_uv", "__radiosity_color"

# procedural textures read Generated coordinates where their Vector is not linked
_PROCEDURAL = {
    "ShaderNodeTexNoise", "ShaderNodeTexVoronoi", "ShaderNodeTexWave", "ShaderNodeTexMagic",
    "ShaderNodeTexChecker", "ShaderNodeTexBrick", "ShaderNodeTexGradient",
    "ShaderNodeTexMusgrave", "ShaderNodeTexWhiteNoise", "ShaderNodeTexGabor",
}
_OWN_NODES = {  # read the object (or its particles, instancer) itself
    "ShaderNodeObjectInfo", "ShaderNodeParticleInfo", "ShaderNodeHairInfo",
    "ShaderNodePointInfo", "ShaderNodeTexPointDensity", "ShaderNodeVectorTransform",
    "ShaderNodeScript",
}
_TEXCOORD = {"Generated": GENERATED, "Object": OBJECT, "Normal": OBJECT_NORMAL}
_GEOMETRY_WORLD = {"Position", "Normal", "True Normal", "Incoming", "Tangent"}
_SKIP_ATTRIBUTES = {"position", "material_index", "sharp_face", "sharp_edge", "custom_normal"}
# data type -> (kind, foreach property, width)
_TYPES = {
    "FLOAT": ("FLOAT", "value", 1), "INT": ("FLOAT", "value", 1),
    "INT8": ("FLOAT", "value", 1), "BOOLEAN": ("FLOAT", "value", 1),
    "FLOAT2": ("FLOAT2", "vector", 2), "INT32_2D": ("FLOAT2", "value", 2),
    "FLOAT_VECTOR": ("FLOAT_VECTOR", "vector", 3),
    "FLOAT_COLOR": ("FLOAT_COLOR", "color", 4), "BYTE_COLOR": ("FLOAT_COLOR", "color", 4),
    "QUATERNION": ("QUATERNION", "value", 4),
}


@dataclass
class MaterialScan:
    """What a material's nodes read of the object and whether it may emit."""

    space: str  # NONE (nothing of where it is), WORLD (world positions) or OWN (the object)
    emits: bool
    redirect: frozenset = frozenset()  # of GENERATED, OBJECT, OBJECT_NORMAL: read from attributes
    notes: list = field(default_factory=list)

    @property
    def shared(self) -> bool:
        """Whether occurrences of one mesh can share the evaluation (not at world places)."""
        return self.space != WORLD


def _linked(node, name: str) -> bool:
    sock = node.outputs.get(name)
    return sock is not None and sock.is_linked


def _reads(node) -> set:
    """The object-space coordinates ``node`` reads (GENERATED, OBJECT, OBJECT_NORMAL)."""
    kind = node.bl_idname
    if kind == "ShaderNodeTexCoord":
        return {attr for out, attr in _TEXCOORD.items() if _linked(node, out)
                and not (out == "Object" and node.object is not None)}
    if kind in _PROCEDURAL:
        vec = node.inputs.get("Vector")
        return {GENERATED} if vec is not None and not vec.is_linked else set()
    return set()


def scan(material) -> MaterialScan:
    """What ``material``'s nodes read of where they are, whether it may emit (an
    Emission, a Principled BSDF with emission, a Background or an unknown node), and
    what Cycles' bake reads otherwise than a bounce of light would."""
    world = own = emits = False
    redirect: set = set()
    notes = []
    tree = material.node_tree
    for node in all_nodes(tree) if tree is not None else ():
        kind = node.bl_idname
        redirect |= _reads(node)
        if kind == "ShaderNodeTexCoord" and (
                any(_linked(node, n) for n in ("Camera", "Window", "Reflection"))
                or (node.object is not None and _linked(node, "Object"))):
            world = True
        elif kind == "ShaderNodeNewGeometry":
            world |= any(_linked(node, n) for n in _GEOMETRY_WORLD)
            if any(_linked(node, n) for n in ("Pointiness", "Parametric", "Random Per Island")):
                notes.append("its Geometry node is read on a copy cut into small triangles")
        elif kind in ("ShaderNodeTexEnvironment", "ShaderNodeTexSky", "ShaderNodeCameraData"):
            world = True
        elif kind in _OWN_NODES or (kind == "ShaderNodeTexImage" and node.projection == "BOX"):
            own = True
        elif kind == "ShaderNodeAttribute" and node.attribute_type in ("OBJECT", "INSTANCER"):
            own = True
        elif kind == "ShaderNodeUVMap" and node.from_instancer:
            own = True
        elif kind == "ShaderNodeLightPath":
            notes.append("its Light Path node is read as for a camera ray")
        elif kind in ("ShaderNodeAmbientOcclusion", "ShaderNodeBevel"):
            notes.append(f"its {node.name} node sees only the surfaces evaluated with it")
        if node.mute:
            continue
        if kind in ("ShaderNodeEmission", "ShaderNodeBackground", "ShaderNodeScript"):
            emits = True
        elif kind == "ShaderNodeBsdfPrincipled":
            strength = node.inputs.get("Emission Strength")
            emits |= strength is None or strength.is_linked or strength.default_value != 0.0
        elif not kind.startswith(("ShaderNode", "Node")):
            emits = True  # a custom node: anything
    space = OWN if own else WORLD if world else NONE
    return MaterialScan(space, emits, frozenset() if own else frozenset(redirect), notes)


def _attribute_node(tree, name: str):
    node = tree.nodes.new("ShaderNodeAttribute")
    node.attribute_type = "GEOMETRY"
    node.attribute_name = name
    return node


def _needs_redirect(tree, depth: int = 0) -> bool:
    return any(_reads(n) or (getattr(n, "node_tree", None) is not None and depth < 16
                             and _needs_redirect(n.node_tree, depth + 1)) for n in tree.nodes)


def _redirect(tree, groups: dict, made: list, depth: int = 0) -> None:
    """In ``tree`` (a copy), read Generated and Object coordinates (and the object-space
    normal) from the temporary mesh's attributes; node groups that read them are copied
    (once each, into ``groups``) and redirected too."""
    for node in list(tree.nodes):
        sub = getattr(node, "node_tree", None)
        if sub is not None and depth < 16 and _needs_redirect(sub):
            copy = groups.get(sub.name)
            if copy is None:
                copy = groups[sub.name] = sub.copy()
                made.append(copy)
                _redirect(copy, groups, made, depth + 1)
            node.node_tree = copy
            continue
        reads = _reads(node)
        if not reads:
            continue
        if node.bl_idname == "ShaderNodeTexCoord":
            for out, attr in _TEXCOORD.items():
                if attr in reads:
                    src = _attribute_node(tree, attr).outputs["Vector"]
                    for link in list(node.outputs[out].links):
                        tree.links.new(src, link.to_socket)
        else:  # a procedural texture's implicit Generated coordinates
            tree.links.new(_attribute_node(tree, GENERATED).outputs["Vector"],
                           node.inputs["Vector"])


def bake_materials(materials: list, scans: list, made: list) -> list:
    """The materials the temporary mesh uses: each one itself, or (where it reads
    object-space coordinates) a copy reading them from attributes; copies into ``made``."""
    out, groups = [], {}
    for mat, found in zip(materials, scans, strict=True):
        if mat is None or found is None or not found.redirect or mat.node_tree is None:
            out.append(mat)
            continue
        copy = mat.copy()
        made.append(copy)
        _redirect(copy.node_tree, groups, made)
        out.append(copy)
    return out


@dataclass
class MeshAttributes:
    """The attributes of one evaluated mesh that a shader may read, per domain."""

    arrays: dict  # name -> (domain, kind, (n, width) float32)
    render_uv: str | None
    default_color: str | None
    texspace: tuple  # (location (3,), size (3,)): the Generated coordinates' frame


def read_attributes(mesh) -> MeshAttributes:
    """Every attribute of ``mesh`` a shader could read (not Blender's internal ones)."""
    uv_names = {u.name for u in mesh.uv_layers}
    sizes = {"POINT": len(mesh.vertices), "CORNER": len(mesh.loops),
             "FACE": len(mesh.polygons)}
    arrays = {}
    for attr in mesh.attributes:
        name = attr.name
        if name.startswith(".") or name in _SKIP_ATTRIBUTES or attr.domain not in sizes:
            continue
        kind, prop, width = _TYPES.get(attr.data_type, (None, None, 0))
        if kind is None:
            continue
        n = sizes[attr.domain]
        dtype = {"BOOLEAN": bool, "INT": np.int32, "INT8": np.int32,
                 "INT32_2D": np.int32}.get(attr.data_type, np.float32)
        buf = np.empty(n * width, dtype)
        if n:
            attr.data.foreach_get(prop, buf)
        if kind == "FLOAT2" and attr.domain == "CORNER" and name in uv_names:
            kind = "UV"
        arrays[name] = (attr.domain, kind, buf.reshape(n, width).astype(np.float32))
    render_uv = next((u.name for u in mesh.uv_layers if u.active_render), None)
    default_color = mesh.color_attributes.default_color_name or None
    texspace = (np.array(mesh.texspace_location, float), np.array(mesh.texspace_size, float))
    return MeshAttributes(arrays, render_uv, default_color, texspace)


def digest(co: np.ndarray, tri_verts: np.ndarray, tri_loops: np.ndarray,
           tri_poly: np.ndarray, attrs: MeshAttributes) -> bytes:
    """A mesh's content as far as a material that does not read world positions sees
    it: equal digests evaluate alike."""
    import hashlib

    h = hashlib.blake2b(digest_size=16)
    for arr in (co, tri_verts, tri_loops, tri_poly, *attrs.texspace):
        h.update(np.ascontiguousarray(arr).tobytes())
        h.update(str(np.shape(arr)).encode())
    for name in sorted(attrs.arrays):
        domain, kind, arr = attrs.arrays[name]
        h.update(f"{name}|{domain}|{kind}|{arr.shape}".encode())
        h.update(arr.tobytes())
    h.update(f"{attrs.render_uv}|{attrs.default_color}".encode())
    return h.digest()


def generated_coordinates(local: np.ndarray, texspace: tuple) -> np.ndarray:
    """Cycles' Generated coordinates of local positions: the texture space mapped to
    [0, 1]³ (an axis of size 0 reads 0.5)."""
    loc, size = texspace
    safe = np.where(size != 0.0, size, 1.0)
    return np.where(size != 0.0, (local - loc) / (2.0 * safe) + 0.5, 0.5)


@dataclass
class Unit:
    """Triangles of one occurrence whose materials read alike where they are (a
    MaterialScan's space): Cycles evaluates them in one temporary object."""

    tris: np.ndarray  # (n,) core triangles
    world: np.ndarray  # (n, 3, 3) world corners (the lattice is sized in world units)
    corners: np.ndarray  # (n, 3, 3) where they go: world corners, local ones for OWN
    material: np.ndarray  # (n,) index into the materials given to ``evaluate``
    values: dict  # name -> (kind, (n, 3, width) float32) attributes at the corners
    flipped: bool  # corners were reversed (mirroring matrix): the source faces the other way
    space: str
    owner: object = None  # OWN: the source object (its matrix, texture space, properties)
    matrix: np.ndarray | None = None  # OWN: the occurrence's matrix
    texspace: tuple | None = None  # OWN


def corner_values(attrs: MeshAttributes, tri_verts: np.ndarray, tri_loops: np.ndarray,
                  tri_poly: np.ndarray) -> dict:
    """name -> (kind, (n, 3, width)) of every attribute at the corners of the triangles,
    plus the render UV map and default colour attribute under names of their own."""
    out = {}
    for name, (domain, kind, arr) in attrs.arrays.items():
        if domain == "POINT":
            v = arr[tri_verts]
        elif domain == "CORNER":
            v = arr[tri_loops]
        else:
            v = np.repeat(arr[tri_poly][:, None], 3, axis=1)
        out[name] = (kind, v)
    if attrs.render_uv in out:
        out[RENDER_UV] = ("UV", out[attrs.render_uv][1])
    if attrs.default_color in out and out[attrs.default_color][0] == "FLOAT_COLOR":
        out[DEFAULT_COLOR] = ("FLOAT_COLOR", out[attrs.default_color][1])
    return out


@dataclass
class Evaluation:
    """Cycles' values for the scene's triangles (rows of the evaluated ones only)."""

    tris: np.ndarray  # (n,) core triangles evaluated
    corner_reflectance: np.ndarray  # (n, 3, 3)
    corner_emission: np.ndarray  # (n, 3, 3)
    cuts: np.ndarray  # (n,)
    reflectance: np.ndarray  # (Σ cuts², 3) the texture samples, triangle by triangle
    emission: np.ndarray
    brightest: np.ndarray  # (materials,) the highest albedo Cycles gave each material
    seconds: float = 0.0
    points: int = 0


def cuts_for(world: np.ndarray, spacing: float) -> np.ndarray:
    """(n,) lattice cuts of triangles (n, 3, 3): their longest edge over the spacing; 0
    (the corners alone, interpolated) for triangles under half the spacing, whose
    corners sample the surface densely enough."""
    edges = np.linalg.norm(world - np.roll(world, 1, axis=1), axis=2).max(axis=1)
    cuts = np.clip(np.ceil(edges / spacing), 1, MAX_CUTS).astype(np.int64)
    return np.where(edges < 0.5 * spacing, 0, cuts)


def spacing_for(diagonal: float, cuts_of, triangles: int) -> float:
    """Sample spacing: 1/120 of the scene diagonal, wider where the points would pass
    MAX_POINTS (every triangle keeps its corners)."""
    spacing = diagonal / SAMPLES_PER_DIAGONAL
    for _ in range(32):
        k = cuts_of(spacing)
        points = np.where(k > 0, (k + 1) * (k + 2) // 2 + k * k, 3)
        if int(points.sum()) <= max(MAX_POINTS, 3 * triangles):
            break
        spacing *= 1.5
    return spacing


@dataclass
class _Lattice:
    """A bucket's triangles cut for the bake: the temporary mesh and where each
    triangle's corners and inside points are."""

    bary: np.ndarray  # (V, 3) of each vertex in its triangle
    tri: np.ndarray  # (V,) its triangle (row of the bucket)
    faces: np.ndarray  # (F, 3)
    face_tri: np.ndarray  # (F,)
    corner_vertex: np.ndarray  # (n, 3)
    inside: list  # per cut count: (rows of the bucket, (rows, k²) vertices)


def _cut(cuts: np.ndarray, flipped: np.ndarray, rng: np.random.Generator) -> _Lattice:
    """Each triangle cut ``cuts`` times, with a uniform point inside every sub-triangle.
    The point is a vertex of one face: the largest of the three it makes with two of the
    sub-triangle's corners (a third of it or more: never a sliver whose normal would
    tilt). The faces are what Cycles' bake costs; lattice vertices in no face cost
    nothing, but the triangle's own three corners are each put in a face too."""
    bary_parts, tri_parts, face_parts, face_tri_parts = [], [], [], []
    corner_vertex = np.zeros((len(cuts), 3), np.int64)
    inside = []
    offset = 0
    for k in np.unique(cuts):
        k = int(k)
        sel = np.flatnonzero(cuts == k)
        n = len(sel)
        if k == 0:  # the triangle itself
            base = offset + 3 * np.arange(n)
            faces = base[:, None] + np.array([0, 1, 2])
            faces[flipped[sel]] = faces[flipped[sel]][:, [1, 0, 2]]
            bary_parts.append(np.tile(np.eye(3), (n, 1)))
            tri_parts.append(np.repeat(sel, 3))
            face_parts.append(faces)
            face_tri_parts.append(sel)
            corner_vertex[sel] = base[:, None] + np.array([0, 1, 2])
            offset += 3 * n
            continue
        lb, sub = lattice(k)
        p, s = len(lb), len(sub)
        u = rng.random((2, n, s))
        w = uniform_barycentric(u[0], u[1])  # (n, s, 3) of the point in its sub-triangle
        vb = np.concatenate([np.broadcast_to(lb, (n, p, 3)),
                             np.einsum("tsj,sjc->tsc", w, lb[sub])], axis=1)
        x = np.broadcast_to(p + np.arange(s), (n, s))
        # fan face f leaves out corner f of the sub-triangle: (b, c), (c, a), (a, b)
        fan = np.stack([sub[:, [1, 2]], sub[:, [2, 0]], sub[:, [0, 1]]], axis=1)  # (s, 3, 2)
        pick = np.argmax(w, axis=2)  # the largest face leaves out the heaviest corner
        faces = [np.concatenate([fan[np.arange(s), pick], x[..., None]], axis=2)]
        # the triangle's corners (0,0), (k,0), (0,k) in up(0,0), up(k-1,0), up(0,k-1)
        extra = []
        for corner, sub_i in ((0, 0), (1, 2 * (k - 1)), (2, s - 1)):
            has = pick[:, sub_i] != corner  # its face already holds the corner
            # of the two faces with that corner, the larger leaves out the heavier other
            others = [f for f in range(3) if f != corner]
            best = np.where(w[:, sub_i, others[0]] >= w[:, sub_i, others[1]],
                            others[0], others[1])
            f = np.concatenate([fan[sub_i, best], x[:, sub_i, None]], axis=1)
            extra.append(np.where(has[:, None], -1, f))
        faces.append(np.stack(extra, axis=1))
        base = offset + np.arange(n) * (p + s)
        local = np.concatenate(faces, axis=1)  # (n, s + 3, 3), -1 rows unused
        keep = local[..., 0] >= 0
        local = local + base[:, None, None]
        flip = flipped[sel]
        local[flip] = local[flip][..., [1, 0, 2]]  # the source's winding
        bary_parts.append(vb.reshape(-1, 3))
        tri_parts.append(np.repeat(sel, p + s))
        face_parts.append(local[keep])
        face_tri_parts.append(np.broadcast_to(sel[:, None], keep.shape)[keep])
        corner_vertex[sel] = base[:, None] + np.array([0, k, p - 1])
        inside.append((sel, base[:, None] + p + np.arange(s)[None]))
        offset += n * (p + s)
    return _Lattice(np.concatenate(bary_parts), np.concatenate(tri_parts),
                    np.concatenate(face_parts), np.concatenate(face_tri_parts),
                    corner_vertex, inside)


def _new_mesh(name: str, units: list, cuts: np.ndarray, materials: list, rng, made: list):
    """The temporary mesh of a bucket's units (into ``made`` as soon as it exists) and
    its lattice."""
    import bpy

    corners = np.concatenate([u.corners for u in units])
    flipped = np.concatenate([np.full(len(u.tris), u.flipped) for u in units])
    lat = _cut(cuts, flipped, rng)
    nv, nf = len(lat.bary), len(lat.faces)
    pos = np.einsum("vk,vkc->vc", lat.bary, corners[lat.tri])
    mesh = bpy.data.meshes.new(name)
    made.append(mesh)
    mesh.vertices.add(nv)
    mesh.vertices.foreach_set("co", pos.astype(np.float32).ravel())
    mesh.loops.add(3 * nf)
    mesh.loops.foreach_set("vertex_index", lat.faces.astype(np.int32).ravel())
    mesh.polygons.add(nf)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * nf, 3, dtype=np.int32))
    mat = np.concatenate([u.material for u in units])
    used = np.unique(mat)
    for m in used:
        mesh.materials.append(materials[m])
    mesh.polygons.foreach_set("material_index",
                              np.searchsorted(used, mat[lat.face_tri]).astype(np.int32))
    mesh.update(calc_edges=True)
    _interpolated_attributes(mesh, units, lat)
    for name_ in (ALBEDO, EMISSION):
        mesh.color_attributes.new(name_, "FLOAT_COLOR", "POINT")
    return mesh, lat


def _interpolated_attributes(mesh, units: list, lat: _Lattice) -> None:
    """The units' attributes, interpolated at the lattice's vertices: on the points
    (each vertex belongs to one source triangle, so a point holds corner and face values
    too), UV maps on the corners."""
    kinds: dict = {}
    for u in units:
        for name, (kind, v) in u.values.items():
            kinds.setdefault(name, (kind, v.shape[2]))
    rows = np.cumsum([0] + [len(u.tris) for u in units])
    corner_vert = lat.faces.reshape(-1)
    for name, (kind, width) in kinds.items():
        per_corner = np.zeros((rows[-1], 3, width), np.float32)
        for u, start in zip(units, rows[:-1], strict=False):
            got = u.values.get(name)
            if got is not None and got[0] == kind and got[1].shape[2] == width:
                per_corner[start:start + len(u.tris)] = got[1]
        at = np.einsum("vk,vkc->vc", lat.bary.astype(np.float32), per_corner[lat.tri])
        if kind == "UV":
            attr = mesh.attributes.new(name, "FLOAT2", "CORNER")
            attr.data.foreach_set("vector", at[corner_vert].ravel())
            if name == RENDER_UV:
                mesh.uv_layers[name].active_render = True
            continue
        attr = mesh.attributes.new(name, kind, "POINT")
        prop = {"FLOAT": "value", "FLOAT2": "vector", "FLOAT_VECTOR": "vector",
                "FLOAT_COLOR": "color", "QUATERNION": "value"}[kind]
        attr.data.foreach_set(prop, at.ravel())
    if DEFAULT_COLOR in kinds:
        mesh.color_attributes.default_color_name = DEFAULT_COLOR


def _bake_scene(scene, objects: list, passes: list) -> None:
    """Cycles' passes ((type, target attribute, objects) each) into the objects' colour
    attributes, all objects of a pass in one call."""
    import bpy

    vl = scene.view_layers[0]
    for kind, target, objs in passes:
        objs = [o for o in objs if o is not None]
        if not objs:
            continue
        for o in objects:
            o.data.color_attributes.active_color = o.data.color_attributes[target]
        extra = {"pass_filter": {"COLOR"}} if kind == "DIFFUSE" else {}
        with bpy.context.temp_override(scene=scene, view_layer=vl, active_object=objs[0],
                                       object=objs[0], selected_objects=objs,
                                       selected_editable_objects=objs):
            result = bpy.ops.object.bake(type=kind, target="VERTEX_COLORS", **extra)
        if result != {"FINISHED"}:
            raise RuntimeError(f"Cycles' {kind.lower()} bake returned {result}")


def _bucket_key(unit: Unit) -> tuple:
    """Units evaluated in one temporary object: all at their world places, OWN ones in
    an object per source object."""
    if unit.space == OWN:
        return (OWN, unit.owner.session_uid if unit.owner is not None else 0)
    return (WORLD, 0)


def evaluate(units: list, materials: list, scans: list, spacing: float,
             shading_system: bool = False, seed: int = 0) -> Evaluation:
    """Cycles' albedo and emission at the corners of ``units``' triangles and at one
    uniform point in each of their sub-triangles (``spacing`` apart). ``materials``:
    the (original) materials the units' indices name, ``scans`` their MaterialScan (None
    for those not evaluated). Raises what Cycles or Blender raise; nothing it made
    (scene, objects, meshes, material and node group copies) is left behind."""
    import time

    import bpy
    from mathutils import Matrix

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    buckets: dict = {}
    for u in units:
        buckets.setdefault(_bucket_key(u), []).append(u)
    made_meshes, made_objects, made = [], [], []
    emits = np.array([s is not None and s.emits for s in scans], bool)
    scene = None
    try:
        baked = bake_materials(materials, scans, made)
        scene = bpy.data.scenes.new("radiosity_materials")
        _setup(scene, shading_system)
        plans = []
        for key, group in buckets.items():
            cuts = cuts_for(np.concatenate([u.world for u in group]), spacing)
            mesh, lat = _new_mesh(f"radiosity_materials_{len(plans)}", group, cuts,
                                  baked, rng, made_meshes)
            obj = bpy.data.objects.new(mesh.name, mesh)
            made_objects.append(obj)
            first = group[0]
            if key[0] == OWN:
                _like(obj, mesh, first)
                obj.matrix_world = Matrix(first.matrix.tolist())
            scene.collection.objects.link(obj)
            mat = np.concatenate([u.material for u in group])
            plans.append((group, cuts, mesh, lat, obj, bool(emits[mat].any())))
        objs = [p[4] for p in plans]
        _bake_scene(scene, objs, [("DIFFUSE", ALBEDO, objs),
                                  ("EMIT", EMISSION, [p[4] for p in plans if p[5]])])
        out = _collect(plans, len(materials))
        out.seconds = time.perf_counter() - t0
        out.points = sum(len(p[3].bary) for p in plans)
        return out
    finally:
        done = made_objects + made_meshes + made + ([scene] if scene is not None else [])
        if done:
            bpy.data.batch_remove(done)


def _setup(scene, shading_system: bool) -> None:
    """Cycles on the CPU, one sample, no bounces: only the shaders are evaluated."""
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = 1
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.max_bounces = 0
    cy.seed = 0
    cy.shading_system = bool(shading_system)
    scene.world = None


def _like(obj, mesh, unit: Unit) -> None:
    """An OWN object looks like its source to Object Info and Attribute nodes."""
    src = unit.owner
    if unit.texspace is not None:
        mesh.use_auto_texspace = False
        mesh.texspace_location = tuple(unit.texspace[0])
        mesh.texspace_size = tuple(unit.texspace[1])
    if src is None:
        return
    obj.color = src.color
    obj.pass_index = src.pass_index
    for key in src.keys():
        try:
            value = src[key]
            obj[key] = value.to_dict() if hasattr(value, "to_dict") else value
        except (TypeError, ValueError, AttributeError):
            continue


def _read_color(mesh, name: str) -> np.ndarray:
    n = len(mesh.vertices)
    buf = np.empty(n * 4, np.float32)
    mesh.attributes[name].data.foreach_get("color", buf)
    rgb = buf.reshape(n, 4)[:, :3].astype(np.float64)
    return np.where(np.isfinite(rgb), rgb, 0.0)


def _collect(plans: list, n_materials: int) -> Evaluation:
    """The baked values, triangle by triangle in core order."""
    tris, c_rho, c_emit, cuts_all, s_rho, s_emit = [], [], [], [], [], []
    brightest = np.zeros(n_materials)
    for group, cuts, mesh, lat, _obj, emits in plans:
        albedo = _read_color(mesh, ALBEDO)
        emission = _read_color(mesh, EMISSION) if emits else np.zeros_like(albedo)
        mat = np.concatenate([u.material for u in group])
        np.maximum.at(brightest, mat[lat.tri], albedo.max(axis=1))
        # the samples of each triangle in lattice order, triangles in the bucket's order
        n = len(cuts)
        start = np.concatenate([[0], np.cumsum(cuts * cuts)])
        rho = np.zeros((start[-1], 3))
        emit = np.zeros((start[-1], 3))
        for sel, verts in lat.inside:
            rows = (start[sel][:, None] + np.arange(verts.shape[1])[None]).reshape(-1)
            rho[rows] = albedo[verts.reshape(-1)]
            emit[rows] = emission[verts.reshape(-1)]
        tris.append(np.concatenate([u.tris for u in group]))
        c_rho.append(albedo[lat.corner_vertex])
        c_emit.append(emission[lat.corner_vertex])
        cuts_all.append(cuts)
        s_rho.append(rho)
        s_emit.append(emit)
        assert len(tris[-1]) == n
    return Evaluation(np.concatenate(tris), np.concatenate(c_rho), np.concatenate(c_emit),
                      np.concatenate(cuts_all), np.concatenate(s_rho),
                      np.concatenate(s_emit), brightest)


def scene_texture(n_tris: int, base_rho: np.ndarray, base_emit: np.ndarray,
                  ev: Evaluation, copies: tuple[np.ndarray, np.ndarray]):
    """(corner reflectance, corner emission, Texture) for the whole scene: the
    materials' own values (``base_*``, (T, 3)) where Cycles did not evaluate, its
    values where it did, and for each triangle in ``copies[0]`` those of the triangle in
    ``copies[1]`` (another occurrence of the same mesh). Reflectance is clipped below
    1, emission at 0."""
    from .materials import MAX_REFLECTANCE

    rho = np.repeat(np.asarray(base_rho, float)[:, None], 3, axis=1)
    emit = np.repeat(np.asarray(base_emit, float)[:, None], 3, axis=1)
    rho[ev.tris] = ev.corner_reflectance
    emit[ev.tris] = ev.corner_emission
    cuts = np.zeros(n_tris, np.int64)
    cuts[ev.tris] = ev.cuts
    dst, src = copies
    rho[dst], emit[dst], cuts[dst] = rho[src], emit[src], cuts[src]
    start = np.concatenate([[0], np.cumsum(cuts * cuts)])
    s_rho = np.zeros((start[-1], 3))
    s_emit = np.zeros((start[-1], 3))
    ev_start = np.concatenate([[0], np.cumsum(ev.cuts * ev.cuts)])
    from ..core.arrays import ranges

    k2 = ev.cuts * ev.cuts
    s_rho[ranges(start[ev.tris], k2)] = ev.reflectance[ranges(ev_start[:-1], k2)]
    s_emit[ranges(start[ev.tris], k2)] = ev.emission[ranges(ev_start[:-1], k2)]
    k2 = cuts[src] ** 2
    s_rho[ranges(start[dst], k2)] = s_rho[ranges(start[src], k2)]
    s_emit[ranges(start[dst], k2)] = s_emit[ranges(start[src], k2)]
    clip = np.clip
    return (clip(rho, 0.0, MAX_REFLECTANCE), np.maximum(emit, 0.0),
            Texture(cuts, clip(s_rho, 0.0, MAX_REFLECTANCE), np.maximum(s_emit, 0.0)))
