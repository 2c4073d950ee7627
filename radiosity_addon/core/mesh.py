"""Element mesh: input triangles subdivided into receivers, grouped into shooting patches.

Substructuring (Cohen et al. 1986): patches shoot, elements receive. Elements are the
triangles of a uniform subdivision of each input triangle (edge ≤ the element size),
refined 1→4 where light changes fast; patches are the elements of one coplanar,
one-material surface that fall into one cell of a grid of the patch size.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .arrays import ranges, unique_rows
from .geometry import triangle_areas_normals

QUANT = 1e-7  # position quantum (normalised units) that merges shared element vertices
MAX_SPLIT = 256  # uniform subdivision cap per input edge


@dataclass
class ElementMesh:
    vertices: np.ndarray  # (N, 3) normalised coordinates
    tris: np.ndarray  # (E, 3) indices into vertices
    source: np.ndarray  # (E,) input triangle
    group: np.ndarray  # (E,) coplanar surface id (vertices are shared within a group)
    patch: np.ndarray  # (E,) shooting patch id
    area: np.ndarray  # (E,)
    normal: np.ndarray  # (E, 3) unit front normal
    corners: np.ndarray  # (E, 3, 3) vertices[tris], kept because every shot samples it

    # the geometry of a mesh never changes once built: its derived arrays are kept
    @cached_property
    def size(self) -> np.ndarray:
        """Longest edge of each element."""
        c = self.corners
        e = np.stack([c[:, 1] - c[:, 0], c[:, 2] - c[:, 1], c[:, 0] - c[:, 2]], axis=1)
        return np.linalg.norm(e, axis=2).max(axis=1)

    @cached_property
    def centroids(self) -> np.ndarray:
        return self.corners.mean(axis=1)

    def __len__(self) -> int:
        return len(self.tris)


def plane_groups(corners: np.ndarray, material: np.ndarray, flags: np.ndarray) -> np.ndarray:
    """Id per triangle of its coplanar surface: same material, flags, normal and plane."""
    _, n = triangle_areas_normals(corners)
    d = np.einsum("ij,ij->i", n, corners[:, 0])
    key = np.column_stack([material, flags, np.round(n * 2000.0), np.round(d * 2e4)]).astype(
        np.int64
    )
    return unique_rows(key)[2]


def lattice(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Barycentric lattice of a triangle cut k times per edge and its k² sub-triangles
    (row j of the lattice holds up(0), down(0), up(1), …, up(k-1-j): see lattice_index)."""
    ij = [(i, j) for j in range(k + 1) for i in range(k + 1 - j)]
    index = {p: n for n, p in enumerate(ij)}
    bary = np.array([(1.0 - (i + j) / k, i / k, j / k) for i, j in ij])
    tris = []
    for j in range(k):
        for i in range(k - j):
            tris.append((index[(i, j)], index[(i + 1, j)], index[(i, j + 1)]))
            if i + j <= k - 2:
                tris.append((index[(i + 1, j)], index[(i + 1, j + 1)], index[(i, j + 1)]))
    return bary, np.array(tris, dtype=np.int64)


