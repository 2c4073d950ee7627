"""A game-level scene for the benchmark: a village square (issue #16's target).

    .venv/bin/python bench/level_scene.py OUT.blend            # build and save
    .venv/bin/python bench/level_scene.py OUT.blend --describe # ... and print what it holds

What it holds (metres, z up; every choice from fixed numbers or a seeded generator, so
every run builds the same file):

* ``paving``: the square, a closed 80 × 80 × 0.3 m slab (its top cut into 0.7 m cells);
* 24 ``houses`` (plastered boxes, 6 per side of the square, 0.6 m cells) and their
  pitched ``roofs`` (closed prisms with overhanging eaves);
* a colonnade: 16 ``pillars`` (16-sided, flat-shaded, single-user meshes) under a slab
  roof (kind ``roofs``);
* 96 ``crates`` in 12 stacks, all linked duplicates of ONE mesh, and 24 ``barrels``
  (flat-shaded bulging 16-sided cylinders) sharing two meshes;
* garden ``walls`` between the houses;
* a smooth-shaded ``fountain`` (basin ring and column, sharp rims by angle);
* light: a sun (2°), a uniform pale-blue world of strength 1, 4 point lanterns, 2 spot
  lights on the fountain and 2 area lights under the colonnade.

Materials are Principled BSDFs with a plain Base Color and Specular IOR Level 0 (purely
diffuse, so a Cycles bake and a diffuse-only bake transport the same light). Faceted
meshes are flat-shaded explicitly: a mesh made through the API is smooth-shaded.
Every object has ``obj["bench_kind"]`` (the kinds above) for the per-kind breakdown.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import bpy
import numpy as np

SEED = 16  # issue #16
SLAB = 40.0  # the square spans -SLAB..SLAB in x and y
KINDS = ("paving", "houses", "roofs", "walls", "crates", "barrels", "pillars", "fountain")
SKY = (0.55, 0.7, 0.95)  # world colour (strength 1)
# how much of the level: the full one, and a small one for smoke runs (same lights)
FULL = {"per_side": 6, "stacks": 12, "barrel_groups": 6, "pillars": 8, "paving_cell": 0.7,
        "cell": 0.6}
SMALL = {"per_side": 2, "stacks": 2, "barrel_groups": 1, "pillars": 3, "paving_cell": 2.0,
         "cell": 1.5}


# --------------------------------------------------------------------------- geometry


class Parts:
    """Polygons in local coordinates; vertices closer than ``tol`` are merged, so faces
    built on the same edge with the same cuts make a watertight mesh."""

    def __init__(self, tol: float = 1e-6):
        self.points: list[np.ndarray] = []
        self.faces: list[list[int]] = []
        self.count = 0
        self.tol = tol

    def add(self, pts: np.ndarray, faces) -> None:
        pts = np.asarray(pts, float).reshape(-1, 3)
        self.points.append(pts)
        self.faces += [[self.count + i for i in f] for f in faces]
        self.count += len(pts)

    def grid(self, c0, c1, c3, nu: int, nv: int) -> None:
        """Parallelogram c0 + u (c1 - c0) + v (c3 - c0) cut nu × nv; normal (c1-c0)×(c3-c0)."""
        c0, c1, c3 = (np.asarray(c, float) for c in (c0, c1, c3))
        u = np.linspace(0.0, 1.0, nu + 1)
        v = np.linspace(0.0, 1.0, nv + 1)
        pts = (c0 + u[None, :, None] * (c1 - c0) + v[:, None, None] * (c3 - c0)).reshape(-1, 3)
        w = nu + 1
        faces = [[j * w + i, j * w + i + 1, (j + 1) * w + i + 1, (j + 1) * w + i]
                 for j in range(nv) for i in range(nu)]
        self.add(pts, faces)

    def mesh_arrays(self) -> tuple[np.ndarray, list[tuple[int, ...]]]:
        pts = np.concatenate(self.points)
        keys = np.round(pts / self.tol).astype(np.int64)
        _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        order = np.argsort(first)  # vertices in the order they were first made
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        verts = pts[first[order]]
        remap = rank[inverse.reshape(-1)]
        faces = []
        for f in self.faces:
            g = [int(remap[i]) for i in f]
            faces.append(tuple(x for k, x in enumerate(g) if x != g[k - 1]))
        return verts, faces


def cuts(length: float, cell: float) -> int:
    return max(1, int(math.ceil(length / cell - 1e-9)))


def box(lo, hi, cell: float) -> Parts:
    """Closed axis-aligned box, each side cut into cells of at most ``cell``."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    nx, ny, nz = cuts(x1 - x0, cell), cuts(y1 - y0, cell), cuts(z1 - z0, cell)
    p = Parts()
    p.grid((x0, y0, z1), (x1, y0, z1), (x0, y1, z1), nx, ny)  # top, +z
    p.grid((x0, y0, z0), (x0, y1, z0), (x1, y0, z0), ny, nx)  # bottom, -z
    p.grid((x0, y0, z0), (x1, y0, z0), (x0, y0, z1), nx, nz)  # -y
    p.grid((x1, y1, z0), (x0, y1, z0), (x1, y1, z1), nx, nz)  # +y
    p.grid((x0, y1, z0), (x0, y0, z0), (x0, y1, z1), ny, nz)  # -x
    p.grid((x1, y0, z0), (x1, y1, z0), (x1, y0, z1), ny, nz)  # +x
    return p


