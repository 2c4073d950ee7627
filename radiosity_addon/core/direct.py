"""Direct light at receiver points by shadow rays: emitting elements and light sources.

Emitters are sampled by area in proportion to their power, stratified per receiver, and
weighted by the balance heuristic against a cosine-weighted gather of ``mis_gather``
rays (Veach 1995) so that neither small bright lights nor large dim ones are noisy.
Light sources get a point's shadow rays in proportion to what each would give it
unshadowed, the brightest all of them (at least one ray each, every estimate unbiased):
a lamp behind the point or far away costs a ray, not ``samples`` of them, and with a
``LightGrid`` the far lamps of a level share a few rays as one group (light_grid.py), so
many lamps cost about what the few close by do.
Irradiance E is in W/m²; a Lambertian receiver reflects L = ρ E / π.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import (
    luminance,
    normalize,
    orthonormal_frames,
    uniform_barycentric,
    uniform_disk,
)
from .lamps import AreaTable, LampTable, row_patterns
from .light_grid import FAR_SHARE, LightGrid
from .raycast import RayEngine
from .sampling import pattern_count, stratified_2d
from .scene import AreaLight, PointLight, SpotLight, SunLight
from .strata import Strata

CHUNK_RAYS = 1 << 21  # points × samples (or lights) evaluated at once: bounds temporaries
LIGHT_PATTERNS = 64  # stratified emitter point sets drawn per call
# a light due less than 1/ROULETTE of a shadow ray gets one with ROULETTE × that chance
ROULETTE = 8.0
ONE_CANDIDATES = 2  # lamps drawn per point to resample one light from (``_resampled``)


@dataclass
class Emitters:
    """Front-emitting elements (indices into the element mesh) and their sampling pdf."""

    index: np.ndarray  # (K,) element ids
    corners: np.ndarray  # (K, 3, 3)
    normal: np.ndarray  # (K, 3)
    area: np.ndarray  # (K,)
    radiance: np.ndarray  # (K, 3)
    cdf: np.ndarray  # (K,) cumulative probability of choosing each element
    prob_area: np.ndarray  # (E,) for every element: P(choose it) / area (0 if not an emitter)
    # what every emitter shares, or None: the one normal of a flat light, and the radiance
    # per unit pdf of lights of one colour (sampled by power, L / pdf is then the same)
    common_normal: np.ndarray | None = None
    common_weight: np.ndarray | None = None
    corners32: np.ndarray | None = None  # (K, 3, 3) float32, what the patterns are built on

    def __post_init__(self) -> None:
        if self.corners32 is None:
            self.corners32 = np.ascontiguousarray(self.corners, np.float32)

    @classmethod
    def from_elements(cls, corners, normal, area, radiance) -> Emitters:
        power = luminance(np.maximum(radiance, 0.0)) * area
        idx = np.nonzero(power > 0)[0]
        prob_area = np.zeros(len(area))
        if len(idx):
            p = power[idx] / power[idx].sum()
            prob_area[idx] = p / area[idx]
            cdf = np.cumsum(p)
            cdf[-1] = 1.0
        else:
            cdf = np.zeros(0)
        nrm, rad = normal[idx], radiance[idx]
        weight = rad / np.maximum(prob_area[idx], 1e-300)[:, None]
        common_n = nrm[0] if len(idx) and np.ptp(nrm, axis=0).max() <= 1e-12 else None
        same = len(idx) and np.ptp(weight, axis=0).max() <= 1e-12 * np.abs(weight).max()
        common_w = weight[0] if same else None
        return cls(idx, corners[idx], nrm, area[idx], rad, cdf, prob_area, common_n, common_w)

    def __len__(self) -> int:
        return len(self.index)


def _patterns(count: int, m: int, rng: np.random.Generator, strata: Strata | None = None,
              salt: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A few stratified sets of ``count`` points in [0,1)², (P, k, 2), and the set each
    of ``m`` receivers uses (a random permutation, so every set alike): where a light is
    sampled does not depend on the receiver, so it is built per call, not per ray. With
    ``strata`` (adaptive sampling) the sets are the points' own across passes, and k is
    this pass's slice of the ``count``."""
    if strata is not None:
        return strata.patterns(count, LIGHT_PATTERNS, salt)
    npat = pattern_count(m, LIGHT_PATTERNS)
    return stratified_2d(count, rng, npat), rng.permutation(m) % npat


