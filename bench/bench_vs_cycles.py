"""Radiosity Bake against Cycles: per-vertex error and time on the Cornell box.

Run with the bpy venv (bpy 5.0.1, numpy, embreex)::

    .venv/bin/python bench/bench_vs_cycles.py                  # small + dense, all of it
    .venv/bin/python bench/bench_vs_cycles.py --scenes small   # one scene (results merge)
    .venv/bin/python bench/bench_vs_cycles.py --refs-only --scenes dense   # just the Cycles runs
    .venv/bin/python bench/bench_vs_cycles.py --quick --out /tmp/q  # tiny scene, seconds

What is measured (see bench/README.md for the discussion of the numbers):

* Scenes: ``small`` = sample_blends/cornell_box.blend (every quad cut 16×16, 4360 vertices),
  ``dense`` = the same built by sample_blends/build_samples.py with cuts=64 (66.6k vertices).
  Both go through ``extract_scene`` (the add-on's own Blender → core path).
* Reference: Cycles CPU Combined bake into a POINT float color attribute of the extracted
  meshes (bench/cycles_reference.py: 32 diffuse bounces, glossy off, black world, no
  adaptive sampling or denoising, one-sided emission).  It is the mean of independent
  runs with different seeds (``REFERENCE``); their spread gives the reference's own noise.
  Every Cycles run is cached in bench/cache/, keyed by scene, cuts, Blender version,
  samples, seed and a hash of the geometry; missing runs are baked.
* Error: relative RMSE over all non-emitting vertices, RGB together:
  sqrt(mean((ours - ref)²)) / mean(ref).  Our per-vertex value is the mean of our corner
  values at the vertex, which is what Cycles writes into a POINT attribute (the mean of
  its corner values).  Errors are quoted raw and with the reference noise removed in
  quadrature (``*_corr``: sqrt(e² - σ_ref²)).
* Radiosity Bake runs in a fresh subprocess per bake (time, peak RSS, CPU use of that
  process), ``repeats`` times; medians are quoted.
* Cycles at ``CYCLES_SAMPLES`` (seed 0, independent of the reference): time and error.
  Fit error = c / √samples and time = a + b · samples; the time Cycles needs to match
  our error is a + b · (c / e_ours)².
* Raw Embree (embreex) throughput: random rays inside the box against our element mesh,
  intersect and occluded queries, chunks over a thread pool on all cores, vs. the rays/s
  of the solver (all rays / whole bake time, and per phase).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

# --------------------------------------------------------------------------- configuration

PRESETS = {
    "default": {},
    "high": {"hemicube_resolution": 256},
}
SCENES = {
    # name: how to get it (the .blend in sample_blends/ or build_samples.build with cuts)
    "small": {"cuts": 16, "blend": "sample_blends/cornell_box.blend"},
    "dense": {"cuts": 64, "blend": None},
    # the larger scene: sun and sky through a window, ≈ 24k vertices, > 100k elements
    "room": {"cuts": 64, "blend": None, "builder": "window_room"},
    "tiny": {"cuts": 4, "blend": None},  # --quick (smoke test)
}
TITLES = {"room": "window room (sun and sky through a window, furniture)"}
CYCLES_SAMPLES = {"small": (16, 64, 256, 1024), "dense": (16, 64, 256), "room": (16, 64, 256),
                  "tiny": (4, 16)}
CURVE_SEED = 0
# samples per run and seeds of the runs whose mean is the reference
REFERENCE = {"small": (1024, (1, 2)), "dense": (256, (1, 2, 3, 4)), "room": (256, (1, 2)),
             "tiny": (64, (1, 2))}
REPEATS = {"small": 3, "dense": 3, "room": 3, "tiny": 1}
QUICK_PRESETS = {"default": {"gather_rays": 32, "light_samples": 16, "hemicube_resolution": 16,
                             "max_element_size": 0.08, "refinement_passes": 0}}
EMBREE_RAYS = 1 << 21
# bumped whenever bench/cycles_reference.py changes what it renders (part of the cache key);
# 2: flat shading (1 smoothed normals across merged block edges) and no indirect clamp
REFERENCE_VERSION = 2
CACHE = REPO / "bench" / "cache"
RESULTS = REPO / "bench" / "results.json"
PLOT = REPO / "docs" / "bench_error_vs_time.png"


# --------------------------------------------------------------------------- error metric


def vertex_values(corner_radiance: np.ndarray, triangles: np.ndarray, nverts: int) -> np.ndarray:
    """(V, 3) mean of the corner values at each vertex (Cycles' POINT-domain rule)."""
    from radiosity_addon.core.arrays import sum_rows

    vid = np.asarray(triangles, np.int64).reshape(-1)
    flat = np.asarray(corner_radiance, float).reshape(-1, 3)
    count = np.bincount(vid, minlength=nverts).astype(float)
    out = sum_rows(vid, flat, nverts)
    return out / np.maximum(count, 1.0)[:, None]


def relative_rmse(values: np.ndarray, reference: np.ndarray, mask=None) -> float:
    """sqrt(mean((values - reference)²)) / mean(reference), RGB together, over ``mask``."""
    v = np.asarray(values, float)
    r = np.asarray(reference, float)
    if mask is not None:
        v, r = v[mask], r[mask]
    return float(np.sqrt(np.mean((v - r) ** 2)) / np.mean(r))


def reference_noise(runs: list[np.ndarray], mask=None) -> float:
    """Relative noise (same normalisation as ``relative_rmse``) of the mean of ``runs``.

    For two runs a, b: σ(one run) ≈ RMS(a - b) / √2, and of their mean σ / √2."""
    x = np.stack([np.asarray(r, float) for r in runs])
    if mask is not None:
        x = x[:, mask]
    k = len(x)
    if k < 2:
        return float("nan")
    var_one = np.var(x, axis=0, ddof=1)  # per vertex and channel, one run
    return float(np.sqrt(np.mean(var_one) / k) / np.mean(x.mean(axis=0)))


def minus_noise(err: float, noise: float) -> float:
    """Error with the reference's own noise removed in quadrature (0 if below it)."""
    if not np.isfinite(noise):
        return err
    return float(np.sqrt(max(err * err - noise * noise, 0.0)))


def fit_cycles(samples, errors, seconds) -> dict:
    """error = c / √n (least squares in log space); times kept for ``cycles_time``;
    ``a``, ``b``: least-squares time = a + b n, for information."""
    n = np.asarray(samples, float)
    e = np.asarray(errors, float)
    t = np.asarray(seconds, float)
    ok = e > 0
    c = float(np.exp(np.mean(np.log(e[ok]) + 0.5 * np.log(n[ok])))) if ok.any() else float("nan")
    b, a = np.polyfit(n, t, 1) if len(n) >= 2 else (t[0] / n[0], 0.0)
    order = np.argsort(n)
    return {"c": c, "a": float(a), "b": float(b),
            "samples": n[order].tolist(), "seconds": t[order].tolist()}


def cycles_time(fit: dict, n: float) -> float:
    """Cycles time at ``n`` samples: piecewise linear in n through the measured runs; above
    them the last segment's slope (the marginal cost per sample), below them ∝ n."""
    ns, ts = np.asarray(fit["samples"]), np.asarray(fit["seconds"])
    if n <= ns[0]:
        return float(ts[0] * n / ns[0])
    if n <= ns[-1]:
        return float(np.interp(n, ns, ts))
    slope = (ts[-1] - ts[-2]) / (ns[-1] - ns[-2]) if len(ns) > 1 else 0.0
    if not slope > 0:
        slope = ts[-1] / ns[-1]
    return float(ts[-1] + slope * (n - ns[-1]))


def cycles_match(fit: dict, error: float) -> tuple[float, float]:
    """(samples, seconds) Cycles needs for ``error`` according to ``fit``."""
    if not error > 0:
        return float("inf"), float("inf")
    n = (fit["c"] / error) ** 2
    return float(n), cycles_time(fit, n)


def core_fingerprint() -> dict:
    """Which core was measured: git HEAD, whether radiosity_addon/ differs from it, and a
    hash of the working-tree core sources (the core is tuned while benchmarks run)."""
    h = hashlib.sha1()
    for f in sorted((REPO / "radiosity_addon" / "core").glob("*.py")):
        h.update(f.name.encode() + f.read_bytes())

    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=REPO, capture_output=True, text=True,
                                  timeout=30).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    return {"git_head": git("rev-parse", "--short", "HEAD"),
            "core_dirty": bool(git("status", "--porcelain", "--", "radiosity_addon/core")),
            "core_sha1": h.hexdigest()[:12]}