def slab(x0, x1, y0, y1, z0, z1, cell: float) -> Parts:
    """Closed slab whose top alone is cut into cells (the sides are triangle fans down to
    the bottom's four corners): the paving, without a hidden fine grid underneath."""
    nx, ny = cuts(x1 - x0, cell), cuts(y1 - y0, cell)
    p = Parts()
    p.grid((x0, y0, z1), (x1, y0, z1), (x0, y1, z1), nx, ny)
    p.add([(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)], [[0, 1, 2, 3]])
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2])
    for a, b, n in (((x0, y0), (x1, y0), nx), ((x1, y0), (x1, y1), ny),
                    ((x1, y1), (x0, y1), nx), ((x0, y1), (x0, y0), ny)):
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        top = np.c_[(1 - t) * a[0] + t * b[0], (1 - t) * a[1] + t * b[1], np.full(n + 1, z1)]
        pts = np.vstack([top, [(a[0], a[1], z0), (b[0], b[1], z0)]])
        b0, b1 = n + 1, n + 2
        tris = [[b0, i, i + 1] for i in range(n)] + [[b0, n, b1]]
        out = ((np.array([*a, 0.0]) + np.array([*b, 0.0])) / 2 - centre) * (1, 1, 0)
        if np.dot(np.cross(pts[1] - pts[b0], pts[2] - pts[b0]), out) < 0:
            tris = [f[::-1] for f in tris]
        p.add(pts, tris)
    return p


def prism_roof(x0, x1, y0, y1, z, rise, cell: float) -> Parts:
    """Closed pitched roof: ridge along x at the middle of y0..y1, ``rise`` above the
    eaves at height z; slopes cut into cells, gables in strips, flat bottom."""
    ym = 0.5 * (y0 + y1)
    slope = math.hypot(ym - y0, rise)
    nu, nv = cuts(x1 - x0, cell), cuts(slope, cell)
    p = Parts()
    p.grid((x0, y0, z), (x1, y0, z), (x0, ym, z + rise), nu, nv)  # front slope (-y)
    p.grid((x1, y1, z), (x0, y1, z), (x1, ym, z + rise), nu, nv)  # back slope (+y)
    xs = np.linspace(x0, x1, nu + 1)
    p.add([(x, y, z) for x in xs for y in (y0, y1)],  # bottom: strips across y, -z
          [[2 * i, 2 * i + 1, 2 * i + 3, 2 * i + 2] for i in range(nu)])
    t = np.linspace(0.0, 1.0, nv + 1)
    for x, sign in ((x0, 1), (x1, -1)):  # gables, -x then +x
        left = [(x, y0 + s * (ym - y0), z + s * rise) for s in t]
        right = [(x, y1 - s * (y1 - ym), z + s * rise) for s in t]
        pts = left[:-1] + right[:-1] + [left[-1]]
        top = len(pts) - 1
        faces = []
        for k in range(nv):
            a, b = k, nv + k
            c = top if k == nv - 1 else nv + k + 1
            d = top if k == nv - 1 else k + 1
            f = [a, d, c, b] if k < nv - 1 else [a, top, b]
            faces.append(f if sign > 0 else f[::-1])
        p.add(pts, faces)
    return p