def _cosines(w: np.ndarray, n: np.ndarray, ng: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m, k) cosines of each point's k unit directions ``w`` (m, k, 3, float32) with its
    shading and its geometric normal."""
    f32 = np.float32
    return (
        np.matmul(w, n.astype(f32)[:, :, None])[..., 0],
        np.matmul(w, ng.astype(f32)[:, :, None])[..., 0],
    )


def _offset_origin(points: np.ndarray, geo_normal: np.ndarray, eps: float) -> np.ndarray:
    return points + geo_normal * eps


def unshadowed(light, p: np.ndarray, n: np.ndarray, coarse: bool = False) -> np.ndarray:
    """(m,) luminance of the irradiance ``light`` would give points ``p`` (normals ``n``)
    with nothing in the way: cheap, for sharing shadow rays, not for the result.
    ``coarse``: an area light from its centre only (enough to pick one light by)."""
    if isinstance(light, SunLight):
        d = normalize(np.asarray(light.direction, float))
        spread = np.sin(light.angle / 2)  # a wide sun still reaches past the horizon
        cos = np.einsum("ij,j->i", n, d)  # (einsum: no BLAS threads for a product this thin)
        return luminance(np.asarray(light.irradiance, float)) * np.maximum(cos + spread, 0)
    if isinstance(light, AreaLight):
        return AreaTable.of([light]).unshadowed(np.zeros(len(p), np.int64), p, n, coarse)
    return LampTable.of([light]).unshadowed(np.zeros(len(p), np.int64), p, n)


def _rays_for(want: np.ndarray, samples: int, rng: np.random.Generator,
              share: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Shadow rays for lights ``want`` rays each (any shape): the count rounded up to a power
    of two (at most ``samples``), and the scale of its light; below 1/ROULETTE of a ray,
    one with ROULETTE × ``want`` chance and the light divided by it; none for 0.
    ``share``: a pass of adaptive sampling casts this share of each count, and where
    that is under one ray, one ray with that chance (as a pass's slice of a light's
    pattern holds at least one point): a lamp due one ray costs one over all passes,
    not one in each."""
    count = np.minimum(2 ** np.ceil(np.log2(np.clip(np.ceil(want), 1, samples))).astype(
        np.int64), samples)
    chance = np.minimum(ROULETTE * want, 1.0)
    if share < 1.0:
        chance = chance * np.minimum(count * share, 1.0)
    dim = chance < 1.0
    count[dim & (rng.random(want.shape) >= chance)] = 0
    return count, np.where(dim, 1.0 / np.maximum(chance, 1e-300), 1.0)


