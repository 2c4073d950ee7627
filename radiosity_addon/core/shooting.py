"""Progressive refinement radiosity (Cohen, Chen, Wallace & Greenberg 1988).

Quantities are outgoing *radiance* per element side, L = B / π (Lambertian), so the
shooting update ΔB_j += ρ_j ΔB_i F_ij A_i / A_j holds unchanged for L. Each element has a
front (0) and a back (1) side; only two-sided elements ever light their back.
Shots are batched: the patches with the largest unshot power ΔL·A are shot together in
one ray batch, which keeps Embree busy on every core. Within a batch, the rays of one
resolution group are cast while the next group is built and the previous one delivered,
so numpy works while Embree casts; every group is built before any light lands, so the
result is that of one batch. (Letting a whole batch fly while the next is chosen doubled
the shots: the next choice cannot see what is about to land.)
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .geometry import luminance, orthonormal_frames, sample_triangles
from .hemicube import pixel_samples_batch, ray_count
from .mesh import ElementMesh
from .raycast import RayEngine

MAX_HEMICUBES = 32  # a patch holding all the unshot power is shot with this many cubes
BATCH_RAYS = 1 << 16
MIN_RESOLUTION = 8


class Shooter:
    def __init__(
        self,
        mesh: ElementMesh,
        engine: RayEngine,
        reflectance: np.ndarray,  # (E, 3)
        two_sided: np.ndarray,  # (E,) bool
        resolution: int,
        eps: float,
        rng: np.random.Generator,
    ) -> None:
        self.mesh = mesh
        self.engine = engine
        self.rho = reflectance
        self.two_sided = two_sided
        self.resolution = resolution
        self.eps = eps
        self.rng = rng
        e = len(mesh)
        self.L = np.zeros((e, 2, 3))  # reflected + emitted-by-shooting radiance per side
        npatch = int(mesh.patch.max()) + 1 if e else 0
        self.patch_area = np.bincount(mesh.patch, mesh.area, minlength=npatch)
        pn = np.zeros((npatch, 3))
        np.add.at(pn, mesh.patch, mesh.normal * mesh.area[:, None])
        self.patch_normal = pn / np.maximum(np.linalg.norm(pn, axis=1, keepdims=True), 1e-30)
        self._normal32 = mesh.normal.astype(np.float32)
        self._corners32 = mesh.corners.astype(np.float32)
        self.unshot = np.zeros((e, 2, 3))  # per element side; patches pick, elements shoot
        self._unshot_w = np.zeros((e, 2))  # its luminance power, kept up to date
        order = np.argsort(mesh.patch, kind="stable")
        self._order = order
        self._start = np.searchsorted(mesh.patch[order], np.arange(npatch + 1))
        self.shots = 0
        self.initial_power = 0.0
        self._pool: ThreadPoolExecutor | None = None  # casts one group while numpy works
        rho_area = (reflectance * mesh.area[:, None]).sum(0) / max(mesh.area.sum(), 1e-30)
        self.overall_reflectance = 1.0 / (1.0 - np.clip(rho_area, 0.0, 0.999))

    # -- light entering the element solution ------------------------------------------
    def add_emission(self, emission: np.ndarray) -> None:
        """Emitting elements start with their emitted radiance unshot (front side)."""
        self._add(np.stack([emission, np.zeros_like(emission)], axis=1), keep=False)

    def add_reflected(self, side_radiance: np.ndarray) -> None:
        """Reflected radiance (E, 2, 3) computed elsewhere (light sources, sky): stored and
        made unshot so that it bounces on."""
        self._add(side_radiance, keep=True)

    def _add(self, side_radiance: np.ndarray, keep: bool) -> None:
        if keep:
            self.L += side_radiance
        self.unshot += side_radiance
        self._unshot_w = luminance(self.unshot) * self.mesh.area[:, None]
        self.initial_power = self.unshot_power()

    # -- state -------------------------------------------------------------------------
    def unshot_power(self) -> float:
        return float(self._unshot_w.sum())

    def patch_power(self) -> np.ndarray:
        """(P, 2) unshot power ΔL·A of each patch side."""
        w = self._unshot_w
        np_ = len(self.patch_area)
        return np.stack([np.bincount(self.mesh.patch, w[:, s], minlength=np_) for s in range(2)], 1)

    def ambient(self) -> np.ndarray:
        """Cohen et al. 1988: unshot radiance spread evenly, times the inter-reflection
        factor 1 / (1 - ρ̄). For display of partial solutions only."""
        total = max(self.mesh.area.sum(), 1e-30)
        mean_unshot = (self.unshot * self.mesh.area[:, None, None]).sum(axis=(0, 1)) / total
        return self.overall_reflectance * mean_unshot

    # -- one batch of shots ------------------------------------------------------------
    def shoot_batch(self) -> int:
        """Shoot the patches with the most unshot power; returns rays cast (0 = nothing).

        Rays per shot follow the power shot, so every ray carries about the same energy:
        a patch holding a share ≥ 1/16 of the initial power casts up to 16 full
        hemi-cubes, a weaker one a single cube of reduced resolution (≥ 8)."""
        flat = self.patch_power().reshape(-1)
        if not flat.size or flat.max() <= 0:
            return 0
        order = np.argsort(-flat)
        ref = max(self.initial_power, flat[order[0]])
        plan, rays = [], 0
        for k in order:
            if flat[k] <= 0 or (plan and rays >= BATCH_RAYS):
                break
            share = MAX_HEMICUBES * flat[k] / ref
            if share >= 1.0:
                m, res = int(min(np.ceil(share), MAX_HEMICUBES)), self.resolution
            else:
                m = 1
                res = int(max(MIN_RESOLUTION, 2 * round(self.resolution * np.sqrt(share) / 2)))
            plan.append((int(k), m, res))
            rays += m * ray_count(res)
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1)
        flying, cast = [], 0
        for res in sorted({r for _, _, r in plan}, reverse=True):  # biggest group first
            group = [(k, m) for k, m, r in plan if r == res]
            o, d, en = self._group_rays(group, res)
            flying.append((self._pool.submit(self.engine.intersect, o, d), d, en))
            cast += len(o)
        for future, d, en in flying:
            self._deliver(future.result(), d, en)
        self.shots += len(plan)
        return cast

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def _group_rays(self, group: list[tuple[int, int]], res: int):
        """Rays of patch sides shot at one resolution, and the energy each carries;
        zeroes what they shoot.

        Origins are spread over each patch in proportion to its elements' own unshot
        power (stratified), so a patch that is half in shadow shoots from its lit half:
        the patch is the unit that is chosen, elements are what shoot."""
        keys = np.array([k for k, _ in group])
        cubes = np.array([m for _, m in group])
        patch, side = keys // 2, keys % 2
        # elements of every chosen patch side, one segment each
        lo, hi = self._start[patch], self._start[patch + 1]
        seg_len = hi - lo
        seg = np.repeat(np.arange(len(group)), seg_len)
        pos = np.arange(seg_len.sum()) - np.repeat(np.cumsum(seg_len) - seg_len, seg_len)
        elems = self._order[np.repeat(lo, seg_len) + pos]
        esides = side[seg]
        flux = self.unshot[elems, esides] * self.mesh.area[elems, None]
        w = luminance(flux)
        wsum = np.bincount(seg, w, minlength=len(group))
        prob = w / wsum[seg]
        seg_prob = np.bincount(seg, prob)
        cdf = np.cumsum(prob) - np.repeat(np.cumsum(seg_prob) - seg_prob, seg_len)
        cdf = np.minimum(cdf, 1.0) + seg  # monotone across segments
        # hemi-cubes, each with its patch side
        ncube = int(cubes.sum())
        cube_of = np.repeat(np.arange(len(group)), cubes)
        local, ff = pixel_samples_batch(res, ncube, self.rng)
        n = local.shape[1]
        ff = ff / cubes[cube_of, None]
        u = (np.arange(n)[None, :] + self.rng.random((ncube, n))) / n
        u = self.rng.permuted(u, axis=1)  # strata in random pixel order, per cube
        target = (u * (1.0 - 1e-12) + cube_of[:, None]).reshape(-1)
        pick = np.searchsorted(cdf, target, side="right")
        pick = np.clip(pick, 0, len(elems) - 1)
        e = np.take(elems, pick)
        uv = self.rng.random((2, len(e)), dtype=np.float32)
        pts = sample_triangles(np.take(self._corners32, e, axis=0), uv[0], uv[1])
        per_prob = np.divide(flux, prob[:, None], out=np.zeros_like(flux), where=prob[:, None] > 0)
        energy = np.take(per_prob, pick, axis=0) * ff.reshape(-1, 1)
        normal = self.patch_normal[patch] * (1.0 - 2.0 * side)[:, None]
        cn = normal[cube_of]  # (C, 3)
        t, s = orthonormal_frames(cn)
        frame = np.stack([t, s, cn], axis=1).astype(np.float32)  # (C, 3, 3) rows t, s, n
        world = np.matmul(local.astype(np.float32), frame).reshape(-1, 3)
        self.unshot[elems, esides] = 0.0
        self._unshot_w[elems, esides] = 0.0
        origin = pts + np.repeat((cn * self.eps).astype(np.float32), n, axis=0)
        return origin, world, energy

    def _deliver(self, hits, dirs: np.ndarray, energy: np.ndarray) -> None:
        ok = np.flatnonzero(hits.prim >= 0)
        j = np.take(hits.prim, ok)
        cosh = np.einsum("ij,ij->i", np.take(dirs, ok, axis=0), np.take(self._normal32, j, axis=0))
        side = cosh > 0
        good = ~side | np.take(self.two_sided, j)
        slot = (2 * j + side)[good]
        en = np.take(energy, ok[good], axis=0)
        # sum energy per element side (bincount: no sort), then touch only those hit
        nslot = 2 * len(self.mesh)
        count = np.bincount(slot, minlength=nslot)
        hit = np.flatnonzero(count)
        flux = np.stack([np.bincount(slot, en[:, c], minlength=nslot)[hit] for c in range(3)], 1)
        e, sd = hit // 2, hit % 2
        dl = self.rho[e] * flux / self.mesh.area[e, None]
        self.L[e, sd] += dl
        self.unshot[e, sd] += dl
        self._unshot_w[e, sd] = luminance(self.unshot[e, sd]) * self.mesh.area[e]