# --------------------------------------------------------------------------- scenes (bpy)


def _blender_version() -> str:
    import bpy

    return bpy.app.version_string.split(" ")[0]


def _scene_hash(sc) -> str:
    h = hashlib.sha1()
    for a in (sc.vertices, sc.triangles, sc.tri_material, sc.reflectance, sc.emission):
        h.update(np.ascontiguousarray(np.asarray(a, np.float64)).tobytes())
    for light in sc.lights:  # only sun lamps are carried (see save_scene)
        h.update(repr(light).encode())
    return h.hexdigest()[:10]


def load_scene(name: str):
    """(SceneInput, info) of a bench scene, extracted from Blender with ``extract_scene``."""
    import bpy

    from radiosity_addon.blender.extract import extract_scene

    spec = SCENES[name]
    if spec["blend"]:
        bpy.ops.wm.open_mainfile(filepath=str(REPO / spec["blend"]))
    else:
        sys.path.insert(0, str(REPO / "sample_blends"))
        import build_samples

        bpy.ops.wm.read_factory_settings(use_empty=True)
        build_samples.build(spec.get("builder", "cornell_box"), cuts=spec["cuts"])
    dg = bpy.context.evaluated_depsgraph_get()
    objs = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    ex = extract_scene(dg, objs)
    sc = ex.scene
    nv = len(sc.vertices)
    surface = np.full(nv, -1, np.int64)
    names = []
    for i, t in enumerate(ex.targets):
        surface[np.asarray(sc.triangles[t.triangles()]).reshape(-1)] = i
        names.append(t.object_name)
    emitting_tri = np.asarray(sc.emission)[np.asarray(sc.tri_material)].max(axis=1) > 0
    emitting = np.zeros(nv, bool)
    emitting[np.asarray(sc.triangles)[emitting_tri].reshape(-1)] = True
    info = {
        "vertices": nv,
        "triangles": len(sc.triangles),
        "surface": surface,
        "surface_names": names,
        "emitting": emitting,
        "edge": _edge_vertices(sc),
        "warnings": ex.warnings,
        "blender": _blender_version(),
        "hash": _scene_hash(sc),
    }
    return sc, info


def _edge_vertices(sc) -> np.ndarray:
    """Vertices on a mesh border or a crease: where one surface meets another."""
    t = np.asarray(sc.triangles, np.int64)
    v = np.asarray(sc.vertices, float)
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    uniq, cnt = np.unique(e, axis=0, return_counts=True)
    out = np.zeros(len(v), bool)
    out[uniq[cnt == 1].reshape(-1)] = True
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    acc = np.zeros((len(v), 3))
    np.add.at(acc, t.reshape(-1), np.repeat(n, 3, axis=0))
    cnt_v = np.bincount(t.reshape(-1), minlength=len(v))
    mean_len = np.linalg.norm(acc, axis=1) / np.maximum(cnt_v, 1)
    out |= mean_len < 0.999
    return out


def save_scene(sc, path: Path) -> None:
    if sc.environment is not None:
        raise NotImplementedError("the bench carries a uniform sky only, no environment map")
    np.savez(
        path,
        vertices=sc.vertices,
        triangles=sc.triangles,
        tri_material=sc.tri_material,
        reflectance=sc.reflectance,
        emission=sc.emission,
        tri_flags=sc.tri_flags if sc.tri_flags is not None else np.zeros(0, np.uint8),
        sky=np.asarray(sc.sky, float),
        corner_normals=(np.zeros(0) if sc.corner_normals is None
                        else np.asarray(sc.corner_normals, float)),
        **_suns_to_arrays(sc.lights),
    )


def _suns_to_arrays(lights) -> dict:
    from radiosity_addon.core.scene import SunLight

    if any(not isinstance(light, SunLight) for light in lights):
        raise NotImplementedError("the bench carries sun lamps only")
    return {
        "sun_direction": np.array([light.direction for light in lights], float).reshape(-1, 3),
        "sun_irradiance": np.array([light.irradiance for light in lights], float).reshape(-1, 3),
        "sun_angle": np.array([light.angle for light in lights], float),
    }


