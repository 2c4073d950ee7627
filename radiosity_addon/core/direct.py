"""Direct light at receiver points by shadow rays: emitting elements and light sources.

Emitters are sampled by area in proportion to their power, stratified per receiver, and
weighted by the balance heuristic against a cosine-weighted gather of ``mis_gather``
rays (Veach 1995) so that neither small bright lights nor large dim ones are noisy.
Light sources get a point's shadow rays in proportion to what each would give it
unshadowed, the brightest all of them (at least one ray each, every estimate unbiased):
a lamp behind the point or far away costs a ray, not ``samples`` of them, so many lamps
cost about what one does.
Irradiance E is in W/m²; a Lambertian receiver reflects L = ρ E / π.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import luminance, normalize, orthonormal_frames, uniform_barycentric
from .raycast import RayEngine
from .sampling import stratified_2d
from .scene import AreaLight, PointLight, SpotLight, SunLight
from .strata import Strata

CHUNK_RAYS = 1 << 21  # points × samples evaluated at once (bounds the temporaries)
LIGHT_PATTERNS = 64  # stratified emitter point sets drawn per call
# a light due less than 1/ROULETTE of a shadow ray gets one with ROULETTE × that chance
ROULETTE = 8.0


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
    npat = min(m, LIGHT_PATTERNS)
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
        au, av = np.asarray(light.axis_u, float), np.asarray(light.axis_v, float)
        c = np.asarray(light.center, float)
        pts = [c] + ([] if coarse else
                     [c + 0.5 * (su * light.size_u * au + sv * light.size_v * av)
                      for su in (-1, 1) for sv in (-1, 1)])
        area = light.size_u * light.size_v
        nl = normalize(np.asarray(light.normal, float))
        total = np.zeros(len(p))
        for y in pts:  # the centre and the corners: a light close by is not a point
            d = y - p
            r2 = np.einsum("ij,ij->i", d, d)
            r = np.sqrt(r2)
            cos_r = np.maximum(np.einsum("ij,ij->i", d, n) / np.maximum(r, 1e-30), 0)
            cos_l = np.maximum(-np.einsum("ij,j->i", d, nl) / np.maximum(r, 1e-30), 0)
            total += cos_r * cos_l / np.maximum(r2, area)
        return luminance(np.asarray(light.radiance, float)) * area * total / len(pts)
    d = np.asarray(light.position, float) - p
    r2 = np.einsum("ij,ij->i", d, d)
    r = np.sqrt(r2)
    w = d / np.maximum(r, 1e-30)[:, None]
    cos = np.einsum("ij,ij->i", w, n)
    if light.radius > 0:  # a sphere light is seen past the horizon by its radius
        cos = cos + light.radius / np.maximum(r, light.radius)
    e = luminance(np.asarray(light.intensity, float)) * np.maximum(cos, 0) / np.maximum(
        r2, light.radius**2 + 1e-30)
    if isinstance(light, SpotLight):
        e = e * spot_factor(light, -w)
    return e


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def spot_factor(light: SpotLight, to_point: np.ndarray) -> np.ndarray:
    """Cycles' spot cone: smoothstep over (cosθ - cos½angle) / ((1 - cos½angle)·blend)."""
    cos_t = to_point @ normalize(np.asarray(light.direction, float))
    smooth = (1.0 - light.cos_half_angle) * light.blend
    if smooth <= 0:
        return (cos_t > light.cos_half_angle).astype(float)
    return smoothstep((cos_t - light.cos_half_angle) / smooth)


