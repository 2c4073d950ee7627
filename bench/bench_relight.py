"""Relight's update rate: how often a strength or tint change rewrites the output on a
generated 60k-vertex scene (issue #17 asks for at least 30 a second).

    .venv/bin/python bench/bench_relight.py [--vertices 60000] [--groups 4] [--meshes 4]

The scene is ``--meshes`` grids with ``--vertices`` in all, each holding a float layer
per light group plus the light in no group (random values: Relight's cost does not
depend on them) and the output attribute. Each update is what the panel does: one
property assignment, whose update callback mixes the cached layers and writes every
mesh (the first one also reads the layers into the cache, timed apart).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import bpy  # noqa: E402

import radiosity_addon  # noqa: E402
from radiosity_addon.blender import light_groups, relight  # noqa: E402

ATTR = "RadiosityBake"


def build(vertices: int, groups: int, meshes: int) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    side = max(2, round(math.sqrt(vertices / meshes)))
    names = [f"Group{i}" for i in range(groups)] + [light_groups.NO_GROUP]
    rng = np.random.default_rng(1)
    for m in range(meshes):
        bpy.ops.mesh.primitive_grid_add(x_subdivisions=side - 1, y_subdivisions=side - 1,
                                        size=2.0, location=(3.0 * m, 0, 0))
        me = bpy.context.object.data
        n = len(me.loops)
        for attr in [ATTR] + [light_groups.layer_name(ATTR, g) for g in names]:
            a = me.color_attributes.new(attr, "FLOAT_COLOR", "CORNER")
            a.data.foreach_set("color", rng.random(n * 4, np.float32))
    relight.set_groups(bpy.context.scene, ATTR,
                       [(g, light_groups.layer_name(ATTR, g)) for g in names])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=60_000)
    ap.add_argument("--groups", type=int, default=4, help="light groups (+ no group)")
    ap.add_argument("--meshes", type=int, default=4)
    ap.add_argument("--updates", type=int, default=200)
    args = ap.parse_args()
    radiosity_addon.register()
    build(args.vertices, args.groups, args.meshes)
    scene = bpy.context.scene
    verts = sum(len(m.vertices) for m in bpy.data.meshes)
    loops = sum(len(m.loops) for m in bpy.data.meshes)
    items = scene.radiosity.relight_groups
    t0 = time.perf_counter()
    items[0].strength = 0.5  # first change: reads the layers into the cache
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for i in range(args.updates):
        item = items[i % len(items)]
        if i % 2:
            item.tint = (1.0, 0.5 + 0.5 * (i % 7) / 7, 1.0)
        else:
            item.strength = 0.25 + (i % 9) / 4
    dt = time.perf_counter() - t0
    print(f"{verts:,} vertices, {loops:,} corners, {len(bpy.data.meshes)} meshes, "
          f"{len(items)} layers: first update {1000 * first:.1f} ms (reads the layers), "
          f"then {args.updates / dt:.0f} updates per second "
          f"({1000 * dt / args.updates:.2f} ms each)")
    radiosity_addon.unregister()


if __name__ == "__main__":
    main()