def cylinder(radii, heights, sides: int = 16) -> Parts:
    """Closed cylinder of rings (radius ``radii[k]`` at height ``heights[k]``), n-gon caps."""
    a = 2.0 * math.pi * np.arange(sides) / sides
    rings = [np.stack([r * np.cos(a), r * np.sin(a), np.full(sides, h)], axis=1)
             for r, h in zip(radii, heights, strict=True)]
    pts = np.concatenate(rings)
    n = len(rings)
    faces = [[k * sides + i, k * sides + (i + 1) % sides,
              (k + 1) * sides + (i + 1) % sides, (k + 1) * sides + i]
             for k in range(n - 1) for i in range(sides)]
    faces.append(list(range(sides))[::-1])  # bottom, -z
    faces.append([(n - 1) * sides + i for i in range(sides)])  # top, +z
    p = Parts()
    p.add(pts, faces)
    return p


def ring(r_in: float, r_out: float, h: float, sides: int, rows: int) -> Parts:
    """Closed annular wall (a fountain basin): outer and inner sides, top and bottom."""
    a = 2.0 * math.pi * np.arange(sides) / sides
    ca, sa = np.cos(a), np.sin(a)
    zs = np.linspace(0.0, h, rows + 1)
    p = Parts()
    for r, outward in ((r_out, True), (r_in, False)):
        pts = np.concatenate([np.stack([r * ca, r * sa, np.full(sides, z)], 1) for z in zs])
        faces = []
        for k in range(rows):
            for i in range(sides):
                f = [k * sides + i, k * sides + (i + 1) % sides,
                     (k + 1) * sides + (i + 1) % sides, (k + 1) * sides + i]
                faces.append(f if outward else f[::-1])
        p.add(pts, faces)
    for z, up in ((h, True), (0.0, False)):
        pts = np.concatenate([np.stack([r_in * ca, r_in * sa, np.full(sides, z)], 1),
                              np.stack([r_out * ca, r_out * sa, np.full(sides, z)], 1)])
        faces = []
        for i in range(sides):
            j = (i + 1) % sides
            f = [i, sides + i, sides + j, j]  # inner -> outer, counter-clockwise: +z
            faces.append(f if up else f[::-1])
        p.add(pts, faces)
    return p


def closed(faces) -> bool:
    """Every edge used by exactly two faces."""
    count: dict = {}
    for f in faces:
        for k in range(len(f)):
            e = (min(f[k - 1], f[k]), max(f[k - 1], f[k]))
            count[e] = count.get(e, 0) + 1
    return all(c == 2 for c in count.values())


# --------------------------------------------------------------------------- Blender


def _tree(idblock):
    if bpy.app.version < (5, 0, 0) and not idblock.use_nodes:
        idblock.use_nodes = True
    nt = idblock.node_tree
    nt.nodes.clear()
    return nt


def material(name: str, rgb) -> bpy.types.Material:
    """Principled BSDF, Base Color = albedo, Specular IOR Level 0: purely diffuse."""
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = (*rgb, 1.0)
    nt = _tree(mat)
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return mat


def mesh(name: str, parts: Parts, mat, shading: str = "FLAT") -> bpy.types.Mesh:
    """A closed mesh from ``parts``; ``shading`` FLAT (faceted) or SMOOTH (sharp rims by
    angle), as a user would shade it."""
    verts, faces = parts.mesh_arrays()
    if not closed(faces):
        raise RuntimeError(f"mesh {name} is not closed")
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts.tolist(), [], faces)
    me.validate()
    if shading == "FLAT":
        me.shade_flat()
    else:
        me.shade_smooth()
        me.set_sharp_from_angle(angle=math.radians(35.0))
    me.materials.append(mat)
    me.update()
    return me