def lattice_index(bary: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(n,) index into ``lattice(k)``'s sub-triangles of the one holding each barycentric
    point (n, 3), for per-point cut counts ``k`` (n,) ≥ 1 (points on an edge go to either
    side)."""
    k = np.asarray(k, np.int64)
    kb1, kb2 = bary[:, 1] * k, bary[:, 2] * k
    j = np.clip(np.floor(kb2).astype(np.int64), 0, k - 1)
    i = np.clip(np.floor(kb1).astype(np.int64), 0, k - 1 - j)
    down = (kb1 - i + kb2 - j > 1.0) & (i + j <= k - 2)
    # rows before j hold 2(k - j') - 1 sub-triangles each
    return 2 * k * j - j * j + 2 * i + down


def merge_vertices(points: np.ndarray, group: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique (group, position) → (vertices, inverse index)."""
    key = np.column_stack([group, np.round(points / QUANT)]).astype(np.int64)
    _, first, inv = unique_rows(key)
    return points[first], inv


def build_elements(
    corners: np.ndarray,
    groups: np.ndarray,
    element_size: float,
    patch_size: float,
) -> ElementMesh:
    """Uniformly subdivide input triangles (normalised coordinates) into elements."""
    edges = np.stack(
        [
            corners[:, 1] - corners[:, 0],
            corners[:, 2] - corners[:, 1],
            corners[:, 0] - corners[:, 2],
        ],
        axis=1,
    )
    longest = np.linalg.norm(edges, axis=2).max(axis=1)
    cuts = np.clip(np.ceil(longest / element_size), 1, MAX_SPLIT).astype(np.int64)
    pts, tris, src = [], [], []
    offset = 0
    for k in np.unique(cuts):
        sel = np.nonzero(cuts == k)[0]
        bary, sub = lattice(int(k))
        p = np.einsum("pk,tkd->tpd", bary, corners[sel])  # (t, P, 3)
        npts = bary.shape[0]
        base = offset + np.arange(len(sel))[:, None, None] * npts
        tris.append((sub[None] + base).reshape(-1, 3))
        pts.append(p.reshape(-1, 3))
        src.append(np.repeat(sel, len(sub)))
        offset += len(sel) * npts
    points = np.concatenate(pts)
    tris = np.concatenate(tris)
    source = np.concatenate(src)
    point_group = np.empty(len(points), np.int64)
    point_group[tris.reshape(-1)] = np.repeat(groups[source], 3)
    vertices, inv = merge_vertices(points, point_group)
    tris = inv[tris]
    group = groups[source]
    mesh = _finish(vertices, tris, source, group, np.zeros(len(tris), np.int64))
    mesh.patch = assign_patches(mesh, patch_size)
    return mesh


def assign_patches(mesh: ElementMesh, patch_size: float) -> np.ndarray:
    cell = np.floor(mesh.centroids / patch_size).astype(np.int64)
    key = np.column_stack([mesh.group, cell])
    return unique_rows(key)[2]


def _finish(vertices, tris, source, group, patch) -> ElementMesh:
    corners = vertices[tris]
    area, normal = triangle_areas_normals(corners)
    return ElementMesh(vertices, tris, source, group, patch, area, normal, corners)


def _edge_keys(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return lo * n + hi


def split(mesh: ElementMesh, mark: np.ndarray) -> ElementMesh:
    """Split marked elements 1→4 at edge midpoints, then close the mesh so no vertex
    hangs on a neighbour's edge (red–green refinement): neighbours with two or three
    split edges are split 1→4 as well, those with one are cut in two."""
    mark = mark.copy()
    n = len(mesh.vertices)
    t = mesh.tris
    ek = np.stack(
        [
            _edge_keys(t[:, 0], t[:, 1], n),
            _edge_keys(t[:, 1], t[:, 2], n),
            _edge_keys(t[:, 2], t[:, 0], n),
        ],
        axis=1,
    )
    # closure: unmarked elements with two or more split edges are marked too, until none
    # is left. An element's count changes only when an edge it holds is newly split, so
    # each round looks at those elements alone (by an edge → slots index).
    flat = ek.reshape(-1)
    order = np.argsort(flat, kind="stable")
    keys = flat[order]

    def slots_of(edges: np.ndarray) -> np.ndarray:
        """Every (element, edge) slot holding one of the sorted unique keys ``edges``."""
        lo = np.searchsorted(keys, edges, "left")
        return order[ranges(lo, np.searchsorted(keys, edges, "right") - lo)]

    is_split = np.zeros(flat.size, bool)
    touched = slots_of(np.unique(ek[mark]))
    while True:
        is_split[touched] = True
        cand = np.unique(touched // 3)
        cand = cand[~mark[cand]]
        promote = cand[is_split.reshape(-1, 3)[cand].sum(axis=1) >= 2]
        if not len(promote):
            break
        mark[promote] = True
        touched = slots_of(np.unique(ek[promote]))
    hanging = is_split.reshape(-1, 3) & ~mark[:, None]
    green = hanging.any(axis=1) & ~mark
    # midpoints of every split edge, shared by both sides through merge_vertices
    c = mesh.vertices[t]
    mids = np.stack(
        [(c[:, 0] + c[:, 1]) * 0.5, (c[:, 1] + c[:, 2]) * 0.5, (c[:, 2] + c[:, 0]) * 0.5], 1
    )
    red = np.nonzero(mark)[0]
    grn = np.nonzero(green)[0]
    keep = np.nonzero(~mark & ~green)[0]
    g_edge = np.argmax(hanging[grn], axis=1)  # which edge of a green element is split
    new_pts = np.concatenate([mids[red].reshape(-1, 3), mids[grn, g_edge]])
    new_group = np.concatenate([np.repeat(mesh.group[red], 3), mesh.group[grn]])
    all_pts = np.concatenate([mesh.vertices, new_pts])
    vgroup = np.empty(n, np.int64)
    vgroup[t.reshape(-1)] = np.repeat(mesh.group, 3)
    all_group = np.concatenate([vgroup, new_group])
    vertices, inv = merge_vertices(all_pts, all_group)
    m = inv[n:]
    rm = m[: 3 * len(red)].reshape(-1, 3)
    gm = m[3 * len(red) :]
    tv = inv[t]
    a, b, cc = tv[red, 0], tv[red, 1], tv[red, 2]
    m01, m12, m20 = rm[:, 0], rm[:, 1], rm[:, 2]
    red_tris = np.concatenate(
        [
            np.stack([a, m01, m20], 1),
            np.stack([m01, b, m12], 1),
            np.stack([m20, m12, cc], 1),
            np.stack([m01, m12, m20], 1),
        ]
    )
    gv = tv[grn]
    e = g_edge
    p0 = gv[np.arange(len(grn)), e]
    p1 = gv[np.arange(len(grn)), (e + 1) % 3]
    p2 = gv[np.arange(len(grn)), (e + 2) % 3]
    green_tris = np.concatenate([np.stack([p0, gm, p2], 1), np.stack([gm, p1, p2], 1)])
    tris = np.concatenate([tv[keep], red_tris, green_tris])
    parent = np.concatenate([keep, np.tile(red, 4), np.tile(grn, 2)])
    return _finish(vertices, tris, mesh.source[parent], mesh.group[parent], mesh.patch[parent])