def _every_pair(lights: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(light, point) of every pair of ``lights`` lights and ``m`` points, light-major."""
    return np.repeat(np.arange(lights), m), np.tile(np.arange(m), lights)


def _most_per_point(rows: np.ndarray, values: np.ndarray, m: int) -> np.ndarray:
    """(m,) the largest of ``values`` (r,) >= 0 by their point ``rows`` (r,), 0 where none."""
    out = np.zeros(m)
    np.maximum.at(out, rows, values)
    return out


def _per_point(rows: np.ndarray, values: np.ndarray, m: int) -> np.ndarray:
    """(m, 3) the sums of ``values`` (r, 3) by their point ``rows`` (r,)."""
    return np.column_stack([np.bincount(rows, weights=values[:, c], minlength=m)
                            for c in range(3)])


class DirectLight:
    """Irradiance at points from emitting elements and light sources."""

    def __init__(self, engine: RayEngine, emitters: Emitters, lights: list, eps: float,
                 share_samples: bool = True, grid: LightGrid | None = None):
        self.engine = engine
        self.emitters = emitters
        self.lights = lights
        self.eps = eps
        self.share_samples = share_samples  # False: every light gets ``samples`` rays
        self.grid = grid  # where lamps are near and far (None: all are near everywhere)
        self.table = LampTable.of(lights)
        self.areas = AreaTable.of(lights)
        self.sun = np.array([isinstance(x, SunLight) for x in lights], bool)

    def irradiance(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        geo_normals: np.ndarray,
        samples: int,
        rng: np.random.Generator,
        mis_gather: int = 0,
        include_emitters: bool = True,
        strata: Strata | None = None,
        one_light: bool = False,
    ) -> np.ndarray:
        """(N,3) irradiance; ``normals`` weight the cosine, ``geo_normals`` offset rays;
        ``strata``: this pass's slice of each point's own patterns (adaptive sampling);
        ``one_light``: each point samples one light source, picked at random (for the
        many points inside a gather, whose noise the gather averages)."""
        out = np.zeros((len(points), 3))
        # many points with few samples (gather hits) go in big chunks: per-call overhead;
        # but no bigger than the (points, lights) tables of the light choice allow
        chunk = max(2048, CHUNK_RAYS // max(samples, len(self.lights) + 1))
        for s in range(0, len(points), chunk):
            sl = slice(s, s + chunk)
            # geometry from the point itself; only the shadow rays start off the surface
            p = points[sl]
            st = strata.subset(sl) if strata is not None else None
            if include_emitters and len(self.emitters):
                out[sl] += self._emitters(p, normals[sl], geo_normals[sl], samples, rng,
                                          mis_gather, st)
            if one_light and len(self.lights) > 1:
                out[sl] += self._one_of(p, normals[sl], geo_normals[sl], samples, rng)
                continue
            if self.share_samples and len(self.lights) > 1:
                out[sl] += self._shared(p, normals[sl], geo_normals[sl], samples, rng, st)
                continue
            for li in range(len(self.lights)):
                out[sl] += self._light(li, p, normals[sl], geo_normals[sl], samples, rng, st)
        return out

    def _shared(self, p, n, ng, samples, rng, strata=None):
        """All light sources at points ``p``: the one that gives a point the most light
        gets ``samples`` shadow rays there, each other one in proportion to what it gives
        next to that (rounded up to powers of two). One that would get less than
        1/ROULETTE of a ray gets one with ROULETTE times that chance, its light divided by
        the chance (Russian roulette: unbiased), so the lamps at the far end of a level
        cost next to nothing; one that cannot reach the point at all (behind it, outside
        a spot's cone) gets none. The grid's far lamps go as one group (``_far``)."""
        m = len(p)
        cell, which, rows, weight, skip = self._pairs(p, n)
        # (lists of (light, point) pairs, not (points, lights) tables: a point of a level
        # looks at a few of its many lamps, and tables cost every lamp at every point)
        brightest = _most_per_point(rows, weight, m)
        want = samples * weight / np.maximum(brightest[rows], 1e-300)
        share = 1.0 if strata is None else strata.stop - strata.start
        count, scale = _rays_for(want, samples, rng, share)
        cast = np.flatnonzero(count > 0)
        which, rows, count, scale = which[cast], rows[cast], count[cast], scale[cast]
        out = np.zeros((m, 3))
        sun = self.sun[which]
        for li in np.flatnonzero(self.sun):
            mine = which == li
            for k in np.unique(count[mine]):
                sel = np.flatnonzero(mine & (count == k))
                idx = rows[sel]
                e = self._light(li, p[idx], n[idx], ng[idx], int(k), rng,
                                strata.subset(idx) if strata is not None else None)
                out[idx] += e * scale[sel][:, None]
        # the other lights that take k rays at a point: all in one call
        for k in np.unique(count[~sun]):
            sel = np.flatnonzero(~sun & (count == k))
            r = rows[sel]
            e = self._each(which[sel], p[r], n[r], ng[r], int(k), rng,
                           strata.subset(r) if strata is not None else None)
            out += _per_point(r, e * scale[sel][:, None], m)
        if cell is not None:
            out += self._far(p, n, ng, samples, rng, cell, skip, brightest, share)
        return out

    def _pairs(self, p, n, coarse: bool = False, alone: bool = True):
        """The grid cell of each point (m,); the (light, point) pairs it looks at one by
        one, ``which`` and ``rows`` (r,), and what each would give unshadowed (r,); and
        how many of its cell's far lamps, brightest first, are among them (m,). Those are
        its cell's near lamps; ``alone`` (the far group's estimate is not averaged by a
        gather), where the far lamps could give more than FAR_SHARE of what the brightest
        near one does, as many of the brightest far ones as it takes for the rest to stay
        under that, as there the group's noise would show. Without a grid: (None, every
        pair, their light, None)."""
        m, lights = len(p), len(self.lights)
        if self.grid is None:
            which, rows = _every_pair(lights, m)
            return None, which, rows, self._pairs_unshadowed(which, rows, p, n, coarse), None
        grid = self.grid
        cell = grid.cell_of(p)
        near = grid.near[:, cell]
        which, rows = np.nonzero(near)
        weight = self._pairs_unshadowed(which, rows, p, n, coarse)
        skip = np.zeros(m, np.int64)
        if alone:
            facing = grid.far_facing(cell, n)
            limit = FAR_SHARE * _most_per_point(rows, weight, m)
            full = np.flatnonzero(facing > limit)
            if len(full):
                # (the far bound's facing share taken as the same for all its lamps)
                k = grid.looked_at(cell[full], limit[full] / facing[full])
                skip[full] = k
                r, j = np.nonzero(np.arange(lights)[None, :] < k[:, None])
                lamp, at = grid.far_order[cell[full[r]], j], full[r]
                new = ~near[lamp, at]
                lamp, at = lamp[new].astype(np.int64), at[new]
                which = np.concatenate([which, lamp])
                rows = np.concatenate([rows, at])
                weight = np.concatenate([weight, self._pairs_unshadowed(lamp, at, p, n,
                                                                        coarse)])
        return cell, which, rows, weight, skip

    def _far(self, p, n, ng, samples, rng, cell, skip, brightest, share=1.0):
        """The grid's far lamps at points ``p``, but the ``skip`` (m,) brightest of each
        point's cell (looked at one by one), as one light: its rays counted as for a
        lamp whose light is the group's bound, each ray to one far lamp picked by its
        bound, its light divided by the odds (unbiased); a pass casts its ``share`` of
        them (see ``_rays_for``)."""
        m = len(p)
        bound = self.grid.far_facing(cell, n) * self.grid.far_tail[cell, skip]
        out = np.zeros((m, 3))
        if not (bound > 0).any():
            return out
        want = samples * bound / np.maximum(np.maximum(brightest, bound), 1e-300)
        count, scale = _rays_for(want, samples, rng, share)
        count = np.where(count > 0, np.maximum(np.rint(count * share), 1), 0).astype(np.int64)
        ray_of = np.repeat(np.arange(m), count)  # each ray's point
        if not len(ray_of):
            return out
        lamp, odds = self.grid.pick_far(cell[ray_of], rng.random(len(ray_of)), skip[ray_of])
        weight = scale[ray_of] / (odds * count[ray_of])
        return _per_point(ray_of, self._each(lamp, p[ray_of], n[ray_of], ng[ray_of], 1, rng)
                          * weight[:, None], m)

    def _each(self, which, p, n, ng, samples, rng, strata=None):
        """(r, 3) irradiance at each point ``p`` from its own light ``which`` (r,)."""
        out = np.zeros((len(p), 3))
        kinds = ((self.table.point_like, self._lamps), (self.areas.area_light, self._panels))
        for kind, cast in kinds:
            at = np.flatnonzero(kind[which])
            if len(at):
                out[at] = cast(which[at], p[at], n[at], ng[at], samples, rng,
                               strata.subset(at) if strata is not None else None)
        for li in np.unique(which[self.sun[which]]):
            at = np.flatnonzero(which == li)
            out[at] = self._light(li, p[at], n[at], ng[at], samples, rng,
                                  strata.subset(at) if strata is not None else None)
        return out

    def _unshadowed(self, p, n, coarse: bool = False) -> np.ndarray:
        """(m, lights) what each light source would give points ``p`` unshadowed."""
        m, lights = len(p), len(self.lights)
        which, rows = _every_pair(lights, m)
        return self._pairs_unshadowed(which, rows, p, n, coarse).reshape(lights, m).T

    def _pairs_unshadowed(self, which, rows, p, n, coarse: bool = False) -> np.ndarray:
        """(r,) what light ``which`` (r,) would give point ``rows`` (r,) unshadowed."""
        out = np.zeros(len(which))
        at = np.flatnonzero(self.table.point_like[which])
        if len(at):
            out[at] = self.table.unshadowed(which[at], p[rows[at]], n[rows[at]])
        at = np.flatnonzero(self.areas.area_light[which])
        if len(at):
            out[at] = self.areas.unshadowed(which[at], p[rows[at]], n[rows[at]], coarse)
        for li in np.unique(which[self.sun[which]]):
            at = np.flatnonzero(which == li)
            out[at] = unshadowed(self.lights[li], p[rows[at]], n[rows[at]], coarse)
        return out

    def _one_of(self, p, n, ng, samples, rng):
        """One light source per point, its light divided by the odds of picking it
        (unbiased while every light that reaches the point can be picked). With a grid,
        by resampling (``_resampled``); without one (one lamp besides the suns), in
        proportion to what each would give the point unshadowed, a tenth of the odds
        spread evenly."""
        if self.grid is not None:
            return self._resampled(p, n, ng, samples, rng)
        m, lights = len(p), len(self.lights)
        weight = self._unshadowed(p, n, coarse=True)  # (m, lights)
        total = weight.sum(axis=1, keepdims=True)
        odds = np.where(total > 0, 0.9 * weight / np.maximum(total, 1e-300) + 0.1 / lights,
                        1.0 / lights)
        cum = np.cumsum(odds, axis=1)
        pick = np.minimum((cum < rng.random(m)[:, None] * cum[:, -1:]).sum(axis=1),
                          lights - 1)
        chosen = odds[np.arange(m), pick]
        return self._each(pick, p, n, ng, samples, rng) / chosen[:, None]

    def _resampled(self, p, n, ng, samples, rng):
        """One light per point by resampled importance sampling (Talbot et al. 2005):
        ONE_CANDIDATES lamps drawn by the odds of the point's cell (``pick_one``: one
        lookup, however many lamps), one of them kept in proportion to what it would
        give the point unshadowed over its odds, and its light weighed by
        f / p̂ · mean(p̂ / q). Unbiased: the target p̂ (unshadowed light plus a tenth of
        the cell's share, so never 0 for a lamp that reaches the cell) is a function of
        the lamp and the point alone. Close to picking by what every lamp gives, for
        two unshadowed estimates per point and no (lights × points) tables."""
        m, k = len(p), ONE_CANDIDATES
        cells = np.tile(self.grid.cell_of(p), k)  # candidate after candidate
        cand, q = self.grid.pick_one(cells, rng.random(k * m))
        rows = np.tile(np.arange(m), k)
        target = 0.1 * q * self.grid.one_total[cells]
        ok = np.flatnonzero(q > 0)  # no candidate where no lamp reaches the cell
        target[ok] += self._pairs_unshadowed(cand[ok], rows[ok], p, n, coarse=True)
        w = (target / np.maximum(q, 1e-300)).reshape(k, m)
        wsum = w.sum(axis=0)
        # Keep candidate j with the odds w_j / Σ w (u in (0, 1]: never one of weight 0)
        keep = (np.cumsum(w, axis=0) < ((1.0 - rng.random(m)) * wsum)[None]).sum(axis=0)
        keep = np.minimum(keep, k - 1)
        at = np.flatnonzero(wsum > 0)
        slot = keep[at] * m + at
        out = np.zeros((m, 3))
        out[at] = self._each(cand[slot], p[at], n[at], ng[at], samples, rng) * (
            wsum[at] / (k * target[slot]))[:, None]
        return out

    # -- emitting geometry -------------------------------------------------------------
    def _emitters(self, p, n, ng, samples, rng, mis_gather, strata=None):
        em = self.emitters
        m = len(p)
        # A few stratified sets of points on the emitters per call, each receiver one of
        # them: 2-D stratified, u picks the element through the power CDF and, rescaled
        # inside that element's interval, is also its first surface coordinate.
        uv, pick = _patterns(samples, m, rng, strata, 0)
        npat, taken = uv.shape[:2]  # (a pass takes a slice of the samples)
        uv = uv.reshape(-1, 2)
        u = uv[:, 0]
        k = np.minimum(np.searchsorted(em.cdf, u, side="right"), len(em) - 1)
        lo = np.where(k > 0, em.cdf[np.maximum(k - 1, 0)], 0.0)
        uu = np.clip((u - lo) / np.maximum(em.cdf[k] - lo, 1e-30), 0.0, 1.0 - 1e-12)
        pdf_area = em.prob_area[em.index[k]]
        shape = (npat, taken)
        f32 = np.float32
        bary = uniform_barycentric(uu, uv[:, 1]).astype(f32)  # stratified in area
        pat_y = np.einsum("nk,nkj->nj", bary, np.take(em.corners32, k, axis=0))
        pat_y = pat_y.reshape(shape + (3,))
        pat_pdf = pdf_area.reshape(shape)
        p32 = p.astype(f32)
        d = np.take(pat_y, pick, axis=0) - p32[:, None]  # (m, S, 3)
        r2 = np.einsum("msj,msj->ms", d, d)
        dn = np.matmul(d, n.astype(f32)[:, :, None])[..., 0]  # r·cos at the receiver
        if em.common_normal is not None:  # one flat light: no per-ray normal to gather
            de = -np.matmul(d, em.common_normal.astype(f32))
        else:
            pat_n = em.normal[k].astype(f32).reshape(shape + (3,))
            de = -np.einsum("msj,msj->ms", d, np.take(pat_n, pick, axis=0))
        ok = (dn > 0) & (de > 0) & (r2 > f32(self.eps) ** 2)
        if np.abs(n - ng).max() > 1e-6:
            ok &= np.matmul(d, ng.astype(f32)[:, :, None])[..., 0] > 0
        geom = np.where(ok, dn * de / np.maximum(r2 * r2, 1e-30), f32(0))  # cos_r cos_e / r²
        if mis_gather > 0:
            # balance heuristic against the cosine gather: with the light's solid-angle pdf
            # p_l = pdf_A r² / cos_e and the gather's p_g = cos_r / π, the weight
            # S p_l / (S p_l + G p_g) is 1 / (1 + geom · G / (S π pdf_A))
            g_over = f32(mis_gather / (samples * np.pi))
            pdf = np.take(pat_pdf.astype(f32), pick, axis=0)
            geom /= 1.0 + geom * (g_over / np.maximum(pdf, 1e-30))
        idx = np.flatnonzero(ok)
        if len(idx):
            rr = np.sqrt(np.take(r2.reshape(-1), idx))
            w = np.take(d.reshape(-1, 3), idx, axis=0) / rr[:, None]
            blocked = self._blocked(p, ng, idx, taken, w, rr * (1.0 - 1e-4) - 2 * self.eps)
            geom.reshape(-1)[idx[blocked]] = 0.0
        if em.common_weight is not None:  # lights of one colour: L / pdf is one value
            return geom.sum(axis=1, dtype=float)[:, None] * em.common_weight / taken
        pat_l = (em.radiance[k] / pdf_area[:, None]).astype(f32).reshape(shape + (3,))
        lum = np.take(pat_l, pick, axis=0)  # (m, S, 3) radiance / pdf
        return np.matmul(geom[:, None, :], lum)[:, 0].astype(float) / taken

    def mis_weight_for_gather(
        self,
        elem: np.ndarray,
        t: np.ndarray,
        cos_r: np.ndarray,
        cos_e: np.ndarray,
        light_samples: int,
        gather: int,
    ) -> np.ndarray:
        """Balance-heuristic weight of a gather ray that hit emitting element ``elem``."""
        p_light = self.emitters.prob_area[elem] * t * t / np.maximum(cos_e, 1e-30)
        p_bsdf = np.maximum(cos_r, 0.0) / np.pi
        return gather * p_bsdf / (gather * p_bsdf + light_samples * p_light)

    # -- light sources -----------------------------------------------------------------
    def _shadow(self, p, ng, w, dist, ok):
        """(m, k) ``ok`` and not blocked: shadow rays from each point's offset origin along
        its k unit directions ``w`` (m, k, 3), blocked before ``dist`` (m, k)."""
        idx = np.flatnonzero(ok)
        vis = ok.copy()
        if len(idx):
            blocked = self._blocked(
                p,
                ng,
                idx,
                ok.shape[1],
                np.take(w.reshape(-1, 3), idx, axis=0),
                np.take(dist.reshape(-1), idx) - 2 * self.eps,
            )
            vis.reshape(-1)[idx[blocked]] = False
        return vis

    def _blocked(self, p, ng, idx, k, w, tfar):
        """Whether the shadow rays ``idx`` (flat indices into (points, k)) are blocked:
        each from its point's origin off the surface, along ``w`` (unit, one row per ray),
        up to ``tfar``."""
        start = _offset_origin(p, ng, self.eps).astype(np.float32)
        return self.engine.occluded(np.take(start, idx // k, axis=0), w, tfar)

    def _light(self, li, p, n, ng, samples, rng, strata=None):
        """(m, 3) irradiance at points ``p`` from light ``li``, ``samples`` rays each."""
        light, salt = self.lights[li], li + 1
        if isinstance(light, SunLight):
            return self._sun(light, p, n, ng, samples, rng, strata, salt)
        if isinstance(light, AreaLight):
            return self._panels(np.full(len(p), li), p, n, ng, samples, rng, strata)
        if not isinstance(light, (PointLight, SpotLight)):
            raise TypeError(f"unknown light {type(light).__name__}")
        return self._lamps(np.full(len(p), li), p, n, ng, samples, rng, strata)

    def _lamps(self, which, p, n, ng, samples, rng, strata=None):
        """(r, 3) irradiance at each point ``p`` from its point or spot light ``which``
        (r,): one ray to a point light, ``samples`` / 4 to a sphere light's disk."""
        out = np.zeros((len(p), 3))
        sphere = self.table.radius[which] > 0
        rays = max(1, samples // 4)
        for part in (np.flatnonzero(~sphere), np.flatnonzero(sphere)):
            step = max(1, CHUNK_RAYS // rays)  # bounds the temporaries, as elsewhere
            for s in range(0, len(part), step):
                at = part[s:s + step]
                out[at] = self._lamp_rays(which[at], p[at], n[at], ng[at], samples, rng,
                                          strata.subset(at) if strata is not None else None)
        return out

    def _lamp_rays(self, which, p, n, ng, samples, rng, strata):
        f32 = np.float32  # as for emitters: half the bytes, and rays are float32 anyway
        table = self.table

        def patterns(count):
            return row_patterns(count, rng, strata, which + 1, LIGHT_PATTERNS, stratified_2d)

        vec = table.offsets(which, p, samples, patterns)
        dist = np.sqrt(np.einsum("mkj,mkj->mk", vec, vec))
        w = vec / np.maximum(dist, f32(1e-30))[..., None]
        cos_r, cos_g = _cosines(w, n, ng)
        ok = (cos_r > 0) & (cos_g > 0) & (dist > self.eps)
        e = np.where(ok, cos_r / np.maximum(dist * dist, f32(1e-30)), f32(0))
        if table.spot[which].any():
            e = e * table.cone(which, -w)
            ok &= e > 0
        e = e * self._shadow(p, ng, w, dist, ok)
        return e.mean(axis=1, dtype=float)[:, None] * table.intensity[which]

    def _sun(self, light, p, n, ng, samples, rng, strata=None, salt=1):
        m = len(p)
        f32 = np.float32
        d0 = normalize(np.asarray(light.direction, float))
        count = 1 if light.angle <= 0 else max(1, samples // 4)
        if count == 1:
            w = np.broadcast_to(d0.astype(f32), (m, 1, 3))
        else:
            # a few stratified sets of directions in the sun's cone per call, each point
            # one of them (as for emitters): the directions do not depend on the point,
            # and building them per ray cost more than the shadow rays themselves
            uv, pick = _patterns(count, m, rng, strata, salt)
            t, s = orthonormal_frames(d0[None])
            disk = np.tan(light.angle / 2) * uniform_disk(uv)  # the cone's disk at 1
            pat = normalize(d0 + t * disk[..., 0:1] + s * disk[..., 1:2])
            w = np.take(pat.astype(f32), pick, axis=0)  # (m, count, 3)
        cos_r, cos_g = _cosines(w, n, ng)
        ok = (cos_r > 0) & (cos_g > 0)
        far = np.broadcast_to(np.float32(np.inf), ok.shape)
        e = np.where(self._shadow(p, ng, w, far, ok), cos_r, f32(0))
        return e.mean(axis=1, dtype=float)[:, None] * np.asarray(light.irradiance, float)

    def _panels(self, which, p, n, ng, samples, rng, strata=None):
        """(r, 3) irradiance at each point ``p`` from its area light ``which`` (r,),
        ``samples`` rays each, stratified over the light."""
        out = np.zeros((len(p), 3))
        step = max(1, CHUNK_RAYS // max(samples, 1))
        for s in range(0, len(p), step):
            at = slice(s, s + step)
            out[at] = self._panel_rays(which[at], p[at], n[at], ng[at], samples, rng,
                                       strata.subset(at) if strata is not None else None)
        return out

    def _panel_rays(self, which, p, n, ng, samples, rng, strata):
        table = self.areas
        uv, pick = row_patterns(samples, rng, strata, which + 1, LIGHT_PATTERNS,
                                stratified_2d)
        f32 = np.float32  # as for emitters: half the bytes, and rays are float32 anyway
        y = table.points(which, np.take(uv, pick, axis=0))
        d = (y - p[:, None]).astype(f32)  # (r, S, 3)
        r2 = np.einsum("msj,msj->ms", d, d)
        dist = np.sqrt(r2)
        w = d / np.maximum(dist, f32(1e-30))[..., None]
        cos_r, cos_g = _cosines(w, n, ng)
        cos_l = -np.matmul(w, table.normal[which].astype(f32)[:, :, None])[..., 0]
        ok = (cos_r > 0) & (cos_g > 0) & (cos_l > 0) & (dist > self.eps)
        g = np.where(ok, cos_r * cos_l / np.maximum(r2, f32(1e-30)), f32(0))
        g = g * self._shadow(p, ng, w, dist, ok)
        return g.mean(axis=1, dtype=float)[:, None] * (
            table.area(which)[:, None] * table.radiance[which])