def place(name: str, me, kind: str, location=(0.0, 0.0, 0.0), yaw: float = 0.0):
    obj = bpy.data.objects.new(name, me)
    obj.location = location
    obj.rotation_euler = (0.0, 0.0, yaw)
    obj["bench_kind"] = kind
    bpy.context.scene.collection.objects.link(obj)
    return obj


def light(name: str, kind: str, location, energy: float, color=(1.0, 1.0, 1.0),
          target=None, **props):
    from mathutils import Vector

    data = bpy.data.lights.new(name, kind)
    data.energy = energy
    data.color = color
    for k, v in props.items():
        setattr(data, k, v)
    obj = bpy.data.objects.new(name, data)
    obj.location = location
    if target is not None:  # the lamp shines along its -Z
        obj.rotation_euler = (Vector(target) - Vector(location)).to_track_quat("-Z", "Y").to_euler()
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _clear() -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for coll in ("objects", "meshes", "materials", "lights", "worlds", "cameras"):
        ids = list(getattr(bpy.data, coll))
        if ids:
            bpy.data.batch_remove(ids)


def build(small: bool = False) -> None:
    """Build the village square (``small``: a few of each kind, coarser cells) into the
    current (emptied) file."""
    size = SMALL if small else FULL
    cell = size["cell"]
    _clear()
    rng = np.random.default_rng(SEED)
    sc = bpy.context.scene
    sc.name = "village_square"
    sc.render.engine = "CYCLES"
    sc.cycles.use_denoising = False

    mats = {
        "paving": material("paving", (0.42, 0.40, 0.36)),
        "plaster": [material(f"plaster_{i}", c) for i, c in enumerate(
            [(0.80, 0.76, 0.66), (0.75, 0.55, 0.35), (0.62, 0.66, 0.70), (0.78, 0.70, 0.45),
             (0.55, 0.35, 0.28), (0.70, 0.72, 0.60)])],
        "roof": [material(f"roof_{i}", c) for i, c in enumerate(
            [(0.50, 0.18, 0.10), (0.18, 0.19, 0.22), (0.40, 0.26, 0.16)])],
        "stone": material("stone", (0.52, 0.49, 0.43)),
        "marble": material("marble", (0.78, 0.76, 0.72)),
        "wood": material("crate_wood", (0.46, 0.31, 0.16)),
        "barrel": material("barrel_wood", (0.33, 0.20, 0.11)),
        "fountain": material("fountain_stone", (0.60, 0.62, 0.64)),
    }

    place("paving", mesh("paving", slab(-SLAB, SLAB, -SLAB, SLAB, -0.3, 0.0, size["paving_cell"]),
                         mats["paving"]), "paving")

    # Houses: 6 per side, fronts facing the square at distance 30 from its centre. Built
    # in a frame where the front faces +y (the south row), then turned into place; the
    # rows stop short of the corners (|x| < 30), so neighbouring rows never meet.
    centres = np.linspace(-25.0, 25.0, size["per_side"])
    for side in range(4):
        yaw = side * math.pi / 2
        sizes = [(rng.uniform(7.0, 8.5), rng.uniform(6.5, 8.0), rng.uniform(5.0, 8.0))
                 for _ in centres]
        for i, (xc, (w, d, h)) in enumerate(zip(centres, sizes, strict=True)):
            k = side * len(centres) + i
            rise, eave = rng.uniform(2.0, 3.2), 0.4
            lo, hi = (xc - w / 2, -30.0 - d, 0.0), (xc + w / 2, -30.0, h)
            place(f"house_{k:02d}", mesh(f"house_{k:02d}", box(lo, hi, cell),
                                         mats["plaster"][int(rng.integers(6))]),
                  "houses", yaw=yaw)
            roof = prism_roof(lo[0] - eave, hi[0] + eave, lo[1] - eave, hi[1] + eave, h,
                              rise, cell)
            place(f"roof_{k:02d}", mesh(f"roof_{k:02d}", roof,
                                        mats["roof"][int(rng.integers(3))]),
                  "roofs", yaw=yaw)
        # garden walls filling the gaps between neighbours, set back from the fronts
        for i in range(len(centres) - 1):
            x0 = centres[i] + sizes[i][0] / 2
            x1 = centres[i + 1] - sizes[i + 1][0] / 2
            k = side * (len(centres) - 1) + i
            place(f"wall_{k:02d}", mesh(f"wall_{k:02d}", box((x0, -31.5, 0.0),
                                                              (x1, -31.1, 2.2), cell),
                                        mats["stone"]), "walls", yaw=yaw)

    # Colonnade in front of the north row: 2 rows of pillars under a slab.
    for r, y in enumerate((22.0, 26.0)):
        for i, x in enumerate(np.linspace(-14.0, 14.0, size["pillars"])):
            heights = np.linspace(0.0, 4.5, 19)
            radii = np.full(len(heights), 0.3)
            radii[:2] = radii[-2:] = 0.38  # base and capital
            k = r * size["pillars"] + i
            place(f"pillar_{k:02d}",
                  mesh(f"pillar_{k:02d}", cylinder(radii, heights), mats["marble"]),
                  "pillars", location=(float(x), y, 0.0))
    place("colonnade_roof", mesh("colonnade_roof", box((-15.5, 20.8, 4.5), (15.5, 27.2, 5.1),
                                                        cell), mats["stone"]), "roofs")

    # Fountain: smooth basin ring and column.
    place("fountain_basin", mesh("fountain_basin", ring(2.8, 3.2, 0.7, 64, 3),
                                 mats["fountain"], "SMOOTH"), "fountain")
    col_h = np.linspace(0.0, 2.4, 13)
    col_r = 0.35 + 0.15 * np.exp(-((col_h - 2.1) / 0.2) ** 2)
    place("fountain_column", mesh("fountain_column", cylinder(col_r, col_h, 32),
                                  mats["fountain"], "SMOOTH"), "fountain")

    # 96 crates, one mesh: 12 stacks of 3 × 2 crates with 2 on top (stacks turned as
    # a whole, so stacked crates sit flush on the ones below).
    crate = mesh("crate", box((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0), 0.34), mats["wood"])
    stacks = [(-24, -22), (-24, -10), (-22, 8), (24, -22), (23, -8), (22, 9), (-12, -24),
              (12, -24), (-8, 12), (9, 14), (-17, -3), (16, 2)]
    n = 0
    for cx, cy in stacks[:size["stacks"]]:
        yaw = float(rng.uniform(0.0, math.pi / 2))
        c, s = math.cos(yaw), math.sin(yaw)
        spots = [(i - 1.0, j - 0.5, 0.0) for j in range(2) for i in range(3)]
        spots += [(-0.5, -0.5, 1.0), (0.5, 0.5, 1.0)]
        for x, y, z in spots:
            place(f"crate_{n:03d}", crate, "crates",
                  location=(cx + c * x - s * y, cy + s * x + c * y, z), yaw=yaw)
            n += 1

    # 24 barrels sharing two meshes (bulging staves).
    def barrel(name, r, h):
        t = np.linspace(0.0, 1.0, 7)
        return mesh(name, cylinder(r * (0.86 + 0.14 * np.sin(np.pi * t)), h * t),
                    mats["barrel"])

    barrels = [barrel("barrel_large", 0.4, 1.1), barrel("barrel_small", 0.3, 0.8)]
    groups = [(-27.5, 16.0), (27.0, -15.0), (-4.0, -27.0), (6.0, -16.0), (-10.5, 3.0),
              (12.0, 6.5)]
    n = 0
    for gx, gy in groups[:size["barrel_groups"]]:
        for dx, dy in ((0.0, 0.0), (0.9, 0.1), (0.4, 0.85), (-0.6, 0.7)):
            place(f"barrel_{n:02d}", barrels[n % 2], "barrels",
                  location=(gx + dx, gy + dy, 0.0), yaw=float(rng.uniform(0, math.pi)))
            n += 1

    # Light: sun and sky, lanterns on house fronts, spots on the fountain, area lights
    # under the colonnade.
    world = bpy.data.worlds.new("sky")
    world.color = SKY
    nt = _tree(world)
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (*SKY, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    out = nt.nodes.new("ShaderNodeOutputWorld")
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    sc.world = world
    elev, azim = math.radians(35.0), math.radians(225.0)  # from the south-west
    to_sun = (math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim), math.sin(elev))
    light("sun", "SUN", (0.0, 0.0, 30.0), 4.0, (1.0, 0.95, 0.85),
          target=tuple(-c for c in to_sun), angle=math.radians(2.0))
    warm = (1.0, 0.78, 0.5)
    for k, (x, y) in enumerate(((-15.0, -29.2), (15.0, -29.2), (-29.2, 5.0), (29.2, -5.0))):
        light(f"lantern_{k}", "POINT", (x, y, 3.0), 150.0, warm, shadow_soft_size=0.1)
    for k, x in enumerate((-10.0, 10.0)):
        light(f"spot_{k}", "SPOT", (x, -9.0, 9.0), 1500.0, (1.0, 0.95, 0.9),
              target=(0.0, 0.0, 1.0), spot_size=math.radians(40.0), spot_blend=0.3,
              shadow_soft_size=0.1)
    for k, x in enumerate((-6.0, 6.0)):
        light(f"colonnade_light_{k}", "AREA", (x, 24.0, 4.4), 250.0, warm,
              target=(x, 24.0, 0.0), shape="RECTANGLE", size=2.0, size_y=1.0)
    bpy.context.view_layer.update()