def read_scene(path: Path):
    from radiosity_addon.core.scene import SceneInput, SunLight

    d = np.load(path)
    flags = d["tri_flags"] if len(d["tri_flags"]) else None
    if len(d["vertices"]) == 0:
        raise ValueError(path)
    return SceneInput(
        vertices=d["vertices"],
        triangles=d["triangles"],
        tri_material=d["tri_material"],
        reflectance=d["reflectance"],
        emission=d["emission"],
        tri_flags=flags,
        sky=d["sky"],
        corner_normals=d["corner_normals"] if d["corner_normals"].size else None,
        lights=[SunLight(np.asarray(a), np.asarray(b), float(c))
                for a, b, c in zip(d["sun_direction"], d["sun_irradiance"], d["sun_angle"],
                                   strict=True)] if "sun_direction" in d else [],
    )


# --------------------------------------------------------------------------- Cycles runs


def cycles_run(name: str, sc, info: dict, samples: int, seed: int, cache: Path,
               log=print, timings: int = 1) -> dict:
    """One Cycles vertex bake, from the cache when it is there.  ``timings``: bake again
    (same seed, same result) until that many times are on record; ``seconds`` is their
    median, ``load`` the 1-minute load average after each."""
    from bench.cycles_reference import cycles_vertex_bake

    key = (f"cycles_{name}_cuts{SCENES[name]['cuts']}_blender{info['blender']}"
           f"_n{samples}_seed{seed}_{info['hash']}_v{REFERENCE_VERSION}.npz")
    path = cache / key
    colors, secs, bake_secs, loads = None, [], [], []
    if path.exists():
        d = np.load(path)
        colors = d["colors"]
        secs = d["seconds_all"].tolist() if "seconds_all" in d else [float(d["seconds"])]
        bake_secs = (d["bake_seconds_all"].tolist() if "bake_seconds_all" in d
                     else [float(d["bake_seconds"])])
        loads = (d["load_all"].tolist() if "load_all" in d
                 else [float(d["load_average"][0])] if "load_average" in d else [float("nan")])
    while colors is None or len(secs) < timings:
        log(f"  cycles {name}: {samples} samples, seed {seed} ({info['vertices']} vertices)"
            f" run {len(secs) + 1} ...")
        timing: dict = {}
        t0 = time.perf_counter()
        c = cycles_vertex_bake(sc, samples=samples, seed=seed, timing=timing)
        secs.append(time.perf_counter() - t0)
        bake_secs.append(timing["bake_seconds"])
        loads.append(os.getloadavg()[0])
        if colors is None:
            colors = c
        log(f"    {secs[-1]:.1f} s (bake call {bake_secs[-1]:.1f} s), load {loads[-1]:.1f}")
        cache.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, colors=colors, seconds=statistics.median(secs),
                 seconds_all=np.array(secs), bake_seconds=statistics.median(bake_secs),
                 bake_seconds_all=np.array(bake_secs), load_all=np.array(loads),
                 samples=samples, seed=seed)
        os.replace(tmp, path)
    return {"colors": colors, "seconds": statistics.median(secs),
            "bake_seconds": statistics.median(bake_secs), "seconds_all": secs, "load": loads}


# --------------------------------------------------------------------------- our bake (worker)


def _rss_kb() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def worker_bake(scene_path: str, preset_json: str, out_path: str, embree: bool) -> None:
    """In a fresh process: one bake, its time, CPU use and peak RSS (+ raw Embree rays/s)."""
    from dataclasses import asdict

    import embreex  # noqa: F401  (imported before the baseline, as the bake needs it)

    from radiosity_addon.core.job import bake
    from radiosity_addon.core.settings import BakeSettings

    sc = read_scene(Path(scene_path))
    settings = BakeSettings(**json.loads(preset_json))
    rss0 = _rss_kb()
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    res = bake(sc, settings)
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    stats = {k: (v if isinstance(v, str | int | float) else float(v))
             for k, v in res.stats.items()}
    out = {
        "wall_seconds": wall,
        "cpu_seconds": cpu,
        "cores_busy": cpu / wall,
        "rss_before_mb": rss0 / 1024,
        "peak_rss_mb": ru1.ru_maxrss / 1024,
        "stats": stats,
        "resolved_settings": asdict(settings),
        "core": core_fingerprint(),
    }
    if embree:
        out["embree"] = raw_embree(res.element_vertices, res.element_triangles)
        out["embree"].update(replayed_embree(sc, settings, int(res.stats["rays"])))
    np.save(out_path + ".npy", res.corner_radiance)
    with open(out_path, "w") as f:
        json.dump(out, f)


def raw_embree(vertices: np.ndarray, tris: np.ndarray, n: int = EMBREE_RAYS) -> dict:
    """Rays/s of embreex alone on the element mesh: random origins in the bounding box,
    uniform directions, 32k-ray chunks over a thread pool (the solver's chunking)."""

    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    v = np.asarray(vertices, float)
    lo, hi = v.min(0), v.max(0)
    center, scale = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    corners = ((v - center) / scale)[np.asarray(tris)]  # same normalisation as the core
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(corners, np.float32))
    rng = np.random.default_rng(7)
    lo_n, hi_n = (lo - center) / scale, (hi - center) / scale
    o = (lo_n + (hi_n - lo_n) * rng.random((n, 3))).astype(np.float32)
    d = rng.normal(size=(n, 3))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    far = np.full(n, 1e30, np.float32)
    chunk = 1 << 15
    slices = [slice(i, min(i + chunk, n)) for i in range(0, n, chunk)]

    def inter(s):
        r = scene.run(o[s], d[s], output=1)
        return int((r["primID"] >= 0).sum())

    def occl(s):
        return int((scene.run(o[s], d[s], dists=far[s].copy(), query="OCCLUDED") >= 0).sum())

    out = {"rays": n, "elements": len(tris)}
    threads = os.cpu_count() or 1
    for label, fn in (("intersect", inter), ("occluded", occl)):
        for nthreads in sorted({1, threads}):
            best, hits = _best_of_3(fn, slices, nthreads)
            out[f"{label}_{nthreads}t_mrays_s"] = n / best / 1e6
            out[f"{label}_hit_fraction"] = sum(hits) / n
    out["threads"] = threads
    return out


