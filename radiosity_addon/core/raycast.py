"""One small ray-casting interface over interchangeable engines (Embree, Blender's BVH).

Coordinates should be normalised to about unit size by the caller: engines take float32.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

CHUNK = 1 << 15  # rays per engine call: large enough to amortise Python, small for threads


@dataclass
class Hits:
    prim: np.ndarray  # (N,) triangle index (int32 from Embree), -1 where the ray escaped
    t: np.ndarray  # (N,) distance along the unit direction (inf on a miss); float32 from Embree
    u: np.ndarray  # barycentric weight of corner 1 (0 on a miss)
    v: np.ndarray  # barycentric weight of corner 2 (0 on a miss)


class RayEngine:
    """Interface: ``intersect`` nearest hits, ``first_hit`` only the triangle of each,
    ``occluded`` any hit before ``tfar``."""

    name = "abstract"
    rays_cast = 0

    def intersect(
        self, origins: np.ndarray, dirs: np.ndarray, tfar: np.ndarray | None = None
    ) -> Hits:
        """Nearest hits; ``tfar`` (optional) bounds each ray (0: not cast, a miss)."""
        raise NotImplementedError

    def first_hit(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """(N,) triangle each ray hits first, -1 where it escapes."""
        return self.intersect(origins, dirs).prim

    def occluded(self, origins: np.ndarray, dirs: np.ndarray, tfar: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def close(self) -> None:
        """Release worker threads."""

    def _count(self, n: int) -> None:
        with self._count_lock:  # callers may cast from several threads
            self.rays_cast += n


class EmbreeEngine(RayEngine):
    """Embree 4 via embreex. ``run`` releases the GIL, so chunks run on all cores."""

    name = "embree"

    def __init__(
        self,
        corners: np.ndarray,
        threads: int = 0,
        indexed: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self._scene = rtcore_scene.EmbreeScene()
        if indexed is not None:  # shared vertices: embreex copies them one by one, so
            # fewer of them build faster
            vertices, tris = indexed
            TriangleMesh(
                self._scene,
                np.ascontiguousarray(vertices, dtype=np.float32),
                np.ascontiguousarray(tris, dtype=np.int32),
            )
        else:
            TriangleMesh(self._scene, np.ascontiguousarray(corners, dtype=np.float32))
        self._threads = threads or os.cpu_count() or 1
        self._pool = ThreadPoolExecutor(self._threads) if self._threads > 1 else None
        self.rays_cast = 0
        self._count_lock = threading.Lock()

    def _map(self, fn, n: int):
        k = max(1, -(-n // CHUNK))  # as many equal slices as CHUNK needs: no straggler
        edges = [n * i // k for i in range(k + 1)]
        slices = [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]
        if self._pool is None or len(slices) == 1:
            return [fn(s) for s in slices]
        return list(self._pool.map(fn, slices))

    def intersect(
        self, origins: np.ndarray, dirs: np.ndarray, tfar: np.ndarray | None = None
    ) -> Hits:
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(dirs, dtype=np.float32)
        n = len(o)
        f = None if tfar is None else np.minimum(tfar, 1e30).astype(np.float32)
        self._count(n if f is None else int(np.count_nonzero(f > 0)))  # rays bounded to
        # nothing are not cast: Embree drops them at once, and they are not counted either
        # Embree's own dtypes: widening here would only cost memory bandwidth
        prim = np.empty(n, np.int32)
        t = np.empty(n, np.float32)
        u = np.empty(n, np.float32)
        v = np.empty(n, np.float32)

        def run(s: slice) -> None:
            dists = None if f is None else f[s]  # our own array: Embree may write to it
            r = self._scene.run(o[s], d[s], dists=dists, output=1)
            prim[s] = r["primID"]
            t[s] = r["tfar"]
            u[s] = r["u"]
            v[s] = r["v"]

        self._map(run, n)
        miss = prim < 0  # Embree leaves u, v of a miss as they were: make them 0
        t[miss] = np.inf
        u[miss] = 0.0
        v[miss] = 0.0
        return Hits(prim, t, u, v)

    def first_hit(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        # Embree's ids-only query: cheaper than the full hit record, and shooting needs
        # no more than the triangle
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(dirs, dtype=np.float32)
        n = len(o)
        self._count(n)
        prim = np.empty(n, np.int32)

        def run(s: slice) -> None:
            prim[s] = self._scene.run(o[s], d[s], output=0)

        self._map(run, n)
        return prim

    def occluded(self, origins: np.ndarray, dirs: np.ndarray, tfar: np.ndarray) -> np.ndarray:
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(dirs, dtype=np.float32)
        f = np.ascontiguousarray(np.minimum(tfar, 1e30), dtype=np.float32)
        n = len(o)
        self._count(int(np.count_nonzero(f > 0)))  # as for intersect: tfar <= 0 is not cast
        out = np.empty(n, bool)

        def run(s: slice) -> None:
            out[s] = self._scene.run(o[s], d[s], dists=f[s].copy(), query="OCCLUDED") >= 0

        self._map(run, n)
        return out

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


class BVHEngine(RayEngine):
    """Fallback where no embreex wheel exists: Blender's mathutils BVH, one ray at a time."""

    name = "mathutils-bvh"

    def __init__(self, corners: np.ndarray, threads: int = 0) -> None:
        from mathutils import Vector
        from mathutils.bvhtree import BVHTree

        flat = np.asarray(corners, dtype=np.float64).reshape(-1, 3)
        polys = np.arange(len(flat)).reshape(-1, 3).tolist()
        self._tree = BVHTree.FromPolygons(flat.tolist(), polys, epsilon=0.0)
        self._corners = np.asarray(corners, dtype=np.float64)
        self._vector = Vector
        self.rays_cast = 0
        self._count_lock = threading.Lock()

    def intersect(
        self, origins: np.ndarray, dirs: np.ndarray, tfar: np.ndarray | None = None
    ) -> Hits:
        n = len(origins)
        far = np.full(n, 1e30) if tfar is None else np.minimum(tfar, 1e30)
        self._count(int(np.count_nonzero(far > 0)))
        prim = np.full(n, -1, np.int64)
        t = np.full(n, np.inf)
        vec = self._vector
        for i in range(n):
            if far[i] <= 0:
                continue
            loc, _nrm, idx, dist = self._tree.ray_cast(
                vec(origins[i]), vec(dirs[i]), float(far[i])
            )
            if idx is not None:
                prim[i] = idx
                t[i] = dist
        hit = prim >= 0
        p = origins[hit] + dirs[hit] * t[hit, None]
        c = self._corners[prim[hit]]
        u = np.zeros(n)
        v = np.zeros(n)
        u[hit], v[hit] = _barycentric(p, c)
        return Hits(prim, t, u, v)

    def occluded(self, origins: np.ndarray, dirs: np.ndarray, tfar: np.ndarray) -> np.ndarray:
        n = len(origins)
        far = np.minimum(tfar, 1e30)
        self._count(int(np.count_nonzero(far > 0)))
        out = np.zeros(n, bool)
        vec = self._vector
        for i in range(n):
            if far[i] <= 0:  # bounded to nothing: not cast, not blocked
                continue
            _loc, _nrm, idx, dist = self._tree.ray_cast(
                vec(origins[i]), vec(dirs[i]), float(far[i])
            )
            out[i] = idx is not None
        return out


def _barycentric(p: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e1 = c[:, 1] - c[:, 0]
    e2 = c[:, 2] - c[:, 0]
    w = p - c[:, 0]
    d11 = np.einsum("ij,ij->i", e1, e1)
    d12 = np.einsum("ij,ij->i", e1, e2)
    d22 = np.einsum("ij,ij->i", e2, e2)
    w1 = np.einsum("ij,ij->i", w, e1)
    w2 = np.einsum("ij,ij->i", w, e2)
    den = np.where(d11 * d22 - d12 * d12 == 0, 1.0, d11 * d22 - d12 * d12)
    return (d22 * w1 - d12 * w2) / den, (d11 * w2 - d12 * w1) / den


def make_engine(
    corners: np.ndarray,
    threads: int = 0,
    prefer: str = "embree",
    indexed: tuple[np.ndarray, np.ndarray] | None = None,
) -> RayEngine:
    """Embree where embreex imports, else Blender's BVH tree. ``indexed`` (vertices,
    triangles) may describe the same triangles as ``corners``, in the same order."""
    if prefer == "embree":
        try:
            return EmbreeEngine(corners, threads, indexed)
        except ImportError:
            pass
    return BVHEngine(corners, threads)
