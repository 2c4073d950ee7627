"""Radiance where it is stored: output samples at vertices and the final gather.

An output sample is one vertex of one smooth surface: corners that share a vertex,
material and shading normal share a sample, so creases and material borders keep
separate (corner) values. Samples on a border are nudged a hair into their own faces so
that shadow and gather rays do not start on the neighbouring surface.

At each sample: L = Le + ρ (E_direct / π + mean of the cosine-weighted gather of the
element solution's reflected radiance), direct light by shadow rays, emitters weighted
by multiple importance sampling against the gather.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arrays import sum_rows, unique_rows
from .direct import DirectLight
from .environment import EnvironmentMap
from .geometry import luminance, normalize, orthonormal_frames
from .mesh import QUANT, ElementMesh
from .raycast import RayEngine
from .sampling import cosine_hemisphere, stratified_2d

NUDGE = 2e-4  # normalised units (scene diagonal = 1)
CHUNK_SAMPLES = 1024
SHORT_HIT = 4.0  # gather hits nearer than this × the hit element's size get exact direct
SHORT_HIT_SAMPLES = 8
CONTACT_GATHER = 16  # rays of the one-bounce gather at hits on contact elements
SHARP_JUMP = 0.3  # relative spread of an element's vertex direct light that marks an edge
GATHER_PATTERNS = 32  # stratified direction patterns drawn per gather call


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
) -> tuple[Samples, np.ndarray]:
    """Samples for every input corner, and the (T, 3) sample index of each corner.

    Corners of one vertex and material share a sample when their normals are within
    ``crease_angle`` of the vertex's first corner; sharper ones keep their own value."""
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
    _, first, inv = unique_rows(key)
    s = len(first)
    corner_tri = np.repeat(np.arange(t), 3)
    cent = positions[tris].mean(axis=1)
    toward = cent[corner_tri] - positions[vid]
    nud = sum_rows(inv, normalize(toward), s)
    ng = normalize(sum_rows(inv, tri_normal[corner_tri], s))
    vpos = positions[vid[first]]
    pos = vpos + normalize(nud) * np.where(_open_fans(tris, inv, s), NUDGE, 0.0)[:, None]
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
        reflectance=reflectance[m],
        emission=emission[m],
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


def element_vertex_samples(mesh: ElementMesh, rho_e: np.ndarray, emit_e: np.ndarray) -> Samples:
    """One sample per element vertex (vertices are per coplanar group already)."""
    n = len(mesh.vertices)
    vid = mesh.tris.reshape(-1)
    elem = np.repeat(np.arange(len(mesh)), 3)
    toward = np.repeat(mesh.centroids, 3, axis=0) - mesh.vertices[vid]
    acc = sum_rows(vid, normalize(toward), n)
    count = np.maximum(np.bincount(vid, minlength=n), 1)
    mean_dir = acc / count[:, None]
    step = np.where(np.linalg.norm(mean_dir, axis=1) > 0.2, NUDGE, 0.0)
    first = np.zeros(n, np.int64)
    first[vid] = elem
    ng = mesh.normal[first]
    return Samples(
        position=mesh.vertices + normalize(mean_dir) * step[:, None],
        normal=ng,
        geo_normal=ng,
        reflectance=rho_e[first],
        emission=emit_e[first],
        group=mesh.group[first],
        vertex_position=mesh.vertices,
    )


def vertex_average(
    mesh: ElementMesh, values: np.ndarray, weight: np.ndarray | None = None
) -> np.ndarray:
    """Area-weighted mean of element values at element vertices (Gouraud display);
    ``weight`` (E,) scales each element's area (0 leaves it out)."""
    n = len(mesh.vertices)
    vid = mesh.tris.reshape(-1)
    w = np.repeat(mesh.area if weight is None else mesh.area * weight, 3)
    flat = values.reshape(len(mesh), -1)
    out = sum_rows(vid, w[:, None] * np.repeat(flat, 3, axis=0), n)
    wsum = np.bincount(vid, w, minlength=n)
    return (out / np.maximum(wsum, 1e-30)[:, None]).reshape((n,) + values.shape[1:])