def _best_of_3(fn, jobs: list, nthreads: int) -> tuple[float, list]:
    """Shortest of 3 runs of ``fn`` over ``jobs`` (on one thread, or a pool of
    ``nthreads``) in seconds, and the last run's results."""
    from concurrent.futures import ThreadPoolExecutor

    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        if nthreads == 1:
            res = [fn(j) for j in jobs]
        else:
            with ThreadPoolExecutor(nthreads) as pool:
                res = list(pool.map(fn, jobs))
        best = min(best, time.perf_counter() - t0)
    return best, res


REPLAY_RAYS = 8_000_000  # at most about this many of a bake's rays are kept to replay


def replayed_embree(sc, settings, rays: int, keep_rays: int = REPLAY_RAYS) -> dict:
    """Rays/s of embreex alone on the bake's own rays: the bake is run again with every
    engine query recorded (each call kept with probability keep_rays / rays), then the
    recorded rays are cast again through the same Embree scenes with nothing around
    them, in the engines' 32k-ray chunks over a thread pool. Against this, the solver's
    rays/s is its overhead alone: random rays (raw_embree) are slower than a bake's,
    which start on surfaces and often escape.

    Each kind of query (intersect, ids only, occluded) is timed on its own, and the rates
    are combined with the bake's own count of each kind (of every call, kept or not):
    whole calls kept at random gave a mix, and so a rate, that moved by ±5 % between runs
    where a few large calls carry most of the rays."""

    import radiosity_addon.core.raycast as raycast
    from radiosity_addon.core.job import bake

    keep = min(1.0, keep_rays / max(rays, 1))
    rng = np.random.default_rng(0)
    calls = []
    baked = {"intersect": 0, "first_hit": 0, "occluded": 0}
    seen = set()
    lock = threading.Lock()  # the bake's workers query at once: += on a dict is not atomic

    def record(kind, engine, origins, dirs, tfar):
        # what the engine counts: rays bounded to nothing are not cast
        n = len(origins) if tfar is None else int(np.count_nonzero(np.asarray(tfar) > 0))
        with lock:
            baked[kind] += n
            first = kind not in seen  # every kind gets a rate of its own
            seen.add(kind)
            kept = rng.random() < keep or first
        if kept:
            calls.append((kind, engine._scene, np.array(origins, np.float32),
                          np.array(dirs, np.float32),
                          None if tfar is None else np.minimum(tfar, 1e30).astype(np.float32)))

    class Recording(raycast.RayEngine):
        """An Embree engine that keeps (a sample of) the queries it answers."""

        def __init__(self, *args, **kw):
            self.inner = raycast.EmbreeEngine(*args, **kw)
            self.name = self.inner.name

        @property
        def rays_cast(self):
            return self.inner.rays_cast

        def intersect(self, origins, dirs, tfar=None):
            record("intersect", self.inner, origins, dirs, tfar)
            return self.inner.intersect(origins, dirs, tfar)

        def first_hit(self, origins, dirs):
            record("first_hit", self.inner, origins, dirs, None)
            return self.inner.first_hit(origins, dirs)

        def occluded(self, origins, dirs, tfar):
            record("occluded", self.inner, origins, dirs, tfar)
            return self.inner.occluded(origins, dirs, tfar)

        def close(self):
            self.inner.close()

    bake(sc, settings, engine_factory=Recording)
    jobs, counts = [], {"intersect": 0, "first_hit": 0, "occluded": 0}
    chunk = raycast.CHUNK
    for kind, scene, o, d, tfar in calls:
        if tfar is not None:  # rays bounded to nothing are not cast (nor counted)
            cast = tfar > 0
            o, d, tfar = o[cast], d[cast], tfar[cast]
        counts[kind] += len(o)
        for i in range(0, len(o), chunk):
            jobs.append((kind, scene, o[i:i + chunk], d[i:i + chunk],
                         None if tfar is None else tfar[i:i + chunk]))

    def cast_one(job):
        kind, scene, o, d, tfar = job
        if kind == "occluded":
            scene.run(o, d, dists=tfar.copy(), query="OCCLUDED")
        elif kind == "first_hit":
            scene.run(o, d, output=0)
        else:
            scene.run(o, d, dists=None if tfar is None else tfar.copy(), output=1)

    out = {"replay_rays": sum(counts.values()), "replay_kinds": counts, "bake_kinds": baked}
    threads = os.cpu_count() or 1
    for nthreads in sorted({1, threads}):
        seconds = 0.0  # Embree alone on the bake's exact mix
        for kind, n in counts.items():
            mine = [j for j in jobs if j[0] == kind]
            if n and mine:
                rate = n / _best_of_3(cast_one, mine, nthreads)[0]
                out[f"replay_{nthreads}t_{kind}_mrays_s"] = rate / 1e6
                seconds += baked[kind] / rate
        out[f"replay_{nthreads}t_mrays_s"] = sum(baked.values()) / max(seconds, 1e-12) / 1e6
    return out


def run_ours(scene_path: Path, preset: dict, embree: bool, tmpdir: Path) -> dict:
    out = tmpdir / f"ours_{os.getpid()}_{time.monotonic_ns()}.json"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(scene_path),
           json.dumps(preset), str(out)] + (["--embree"] if embree else [])
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"bake worker failed:\n{proc.stderr[-3000:]}")
    with open(out) as f:
        r = json.load(f)
    r["corner_radiance"] = np.load(str(out) + ".npy")
    return r


# --------------------------------------------------------------------------- one scene


def _mask_stats(ours, ref, mask, mean_ref) -> dict:
    if not mask.any():
        return {"vertices": 0}
    d = ours[mask] - ref[mask]
    return {
        "vertices": int(mask.sum()),
        "rmse_rel": float(np.sqrt(np.mean(d**2)) / mean_ref),  # normalised by the global mean
        "rel_rmse_own": float(np.sqrt(np.mean(d**2)) / np.mean(ref[mask])),
        "bias_rgb_rel": (d.mean(axis=0) / np.maximum(ref[mask].mean(axis=0), 1e-30)).tolist(),
        "share_of_sq_error": float(np.sum(d**2)),
    }


