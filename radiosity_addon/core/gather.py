"""Gathering at points: direct light by shadow rays plus a cosine-weighted gather (no bpy).

At each point: E_direct / π + the light the gather rays bring back, direct light from
emitters weighted by multiple importance sampling against the gather. Two gathers, one
per stage that needs one:

- :class:`SkyGather` (the element solution's direct light): the gather sees only emitters
  and the sky, and records what each ray hit, to find the vertices nothing sees;
- :class:`FinalGather` (the output): the gather rays look up the element solution's
  radiance where they land, and re-evaluate it where interpolation is wrong (contacts,
  shadow edges close by).

Per-ray work is a handful of table lookups (``np.take``) and batched ``matmul`` in
float32: what a hit is worth is precomputed per element side.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .arrays import sum_rows
from .direct import DirectLight
from .environment import EnvironmentMap
from .geometry import luminance
from .mesh import ElementMesh
from .raycast import RayEngine
from .sampling import cosine_directions
from .strata import Strata

# gather hits nearer than this × the hit element's size get exact direct light (where a
# shadow edge crosses it); twice that bought no less error for more shadow rays
# (bench/README.md)
SHORT_HIT = 1.0
SHORT_HIT_SAMPLES = 2
CONTACT_GATHER = 2  # rays of the one-bounce gather at hits on contact elements
SHARP_JUMP = 0.3  # relative spread of an element's vertex direct light that marks an edge
GATHER_PATTERNS = 32  # stratified direction patterns drawn per gather call


class HitTable:
    """What a gather ray hit, as a row number (see docs/notation.md).

    Row ``2·element + side`` is that side of that element (side 0 front, 1 back); ``sky``
    is a ray that escaped; ``nothing`` one that gathers nothing (it left below the
    surface, or met the back of a one-sided element)."""

    def __init__(self, elements: int) -> None:
        self.elements = elements
        self.sky = 2 * elements
        self.nothing = 2 * elements + 1
        self.size = 2 * elements + 2

    def row(self, element: np.ndarray, side: np.ndarray) -> np.ndarray:
        return 2 * element + side

    def side(self, rows: np.ndarray) -> np.ndarray:
        return rows % 2

    def per_side(self, values: np.ndarray) -> np.ndarray:
        """(size, ...) rows from per-element-side values (E, 2, ...); sky and nothing 0."""
        out = np.zeros((self.size,) + values.shape[2:], values.dtype)
        out[: self.sky] = values.reshape((self.sky,) + values.shape[2:])
        return out

    @cached_property
    def _back(self) -> np.ndarray:
        """(size,) bool: the rows that are the back of a surface, or nothing."""
        back = np.zeros(self.size, bool)
        back[1 : self.sky : 2] = True
        back[self.nothing] = True
        return back

    def backs_only(self, rows: np.ndarray) -> np.ndarray:
        """(N,) points whose gather rays (``rows`` (N, k)) all met the back of a surface
        (or nothing): see ``hidden``."""
        if rows.shape[1] == 0:
            return np.zeros(len(rows), bool)
        return np.take(self._back, rows).all(axis=1)


def hidden(backs_only: np.ndarray, direct: np.ndarray) -> np.ndarray:
    """(N,) points with no direct light (``direct`` (N, 3)) whose gather rays all met the
    back of a surface (``backs_only`` (N,), see ``HitTable.backs_only``): under a box
    standing on the floor, inside a closed object. Two-sided or not, an oriented solid is
    seen from inside only by its back faces; a point that sees any front face or the sky
    is visible."""
    return (direct.max(axis=1) <= 0) & backs_only


@dataclass(frozen=True)
class Gathered:
    """What a gather found at each of m points."""

    direct: np.ndarray  # (m, 3) E_direct / π, emitters seen by the gather included
    indirect: np.ndarray  # (m, 3) the rest of what the gather brings: bounces and sky
    hit_distance: np.ndarray  # (m,) harmonic mean distance of the gather hits
    rows: np.ndarray  # (m, rays) HitTable row of what each gather ray hit
    sky: np.ndarray  # (m, 3) the part of ``indirect`` that is sky seen directly
    emitted: np.ndarray  # (m, 3) the part of ``direct`` the gather rays found (MIS)


@dataclass
class _Rays:
    """One gather's rays: ``count`` per point, point of ray k is k // count."""

    count: int
    start: np.ndarray  # (m, 3) float32 origins
    d: np.ndarray  # (m·count, 3) float32 directions
    j: np.ndarray  # (m·count,) element hit (0 on a miss)
    dist: np.ndarray
    u: np.ndarray
    v: np.ndarray
    cosh: np.ndarray  # cosine between the ray and the hit element's front normal
    row: np.ndarray  # HitTable row


