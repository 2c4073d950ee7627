"""A million triangles: the level bench's village tiled n × n in the core, baked at defaults.

    .venv/bin/python bench/bench_million.py [--tiles 3] [--out bench/million.json]

Reads the village (built by bench_level.py into bench/cache), extracts it once through the
Blender layer, repeats its triangles, lights and materials n × n side by side (3 × 3:
1.05M triangles, 1,872 objects' worth) and runs ``BakeJob`` with default settings in this
process. Prints each stage's seconds, elements, output points, rays per point and the
peak resident memory the bake added (VmHWM, after the extraction). Time only on a quiet
machine. The quality at this scale is the level bench's (the same surfaces, the same
method); this bench is about time and memory.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.bench_level import CACHE, scene_file  # noqa: E402 - after the path is set


def tiled(scene, n: int, gap: float = 2.0):
    """``scene`` repeated n × n in x and y, ``gap`` metres apart; lights with it (suns
    and the sky once)."""
    from radiosity_addon.core.scene import SunLight

    v = np.asarray(scene.vertices, float)
    lo, hi = v.min(axis=0), v.max(axis=0)
    step = hi - lo + gap
    shifts = [np.array([i * step[0], j * step[1], 0.0]) for i in range(n) for j in range(n)]
    t = np.asarray(scene.triangles)
    k = len(shifts)

    def rep(a):
        return None if a is None else np.concatenate([a] * k)

    lights = [x for x in scene.lights if isinstance(x, SunLight)]
    for s in shifts:
        for x in scene.lights:
            if isinstance(x, SunLight):
                continue
            y = copy.copy(x)
            if hasattr(y, "position"):
                y.position = np.asarray(y.position, float) + s
            else:
                y.center = np.asarray(y.center, float) + s
            lights.append(y)
    if scene.texture is not None:
        raise SystemExit("the tiled bench expects plain materials")
    return replace(
        scene,
        vertices=np.concatenate([v + s for s in shifts]),
        triangles=np.concatenate([t + i * len(v) for i in range(k)]),
        tri_material=rep(np.asarray(scene.tri_material)),
        tri_flags=rep(scene.tri_flags),
        corner_normals=rep(scene.corner_normals),
        corner_reflectance=rep(scene.corner_reflectance),
        corner_emission=rep(scene.corner_emission),
        lights=lights,
    )


def peak_mb() -> float:
    from radiosity_addon.blender.memory import peak_bytes

    return (peak_bytes() or 0) / 2**20


def resident_mb() -> float:
    from radiosity_addon.blender.memory import resident_bytes

    return (resident_bytes() or 0) / 2**20


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiles", type=int, default=3, help="n: the village n × n times")
    ap.add_argument("--out", default=None, help="write the figures as JSON here")
    ap.add_argument("--threads", type=int, default=0)
    args = ap.parse_args(argv)

    import bpy

    from radiosity_addon.blender.extract import extract_scene
    from radiosity_addon.blender.scope import collect_objects
    from radiosity_addon.core.job import BakeJob
    from radiosity_addon.core.settings import BakeSettings

    bpy.ops.wm.open_mainfile(filepath=str(scene_file(CACHE)))
    dg = bpy.context.evaluated_depsgraph_get()
    ex = extract_scene(dg, collect_objects(bpy.context.scene))
    scene = tiled(ex.scene, args.tiles)
    del ex
    objects = args.tiles**2 * sum(o.type == "MESH" for o in bpy.data.objects)
    before = resident_mb()
    t0 = time.perf_counter()
    job = BakeJob(scene, BakeSettings(threads=args.threads))
    stage = job.stage
    while not job.step(1.0):
        if job.stage != stage:  # live, so a long run shows where it is
            print(f"{time.perf_counter() - t0:7.1f} s  {job.stage}  "
                  f"peak {peak_mb() - before:.0f} MB", file=sys.stderr, flush=True)
            stage = job.stage
    wall = time.perf_counter() - t0
    st = job.result().stats
    stages = {k[len("seconds_"):]: round(v, 1) for k, v in st.items()
              if k.startswith("seconds_")}
    out = {
        "tiles": args.tiles, "objects": objects, "triangles": len(scene.triangles),
        "lights": len(scene.lights), "elements": st["elements"],
        "estimated_elements": st["estimated_elements"], "output_points": st["samples"],
        "seconds": round(wall, 1), "stages": stages,
        "rays_per_point_mean": round(st.get("rays_per_point_mean", 0)),
        "rays_per_point_p95": round(st.get("rays_per_point_p95", 0)),
        "peak_mb": round(peak_mb()), "resident_before_mb": round(before),
        "added_peak_mb": round(peak_mb() - before),
        "estimated_mb": round(st["estimated_bytes"] / 2**20),
        "load": os.getloadavg()[0], "cpu": os.cpu_count(),
    }
    print(json.dumps(out, indent=1))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