def error_breakdown(ours, ref, info, mask) -> dict:
    """Where the error is: per surface (object) and edge vs. interior vertices."""
    mean_ref = float(np.mean(ref[mask]))
    out = {"surfaces": {}, "edge": {}, "interior": {}}
    total = float(np.sum((ours[mask] - ref[mask]) ** 2))
    for i, name in enumerate(info["surface_names"]):
        m = mask & (info["surface"] == i)
        if m.any():
            s = _mask_stats(ours, ref, m, mean_ref)
            s["share_of_sq_error"] /= max(total, 1e-300)
            out["surfaces"][name] = s
    for label, m in (("edge", mask & info["edge"]), ("interior", mask & ~info["edge"])):
        s = _mask_stats(ours, ref, m, mean_ref)
        if s["vertices"]:
            s["share_of_sq_error"] /= max(total, 1e-300)
        out[label] = s
    return out


def bench_scene(name: str, presets: dict, args, log=print) -> dict:
    cache = Path(args.cache)
    log(f"[{name}] extracting the scene")
    sc, info = load_scene(name)
    mask = ~info["emitting"]
    ref_samples, ref_seeds = REFERENCE[name]
    if args.ref_runs:
        ref_seeds = tuple(range(1, args.ref_runs + 1))
    # the cheap curve runs first: their times are the ones that go in the table
    curve_runs = [cycles_run(name, sc, info, n, CURVE_SEED, cache, log, args.cycles_timings)
                  for n in CYCLES_SAMPLES[name]]
    ref_runs = [cycles_run(name, sc, info, ref_samples, s, cache, log) for s in ref_seeds]
    ref = np.mean([r["colors"] for r in ref_runs], axis=0)
    noise = reference_noise([r["colors"] for r in ref_runs], mask)
    curve = []
    for n, r in zip(CYCLES_SAMPLES[name], curve_runs, strict=True):
        e = relative_rmse(r["colors"], ref, mask)
        curve.append({"samples": n, "seconds": r["seconds"], "bake_seconds": r["bake_seconds"],
                      "seconds_all": r["seconds_all"], "error": e,
                      "error_corr": minus_noise(e, noise), "load_average_after": r["load"]})
    result = {
        "scene": name,
        "cuts": SCENES[name]["cuts"],
        "vertices": info["vertices"],
        "compared_vertices": int(mask.sum()),
        "triangles": info["triangles"],
        "blender": info["blender"],
        "geometry_hash": info["hash"],
        "reference_version": REFERENCE_VERSION,
        "reference": {
            "samples_total": ref_samples * len(ref_seeds),
            "runs": [{"samples": ref_samples, "seed": s, "seconds": r["seconds"],
                      "load_average_after": r["load"]}
                     for s, r in zip(ref_seeds, ref_runs, strict=True)],
            "noise_rel": noise,
            "noise_rel_one_run": noise * np.sqrt(len(ref_seeds)),
            "mean_radiance": float(np.mean(ref[mask])),
        },
        "cycles": curve,
    }
    # error and time fits on the curve runs only (the long reference runs may share the
    # machine with other work and are not timed for the table)
    fit = fit_cycles([c["samples"] for c in curve], [c["error_corr"] for c in curve],
                     [c["seconds"] for c in curve])
    fit_raw = fit_cycles([c["samples"] for c in curve], [c["error"] for c in curve],
                         [c["seconds"] for c in curve])
    result["cycles_fit"] = fit
    if args.refs_only:
        return result

    scene_path = cache / f"scene_{name}_cuts{SCENES[name]['cuts']}_{info['hash']}.npz"
    cache.mkdir(parents=True, exist_ok=True)
    save_scene(sc, scene_path)
    ours = {}
    repeats = args.repeats or REPEATS[name]
    with tempfile.TemporaryDirectory() as td:
        for pname, preset in presets.items():
            runs = []
            for k in range(repeats):
                log(f"[{name}] radiosity bake '{pname}' run {k + 1}/{repeats}")
                runs.append(run_ours(scene_path, preset, embree=(k == 0 and pname == "default"
                                                                  and not args.quick),
                                     tmpdir=Path(td)))
                log(f"    {runs[-1]['wall_seconds']:.1f} s")
            first = runs[0]
            vals = vertex_values(first["corner_radiance"], sc.triangles, info["vertices"])
            errors = [relative_rmse(vertex_values(r["corner_radiance"], sc.triangles,
                                                  info["vertices"]), ref, mask) for r in runs]
            e = errors[0]
            e_corr = minus_noise(e, noise)
            st = first["stats"]
            t_med = statistics.median(r["wall_seconds"] for r in runs)
            n_match, t_match = cycles_match(fit, e_corr)
            n_match_raw, t_match_raw = cycles_match(fit_raw, e)
            cores = {json.dumps(r["core"], sort_keys=True) for r in runs}
            if len(cores) > 1:
                log(f"  warning: the core changed between the '{pname}' runs: {cores}")
            entry = {
                "settings": preset,
                "resolved_settings": first["resolved_settings"],
                "core": [json.loads(c) for c in sorted(cores)],
                "seconds_median": t_med,
                "seconds_runs": [r["wall_seconds"] for r in runs],
                "error": e,
                "error_corr": e_corr,
                "error_runs": errors,
                "elements": st.get("elements"),
                "patches": st.get("patches"),
                "shots": st.get("shots"),
                "rays": st.get("rays"),
                "shooting_rays": st.get("shooting_rays"),
                "gather_rays": st.get("gather_rays"),
                "shooting_seconds": st.get("shooting_seconds"),
                "gather_seconds": st.get("gather_seconds"),
                "mrays_per_s": st.get("rays", 0) / t_med / 1e6,
                "mrays_per_s_shooting": (st.get("shooting_rays", 0)
                                         / max(st.get("shooting_seconds", 0), 1e-9) / 1e6),
                "mrays_per_s_gather": (st.get("gather_rays", 0)
                                       / max(st.get("gather_seconds", 0), 1e-9) / 1e6),
                "peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in runs),
                "rss_before_bake_mb": statistics.median(r["rss_before_mb"] for r in runs),
                "cores_busy": statistics.median(r["cores_busy"] for r in runs),
                "stats": st,
                "cycles_samples_to_match": n_match,
                "cycles_seconds_to_match": t_match,
                "speedup_at_equal_error": t_match / t_med,
                "speedup_at_equal_error_raw": t_match_raw / t_med,
                "cycles_samples_to_match_raw": n_match_raw,
                "breakdown": error_breakdown(vals, ref, info, mask),
            }
            if "embree" in first:
                result["embree_raw"] = first["embree"]
                em = first["embree"]
                entry["fraction_of_raw_embree"] = (
                    entry["mrays_per_s"] / em[f"intersect_{em['threads']}t_mrays_s"])
                entry["fraction_of_replayed_embree"] = (
                    entry["mrays_per_s"] / em[f"replay_{em['threads']}t_mrays_s"])
            ours[pname] = entry
    result["radiosity"] = ours
    return result