class DirectLight:
    """Irradiance at points from emitting elements and light sources."""

    def __init__(self, engine: RayEngine, emitters: Emitters, lights: list, eps: float,
                 share_samples: bool = True):
        self.engine = engine
        self.emitters = emitters
        self.lights = lights
        self.eps = eps
        self.share_samples = share_samples  # False: every light gets ``samples`` rays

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
        # many points with few samples (gather hits) go in big chunks: per-call overhead
        chunk = max(2048, CHUNK_RAYS // max(samples, 1))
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
            for li, light in enumerate(self.lights):
                out[sl] += self._light(light, p, normals[sl], geo_normals[sl], samples, rng,
                                       st, li + 1)
        return out

    def _shared(self, p, n, ng, samples, rng, strata=None):
        """All light sources at points ``p``: the one that gives a point the most light
        gets ``samples`` shadow rays there, each other one in proportion to what it gives
        next to that (rounded up to powers of two). One that would get less than
        1/ROULETTE of a ray gets one with ROULETTE times that chance, its light divided by
        the chance (Russian roulette: unbiased), so the lamps at the far end of a level
        cost next to nothing; one that cannot reach the point at all (behind it, outside
        a spot's cone) gets none."""
        weight = self._unshadowed(p, n)
        want = samples * weight / np.maximum(weight.max(axis=1, keepdims=True), 1e-300)
        count = np.minimum(2 ** np.ceil(np.log2(np.clip(np.ceil(want), 1, samples))).astype(
            np.int64), samples)
        chance = np.minimum(ROULETTE * want, 1.0)
        dim = chance < 1.0
        count[dim & (rng.random(want.shape) >= chance)] = 0
        scale = np.where(dim, 1.0 / np.maximum(chance, 1e-300), 1.0)
        out = np.zeros((len(p), 3))
        for li, light in enumerate(self.lights):
            for k in np.unique(count[:, li]):
                if k == 0:
                    continue
                idx = np.flatnonzero(count[:, li] == k)
                e = self._light(light, p[idx], n[idx], ng[idx], int(k), rng,
                                strata.subset(idx) if strata is not None else None, li + 1)
                out[idx] += e * scale[idx, li][:, None]
        return out

    def _unshadowed(self, p, n, coarse: bool = False) -> np.ndarray:
        """(m, lights) what each light source would give points ``p`` unshadowed."""
        return np.stack([unshadowed(light, p, n, coarse) for light in self.lights], axis=1)

    def _one_of(self, p, n, ng, samples, rng):
        """One light source per point, picked in proportion to what each would give it
        unshadowed (a tenth of the odds spread evenly, so that every light that reaches
        the point can be picked: unbiased), its light divided by the odds."""
        lights = len(self.lights)
        weight = self._unshadowed(p, n, coarse=True)
        total = weight.sum(axis=1, keepdims=True)
        odds = np.where(total > 0, 0.9 * weight / np.maximum(total, 1e-300) + 0.1 / lights,
                        1.0 / lights)
        pick = np.minimum((np.cumsum(odds, axis=1) < rng.random(len(p))[:, None]).sum(axis=1),
                          lights - 1)
        out = np.zeros((len(p), 3))
        for li, light in enumerate(self.lights):
            idx = np.flatnonzero(pick == li)
            if len(idx):
                e = self._light(light, p[idx], n[idx], ng[idx], samples, rng, None, li + 1)
                out[idx] = e / odds[idx, li][:, None]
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

    def _light(self, light, p, n, ng, samples, rng, strata=None, salt=1):
        m = len(p)
        if isinstance(light, SunLight):
            return self._sun(light, p, n, ng, samples, rng, strata, salt)
        if isinstance(light, AreaLight):
            return self._area(light, p, n, ng, samples, rng, strata, salt)
        if not isinstance(light, (PointLight, SpotLight)):
            raise TypeError(f"unknown light {type(light).__name__}")
        f32 = np.float32  # as for emitters: half the bytes, and rays are float32 anyway
        vec = (np.asarray(light.position, float) - p).astype(f32)[:, None, :]  # to the centre
        if light.radius > 0:
            # points on the light's disk facing each receiver (Cycles' sphere light), from
            # a few stratified sets per call: one frame per point, none per ray
            count = max(1, samples // 4)
            t, s = orthonormal_frames(normalize(vec[:, 0].astype(float)))
            uv, pick = _patterns(count, m, rng, strata, salt)
            rad = light.radius * np.sqrt(uv[..., 0])
            ang = 2 * np.pi * uv[..., 1]
            disk = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1)
            dk = np.take(disk.astype(f32), pick, axis=0)  # (m, count, 2)
            t, s = t.astype(f32)[:, None], s.astype(f32)[:, None]
            vec = vec + (dk[..., 0:1] * t + dk[..., 1:2] * s)
        dist = np.sqrt(np.einsum("mkj,mkj->mk", vec, vec))
        w = vec / np.maximum(dist, f32(1e-30))[..., None]
        cos_r, cos_g = _cosines(w, n, ng)
        ok = (cos_r > 0) & (cos_g > 0) & (dist > self.eps)
        e = np.where(ok, cos_r / np.maximum(dist * dist, f32(1e-30)), f32(0))
        if isinstance(light, SpotLight):
            e = e * spot_factor(light, -w)
            ok &= e > 0
        e = e * self._shadow(p, ng, w, dist, ok)
        return e.mean(axis=1, dtype=float)[:, None] * np.asarray(light.intensity, float)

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
            rad = np.tan(light.angle / 2) * np.sqrt(uv[..., 0:1])  # uniform on the disk
            ang = 2 * np.pi * uv[..., 1:2]
            pat = normalize(d0 + t * (rad * np.cos(ang)) + s * (rad * np.sin(ang)))
            w = np.take(pat.astype(f32), pick, axis=0)  # (m, count, 3)
        cos_r, cos_g = _cosines(w, n, ng)
        ok = (cos_r > 0) & (cos_g > 0)
        far = np.broadcast_to(np.float32(np.inf), ok.shape)
        e = np.where(self._shadow(p, ng, w, far, ok), cos_r, f32(0))
        return e.mean(axis=1, dtype=float)[:, None] * np.asarray(light.irradiance, float)

    def _area(self, light: AreaLight, p, n, ng, samples, rng, strata=None, salt=1):
        m = len(p)
        uv, pick = _patterns(samples, m, rng, strata, salt)  # points on the light, per call
        au = np.asarray(light.axis_u, float)
        av = np.asarray(light.axis_v, float)
        if light.shape == "DISK":
            r = np.sqrt(uv[..., 0]) * 0.5
            a = 2 * np.pi * uv[..., 1]
            x, y = r * np.cos(a) * light.size_u, r * np.sin(a) * light.size_v
            area = np.pi * 0.25 * light.size_u * light.size_v
        else:
            x = (uv[..., 0] - 0.5) * light.size_u
            y = (uv[..., 1] - 0.5) * light.size_v
            area = light.size_u * light.size_v
        f32 = np.float32  # as for emitters: half the bytes, and rays are float32 anyway
        y_pts = np.asarray(light.center, float) + x[..., None] * au + y[..., None] * av
        d = np.take(y_pts.astype(f32), pick, axis=0) - p.astype(f32)[:, None]  # (m, S, 3)
        r2 = np.einsum("msj,msj->ms", d, d)
        dist = np.sqrt(r2)
        w = d / np.maximum(dist, f32(1e-30))[..., None]
        cos_r, cos_g = _cosines(w, n, ng)
        cos_l = -np.matmul(w, normalize(np.asarray(light.normal, float)).astype(f32))
        ok = (cos_r > 0) & (cos_g > 0) & (cos_l > 0) & (dist > self.eps)
        g = np.where(ok, cos_r * cos_l / np.maximum(r2, f32(1e-30)), f32(0))
        g = g * self._shadow(p, ng, w, dist, ok)
        return g.mean(axis=1, dtype=float)[:, None] * area * np.asarray(light.radiance, float)