def save(path: str, small: bool = False) -> None:
    """Build the scene and write it (compressed, no .blend1 backup) to ``path``."""
    build(small)
    path = os.path.abspath(path)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    prefs = bpy.context.preferences.filepaths
    keep, prefs.save_version = prefs.save_version, 0
    try:
        bpy.ops.wm.save_as_mainfile(filepath=path, compress=True, check_existing=False)
    finally:
        prefs.save_version = keep


def describe() -> dict:
    """What the open file holds: counts of objects, vertices, shared meshes, lights, the
    world colour, flat and smooth faces per kind."""
    sc = bpy.context.scene
    meshes = [o for o in sc.objects if o.type == "MESH"]
    users: dict = {}
    for o in meshes:
        users[o.data.name] = users.get(o.data.name, 0) + 1
    kinds: dict = {}
    for o in meshes:
        k = kinds.setdefault(o.get("bench_kind", "?"), {"objects": 0, "vertices": 0,
                                                        "flat_faces": 0, "smooth_faces": 0})
        k["objects"] += 1
        k["vertices"] += len(o.data.vertices)
        smooth = int(sum(p.use_smooth for p in o.data.polygons))
        k["smooth_faces"] += smooth
        k["flat_faces"] += len(o.data.polygons) - smooth
    lights = [o for o in sc.objects if o.type == "LIGHT"]
    bg = None
    if sc.world is not None and sc.world.node_tree is not None:
        node = sc.world.node_tree.nodes.get("Background")
        if node is not None:
            bg = {"color": list(node.inputs["Color"].default_value[:3]),
                  "strength": float(node.inputs["Strength"].default_value)}
    return {
        "objects": len(sc.objects),
        "mesh_objects": len(meshes),
        "vertices": sum(len(o.data.vertices) for o in meshes),
        "corners": sum(len(o.data.loops) for o in meshes),
        "meshes": len(users),
        "shared_meshes": {m: n for m, n in sorted(users.items()) if n > 1},
        "kinds": kinds,
        "lights": {t: sum(o.data.type == t for o in lights)
                   for t in ("SUN", "POINT", "SPOT", "AREA")},
        "sun_angle_deg": [round(math.degrees(o.data.angle), 3) for o in lights
                          if o.data.type == "SUN"],
        "world": bg,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="the .blend file to write")
    ap.add_argument("--small", action="store_true",
                    help="a few of each kind, coarser cells (for smoke runs)")
    ap.add_argument("--describe", action="store_true",
                    help="then open the written file and print what it holds as JSON")
    args = ap.parse_args(argv)
    save(args.out, args.small)
    if args.describe:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.out))
        print(json.dumps(describe(), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