# --------------------------------------------------------------------------- table + plot


def _fmt_t(s: float) -> str:
    if not np.isfinite(s):
        return "∞"
    return f"{s:.1f} s" if s < 600 else f"{s / 60:.1f} min"


def table(results: dict) -> str:
    lines = []
    for name, r in results.get("scenes", {}).items():
        ref = r["reference"]
        lines.append(
            f"### {name}: {TITLES.get(name, 'Cornell box')}, cuts {r['cuts']}, "
            f"{r['vertices']:,} vertices "
            f"({r['compared_vertices']:,} compared), Blender {r['blender']}")
        lines.append("")
        lines.append(
            f"Reference: Cycles {ref['samples_total']} samples "
            f"({len(ref['runs'])} × {ref['runs'][0]['samples']}, seeds "
            f"{', '.join(str(x['seed']) for x in ref['runs'])}); its own noise "
            f"{100 * ref['noise_rel']:.2f} % (relative RMSE); "
            "`err corr` = error with that noise removed in quadrature.")
        lines.append("")
        cores = sorted({f"{c['git_head']}{'+dirty ' + c['core_sha1'] if c['core_dirty'] else ''}"
                        for o in r.get("radiosity", {}).values() for c in o.get("core", [])})
        if cores:
            lines.append(f"Core measured: {', '.join(cores)}.")
            lines.append("")
        lines.append("| renderer | time | err | err corr | elements | patches | shots | rays "
                     "| Mrays/s | peak RSS | cores busy |")
        lines.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
                     "| ---: |")
        for pname, o in r.get("radiosity", {}).items():
            lines.append(
                f"| Radiosity Bake {pname} | {_fmt_t(o['seconds_median'])} "
                f"| {100 * o['error']:.2f} % | {100 * o['error_corr']:.2f} % "
                f"| {o['elements']:,} | {o['patches']:,} | {o['shots']:,} | {o['rays']:,} "
                f"| {o['mrays_per_s']:.2f} | {o['peak_rss_mb']:.0f} MB "
                f"| {o['cores_busy']:.2f} |")
        for c in r["cycles"]:
            lines.append(
                f"| Cycles {c['samples']} spp | {_fmt_t(c['seconds'])} | {100 * c['error']:.2f} % "
                f"| {100 * c['error_corr']:.2f} % | | | | | | | |")
        lines.append("")
        f = r["cycles_fit"]
        lines.append(f"Cycles fit: error = {100 * f['c']:.1f} % / √spp (on `err corr`); time at "
                     "n spp interpolated linearly in n between the runs, beyond them with the "
                     f"last segment's slope (least squares: {f['a']:.1f} s + "
                     f"{1000 * f['b']:.0f} ms × spp).")
        lines.append("")
        if r.get("radiosity"):
            lines.append("| Radiosity Bake | Cycles spp for equal error | Cycles time | "
                         "**time ratio at equal error** |")
            lines.append("| --- | ---: | ---: | ---: |")
            for pname, o in r["radiosity"].items():
                lines.append(
                    f"| {pname} | {o['cycles_samples_to_match']:.0f} "
                    f"| {_fmt_t(o['cycles_seconds_to_match'])} "
                    f"| **{o['speedup_at_equal_error']:.1f}×** |")
            lines.append("")
        em = r.get("embree_raw")
        if em:
            th = em["threads"]
            o = r["radiosity"]["default"]
            kinds = em.get("bake_kinds") or em.get("replay_kinds", {})
            mix = ", ".join(f"{100 * v / max(sum(kinds.values()), 1):.0f} % {k}"
                            for k, v in kinds.items())
            lines.append(
                f"Solver (default): {o['mrays_per_s']:.2f} Mrays/s over the whole bake; "
                f"shooting {o['mrays_per_s_shooting']:.2f}, final gather "
                f"{o['mrays_per_s_gather']:.2f}. Embreex alone on the bake's own rays "
                f"(replayed, {mix}): {em.get(f'replay_{th}t_mrays_s', float('nan')):.2f} "
                f"Mrays/s on {th} threads ({em.get('replay_1t_mrays_s', float('nan')):.2f} "
                f"on 1), so the solver runs at "
                f"**{100 * o.get('fraction_of_replayed_embree', float('nan')):.0f} %** of it. "
                f"On random rays in the bounding box of the {em['elements']:,}-element mesh "
                f"embreex does {em[f'intersect_{th}t_mrays_s']:.2f} Mrays/s intersect "
                f"({em['intersect_1t_mrays_s']:.2f} on 1), "
                f"{em[f'occluded_{th}t_mrays_s']:.2f} occluded: the solver is "
                f"{100 * o['fraction_of_raw_embree']:.0f} % of that intersect figure.")
            lines.append("")
    return "\n".join(lines)