def fill_hidden(mesh: ElementMesh, values: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """Values at hidden vertices that share an edge with visible ones replaced by the
    mean of those visible neighbours.

    Nothing sees a hidden vertex, but the elements it shares with visible surface
    interpolate it: a 0 there darkens the visible strip beside a contact (the floor next
    to a box standing on it), the contact-shadow leak of Gouraud radiosity. One ring is
    all that interpolation reaches (like dilating a light map's texels one step past its
    chart borders); deeper hidden vertices keep their values."""
    n = len(mesh.vertices)
    known = ~hidden
    if known.all() or not known.any():
        return values
    t = mesh.tris
    a = np.concatenate([t[:, 0], t[:, 1], t[:, 2], t[:, 1], t[:, 2], t[:, 0]])
    b = np.concatenate([t[:, 1], t[:, 2], t[:, 0], t[:, 0], t[:, 1], t[:, 2]])
    src = known[b] & ~known[a]  # edges from a visible vertex into a hidden one
    out = values.copy()
    flat = out.reshape(n, -1)
    cnt = np.bincount(a[src], minlength=n)
    new = cnt > 0
    acc = sum_rows(a[src], flat[b[src]], n)
    flat[new] = acc[new] / cnt[new, None]
    return out


def hidden_vertices(rows: np.ndarray, elements: int, direct: np.ndarray) -> np.ndarray:
    """(N,) vertices with no direct light whose gather rays (``rows``: (N, k) rows of the
    hit table of a ``Gatherer`` over ``elements`` elements) all met the back of a surface:
    under a box standing on the floor, inside a closed object. Two-sided or not, an
    oriented solid is seen from inside only by its back faces; a point that sees any front
    face or the sky is visible."""
    if rows.shape[1] == 0:
        return np.zeros(len(rows), bool)
    back = np.zeros(2 * elements + 2, bool)  # rows 2·element + 1, and zero_row
    back[1 : 2 * elements : 2] = True
    back[2 * elements + 1] = True  # the back of a one-sided element
    return (direct.max(axis=1) <= 0) & np.take(back, rows).all(axis=1)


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


class Gatherer:
    """Final gather over the element solution plus direct light, at samples.

    Per-ray work is a handful of table lookups (``np.take``) and batched ``matmul`` in
    float32: what a hit is worth is precomputed per element side, so the numpy work
    between Embree calls stays small next to the ray casting itself."""

    def __init__(
        self,
        mesh: ElementMesh,
        engine: RayEngine,
        direct: DirectLight,
        vertex_reflected: np.ndarray,  # (N, 2, 3) smooth reflected radiance per side
        emission: np.ndarray,  # (E, 3) front emission per element
        two_sided: np.ndarray,
        sky: np.ndarray,
        eps: float,
        vertex_indirect: np.ndarray | None = None,  # (N, 2, 3) part of it not direct
        reflectance: np.ndarray | None = None,  # (E, 3), with vertex_indirect
        contact: np.ndarray | None = None,  # (E, 2) elements partly under other geometry
        element_offset: np.ndarray | None = None,  # (E, 2, 3) shift of each element's mean
        environment: EnvironmentMap | None = None,  # seen by rays that escape, as the sky
    ) -> None:
        self.mesh = mesh
        self.engine = engine
        self.direct = direct
        self.emission = emission
        self.eps = eps
        self.vi = vertex_indirect
        self.rho = reflectance
        e = len(mesh)
        self.sky_row, self.zero_row = 2 * e, 2 * e + 1
        # hit value table: row 2·element + side holds the side's three corner radiances;
        # two extra rows for escaping rays (sky) and rays that gather nothing
        table = np.zeros((2 * e + 2, 3, 3), np.float32)
        vr32 = np.asarray(vertex_reflected, np.float32)  # gathered in float32: half the bytes
        table[: 2 * e] = vr32[mesh.tris].transpose(0, 2, 1, 3).reshape(2 * e, 3, 3)
        if element_offset is not None:
            # the shift that makes each element's interpolant average to its area mean
            # (see BakeJob._element_correction): a far hit sees the element's power.
            # Raised by adding it to the corners; lowered by scaling them, which keeps
            # them >= 0 without a clamp that would raise the mean again.
            shift = element_offset.reshape(2 * e, 1, 3).astype(np.float32)
            corners = table[: 2 * e]
            mean = corners.mean(axis=1, keepdims=True)
            low = shift < 0
            scale = np.where(
                low & (mean > 0), np.maximum(mean + shift, 0) / np.maximum(mean, 1e-30), 1
            )
            corners *= np.where(low, scale, np.float32(1))  # in place: one of the two
            corners += np.where(low, np.float32(0), shift)
        self.table = table  # the sky row stays 0: escaping rays are counted in float64
        self.interpolates = bool(table.any())
        self.sky = np.asarray(sky, float)
        self.environment = environment
        # back faces of one-sided elements gather nothing
        rows = np.arange(2 * e + 2, dtype=np.int32)
        rows[1 : 2 * e : 2][~np.asarray(two_sided, bool)] = self.zero_row
        self.row_of = rows
        self.normal = mesh.normal.astype(np.float32)
        emits = emission.max(axis=1) > 0
        self.emits_row = np.zeros(2 * e + 2, bool)
        self.emits_row[0 : 2 * e : 2] = emits
        # hits nearer than this get their direct light exactly (see _gather)
        self.short_row = np.zeros(2 * e + 2, np.float32)
        if vertex_indirect is not None:
            lum = luminance(vertex_reflected - vertex_indirect)[mesh.tris]  # (E, 3, 2) direct
            hi_, lo_ = lum.max(axis=1), lum.min(axis=1)
            sharp = (hi_ - lo_) > SHARP_JUMP * np.maximum(hi_, 1e-30)  # (E, 2)
            thr = np.where(sharp, SHORT_HIT * mesh.size[:, None], 0.0).reshape(-1)
            self.short_row[: 2 * e] = thr
            self.short_row[self.zero_row] = 0.0
        # hits on elements that run under other geometry are evaluated where they land
        self.contact_row = np.zeros(2 * e + 2, bool)
        if contact is not None:
            self.contact_row[: 2 * e] = contact.reshape(-1)
            self.contact_row[self.zero_row] = False

    def parts(
        self, p, n, ng, gather: int, light_samples: int, rng: np.random.Generator, nested=False
    ):
        """(direct E/π incl. emitters seen by the gather, gathered indirect radiance,
        harmonic mean distance of the gather hits, (m, gather) what each gather ray hit as
        a row of the hit table: 2·element + side, ``sky_row`` or ``zero_row``) at points."""
        e_direct = self.direct.irradiance(p, n, ng, light_samples, rng, mis_gather=gather)
        indirect, emitted, inv_d, out = self._gather(
            p, n, ng, gather, light_samples, rng, nested
        )
        hmean = 1.0 / np.maximum(inv_d, 1e-12)
        return e_direct / np.pi + emitted, indirect, hmean, out

    def _gather(self, p, n, ng, count, light_samples, rng, nested=False):
        """(gathered reflected radiance, MIS-weighted emission seen, mean 1/distance,
        hit rows). ``nested``: a gather from a hit point (no further refinement)."""
        m = len(p)
        if count <= 0 or m == 0:
            z = np.zeros((m, 3))
            return z, z.copy(), np.zeros(m), np.zeros((m, 0), np.int64)
        # stratified cosine patterns, a few per call, each sample one at a random rotation
        npat = min(m, GATHER_PATTERNS)
        local = cosine_hemisphere(stratified_2d(count, rng, npat)).astype(np.float32)
        loc = np.take(local, rng.permutation(m) % npat, axis=0)  # (m, count, 3)
        t, s = orthonormal_frames(n)
        phi = rng.random(m) * 2 * np.pi
        c, si = np.cos(phi)[:, None], np.sin(phi)[:, None]
        t, s = c * t + si * s, -si * t + c * s
        frame = np.stack([t, s, n], axis=1).astype(np.float32)  # (m, 3, 3) rows t, s, n
        d = np.matmul(loc, frame).reshape(-1, 3)
        start = (p + ng * self.eps).astype(np.float32)
        total = m * count
        below = None
        tfar = None
        if np.abs(n - ng).max() >= 1e-6:
            # a direction may dip below the true surface when the shading normal tilts:
            # such rays are bounded to nothing (they miss at once) and gather nothing
            proj = np.matmul(frame, ng.astype(np.float32)[:, :, None])  # (m, 3, 1)
            below = np.matmul(loc, proj).reshape(-1) <= 0
            tfar = np.where(below, np.float32(0), np.float32(np.inf))
        hits = self.engine.intersect(np.repeat(start, count, axis=0), d, tfar)
        prim, dist, u, v = hits.prim, hits.t, hits.u, hits.v
        miss = prim < 0
        j = np.where(miss, 0, prim)
        cosh = np.einsum("ij,ij->i", d, np.take(self.normal, j, axis=0))
        row = np.take(self.row_of, 2 * j + (cosh > 0))
        row[miss] = self.sky_row
        if below is not None:
            row[below] = self.zero_row
        exact = []  # (rays, their radiance) where the interpolant is replaced

        def hit_points(k):
            """Hit element, side, point and the normal of that side, for rays ``k``."""
            jk, sk = j[k], row[k] % 2
            x = start[k // count] + d[k].astype(float) * dist[k].astype(float)[:, None]
            return jk, sk, x, self.mesh.normal[jk] * (1.0 - 2.0 * sk)[:, None]

        on_contact = np.zeros(0, np.int64)
        if not nested and self.rho is not None:
            # An element that runs under other geometry (the floor under a box) cannot be
            # interpolated across the contact: no vertex sits where its visible part
            # ends. Where a gather ray lands on one, the radiance is evaluated at the hit
            # point itself: exact direct light and a small one-bounce gather.
            on_contact = np.flatnonzero(np.take(self.contact_row, row))
            if len(on_contact):
                jc, _, x, nh = hit_points(on_contact)
                ed, ei, _, _ = self.parts(
                    x, nh, nh, CONTACT_GATHER, SHORT_HIT_SAMPLES, rng, nested=True
                )
                exact.append((on_contact, self.rho[jc] * (ed + ei)))
        if self.vi is not None and not nested:
            # A hit closer than a few element sizes sees the element's interpolation error
            # magnified (contact shadows, corners): take its direct light exactly there.
            # Only where the element's vertices disagree (a shadow edge crosses it) is
            # interpolation wrong enough to pay for shadow rays.
            near = dist < np.take(self.short_row, row)
            near[on_contact] = False
            short = np.flatnonzero(near)
            if len(short):
                js, ss, x, nh = hit_points(short)
                e = self.direct.irradiance(x, nh, nh, SHORT_HIT_SAMPLES, rng)
                tri = self.mesh.tris[js]
                us, vs = u[short, None], v[short, None]
                ind = (
                    (1.0 - us - vs) * self.vi[tri[:, 0], ss]
                    + us * self.vi[tri[:, 1], ss]
                    + vs * self.vi[tri[:, 2], ss]
                )
                exact.append((short, self.rho[js] * e / np.pi + ind))
        emitted = np.zeros((m, 3))
        k = np.flatnonzero(np.take(self.emits_row, row))
        if len(k):
            jk = j[k]
            cos_r = np.einsum("ij,ij->i", d[k], n[k // count]).astype(float)
            wgt = self.direct.mis_weight_for_gather(
                jk, dist[k].astype(float), cos_r, -cosh[k].astype(float), light_samples, count
            )
            emitted = sum_rows(k // count, self.emission[jk] * wgt[:, None], m) / count
        if self.interpolates:
            # what each ray sees: its row's corners weighted by where it hit; misses have
            # u = v = 0 (the engine's promise) on the sky row, whose corners are zero
            corners = np.take(self.table, row, axis=0)  # (total, 3, 3)
            bary = np.empty((total, 3), np.float32)
            bary[:, 1], bary[:, 2] = u, v
            bary[:, 0] = 1.0 - u - v
            for k, _ in exact:  # those rays' interpolated value is replaced: weigh it 0
                bary[k] = 0.0
            # the mean over each point's rays as one (1 × 3·count) @ (3·count × 3) product
            mean = np.matmul(bary.reshape(m, 1, 3 * count), corners.reshape(m, 3 * count, 3))
            mean = mean[:, 0].astype(float)
        else:  # nothing to interpolate (the direct stage gathers emitters and sky only)
            mean = np.zeros((m, 3))
        for k, val in exact:
            mean += sum_rows(k // count, val, m)
        mean /= count
        np.maximum(mean, 0.0, out=mean)  # 1 - u - v can round a hair below 0
        if self.sky.any() or self.environment is not None:
            escaped = row == self.sky_row  # not those below the surface: never cast
            if self.sky.any():
                mean += escaped.reshape(m, count).mean(axis=1)[:, None] * self.sky
            if self.environment is not None:
                k = np.flatnonzero(escaped)
                mean += sum_rows(k // count, self.environment.lookup(d[k]), m) / count
        inv_t = np.reciprocal(np.maximum(dist, 1e-12)).reshape(m, count).mean(axis=1)
        return mean, emitted, inv_t.astype(float), row.reshape(m, count)


def smooth_indirect(
    indirect: np.ndarray,  # (S, 3)
    hmean: np.ndarray,  # (S,) harmonic mean distance of each sample's gather hits
    position: np.ndarray,  # (S, 3)
    edges: np.ndarray,  # (K, 2) neighbouring samples on one surface
    radius: float,
    passes: int,
) -> np.ndarray:
    """Average gathered indirect light over mesh neighbours closer than ``radius`` × their
    harmonic mean hit distance (Ward's irradiance-cache validity), ``passes`` times.

    Indirect light changes over the distance to what is seen, so on a dense mesh many
    neighbours share one value and their gathers can pool their rays; near contacts and
    corners the hit distance is short and nothing is averaged. Direct light, with its
    sharp shadows, is never smoothed."""
    if passes <= 0 or len(edges) == 0:
        return indirect
    a, b = edges[:, 0], edges[:, 1]
    d = np.linalg.norm(position[a] - position[b], axis=1)
    w = np.clip(1.0 - d / (radius * np.minimum(hmean[a], hmean[b])), 0.0, None)
    keep = w > 0
    a, b, w = a[keep], b[keep], w[keep]
    s = len(indirect)
    wsum = 1.0 + np.bincount(a, w, minlength=s) + np.bincount(b, w, minlength=s)
    out = indirect
    for _ in range(passes):
        acc = out.copy()
        for c in range(3):
            acc[:, c] += np.bincount(a, w * out[b, c], minlength=s)
            acc[:, c] += np.bincount(b, w * out[a, c], minlength=s)
        out = acc / wsum[:, None]
    return out
