"""Progressive refinement radiosity (Cohen, Chen, Wallace & Greenberg 1988).

Quantities are outgoing *radiance* per element side, L = B / π (Lambertian), so the
shooting update ΔB_j += ρ_j ΔB_i F_ij A_i / A_j holds unchanged for L. Each element has a
front (0) and a back (1) side; only two-sided elements ever light their back.
Shots are batched: the patches with the largest unshot power ΔL·A are shot together in
one ray batch (≥ 64k rays), split into two parts that worker threads build, cast, sum
and land on their own (numpy on one part overlaps Embree on the other: both release the
GIL). The unshot light is read before any of it lands, so the result is that of one batch.
(Letting a whole batch fly while the next is chosen doubled the shots: the next choice
cannot see what is about to land.)
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .arrays import ranges, sum_rows
from .geometry import luminance, orthonormal_frames
from .hemicube import POOL_MAX_RAYS, pattern_pool, pixel_samples_batch, ray_count, resolution_levels
from .mesh import ElementMesh
from .raycast import RayEngine

MAX_HEMICUBES = 32  # a patch holding all the unshot power is shot with this many cubes
BATCH_RAYS = 1 << 16
MIN_RESOLUTION = 8
PARTS = 2  # a batch is split into this many parts for the worker threads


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
        workers: int = 2,
    ) -> None:
        self.mesh = mesh
        self.workers = max(1, workers)
        self.engine = engine
        self.two_sided = two_sided
        self.resolution = resolution
        self._levels = resolution_levels(resolution, min(MIN_RESOLUTION, resolution))
        # a batch takes at most this many shots (each casts one cube of the least rays)
        self._most_shots = -(-BATCH_RAYS // ray_count(int(self._levels.min()))) + 1
        self.rng = rng
        e = len(mesh)
        self.L = np.zeros((e, 2, 3))  # reflected + emitted-by-shooting radiance per side
        npatch = int(mesh.patch.max()) + 1 if e else 0
        self.patch_area = np.bincount(mesh.patch, mesh.area, minlength=npatch)
        pn = sum_rows(mesh.patch, mesh.normal * mesh.area[:, None], npatch)
        self.patch_normal = pn / np.maximum(np.linalg.norm(pn, axis=1, keepdims=True), 1e-30)
        self._normal32 = mesh.normal.astype(np.float32)
        # radiance an element side gains per unit flux received: ρ / A
        self._gain = (reflectance / np.maximum(mesh.area, 1e-30)[:, None])[:, None, :]
        # the luminance power a unit of flux adds, ρ·w (luminance is linear)
        self._rho_w = reflectance * luminance(np.eye(3))
        if 2 * e <= BATCH_RAYS:  # dense landing (see _shoot_part): both sides spelled out
            self._gain2 = np.ascontiguousarray(np.broadcast_to(self._gain, (e, 2, 3)))
            self._power_gain = np.ascontiguousarray(
                np.broadcast_to(self._rho_w[:, None, :], (e, 2, 3))
            )
        c = mesh.corners
        # per element side: the ray origin at corner 0 (already off the surface on that
        # side) and the two edges, so that an origin is one take and one small product
        axes = np.stack([c[:, 0], c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]], 1)
        axes = np.repeat(axes[:, None], 2, axis=1)  # (E, 2 sides, 3, 3)
        axes[:, 0, 0] += eps * mesh.normal
        axes[:, 1, 0] -= eps * mesh.normal
        self._axes32 = axes.reshape(-1, 3, 3).astype(np.float32)
        self.unshot = np.zeros((e, 2, 3))  # per element side; patches pick, elements shoot
        order = np.argsort(mesh.patch, kind="stable")
        self._order = order
        self._start = np.searchsorted(mesh.patch[order], np.arange(npatch + 1))
        self.shots = 0
        self.initial_power = 0.0
        self._power: float | None = 0.0  # unshot_power(), None when it must be summed again
        self._unshot_w = np.zeros((e, 2))  # luminance power ΔL·A of each side, kept current
        # the same summed per patch side (P, 2), kept current as shots zero and land it:
        # summing the elements' again for every batch is work as long as the mesh
        self._patch_w = np.zeros((npatch, 2))
        self._pool: ThreadPoolExecutor | None = None  # workers that build, cast and sum parts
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
        self._patch_w = self._summed_patch_power()
        self._power = None
        self.initial_power = self.unshot_power()

    # -- state -------------------------------------------------------------------------
    def unshot_power(self) -> float:
        """Σ luminance(ΔL)·A over element sides."""
        if self._power is None:  # the pipeline asks several times between batches
            self._power = float(self._unshot_w.sum())
        return self._power

    def patch_power(self) -> np.ndarray:
        """(P, 2) unshot power ΔL·A of each patch side."""
        return self._patch_w.copy()

    def _summed_patch_power(self) -> np.ndarray:
        w = self._unshot_w
        np_ = len(self.patch_area)
        return np.stack([np.bincount(self.mesh.patch, w[:, s], minlength=np_) for s in range(2)], 1)

    def ambient(self) -> np.ndarray:
        """Cohen et al. 1988: unshot radiance spread evenly, times the inter-reflection
        factor 1 / (1 - ρ̄). For display of partial solutions only."""
        if self.unshot is None:  # closed
            return self._ambient
        total = max(self.mesh.area.sum(), 1e-30)
        mean_unshot = (self.unshot * self.mesh.area[:, None, None]).sum(axis=(0, 1)) / total
        return self.overall_reflectance * mean_unshot

    # -- one batch of shots ------------------------------------------------------------
    def shoot_batch(self) -> int:
        """Shoot the patches with the most unshot power; returns rays cast (0 = nothing).

        Rays per shot follow the power shot, so every ray carries about the same energy:
        a patch holding a share ≥ 1/32 of the initial power casts up to 32 full
        hemi-cubes, a weaker one a single cube of reduced resolution (≥ 8, or the full
        resolution where that is lower)."""
        plan = self._plan()
        if not plan:
            return 0
        parts = _parts(plan, PARTS)  # not per worker: the same bake on any core count
        seeds = self.rng.integers(0, 2**63, size=len(parts))
        if self._pool is None and self.workers > 1:
            # a thread per part: each waits for the part before it to land (_run_parts)
            self._pool = ThreadPoolExecutor(max(self.workers, PARTS))
        if self.workers == 1:  # one core: part after part on this thread
            shots = [self._unshot_of_part(part) for part in parts]
            self._zero(shots)
            for a in zip(shots, seeds, strict=True):
                self._land(*self._shoot_part(*a))
        else:
            self._run_parts(parts, seeds)
        self._power = None
        self.shots += len(plan)
        return sum(int(g[2].sum()) * ray_count(g[0]) for part in parts for g in part)

    def _run_parts(self, parts: list, seeds: np.ndarray) -> None:
        """Shoot the parts of a batch on the worker threads, which also zero and land what
        they shoot: the main thread only waits, and never competes with them for the GIL.

        What each shot sends is read before any of it is zeroed or lands: each part
        reads its own, the first zeroes every chosen side once all have read, and the
        parts land in order (each after the one before it), so that a seed gives the
        same sums however the threads interleave."""
        shots: list = [None] * len(parts)
        read = [threading.Event() for _ in parts]
        landed = [threading.Event() for _ in parts]
        failed = threading.Event()

        def run(i: int) -> None:
            try:
                try:
                    shots[i] = self._unshot_of_part(parts[i])
                finally:
                    read[i].set()
                if i == 0:
                    for ev in read:
                        ev.wait()
                    if any(s is None for s in shots):
                        return  # another part could not read: its error surfaces
                    self._zero(shots)
                out = self._shoot_part(shots[i], seeds[i])
                if i > 0:
                    landed[i - 1].wait()
                if not failed.is_set():
                    self._land(*out)
            except BaseException:
                failed.set()
                raise
            finally:
                landed[i].set()  # on failure too: no later part waits forever

        for f in [self._pool.submit(run, i) for i in range(len(parts))]:
            f.result()  # a worker's exception surfaces here

    def close(self) -> None:
        """No more shots: end the worker threads and let go of what only shooting reads
        (about 220 bytes per element, which the final gather can use), keeping the
        solution, its unshot power and its ambient term."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self.unshot is not None:
            self._ambient = self.ambient()
            self.unshot_power()  # kept in _power
            self.unshot = self._unshot_w = self._patch_w = None
        self._axes32 = self._gain = self._gain2 = self._power_gain = None
        self._normal32 = self._rho_w = self._order = self._start = None

    def _plan(self) -> list[tuple[int, int, int]]:
        """(patch side key = 2·patch + side, hemi-cubes, resolution) of the next batch."""
        flat = self._patch_w.reshape(-1)
        order = _largest_first(flat, self._most_shots)
        if not len(order):
            return []
        power = flat[order]
        share = MAX_HEMICUBES * power / max(self.initial_power, power[0])
        full = share >= 1.0
        cubes = np.where(full, np.minimum(np.ceil(share), MAX_HEMICUBES), 1).astype(int)
        want = self.resolution * np.sqrt(share)  # rays ∝ power shot
        near = np.abs(np.log(self._levels[None, :] / want[:, None])).argmin(axis=1)
        res = np.where(full, self.resolution, self._levels[near])
        rays = cubes * ray_count(res)
        # shots while the batch holds fewer than BATCH_RAYS rays (at least one)
        take = min(len(order), 1 + int(np.searchsorted(np.cumsum(rays), BATCH_RAYS)))
        return [(int(k), int(m), int(r)) for k, m, r in zip(
            order[:take], cubes[:take], res[:take], strict=True)]

    def _elements_of(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Elements of patch sides ``keys``, their sides, and the index of their key."""
        patch = keys // 2
        lo, hi = self._start[patch], self._start[patch + 1]
        seg_len = hi - lo
        seg = np.repeat(np.arange(len(keys)), seg_len)
        return self._order[ranges(lo, seg_len)], (keys % 2)[seg], seg

    def _unshot_of_part(self, part) -> list:
        """Each group of a part with the unshot light its patch sides send."""
        return [(g, self._unshot_of(g[1])) for g in part]

    def _zero(self, shots: list) -> None:
        """Every element side of every chosen patch side has shot its light."""
        for part in shots:
            for group, (elems, esides, _, _) in part:
                slot = 2 * elems + esides
                self.unshot.reshape(-1, 3)[slot] = 0.0
                self._unshot_w.reshape(-1)[slot] = 0.0
                self._patch_w.reshape(-1)[group[1]] = 0.0

    def _unshot_of(self, keys: np.ndarray):
        """The elements of patch sides ``keys``, their sides, key index, and unshot flux."""
        elems, esides, seg = self._elements_of(keys)
        # np.take, not fancy indexing: several times faster on rows, and it frees the GIL
        flux = np.take(self.unshot.reshape(-1, 3), 2 * elems + esides, axis=0)
        flux *= np.take(self.mesh.area, elems)[:, None]
        return elems, esides, seg, flux

    def _shoot_part(self, part, seed):
        """Cast one part of a batch on the calling worker thread, sum the flux each
        element side receives and reflect it: (slots hit, (their (K, 3) radiance
        gained, its power)), or on a mesh with fewer element sides than a batch has
        rays, (None, (all sides' (E, 2, 3) radiance gained, its power))."""
        rng = np.random.default_rng(seed)
        rays = [self._part_rays(group, unshot, rng) for group, unshot in part]
        origin, dirs, energy = (np.concatenate(r) for r in zip(*rays, strict=True))
        prim = self.engine.first_hit(origin, dirs)
        ok = np.flatnonzero(prim >= 0)
        j = np.take(prim, ok)
        cosh = np.einsum("ij,ij->i", np.take(dirs, ok, axis=0), np.take(self._normal32, j, axis=0))
        side = cosh > 0
        good = ~side | np.take(self.two_sided, j)
        slot = (2 * j + side)[good]
        en = np.take(energy, ok[good], axis=0)
        # RGB energy per element side (one bincount: no sort)
        nslot = 2 * len(self.mesh)
        if nslot <= BATCH_RAYS:  # a part reaches a good share of all sides
            # reflected here, on the worker, with the power it adds: landing is three adds
            f = sum_rows(slot, en, nslot).reshape(-1, 2, 3)
            return None, (f * self._gain2, np.einsum("esc,esc->es", f, self._power_gain))
        # few of many sides are hit: sum over the sides hit alone (a sort of this part's
        # rays), not over every side of the mesh (bincounts as long as the mesh, per part)
        hit, inv = np.unique(slot, return_inverse=True)
        f = sum_rows(inv, en, len(hit))
        e = hit // 2
        return hit, (f * self._gain.reshape(-1, 3)[e], np.einsum("kc,kc->k", f, self._rho_w[e]))

    def _part_rays(self, group, unshot, rng: np.random.Generator):
        """Rays of some patch sides' hemi-cubes at one resolution and the RGB energy each
        carries (W, normalised units).

        Origins are spread over each patch in proportion to its elements' own unshot
        power, so a patch that is half in shadow shoots from its lit half: the patch is
        the unit that is chosen, elements are what shoot. Each cube lays its n origins
        out by systematic sampling of that power (one random offset: the k-th origin in
        the k-th n-quantile), in element order, then pairs them with pixels at random (a
        shuffle for fresh cubes; a random cyclic turn of the pool cube's own random pixel
        order for pooled ones)."""
        res, keys, cubes, total = group
        elems, esides, seg, flux = unshot  # see _unshot_of
        w = luminance(flux)
        wsum = np.bincount(seg, w, minlength=len(keys))
        prob = w / wsum[seg]
        # one column per cube: its patch side's elements and their cumulative power
        cube_of = np.repeat(np.arange(len(keys)), cubes)
        ncube = len(cube_of)
        seg_len = np.bincount(seg, minlength=len(keys))
        first = np.cumsum(seg_len) - seg_len
        cl = seg_len[cube_of]
        row = np.repeat(np.arange(ncube), cl)
        at = ranges(first[cube_of], cl)
        cdf = np.cumsum(prob)
        base = np.repeat(cdf[first] - prob[first], seg_len)  # cdf at each segment's start
        cdf_in = cdf - base  # within its segment; divided by its own end to end at exactly
        # 1, so that zero-power elements at a segment's end share that 1 and get no origin
        cdf_in /= np.repeat(cdf_in[first + seg_len - 1], seg_len)
        n = ray_count(res)
        xi = rng.random(ncube)
        # systematic sampling: origins of cube c in element at[k] = floor(n·cdf + ξ) steps
        upto = np.floor(cdf_in[at] * n + xi[row]).astype(np.int64)
        prev = np.empty_like(upto)
        prev[1:] = upto[:-1]
        starts = np.cumsum(cl) - cl
        prev[starts] = np.floor(xi).astype(np.int64)  # 0
        take = upto - prev
        pick = np.repeat(at, take)  # (ncube·n,) index into elems, cube after cube
        if res == self.resolution or ray_count(res) > POOL_MAX_RAYS:
            # full cubes carry most of the power (a sunlit outside seen through a window):
            # freshly jittered, as a small pool's fixed pixels alias on them; so are big
            # cubes, whose pool would be few cubes and much memory
            local, ff = pixel_samples_batch(res, ncube, rng)
            pick = rng.permuted(pick.reshape(ncube, n), axis=1).reshape(-1)
        else:  # the weak tail: cubes from the pool (each turned below), each met by the
            # origins at a random cyclic offset, so an origin's rank is paired with every
            # pixel of the cube alike (not only with the pool's few fixed ones)
            turn = np.arange(n) + rng.integers(0, n, ncube)[:, None]  # (k + offset) mod n
            turn = np.where(turn >= n, turn - n, turn) + (n * np.arange(ncube))[:, None]
            pick = np.take(pick, turn.reshape(-1))
            pool_dirs, pool_ff = pattern_pool(res)
            pat = rng.integers(0, len(pool_dirs), ncube)
            local = np.take(pool_dirs, pat, axis=0)  # (C, n, 3)
            ff = np.take(pool_ff, pat, axis=0)
        e = np.take(2 * elems + esides, pick)  # the element side each origin is on
        uv = rng.random((2, len(e)), dtype=np.float32)
        # uniform points on corner 0 + the two edges, with weights (1, min(u, v), |u - v|)
        # of the rows of the corner + edges table: the spacings of two sorted uniforms are
        # uniform barycentric coordinates (5× cheaper than folding (u, v) into the triangle)
        wts = np.empty((3, len(e)), np.float32)
        wts[0] = 1.0
        np.minimum(uv[0], uv[1], out=wts[1])
        np.abs(np.subtract(uv[0], uv[1], out=wts[2]), out=wts[2])
        pts = np.einsum("kn,nkj->nj", wts, np.take(self._axes32, e, axis=0))
        # each ray: its pixel's ΔF times the flux / probability of its origin's element
        # (only elements with power are picked)
        per_elem = (flux / np.maximum(prob, 1e-300)[:, None]).astype(np.float32)
        ff32 = (ff / total[cube_of, None]).astype(np.float32).reshape(-1, 1)
        energy = np.multiply(np.take(per_elem, pick, axis=0), ff32)
        side = keys % 2
        cn = (self.patch_normal[keys // 2] * (1.0 - 2.0 * side)[:, None])[cube_of]  # (C, 3)
        t, s = orthonormal_frames(cn)
        phi = rng.random(ncube) * 2.0 * np.pi
        c, si = np.cos(phi)[:, None], np.sin(phi)[:, None]
        frame = np.stack([c * t + si * s, c * s - si * t, cn], axis=1).astype(np.float32)
        world = np.matmul(local, frame).reshape(-1, 3)
        return pts, world, energy

    def _land(self, hit: np.ndarray | None, gained) -> None:
        """Add what a part reflected: ``gained`` = (radiance, its luminance power) of
        element sides ``hit`` (2·element + side, their (K, 3) and (K,)), or of all of
        them (``hit`` None: (E, 2, 3) and (E, 2)). Dense where a part reaches many
        sides, indexing only those hit where they are few of many (a large mesh). The
        reflection itself was computed on the worker."""
        dl, dw = gained
        if hit is None:
            self.L += dl
            self.unshot += dl
            self._unshot_w += dw  # luminance is linear: the power of the new unshot light
            self._patch_w = self._summed_patch_power()
            return
        self.L.reshape(-1, 3)[hit] += dl
        self.unshot.reshape(-1, 3)[hit] += dl
        self._unshot_w.reshape(-1)[hit] += dw
        np.add.at(self._patch_w.reshape(-1), 2 * self.mesh.patch[hit // 2] + hit % 2, dw)


def _largest_first(flat: np.ndarray, k: int) -> np.ndarray:
    """Indices of the positive entries of ``flat``, largest first and ties in index
    order (a stable sort's), cut to the ``k`` largest and their ties: the head of a
    sort of all of them, without sorting them all."""
    pos = np.flatnonzero(flat > 0)
    if len(pos) > k:
        kth = np.partition(flat[pos], len(pos) - k)[len(pos) - k]  # the k-th largest
        pos = pos[flat[pos] >= kth]
    return pos[np.argsort(-flat[pos], kind="stable")]


def _parts(plan: list[tuple[int, int, int]], count: int) -> list[list[tuple]]:
    """Split a batch into ``count`` parts of about equal rays for the worker threads.
    A part is a list of groups at one resolution each: (resolution, keys, cubes in this
    group, cubes of the key's whole shot); a shot of many cubes may span parts, each cube
    carrying 1/cubes of its shot."""
    cubes = sorted(((r, k, m) for k, m, r in plan for _ in range(m)), reverse=True)
    # largest first, each cube to the part with the fewest rays so far: parts of equal
    # rays and the same mix of fresh full cubes and pooled small ones (which cost less
    # per ray), so that neither worker waits for the other at the end of the batch
    load = [0] * count
    owner = []
    for r, _, _ in cubes:
        w = load.index(min(load))
        owner.append(w)
        load[w] += ray_count(r)
    parts = []
    for w in range(count):
        mine = [c for c, o in zip(cubes, owner, strict=True) if o == w]
        groups = {}
        for r, k, m in mine:
            g = groups.setdefault(r, {})
            g[k] = (g.get(k, (0, m))[0] + 1, m)
        part = [
            (r, np.array(list(g)), np.array([c for c, _ in g.values()]),
             np.array([m for _, m in g.values()]))
            for r, g in groups.items()
        ]
        if part:
            parts.append(part)
    return parts