FONT = {  # 5×7 bitmap glyphs, rows top to bottom, 5 bits each (MSB left)
    "0": "0E 11 13 15 19 11 0E", "1": "04 0C 04 04 04 04 0E", "2": "0E 11 01 02 04 08 1F",
    "3": "1F 02 04 02 01 11 0E", "4": "02 06 0A 12 1F 02 02", "5": "1F 10 1E 01 01 11 0E",
    "6": "06 08 10 1E 11 11 0E", "7": "1F 01 02 04 08 08 08", "8": "0E 11 11 0E 11 11 0E",
    "9": "0E 11 11 0F 01 02 0C", ".": "00 00 00 00 00 0C 0C", "%": "18 19 02 04 08 13 03",
    "(": "02 04 08 08 08 04 02", ")": "08 04 02 02 02 04 08", "-": "00 00 00 1F 00 00 00",
    ",": "00 00 00 00 0C 04 08", "/": "00 01 02 04 08 10 00", " ": "00 00 00 00 00 00 00",
    ":": "00 0C 0C 00 0C 0C 00", "=": "00 00 1F 00 1F 00 00", "x": "00 00 11 0A 04 0A 11",
    "A": "0E 11 11 1F 11 11 11", "B": "1E 11 11 1E 11 11 1E", "C": "0E 11 10 10 10 11 0E",
    "D": "1E 11 11 11 11 11 1E", "E": "1F 10 10 1E 10 10 1F", "F": "1F 10 10 1E 10 10 10",
    "G": "0E 11 10 17 11 11 0F", "H": "11 11 11 1F 11 11 11", "I": "0E 04 04 04 04 04 0E",
    "K": "11 12 14 18 14 12 11", "L": "10 10 10 10 10 10 1F", "M": "11 1B 15 15 11 11 11",
    "N": "11 11 19 15 13 11 11", "O": "0E 11 11 11 11 11 0E", "P": "1E 11 11 1E 10 10 10",
    "R": "1E 11 11 1E 14 12 11", "S": "0F 10 10 0E 01 01 1E", "T": "1F 04 04 04 04 04 04",
    "U": "11 11 11 11 11 11 0E", "V": "11 11 11 11 11 0A 04", "W": "11 11 11 15 15 15 0A",
    "Y": "11 11 0A 04 04 04 04", "Z": "1F 01 02 04 08 10 1F", "Q": "0E 11 11 11 15 12 0D",
    "J": "07 02 02 02 02 12 0C", "X": "11 11 0A 04 0A 11 11",
}


