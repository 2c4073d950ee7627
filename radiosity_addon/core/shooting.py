"""Progressive refinement radiosity (Cohen, Chen, Wallace & Greenberg 1988).

Quantities are outgoing *radiance* per element side, L = B / π (Lambertian), so the
shooting update ΔB_j += ρ_j ΔB_i F_ij A_i / A_j holds unchanged for L. Each element has a
front (0) and a back (1) side; only two-sided elements ever light their back.
Shots are batched: the patches with the largest unshot power ΔL·A are shot together in
one ray batch, which keeps Embree busy on every core.
"""

from __future__ import annotations

import numpy as np

from .geometry import luminance, orthonormal_frames, sample_triangles
from .hemicube import pixel_samples, ray_count
from .mesh import ElementMesh
from .raycast import RayEngine
from .sampling import to_world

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
        self.unshot = np.zeros((e, 2, 3))  # per element side; patches pick, elements shoot
        order = np.argsort(mesh.patch, kind="stable")
        self._order = order
        self._start = np.searchsorted(mesh.patch[order], np.arange(npatch + 1))
        self.shots = 0
        self.initial_power = 0.0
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
        self.initial_power = self.unshot_power()

    # -- state -------------------------------------------------------------------------
    def unshot_power(self) -> float:
        return float((luminance(self.unshot) * self.mesh.area[:, None]).sum())

    def patch_power(self) -> np.ndarray:
        """(P, 2) unshot power ΔL·A of each patch side."""
        w = luminance(self.unshot) * self.mesh.area[:, None]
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
        origins, dirs, energy = [], [], []
        for k, m, res in plan:
            p, s = divmod(k, 2)
            o, d, en = self._patch_rays(p, s, m, res)
            origins.append(o)
            dirs.append(d)
            energy.append(en)
        origins = np.concatenate(origins)
        dirs = np.concatenate(dirs)
        energy = np.concatenate(energy)
        self._deliver(origins, dirs, energy)
        self.shots += len(plan)
        return len(origins)

    def _patch_rays(self, p: int, side: int, cubes: int, res: int):
        """Rays of one patch side and the energy each carries; zeroes what it shoots.

        Origins are spread over the patch in proportion to each element's own unshot
        power (stratified), so a patch that is half in shadow shoots from its lit half:
        the patch is the unit that is chosen, elements are what shoot."""
        elems = self._order[self._start[p] : self._start[p + 1]]
        n = self.patch_normal[p] * (1.0 - 2.0 * side)
        dirs, ffs = [], []
        for _ in range(cubes):
            d, f = pixel_samples(res, self.rng)
            dirs.append(d)
            ffs.append(f / cubes)
        local = np.concatenate(dirs) if cubes > 1 else dirs[0]
        ff = np.concatenate(ffs) if cubes > 1 else ffs[0]
        count = len(local)
        flux = self.unshot[elems, side] * self.mesh.area[elems, None]  # (k, 3)
        w = luminance(flux)
        prob = w / w.sum()
        cdf = np.cumsum(prob)
        cdf[-1] = 1.0
        u = (np.arange(count) + self.rng.random(count)) / count
        k = np.minimum(np.searchsorted(cdf, u, side="right"), len(elems) - 1)
        k = k[self.rng.permutation(count)]
        pick = elems[k]
        pts = sample_triangles(
            self.mesh.corners[pick], self.rng.random(count), self.rng.random(count)
        )
        energy = flux[k] / prob[k, None] * ff[:, None]
        self.unshot[elems, side] = 0.0
        t, s = orthonormal_frames(n[None])
        world = to_world(local, t, s, n[None])
        return pts + n * self.eps, world, energy

    def _deliver(self, origins: np.ndarray, dirs: np.ndarray, energy: np.ndarray) -> None:
        hits = self.engine.intersect(origins, dirs)
        ok = np.flatnonzero(hits.prim >= 0)
        j = hits.prim[ok]
        cosh = np.einsum("ij,ij->i", dirs[ok], self.mesh.normal[j])
        side = (cosh > 0).astype(np.int64)
        good = (side == 0) | self.two_sided[j]
        slot = (j * 2 + side)[good]
        en = energy[ok[good]]
        # sum energy per hit element side, then touch only those
        uniq, inv = np.unique(slot, return_inverse=True)
        flux = np.stack([np.bincount(inv, en[:, c], minlength=len(uniq)) for c in range(3)], 1)
        e, sd = uniq // 2, uniq % 2
        dl = self.rho[e] * flux / self.mesh.area[e, None]
        self.L[e, sd] += dl
        self.unshot[e, sd] += dl