class _Gather:
    """Ray casting and the parts both gathers share."""

    def __init__(
        self,
        mesh: ElementMesh,
        engine: RayEngine,
        direct: DirectLight,
        emission: np.ndarray,  # (E, 3) front emission per element
        two_sided: np.ndarray,  # (E,) bool
        sky: np.ndarray,
        eps: float,
        environment: EnvironmentMap | None,  # seen by rays that escape, as the sky
    ) -> None:
        self.mesh = mesh
        self.engine = engine
        self.direct = direct
        self.emission = emission
        self.eps = eps
        self.sky = np.asarray(sky, float)
        self.environment = environment
        self.hits = HitTable(len(mesh))
        h = self.hits
        # back faces of one-sided elements gather nothing
        rows = np.arange(h.size, dtype=np.int32)
        rows[1 : h.sky : 2][~np.asarray(two_sided, bool)] = h.nothing
        self.row_of = rows
        self.normal = mesh.normal.astype(np.float32)
        self.emits_row = np.zeros(h.size, bool)
        self.emits_row[0 : h.sky : 2] = emission.max(axis=1) > 0

    def gather(
        self, p, n, ng, rays: int, light_samples: int, rng: np.random.Generator,
        strata: Strata | None = None, lit: np.ndarray | None = None,
        bounced: np.ndarray | None = None,
    ) -> Gathered:
        """Direct light and the gather at points ``p`` with shading normals ``n`` and
        surface normals ``ng``; ``strata``: this pass's slice of each point's own patterns
        (adaptive sampling), of ``rays`` and ``light_samples`` in all. ``lit`` and
        ``bounced`` (m,) bool: the points that cast shadow rays and gather rays (default
        all); the others get 0 for that part."""
        return self._parts(p, n, ng, rays, light_samples, rng, nested=False, strata=strata,
                           lit=lit, bounced=bounced)

    def _parts(self, p, n, ng, rays, light_samples, rng, nested: bool,
               strata: Strata | None = None, lit: np.ndarray | None = None,
               bounced: np.ndarray | None = None) -> Gathered:
        """``nested``: a gather from gather hits, which re-evaluates nothing it hits
        (and samples one light source per hit: the gather averages their noise)."""
        m = len(p)
        e_direct = np.zeros((m, 3))
        if lit is None or lit.any():
            at = slice(None) if lit is None else lit
            e_direct[at] = self.direct.irradiance(
                p[at], n[at], ng[at], light_samples, rng, mis_gather=rays,
                strata=None if strata is None else strata.subset(at), one_light=nested)
        if bounced is None:
            indirect, emitted, inv_d, rows, sky = self._gather(p, n, ng, rays, light_samples,
                                                               rng, nested, strata)
        else:
            indirect, emitted, sky = np.zeros((m, 3)), np.zeros((m, 3)), np.zeros((m, 3))
            inv_d, rows = np.zeros(m), np.zeros((m, 0), np.int64)
            if bounced.any():
                got = self._gather(p[bounced], n[bounced], ng[bounced], rays, light_samples,
                                   rng, nested, None if strata is None else strata.subset(
                                       bounced))
                indirect[bounced], emitted[bounced], inv_d[bounced] = got[:3]
                sky[bounced] = got[4]
        hit_distance = 1.0 / np.maximum(inv_d, 1e-12)
        return Gathered(e_direct / np.pi + emitted, indirect, hit_distance, rows, sky, emitted)

    def _exact(self, rays: _Rays, rng: np.random.Generator) -> list:
        """(rays, their radiance) where the interpolated value is replaced."""
        return []

    def _interpolated(self, rays: _Rays, exact: list, m: int) -> np.ndarray:
        """(m, 3) the sum over each point's rays of what the element solution holds where
        they hit."""
        return np.zeros((m, 3))

    def _gather(self, p, n, ng, count, light_samples, rng, nested, strata=None):
        """(gathered radiance, MIS-weighted emission seen, mean 1/distance, hit rows, the
        part of the gathered radiance that is sky)."""
        m = len(p)
        if count <= 0 or m == 0:
            z = np.zeros((m, 3))
            return z, z.copy(), np.zeros(m), np.zeros((m, 0), np.int64), z.copy()
        rays = self._cast(p, n, ng, count, rng, strata)
        # (a pass of adaptive sampling casts a slice of them; the MIS weights are those
        # of all of them, as the emitters' shadow rays are sliced alike)
        emitted = self._emitted(rays, n, light_samples, count, m)
        count = rays.count
        exact = [] if nested else self._exact(rays, rng)
        mean = self._interpolated(rays, exact, m)
        for k, val in exact:
            mean += sum_rows(k // count, val, m)
        mean /= count
        np.maximum(mean, 0.0, out=mean)  # 1 - u - v can round a hair below 0
        sky = self._add_sky(rays, mean, m)
        inv_t = np.reciprocal(np.maximum(rays.dist, 1e-12)).reshape(m, count).mean(axis=1)
        return mean, emitted, inv_t.astype(float), rays.row.reshape(m, count), sky

    def _cast(self, p, n, ng, count, rng, strata=None) -> _Rays:
        h = self.hits
        # Draw stratified cosine patterns, a few per call, each point one at a random turn
        loc, frame = cosine_directions(n, count, rng, GATHER_PATTERNS, strata)
        count = loc.shape[1]
        d = np.matmul(loc, frame).reshape(-1, 3)
        start = (p + ng * self.eps).astype(np.float32)
        below = None
        tfar = None
        if np.abs(n - ng).max() >= 1e-6:
            # Bound to nothing the directions that dip below the true surface where the
            # shading normal tilts: they miss at once and gather nothing
            proj = np.matmul(frame, ng.astype(np.float32)[:, :, None])  # (m, 3, 1)
            below = np.matmul(loc, proj).reshape(-1) <= 0
            tfar = np.where(below, np.float32(0), np.float32(np.inf))
        hits = self.engine.intersect(np.repeat(start, count, axis=0), d, tfar)
        miss = hits.prim < 0
        j = np.where(miss, 0, hits.prim)
        cosh = np.einsum("ij,ij->i", d, np.take(self.normal, j, axis=0))
        row = np.take(self.row_of, 2 * j + (cosh > 0))
        row[miss] = h.sky
        if below is not None:
            row[below] = h.nothing
        return _Rays(count, start, d, j, hits.t, hits.u, hits.v, cosh, row)

    def _hit_points(self, rays: _Rays, k: np.ndarray):
        """Hit element, side, point and the normal of that side, for rays ``k``."""
        jk, sk = rays.j[k], self.hits.side(rays.row[k])
        x = rays.start[k // rays.count] + rays.d[k].astype(float) * rays.dist[k].astype(
            float)[:, None]
        return jk, sk, x, self.mesh.normal[jk] * (1.0 - 2.0 * sk)[:, None]

    def _emitted(self, rays: _Rays, n, light_samples: int, gather: int, m: int) -> np.ndarray:
        """Emission the gather rays see, MIS-weighted against the emitters' shadow rays
        (``light_samples`` of them to ``gather`` gather rays)."""
        emitted = np.zeros((m, 3))
        k = np.flatnonzero(np.take(self.emits_row, rays.row))
        if len(k):
            count = rays.count
            jk = rays.j[k]
            cos_r = np.einsum("ij,ij->i", rays.d[k], n[k // count]).astype(float)
            wgt = self.direct.mis_weight_for_gather(
                jk, rays.dist[k].astype(float), cos_r, -rays.cosh[k].astype(float),
                light_samples, gather,
            )
            emitted = sum_rows(k // count, self.emission[jk] * wgt[:, None], m) / count
        return emitted

    def _add_sky(self, rays: _Rays, mean: np.ndarray, m: int) -> np.ndarray:
        """Add to ``mean`` what escaping rays see, the uniform sky and the environment
        map; returns that part on its own."""
        sky = np.zeros((m, 3))
        if self.sky.any() or self.environment is not None:
            escaped = rays.row == self.hits.sky  # not those below the surface: never cast
            if self.sky.any():
                uniform = escaped.reshape(m, rays.count).mean(axis=1)[:, None] * self.sky
                mean += uniform
                sky += uniform
            if self.environment is not None:
                k = np.flatnonzero(escaped)
                seen = sum_rows(k // rays.count, self.environment.lookup(rays.d[k]), m) / (
                    rays.count)
                mean += seen
                sky += seen
        return sky


class SkyGather(_Gather):
    """The element solution's direct light: emitters and sky only (nothing to
    interpolate yet), and the rows of what each gather ray hit."""


class FinalGather(_Gather):
    """The output: gather rays interpolate the element solution where they land.

    A far hit sees the element's power; a near one its interpolation error magnified, so
    where an element's vertices disagree (a shadow edge crosses it) a close hit takes its
    direct light exactly; hits on elements that run under other geometry are evaluated
    where they land."""

    def __init__(
        self,
        mesh: ElementMesh,
        engine: RayEngine,
        direct: DirectLight,
        emission: np.ndarray,
        two_sided: np.ndarray,
        sky: np.ndarray,
        eps: float,
        environment: EnvironmentMap | None,
        *,
        vertex_reflected: np.ndarray,  # (N, 2, 3) smooth reflected radiance per side
        vertex_indirect: np.ndarray,  # (N, 2, 3) the part of it that is not direct light
        reflectance: np.ndarray,  # (E, 3)
        element_offset: np.ndarray,  # (E, 2, 3) shift of each element's mean
        contact: np.ndarray | None,  # (E, 2) elements partly under other geometry
    ) -> None:
        super().__init__(mesh, engine, direct, emission, two_sided, sky, eps, environment)
        self.vi = vertex_indirect
        self.rho = reflectance
        h = self.hits
        e = len(mesh)
        # Tabulate each element side's three corner radiances (float32: half the bytes)
        table = np.zeros((h.size, 3, 3), np.float32)
        vr32 = np.asarray(vertex_reflected, np.float32)
        table[: h.sky] = vr32[mesh.tris].transpose(0, 2, 1, 3).reshape(2 * e, 3, 3)
        # Shift each element's interpolant to average to its area mean (see
        # element_light.correct): raised by adding to the corners, lowered by scaling them,
        # which keeps them >= 0 without a clamp that would raise the mean again
        shift = element_offset.reshape(2 * e, 1, 3).astype(np.float32)
        corners = table[: h.sky]
        mean = corners.mean(axis=1, keepdims=True)
        low = shift < 0
        scale = np.where(
            low & (mean > 0), np.maximum(mean + shift, 0) / np.maximum(mean, 1e-30), 1
        )
        corners *= np.where(low, scale, np.float32(1))  # in place: one of the two
        corners += np.where(low, np.float32(0), shift)
        self.table = table  # the sky row stays 0: escaping rays are counted in float64
        self.interpolates = bool(table.any())
        # Mark hits nearer than a few element sizes on elements a shadow edge crosses
        self.short_row = np.zeros(h.size, np.float32)
        lum = luminance(vertex_reflected - vertex_indirect)[mesh.tris]  # (E, 3, 2) direct
        hi_, lo_ = lum.max(axis=1), lum.min(axis=1)
        sharp = (hi_ - lo_) > SHARP_JUMP * np.maximum(hi_, 1e-30)  # (E, 2)
        self.short_row[: h.sky] = np.where(sharp, SHORT_HIT * mesh.size[:, None], 0.0).reshape(-1)
        self.contact_row = np.zeros(h.size, bool)
        if contact is not None:
            self.contact_row[: h.sky] = contact.reshape(-1)

    def _exact(self, rays: _Rays, rng: np.random.Generator) -> list:
        exact = []
        # Evaluate hits on contact elements where they land: no vertex sits where the
        # visible part of an element under other geometry ends, so it cannot be
        # interpolated; exact direct light and a small one-bounce gather there instead
        on_contact = np.flatnonzero(np.take(self.contact_row, rays.row))
        if len(on_contact):
            jc, _, x, nh = self._hit_points(rays, on_contact)
            at = self._bounce(x, nh, rng)
            exact.append((on_contact, self.rho[jc] * (at.direct + at.indirect)))
        # Take the direct light exactly at close hits on elements a shadow edge crosses
        near = rays.dist < np.take(self.short_row, rays.row)
        near[on_contact] = False
        short = np.flatnonzero(near)
        if len(short):
            js, ss, x, nh = self._hit_points(rays, short)
            e = self.direct.irradiance(x, nh, nh, SHORT_HIT_SAMPLES, rng, one_light=True)
            tri = self.mesh.tris[js]
            us, vs = rays.u[short, None], rays.v[short, None]
            ind = (
                (1.0 - us - vs) * self.vi[tri[:, 0], ss]
                + us * self.vi[tri[:, 1], ss]
                + vs * self.vi[tri[:, 2], ss]
            )
            exact.append((short, self.rho[js] * e / np.pi + ind))
        return exact

    def _bounce(self, x, nh, rng) -> Gathered:
        """One bounce gathered at hit points, without re-evaluating what it hits."""
        return self._parts(x, nh, nh, CONTACT_GATHER, SHORT_HIT_SAMPLES, rng, nested=True)

    def _interpolated(self, rays: _Rays, exact: list, m: int) -> np.ndarray:
        if not self.interpolates:
            return np.zeros((m, 3))
        count = rays.count
        # Weigh each ray's row corners by where it hit; misses have u = v = 0 (the
        # engine's promise) on the sky row, whose corners are zero
        corners = np.take(self.table, rays.row, axis=0)  # (total, 3, 3)
        bary = np.empty((m * count, 3), np.float32)
        bary[:, 1], bary[:, 2] = rays.u, rays.v
        bary[:, 0] = 1.0 - rays.u - rays.v
        for k, _ in exact:  # those rays' interpolated value is replaced: weigh it 0
            bary[k] = 0.0
        # the sum over each point's rays as one (1 × 3·count) @ (3·count × 3) product
        mean = np.matmul(bary.reshape(m, 1, 3 * count), corners.reshape(m, 3 * count, 3))
        return mean[:, 0].astype(float)