class Canvas:
    """RGB raster with lines, markers and 5×7 text, written as PNG (zlib, no matplotlib)."""

    def __init__(self, w: int, h: int) -> None:
        self.w, self.h = w, h
        self.px = np.full((h, w, 3), 255, np.uint8)

    def dot(self, x, y, color, r=1):
        x, y = int(round(x)), int(round(y))
        self.px[max(y - r, 0):max(min(y + r + 1, self.h), 0),
                max(x - r, 0):max(min(x + r + 1, self.w), 0)] = color

    def line(self, x0, y0, x1, y1, color, width=1, dash=0):
        n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
        for i in range(n):
            if dash and (i // dash) % 2:
                continue
            f = i / max(n - 1, 1)
            self.dot(x0 + (x1 - x0) * f, y0 + (y1 - y0) * f, color, width // 2)

    def marker(self, x, y, color, kind="o", r=4):
        if kind == "o":
            for a in np.linspace(0, 2 * np.pi, 40):
                self.dot(x + r * np.cos(a), y + r * np.sin(a), color, 1)
        elif kind == "s":
            self.px[int(y) - r:int(y) + r + 1, int(x) - r:int(x) + r + 1] = color
        else:  # diamond
            for k in range(-r, r + 1):
                self.line(x - (r - abs(k)), y + k, x + (r - abs(k)), y + k, color)

    def text(self, x, y, s, color=(0, 0, 0), scale=2, anchor="left"):
        width = len(s) * 6 * scale
        if anchor == "center":
            x -= width / 2
        elif anchor == "right":
            x -= width
        for ch in s:
            glyph = FONT.get(ch, FONT.get(ch.upper(), FONT[" "]))
            for row, bits in enumerate(glyph.split()):
                b = int(bits, 16)
                for col in range(5):
                    if b & (1 << (4 - col)):
                        xx, yy = int(x + col * scale), int(y + row * scale)
                        self.px[yy:yy + scale, xx:xx + scale] = color
            x += 6 * scale

    def png(self, path: Path) -> None:
        import struct
        import zlib

        raw = b"".join(b"\x00" + self.px[y].tobytes() for y in range(self.h))

        def chunk(tag, data):
            c = struct.pack(">I", len(data)) + tag + data
            return c + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

        data = (b"\x89PNG\r\n\x1a\n"
                + chunk(b"IHDR", struct.pack(">IIBBBBB", self.w, self.h, 8, 2, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


def plot(results: dict, path: Path) -> None:
    """Log-log error (reference noise removed) vs. time: Cycles curves (circles, fit
    dashed), Radiosity Bake presets (squares = default, diamonds = high), a colour per
    scene."""
    scenes = results.get("scenes", {})
    pts = []
    for r in scenes.values():
        pts += [(c["seconds"], c["error_corr"]) for c in r["cycles"]]
        pts += [(o["seconds_median"], o["error_corr"]) for o in r.get("radiosity", {}).values()]
    pts = [p for p in pts if p[0] > 0 and p[1] > 0]
    if not pts:
        return
    t = np.array([p[0] for p in pts])
    e = np.array([p[1] for p in pts])
    lt0, lt1 = np.floor(np.log10(t.min())), np.ceil(np.log10(t.max()))
    le0, le1 = np.floor(np.log10(e.min() * 0.8)), np.ceil(np.log10(e.max() * 1.2))
    W, H, L, R, T, B = 900, 620, 110, 30, 60, 80
    cv = Canvas(W, H)

    def X(s):
        return L + (np.log10(s) - lt0) / (lt1 - lt0) * (W - L - R)

    def Y(err):
        return T + (le1 - np.log10(err)) / (le1 - le0) * (H - T - B)

    grey, black = (215, 215, 215), (0, 0, 0)
    for k in range(int(lt0), int(lt1) + 1):
        for m in (1, 2, 5):
            v = m * 10.0**k
            if 10**lt0 <= v <= 10**lt1:
                cv.line(X(v), T, X(v), H - B, grey)
                lab = f"{v:g}"
                cv.text(X(v), H - B + 10, lab, scale=2, anchor="center")
    for k in range(int(le0), int(le1) + 1):
        for m in (1, 2, 5):
            v = m * 10.0**k
            if 10**le0 <= v <= 10**le1:
                cv.line(L, Y(v), W - R, Y(v), grey)
                cv.text(L - 8, Y(v) - 7, f"{100 * v:g}%", scale=2, anchor="right")
    cv.line(L, T, L, H - B, black)
    cv.line(L, H - B, W - R, H - B, black)
    cv.text((L + W - R) / 2, H - 35, "TIME (S, LOG)", scale=2, anchor="center")
    cv.text(10, 14, "CORNELL BOX: RELATIVE RMSE VS CYCLES REFERENCE (LOG),", scale=2)
    cv.text(10, 34, "REFERENCE NOISE REMOVED IN QUADRATURE", scale=2)
    colors = [(200, 40, 40), (30, 90, 200), (30, 150, 60), (150, 60, 180)]
    ly = H - B - 60 - 20 * len(scenes)
    for i, (name, r) in enumerate(scenes.items()):
        col = colors[i % len(colors)]
        cyc = [c for c in sorted(r["cycles"], key=lambda c: c["samples"]) if c["error_corr"] > 0]
        for a, b in zip(cyc, cyc[1:], strict=False):
            cv.line(X(a["seconds"]), Y(a["error_corr"]), X(b["seconds"]), Y(b["error_corr"]),
                    col, 3)
        f = r["cycles_fit"]
        ns = np.geomspace(f["samples"][0] / 4, f["samples"][-1] * 64, 80)
        ts = np.array([cycles_time(f, x) for x in ns])
        es = f["c"] / np.sqrt(ns)
        for j in range(len(ns) - 1):
            inside = (10**lt0 <= ts[j] and ts[j + 1] <= 10**lt1
                      and 10**le0 <= es[j + 1] and es[j] <= 10**le1)
            if inside:
                cv.line(X(ts[j]), Y(es[j]), X(ts[j + 1]), Y(es[j + 1]), col, 1, dash=4)
        for c in cyc:
            cv.marker(X(c["seconds"]), Y(c["error_corr"]), col, "o")
            cv.text(X(c["seconds"]) + 8, Y(c["error_corr"]) + 6, f"{c['samples']}", col,
                    scale=1)
        for pname, o in r.get("radiosity", {}).items():
            if o["error_corr"] > 0:
                cv.marker(X(o["seconds_median"]), Y(o["error_corr"]), col,
                          "s" if pname == "default" else "d", 6)
        cv.text(L + 12, ly, f"{name.upper()}: {r['vertices']} VERTICES", col, scale=2)
        ly += 20
    ly = H - B - 50
    cv.text(L + 12, ly, "CIRCLES: CYCLES (SPP), DASHED: ERROR = C/SQRT(SPP)", scale=2)
    cv.text(L + 12, ly + 20, "SQUARE: RADIOSITY DEFAULT, DIAMOND: HIGH", scale=2)
    cv.png(path)


# --------------------------------------------------------------------------- profile


def profile_bake(name: str, preset: str) -> int:
    """cProfile of one bake (main thread; Embree runs in pool threads, so ray time shows
    up as waiting in ``raycast._map``)."""
    import cProfile
    import io
    import pstats

    from radiosity_addon.core.job import bake
    from radiosity_addon.core.settings import BakeSettings

    sc, _info = load_scene(name)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    res = bake(sc, BakeSettings(**PRESETS[preset]))
    prof.disable()
    wall = time.perf_counter() - t0
    buf = io.StringIO()
    buf.write(f"cProfile: scene {name}, preset {preset}, {wall:.1f} s wall, "
              f"stats {json.dumps({k: v for k, v in res.stats.items()}, default=str)}\n\n")
    for key in ("tottime", "cumulative"):
        pstats.Stats(prof, stream=buf).strip_dirs().sort_stats(key).print_stats(30)
    path = REPO / "bench" / f"profile_{name}_{preset}.txt"
    path.write_text(buf.getvalue())
    print(buf.getvalue()[:6000])
    print(f"wrote {path}")
    return 0


# --------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="small,dense,room",
                    help="comma-separated: small, dense, room")
    ap.add_argument("--quick", action="store_true",
                    help="tiny scene (cuts 4), few samples, cheap settings: a smoke run")
    ap.add_argument("--refs-only", action="store_true", help="only the Cycles runs")
    ap.add_argument("--repeats", type=int, default=0, help="bakes per preset (median)")
    ap.add_argument("--ref-runs", type=int, default=0,
                    help="reference = mean of this many runs (seeds 1..N) instead of REFERENCE")
    ap.add_argument("--cycles-timings", type=int, default=1,
                    help="time each Cycles curve run this often (median; cached)")
    ap.add_argument("--cache", default=str(CACHE))
    ap.add_argument("--out", default=None, help="directory for results.json, table, plot "
                                                "(default: bench/ and docs/)")
    ap.add_argument("--profile", metavar="PRESET", default=None,
                    help="cProfile one bake of the first --scenes scene with PRESET and write "
                         "bench/profile_<scene>_<preset>.txt (no benchmark)")
    ap.add_argument("--report-only", action="store_true",
                    help="rewrite the table and plot from the existing results.json")
    ap.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--embree", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker_bake(*args.worker, embree=args.embree)
        return 0

    if args.profile:
        name = args.scenes.split(",")[0].strip()
        return profile_bake(name, args.profile)
    if args.quick:
        names, presets = ["tiny"], QUICK_PRESETS
    else:
        names, presets = [s.strip() for s in args.scenes.split(",") if s.strip()], PRESETS
    if args.out:
        out_dir = Path(args.out)
        results_path, plot_path = out_dir / "results.json", out_dir / "bench_error_vs_time.png"
    else:
        results_path, plot_path = RESULTS, PLOT
    results_path.parent.mkdir(parents=True, exist_ok=True)
    results = {"scenes": {}}
    if results_path.exists():
        try:
            results = json.loads(results_path.read_text())
        except json.JSONDecodeError:
            pass
    results.setdefault("scenes", {})
    for name in [] if args.report_only else names:
        r = bench_scene(name, presets, args)
        old = results["scenes"].get(name, {})
        if args.refs_only and "radiosity" in old:
            continue
        results["scenes"][name] = r
    import bpy

    results["machine"] = results.get("machine", {}) if args.report_only else {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "blender": bpy.app.version_string,
        "presets": PRESETS if not args.quick else QUICK_PRESETS,
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "load_average_at_end": os.getloadavg(),
    }
    results_path.write_text(json.dumps(results, indent=1, default=float))
    text = table(results)
    (results_path.parent / "results.md").write_text(text + "\n")
    print(text)
    plot(results, plot_path)
    print(f"wrote {results_path}, {results_path.parent / 'results.md'}, {plot_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
