"""Output samples: the points where the bake's radiance is stored (no bpy).

An output sample is one vertex of one smooth surface: corners that share a vertex,
material and shading normal share a sample, so creases and material borders keep
separate (corner) values. Samples on a border are nudged a hair into their own faces so
that shadow and gather rays do not start on the neighbouring surface. Element vertices
are samples too (one per vertex of a coplanar group), where the element solution's
direct light is made exact.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .arrays import sum_rows, unique_rows
from .geometry import normalize
from .mesh import QUANT, ElementMesh


@dataclass
class Samples:
    position: np.ndarray  # (S, 3) nudged
    normal: np.ndarray  # (S, 3) shading normal
    geo_normal: np.ndarray  # (S, 3)
    reflectance: np.ndarray  # (S, 3)
    emission: np.ndarray  # (S, 3)
    group: np.ndarray  # (S,) plane group of the first face (to find element vertices)
    vertex_position: np.ndarray  # (S, 3) un-nudged

    def __len__(self) -> int:
        return len(self.position)

    def subset(self, index: np.ndarray) -> Samples:
        """The samples at ``index``."""
        return Samples(*(getattr(self, f.name)[index] for f in fields(self)))


NUDGE_SHARE = 0.02  # of the way from a corner to its face's centre, at most


def corner_samples(
    positions: np.ndarray,  # (V, 3)
    tris: np.ndarray,  # (T, 3)
    tri_normal: np.ndarray,  # (T, 3)
    tri_group: np.ndarray,  # (T,)
    tri_material: np.ndarray,
    reflectance: np.ndarray,  # (M, 3)
    emission: np.ndarray,  # (M, 3)
    corner_normals: np.ndarray | None,  # (T, 3, 3)
    crease_angle: float = np.pi,
    nudge: float = 2e-4,  # normalised units (scene diagonal = 1)
    *,
    corner_reflectance: np.ndarray | None = None,  # (T, 3, 3) instead of the material's
    corner_emission: np.ndarray | None = None,  # (T, 3, 3)
) -> tuple[Samples, np.ndarray]:
    """Samples for every input corner, and the (T, 3) sample index of each corner.

    Corners of one vertex and material share a sample when their normals are within
    ``crease_angle`` of the vertex's first corner; sharper ones keep their own value.
    With per-corner values, corners that differ in them (a UV seam of a texture, a
    face's own vertex colour) keep their own sample too: a sample holds one albedo."""
    t = len(tris)
    cn = corner_normals if corner_normals is not None else np.repeat(tri_normal[:, None], 3, 1)
    vid = tris.reshape(-1)
    mat = np.repeat(tri_material, 3)
    nrm = normalize(cn.reshape(-1, 3))
    _, lead, g0 = unique_rows(np.column_stack([vid, mat]))
    smooth = np.einsum("ij,ij->i", nrm, nrm[lead[g0]]) >= np.cos(crease_angle) - 1e-9
    qn = np.round(nrm * 1000.0).astype(np.int64)
    qn[smooth] = 0  # one shared key for everything smooth with the leader
    key = np.column_stack([g0, smooth, qn])
    if corner_reflectance is not None:
        rho_c = corner_reflectance.reshape(-1, 3)
        emit_c = corner_emission.reshape(-1, 3)
        # values a hair apart (1/65536 of the brightest) are one value
        scale = 2.0**16 / max(1.0, float(emit_c.max(initial=0.0)))
        q = np.column_stack([np.round(rho_c * 2.0**16), np.round(emit_c * scale)])
        # each part ranked on its own keeps the packed key in int64 for larger scenes
        key = np.column_stack([g0, smooth, unique_rows(qn)[2], unique_rows(q)[2]])
    _, first, inv = unique_rows(key)
    s = len(first)
    corner_tri = np.repeat(np.arange(t), 3)
    cent = positions[tris].mean(axis=1)
    toward = cent[corner_tri] - positions[vid]
    nud = sum_rows(inv, normalize(toward), s)
    ng = normalize(sum_rows(inv, tri_normal[corner_tri], s))
    vpos = positions[vid[first]]
    # Nudge at most a small share of the way to the nearest of the sample's face centres:
    # the nudge is in scene units, and on a big level it would lift a small crate's
    # corner off the ground it stands on, out of the contact shadow Cycles bakes there
    near = np.full(s, np.inf)
    np.minimum.at(near, inv, np.linalg.norm(toward, axis=1))
    step = np.minimum(nudge, NUDGE_SHARE * near)
    pos = vpos + normalize(nud) * np.where(_open_fans(tris, inv, s), step, 0.0)[:, None]
    pos += ng * _lift_above_faces(pos - vpos, ng, tri_normal[corner_tri], inv)[:, None]
    m = mat[first]
    shading = normalize(sum_rows(inv, nrm, s))
    # a shading normal below the surface would gather from inside it: fall back
    below = np.einsum("ij,ij->i", shading, ng) <= 0.05
    shading[below] = ng[below]
    samples = Samples(
        position=pos,
        normal=shading,
        geo_normal=ng,
        reflectance=reflectance[m] if corner_reflectance is None else rho_c[first],
        emission=emission[m] if corner_emission is None else emit_c[first],
        group=tri_group[corner_tri[first]],
        vertex_position=vpos,
    )
    return samples, inv.reshape(t, 3)


def _open_fans(tris: np.ndarray, inv: np.ndarray, s: int) -> np.ndarray:
    """(s,) samples whose fan of corners is open: an edge from the vertex that only one
    of the sample's faces uses (a mesh border, or where a crease or a material splits the
    corners). Only those are nudged into their faces. An interior vertex has its surface
    all round; the mean direction to its faces' centres is not ~0 where a fan is
    lopsided (the ring next to a UV sphere's pole: thin pole triangles on one side,
    quads on the other), and on a curved surface it points under it."""
    ahead, behind = np.roll(tris, -1, axis=1), np.roll(tris, 1, axis=1)
    other = np.concatenate([ahead.reshape(-1), behind.reshape(-1)])  # each corner's 2 edges
    owner = np.concatenate([inv, inv])
    _, _, edge = unique_rows(np.column_stack([owner, other]))
    once = np.bincount(edge)[edge] == 1
    return np.bincount(owner[once], minlength=s) > 0


def _lift_above_faces(
    offset: np.ndarray, ng: np.ndarray, face_normal: np.ndarray, inv: np.ndarray
) -> np.ndarray:
    """(s,) how far along ``ng`` a sample nudged by ``offset`` (s, 3) from its vertex must
    rise to lie on or above the plane of each of its faces (corner c of face normal
    ``face_normal[c]`` belongs to sample ``inv[c]``): a nudge toward the faces of a
    curved border (a cylinder's rim) cuts under them, where every ray is blocked."""
    depth = -np.einsum("ij,ij->i", offset[inv], face_normal)  # > 0: under that face's plane
    rise = np.einsum("ij,ij->i", ng[inv], face_normal)
    need = np.where((depth > 0) & (rise > 0.05), depth / np.maximum(rise, 0.05), 0.0)
    lift = np.zeros(len(offset))
    np.maximum.at(lift, inv, need)
    return lift


def element_vertex_samples(
    mesh: ElementMesh, rho_e: np.ndarray, emit_e: np.ndarray, nudge: float = 2e-4
) -> Samples:
    """One sample per element vertex (vertices are per coplanar group already)."""
    n = len(mesh.vertices)
    vid = mesh.tris.reshape(-1)
    elem = np.repeat(np.arange(len(mesh)), 3)
    toward = np.repeat(mesh.centroids, 3, axis=0) - mesh.vertices[vid]
    acc = sum_rows(vid, normalize(toward), n)
    count = np.maximum(np.bincount(vid, minlength=n), 1)
    mean_dir = acc / count[:, None]
    step = np.where(np.linalg.norm(mean_dir, axis=1) > 0.2, nudge, 0.0)
    first = np.zeros(n, np.int64)
    first[vid] = elem
    ng = mesh.normal[first]
    return Samples(
        position=mesh.vertices + normalize(mean_dir) * step[:, None],
        normal=ng,
        geo_normal=ng,
        reflectance=_vertex_values(mesh, rho_e, first),
        emission=_vertex_values(mesh, emit_e, first),
        group=mesh.group[first],
        vertex_position=mesh.vertices,
    )


def _vertex_values(mesh: ElementMesh, per_element: np.ndarray, first: np.ndarray) -> np.ndarray:
    """(N, 3) an element vertex's value: that of its elements, where they agree (one
    material); where they differ (a texture) their area-weighted mean, so that the
    vertices of a surface weigh its albedo as its elements do."""
    vid = mesh.tris.reshape(-1)
    elem = np.repeat(np.arange(len(mesh)), 3)
    value = per_element[first]
    differs = (per_element[elem] != value[vid]).any(axis=1)
    if not differs.any():
        return value
    n = len(mesh.vertices)
    mixed = np.bincount(vid, differs, minlength=n) > 0
    w = mesh.area[elem]
    total = np.bincount(vid, w, minlength=n)
    mean = sum_rows(vid, per_element[elem] * w[:, None], n) / np.maximum(total, 1e-300)[:, None]
    return np.where((mixed & (total > 0))[:, None], mean, value)


def match_vertices(mesh: ElementMesh, group: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Index of the element vertex at each (group, position); -1 where none is."""
    vgroup = np.zeros(len(mesh.vertices), np.int64)
    vgroup[mesh.tris.reshape(-1)] = np.repeat(mesh.group, 3)
    a = np.column_stack([vgroup, np.round(mesh.vertices / QUANT)]).astype(np.int64)
    b = np.column_stack([group, np.round(positions / QUANT)]).astype(np.int64)
    allk = np.concatenate([a, b])
    inv = unique_rows(allk)[2]
    lookup = np.full(inv.max() + 1, -1, np.int64)
    lookup[inv[: len(a)]] = np.arange(len(a))
    return lookup[inv[len(a) :]]


def sample_edges(corner_sample: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(K, 2) pairs of output samples joined by an edge of a (valid) input triangle."""
    cs = corner_sample[valid]
    e = np.concatenate([cs[:, [0, 1]], cs[:, [1, 2]], cs[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = e[(e[:, 0] != e[:, 1]) & (e[:, 0] >= 0)]
    return unique_rows(e)[0]
