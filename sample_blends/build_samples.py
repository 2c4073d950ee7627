"""Build the sample scenes of Radiosity Bake into .blend files.

Command line (Blender 4.3+ or bpy 5.x)::

    blender -b --python sample_blends/build_samples.py -- --out DIR [--only NAME] [--cuts N]

From Python with ``bpy``::

    import build_samples
    build_samples.build("cornell_box", cuts=16)     # into the current file (it is emptied first)
    build_samples.save("cornell_box", "/tmp/cb.blend")   # build + write (compressed)

Scenes: cornell_box, window_room, lights_showcase, instances_modifiers, hdri_courtyard.
``cuts`` sets mesh density: every Cornell box quad is cut into cuts x cuts quads; the other
scenes use an edge length of (scene size / cuts). Vertex positions depend only on this file
(pure Python floats), so every Blender version builds identical meshes.

Everything is in metres, z up. No file outside this script is read.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import bpy
from mathutils import Vector

DEFAULT_CUTS = 16
SCENE_NAMES = (
    "cornell_box", "window_room", "lights_showcase", "instances_modifiers", "hdri_courtyard"
)
_BLENDER5 = bpy.app.version >= (5, 0, 0)


# --------------------------------------------------------------------------- file / scene


def clear_file() -> bpy.types.Scene:
    """Remove every object, mesh, material, ... so one empty scene remains."""
    scenes = list(bpy.data.scenes)
    for extra in scenes[1:]:
        bpy.data.scenes.remove(extra)
    scene = bpy.data.scenes[0]
    if bpy.context.window is not None:
        bpy.context.window.scene = scene
    for coll_name in (
        "objects",
        "meshes",
        "materials",
        "lights",
        "cameras",
        "worlds",
        "collections",
        "node_groups",
        "images",
        "textures",
        "curves",
    ):
        ids = list(getattr(bpy.data, coll_name))
        if ids:
            bpy.data.batch_remove(ids)
    return scene


def _setup_scene(name: str, cuts: int, samples: int = 128, res: tuple = (512, 512)):
    scene = clear_file()
    scene.name = name
    scene["radiosity_sample"] = name
    scene["cuts"] = cuts
    scene.unit_settings.system = "METRIC"
    scene.unit_settings.scale_length = 1.0
    scene.frame_set(1)
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y = res
    r.resolution_percentage = 100
    r.film_transparent = False
    scene.cycles.samples = samples
    scene.cycles.preview_samples = 32
    # Off: Debian's Blender is built without OpenImageDenoise and would fail the render;
    # noise-free references come from more samples instead.
    scene.cycles.use_denoising = False
    scene.cycles.use_preview_denoising = False
    scene.cycles.max_bounces = 12
    scene.cycles.diffuse_bounces = 8
    # Scene-linear, no tone curve: easier to compare with baked radiance.
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    return scene


def save(name: str, path: str, cuts: int = DEFAULT_CUTS) -> None:
    """Build scene ``name`` (emptying the current file) and write it, compressed, to path."""
    build(name, cuts=cuts)
    path = os.path.abspath(path)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    prefs = bpy.context.preferences.filepaths
    keep, prefs.save_version = prefs.save_version, 0  # no .blend1 backup next to it
    try:
        bpy.ops.wm.save_as_mainfile(filepath=path, compress=True, check_existing=False)
    finally:
        prefs.save_version = keep


def build(name: str, cuts: int = DEFAULT_CUTS) -> None:
    """Build scene ``name`` into the current bpy file (which is emptied first)."""
    if name not in _BUILDERS:
        raise ValueError(f"unknown sample scene {name!r}; one of {', '.join(SCENE_NAMES)}")
    if cuts < 1:
        raise ValueError("cuts must be >= 1")
    _BUILDERS[name](int(cuts))
    bpy.context.view_layer.update()


# --------------------------------------------------------------------------- materials


def _new_tree(idblock):
    if not _BLENDER5:
        idblock.use_nodes = True
    nt = idblock.node_tree
    nt.nodes.clear()
    return nt


def diffuse_material(name: str, rgb) -> bpy.types.Material:
    """Principled BSDF, Base Color = reflectance, roughness 1, no specular: diffuse."""
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = (*rgb, 1.0)
    mat.roughness = 1.0
    mat.specular_intensity = 0.0
    nt = _new_tree(mat)
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.location = (-300, 0)
    bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    bsdf.inputs["Metallic"].default_value = 0.0
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    return mat


def emission_material(name: str, color, strength: float) -> bpy.types.Material:
    """Emission shader: emitted radiance = color * strength (W sr^-1 m^-2)."""
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = (*color, 1.0)
    nt = _new_tree(mat)
    em = nt.nodes.new("ShaderNodeEmission")
    em.location = (-300, 0)
    em.inputs["Color"].default_value = (*color, 1.0)
    em.inputs["Strength"].default_value = strength
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    # Emitters are one-sided in intent; Cycles still emits from the back when hit.
    mat.cycles.emission_sampling = "FRONT"
    return mat


def set_world(scene, color, strength: float = 1.0) -> None:
    world = bpy.data.worlds.new("world")
    world.color = color
    nt = _new_tree(world)
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (*color, 1.0)
    bg.inputs["Strength"].default_value = strength
    out = nt.nodes.new("ShaderNodeOutputWorld")
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    scene.world = world


# --------------------------------------------------------------------------- geometry


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def newell_normal(pts):
    """Unnormalised polygon normal (right-hand rule on the given winding)."""
    nx = ny = nz = 0.0
    for i, p in enumerate(pts):
        q = pts[(i + 1) % len(pts)]
        nx += (p[1] - q[1]) * (p[2] + q[2])
        ny += (p[2] - q[2]) * (p[0] + q[0])
        nz += (p[0] - q[0]) * (p[1] + q[1])
    return (nx, ny, nz)


def centroid(pts):
    n = len(pts)
    return tuple(sum(p[k] for p in pts) / n for k in range(3))


def orient(quad, toward=None, away=None, direction=None):
    """Return ``quad`` with its winding reversed if its normal does not point toward the
    point ``toward``, away from the point ``away`` or along the vector ``direction``."""
    c = centroid(quad)
    if toward is not None:
        want = _sub(toward, c)
    elif away is not None:
        want = _sub(c, away)
    else:
        want = direction
    if _dot(newell_normal(quad), want) < 0.0:
        return [quad[0], quad[3], quad[2], quad[1]]
    return list(quad)


def _params(n: int):
    return [i / n for i in range(n + 1)]


def _segment_params(breaks, h):
    """Parameters in [0, 1] along an edge of length breaks[-1] with lines at every break
    and subdivisions no longer than h."""
    total = breaks[-1] - breaks[0]
    out = [0.0]
    for a, b in zip(breaks[:-1], breaks[1:], strict=True):
        n = max(1, math.ceil((b - a) / h - 1e-9))
        out += [((a - breaks[0]) + (b - a) * i / n) / total for i in range(1, n + 1)]
    out[-1] = 1.0
    return out


def _n(length, h):
    return max(1, math.ceil(length / h - 1e-9))


class MeshBuilder:
    """Collects quads; merges vertices closer than ``tol`` (deterministic)."""

    def __init__(self, tol: float = 1e-6):
        self.verts: list[tuple] = []
        self.faces: list[tuple] = []
        self.mat_index: list[int] = []
        self._tol = tol
        self._hash: dict = {}

    def vert(self, p) -> int:
        t = self._tol
        key = (round(p[0] / t), round(p[1] / t), round(p[2] / t))
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    idx = self._hash.get((key[0] + dx, key[1] + dy, key[2] + dz))
                    if idx is not None:
                        q = self.verts[idx]
                        if max(abs(p[0] - q[0]), abs(p[1] - q[1]), abs(p[2] - q[2])) <= t:
                            return idx
        self.verts.append(tuple(float(x) for x in p))
        self._hash[key] = len(self.verts) - 1
        return len(self.verts) - 1

    def grid(self, corners, us, vs, mat: int = 0, skip=None):
        """Bilinear grid over quad c0 c1 c2 c3 (winding kept): u runs c0->c1, v c0->c3.
        ``us``/``vs`` are ascending parameters in [0, 1]; ``skip(u_mid, v_mid)`` drops cells."""
        c0, c1, c2, c3 = corners
        idx = []
        for v in vs:
            row = []
            for u in us:
                p = tuple(
                    (1 - u) * (1 - v) * c0[k]
                    + u * (1 - v) * c1[k]
                    + u * v * c2[k]
                    + (1 - u) * v * c3[k]
                    for k in range(3)
                )
                row.append(p)
            idx.append(row)
        ids = [[None] * len(us) for _ in vs]

        def vid(j, i):
            if ids[j][i] is None:
                ids[j][i] = self.vert(idx[j][i])
            return ids[j][i]

        for j in range(len(vs) - 1):
            for i in range(len(us) - 1):
                if skip is not None and skip(0.5 * (us[i] + us[i + 1]), 0.5 * (vs[j] + vs[j + 1])):
                    continue
                self.faces.append((vid(j, i), vid(j, i + 1), vid(j + 1, i + 1), vid(j + 1, i)))
                self.mat_index.append(mat)

    def quad(self, corners, nu: int, nv: int | None = None, mat: int = 0):
        self.grid(corners, _params(nu), _params(nv if nv is not None else nu), mat)

    def quad_h(self, corners, h: float, mat: int = 0):
        """Cut a (near-)parallelogram into cells no longer than h."""
        lu = math.dist(corners[0], corners[1])
        lv = math.dist(corners[0], corners[3])
        self.quad(corners, _n(lu, h), _n(lv, h), mat)

    def to_object(self, name: str, materials=(), collection=None, smooth=False):
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata(self.verts, [], self.faces)
        if self.mat_index:
            mesh.polygons.foreach_set("material_index", self.mat_index)
        if smooth:
            mesh.polygons.foreach_set("use_smooth", [True] * len(mesh.polygons))
        mesh.validate(clean_customdata=False)
        mesh.update()
        for m in materials:
            mesh.materials.append(m)
        return link_object(name, mesh, collection)


def link_object(name, data, collection=None):
    obj = bpy.data.objects.new(name, data)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def box_quads(lo, hi, bottom=False):
    """Faces of the axis-aligned box lo..hi, wound outward (no bottom unless asked)."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    c = ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2)
    quads = [
        [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)],  # top
        [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)],  # -y
        [(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)],  # +x
        [(x1, y1, z0), (x0, y1, z0), (x0, y1, z1), (x1, y1, z1)],  # +y
        [(x0, y1, z0), (x0, y0, z0), (x0, y0, z1), (x0, y1, z1)],  # -x
    ]
    if bottom:
        quads.append([(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)])
    return [orient(q, away=c) for q in quads]


def add_box(name, lo, hi, h, materials=(), bottom=False, collection=None):
    mb = MeshBuilder()
    for q in box_quads(lo, hi, bottom):
        mb.quad_h(q, h)
    return mb.to_object(name, materials, collection)


def add_camera(name, location, lens=35.0, sensor=36.0, target=None, rotation=None):
    cam = bpy.data.cameras.new(name)
    cam.lens = lens
    cam.sensor_fit = "AUTO"
    cam.sensor_width = sensor
    cam.sensor_height = sensor
    cam.clip_start = 0.01
    cam.clip_end = 100.0
    obj = link_object(name, cam)
    obj.location = location
    if rotation is not None:
        obj.rotation_euler = rotation
    else:
        aim(obj, target)
    bpy.context.scene.camera = obj
    return obj


def aim(obj, target):
    d = Vector(target) - Vector(obj.location)
    obj.rotation_euler = d.to_track_quat("-Z", "Y").to_euler()


def add_light(name, kind, location, energy, color=(1.0, 1.0, 1.0), target=None, **props):
    light = bpy.data.lights.new(name, type=kind)
    light.energy = energy
    light.color = color
    for k, v in props.items():
        setattr(light, k, v)
    obj = link_object(name, light)
    obj.location = location
    if target is not None:
        aim(obj, target)
    return obj


# --------------------------------------------------------------------------- cornell box

# Published Cornell box data: millimetres, +y up, camera looking +z.
CORNELL_WHITE = (0.725, 0.71, 0.68)
CORNELL_RED = (0.63, 0.065, 0.05)
CORNELL_GREEN = (0.14, 0.45, 0.091)
CORNELL_LIGHT_RADIANCE = (17.0, 12.0, 4.0)  # W sr^-1 m^-2
CORNELL_LIGHT_DROP_MM = 0.5  # light lowered below the ceiling (no z-fighting)
CORNELL_CENTER_MM = (278.0, 274.4, 279.6)

CORNELL_SURFACES_MM = {
    "floor": [(552.8, 0, 0), (0, 0, 0), (0, 0, 559.2), (549.6, 0, 559.2)],
    "ceiling": [(556, 548.8, 0), (556, 548.8, 559.2), (0, 548.8, 559.2), (0, 548.8, 0)],
    "back_wall": [(549.6, 0, 559.2), (0, 0, 559.2), (0, 548.8, 559.2), (556, 548.8, 559.2)],
    "right_wall": [(0, 0, 559.2), (0, 0, 0), (0, 548.8, 0), (0, 548.8, 559.2)],  # green
    "left_wall": [(552.8, 0, 0), (549.6, 0, 559.2), (556, 548.8, 559.2), (556, 548.8, 0)],  # red
}
CORNELL_LIGHT_MM = [(343, 548.8, 227), (343, 548.8, 332), (213, 548.8, 332), (213, 548.8, 227)]
CORNELL_SHORT_BLOCK_MM = [
    [(130, 165, 65), (82, 165, 225), (240, 165, 272), (290, 165, 114)],
    [(290, 0, 114), (290, 165, 114), (240, 165, 272), (240, 0, 272)],
    [(130, 0, 65), (130, 165, 65), (290, 165, 114), (290, 0, 114)],
    [(82, 0, 225), (82, 165, 225), (130, 165, 65), (130, 0, 65)],
    [(240, 0, 272), (240, 165, 272), (82, 165, 225), (82, 0, 225)],
]
CORNELL_TALL_BLOCK_MM = [
    [(423, 330, 247), (265, 330, 296), (314, 330, 456), (472, 330, 406)],
    [(423, 0, 247), (423, 330, 247), (472, 330, 406), (472, 0, 406)],
    [(472, 0, 406), (472, 330, 406), (314, 330, 456), (314, 0, 456)],
    [(314, 0, 456), (314, 330, 456), (265, 330, 296), (265, 0, 296)],
    [(265, 0, 296), (265, 330, 296), (423, 330, 247), (423, 0, 247)],
]
CORNELL_CAMERA_MM = (278.0, 273.0, -800.0)  # looks +z, up +y
CORNELL_CAMERA_LENS_MM = 35.0
CORNELL_CAMERA_SENSOR_MM = 25.0


def cornell_to_blender(p):
    """Cornell mm (+y up) -> Blender m (+z up): (x, y, z) -> (x, -z, y) / 1000.
    A +90 degree rotation about x (det +1), so nothing is mirrored."""
    return (p[0] / 1000.0, -p[2] / 1000.0, p[1] / 1000.0)


def cornell_quads():
    """{object name: [quads in Cornell mm]} with windings fixed: walls/floor/ceiling face
    the box centre, block faces point out of their block, the light faces down (-y)."""
    out = {name: [orient(q, toward=CORNELL_CENTER_MM)] for name, q in CORNELL_SURFACES_MM.items()}
    for name, quads in (
        ("short_block", CORNELL_SHORT_BLOCK_MM),
        ("tall_block", CORNELL_TALL_BLOCK_MM),
    ):
        pts = [p for q in quads for p in q]
        c = centroid(pts)
        c = (c[0], 0.5 * max(p[1] for p in pts), c[2])
        out[name] = [orient(q, away=c) for q in quads]
    light = [(x, y - CORNELL_LIGHT_DROP_MM, z) for (x, y, z) in CORNELL_LIGHT_MM]
    out["light"] = [orient(light, direction=(0.0, -1.0, 0.0))]
    return out


def build_cornell_box(cuts: int) -> None:
    scene = _setup_scene("cornell_box", cuts, samples=256)
    set_world(scene, (0.0, 0.0, 0.0), 0.0)
    mats = {
        "white": diffuse_material("white", CORNELL_WHITE),
        "red": diffuse_material("red", CORNELL_RED),
        "green": diffuse_material("green", CORNELL_GREEN),
    }
    s = max(CORNELL_LIGHT_RADIANCE)
    mats["light"] = emission_material("light", tuple(c / s for c in CORNELL_LIGHT_RADIANCE), s)
    mat_of = {"left_wall": "red", "right_wall": "green", "light": "light"}
    for name, quads in cornell_quads().items():
        mb = MeshBuilder()
        for q in quads:
            mb.quad([cornell_to_blender(p) for p in q], cuts)
        obj = mb.to_object(name, [mats[mat_of.get(name, "white")]])
        if name == "light":
            obj["one_sided"] = True
    add_camera(
        "camera",
        cornell_to_blender(CORNELL_CAMERA_MM),
        lens=CORNELL_CAMERA_LENS_MM,
        sensor=CORNELL_CAMERA_SENSOR_MM,
        rotation=(math.pi / 2, 0.0, math.pi),
    )


# --------------------------------------------------------------------------- window room

ROOM_SIZE = (4.0, 5.0, 2.7)  # x, y, z in metres
WINDOW = {"y": (1.8, 3.4), "z": (0.8, 2.2)}  # opening in the x = 0 wall


def build_window_room(cuts: int) -> None:
    scene = _setup_scene("window_room", cuts, samples=256)
    set_world(scene, (0.4, 0.5, 0.7), 1.0)
    sx, sy, sz = ROOM_SIZE
    h = max(ROOM_SIZE) / cuts
    m_wall = diffuse_material("wall", (0.8, 0.78, 0.74))
    m_floor = diffuse_material("floor", (0.45, 0.3, 0.18))
    m_ceiling = diffuse_material("ceiling", (0.85, 0.85, 0.85))
    m_wood = diffuse_material("wood", (0.55, 0.38, 0.22))
    m_fabric = diffuse_material("fabric", (0.15, 0.25, 0.55))
    inside = (sx / 2, sy / 2, sz / 2)

    def room_quad(name, quad, mat):
        mb = MeshBuilder()
        mb.quad_h(orient(quad, toward=inside), h)
        return mb.to_object(name, [mat])

    room_quad("floor", [(0, 0, 0), (sx, 0, 0), (sx, sy, 0), (0, sy, 0)], m_floor)
    room_quad("ceiling", [(0, 0, sz), (sx, 0, sz), (sx, sy, sz), (0, sy, sz)], m_ceiling)
    room_quad("wall_east", [(sx, 0, 0), (sx, sy, 0), (sx, sy, sz), (sx, 0, sz)], m_wall)
    room_quad("wall_south", [(0, 0, 0), (sx, 0, 0), (sx, 0, sz), (0, 0, sz)], m_wall)
    room_quad("wall_north", [(0, sy, 0), (sx, sy, 0), (sx, sy, sz), (0, sy, sz)], m_wall)

    # West wall (x = 0) with the window: grid lines on the opening's edges, cells inside
    # the opening left out. u along +y, v along +z, so the normal (u x v) is +x: inward.
    (wy0, wy1), (wz0, wz1) = WINDOW["y"], WINDOW["z"]
    us = _segment_params([0.0, wy0, wy1, sy], h)
    vs = _segment_params([0.0, wz0, wz1, sz], h)

    def in_window(u, v):
        return wy0 < u * sy < wy1 and wz0 < v * sz < wz1

    mb = MeshBuilder()
    mb.grid([(0, 0, 0), (0, sy, 0), (0, sy, sz), (0, 0, sz)], us, vs, skip=in_window)
    wall = mb.to_object("wall_window", [m_wall])
    wall["window_opening_m"] = [wy0, wy1, wz0, wz1]

    # Furniture (boxes without bottoms, standing on the floor).
    add_box("table", (2.3, 3.3, 0.0), (3.3, 4.1, 0.75), h / 2, [m_wood])
    add_box("cabinet", (3.45, 4.3, 0.0), (3.95, 4.95, 1.8), h / 2, [m_wood])
    add_box("sofa", (0.5, 4.2, 0.0), (2.2, 4.9, 0.6), h / 2, [m_fabric])

    # Sun through the window: travelling +x (into the room), slightly +y, downward.
    sun = add_light(
        "sun", "SUN", (-2.0, 2.6, 4.0), 4.0, color=(1.0, 0.95, 0.88), angle=math.radians(0.53)
    )
    d = Vector((0.72, 0.25, -0.65)).normalized()
    sun.rotation_euler = d.to_track_quat("-Z", "Y").to_euler()

    add_camera("camera", (3.6, 0.3, 1.6), lens=20.0, target=(0.8, 3.2, 0.8))
    scene.view_settings.exposure = 1.0  # display only: interiors are dark next to the sky


# --------------------------------------------------------------------------- lights showcase


def build_lights_showcase(cuts: int) -> None:
    scene = _setup_scene("lights_showcase", cuts, samples=256)
    set_world(scene, (0.0, 0.0, 0.0), 0.0)
    h = 6.0 / cuts
    m_floor = diffuse_material("floor", (0.6, 0.6, 0.6))
    m_wall = diffuse_material("wall", (0.75, 0.75, 0.72))
    m_orange = diffuse_material("orange", (0.8, 0.35, 0.08))
    m_blue = diffuse_material("blue", (0.1, 0.25, 0.7))
    m_white = diffuse_material("white", (0.8, 0.8, 0.8))
    inside = (0.0, 0.0, 1.5)

    def surface(name, quad, mat):
        mb = MeshBuilder()
        mb.quad_h(orient(quad, toward=inside), h)
        return mb.to_object(name, [mat])

    surface("floor", [(-3, -3, 0), (3, -3, 0), (3, 2.5, 0), (-3, 2.5, 0)], m_floor)
    surface("back_wall", [(-3, 2.5, 0), (3, 2.5, 0), (3, 2.5, 3), (-3, 2.5, 3)], m_wall)
    surface("side_wall", [(-3, -3, 0), (-3, 2.5, 0), (-3, 2.5, 3), (-3, -3, 3)], m_wall)

    # Sphere (under the point light).
    import bmesh

    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=32, v_segments=16, radius=0.5)
    me = bpy.data.meshes.new("sphere")
    bm.to_mesh(me)
    bm.free()
    me.polygons.foreach_set("use_smooth", [True] * len(me.polygons))
    me.materials.append(m_orange)
    sphere = link_object("sphere", me)
    sphere.location = (-1.6, 0.3, 0.5)

    # Box (under the spot) and a tall box (under the area light).
    add_box("cube", (-0.4, 0.2, 0.0), (0.4, 1.0, 0.8), h / 3, [m_white])
    add_box("pillar", (1.3, 0.0, 0.0), (1.9, 0.6, 1.4), h / 3, [m_blue])

    add_light(
        "point", "POINT", (-1.5, -0.3, 1.7), 80.0, color=(1.0, 0.85, 0.7), shadow_soft_size=0.05
    )
    add_light(
        "spot",
        "SPOT",
        (0.0, -0.6, 3.2),
        600.0,
        target=(0.0, 0.6, 0.0),
        spot_size=math.radians(45.0),
        spot_blend=0.3,
        shadow_soft_size=0.05,
    )
    add_light(
        "area",
        "AREA",
        (1.6, -0.9, 2.4),
        80.0,
        color=(0.8, 0.9, 1.0),
        target=(1.6, 0.3, 0.7),
        shape="RECTANGLE",
        size=1.0,
        size_y=0.6,
    )

    add_camera("camera", (0.0, -6.0, 2.2), lens=35.0, target=(0.0, 0.5, 0.7))


# --------------------------------------------------------------------------- instances


def _scatter_node_group(material):
    tree = bpy.data.node_groups.new("scatter_spheres", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    n_in = tree.nodes.new("NodeGroupInput")
    n_out = tree.nodes.new("NodeGroupOutput")
    ico = tree.nodes.new("GeometryNodeMeshIcoSphere")
    ico.inputs["Radius"].default_value = 0.12
    ico.inputs["Subdivisions"].default_value = 2
    setmat = tree.nodes.new("GeometryNodeSetMaterial")
    setmat.inputs["Material"].default_value = material
    iop = tree.nodes.new("GeometryNodeInstanceOnPoints")
    n_in.location, ico.location, setmat.location = (-600, 0), (-600, -200), (-400, -200)
    iop.location, n_out.location = (-200, 0), (0, 0)
    tree.links.new(ico.outputs["Mesh"], setmat.inputs["Geometry"])
    tree.links.new(n_in.outputs[0], iop.inputs["Points"])
    tree.links.new(setmat.outputs["Geometry"], iop.inputs["Instance"])
    tree.links.new(iop.outputs["Instances"], n_out.inputs[0])
    return tree


def build_instances_modifiers(cuts: int) -> None:
    scene = _setup_scene("instances_modifiers", cuts, samples=256)
    set_world(scene, (0.0, 0.0, 0.0), 0.0)
    h = 6.0 / cuts
    m_floor = diffuse_material("floor", (0.6, 0.6, 0.6))
    m_wall = diffuse_material("wall", (0.75, 0.75, 0.72))
    m_red = diffuse_material("red", (0.7, 0.1, 0.08))
    m_green = diffuse_material("green", (0.15, 0.55, 0.15))
    m_blue = diffuse_material("blue", (0.1, 0.2, 0.7))
    m_yellow = diffuse_material("yellow", (0.8, 0.65, 0.1))
    m_white = diffuse_material("white", (0.8, 0.8, 0.8))
    m_panel = emission_material("light_panel", (1.0, 1.0, 1.0), 8.0)
    inside = (0.0, 0.0, 1.5)

    def surface(name, quad, mat):
        mb = MeshBuilder()
        mb.quad_h(orient(quad, toward=inside), h)
        return mb.to_object(name, [mat])

    surface("floor", [(-3, -3, 0), (3, -3, 0), (3, 2.5, 0), (-3, 2.5, 0)], m_floor)
    surface("back_wall", [(-3, 2.5, 0), (3, 2.5, 0), (3, 2.5, 3), (-3, 2.5, 3)], m_wall)
    mb = MeshBuilder()
    mb.quad(
        orient(
            [(-0.75, -0.75, 2.8), (0.75, -0.75, 2.8), (0.75, 0.75, 2.8), (-0.75, 0.75, 2.8)],
            direction=(0, 0, -1),
        ),
        4,
    )
    panel = mb.to_object("light_panel", [m_panel])
    panel.location = (0.0, -0.3, 0.0)
    panel["one_sided"] = True

    # Subdivision Surface on a coarse cube.
    mb = MeshBuilder()
    for q in box_quads((-0.4, -0.4, -0.4), (0.4, 0.4, 0.4), bottom=True):
        mb.quad(q, 1)
    blob = mb.to_object("subsurf_blob", [m_red], smooth=True)
    blob.location = (-1.9, 0.6, 0.45)
    sub = blob.modifiers.new("Subdivision", "SUBSURF")
    sub.levels = 2
    sub.render_levels = 2

    # Array + Bevel.
    mb = MeshBuilder()
    for q in box_quads((0.0, 0.0, 0.0), (0.3, 0.3, 0.3), bottom=True):
        mb.quad(q, 1)
    row = mb.to_object("array_bevel", [m_green])
    row.location = (-1.0, -1.4, 0.0)
    arr = row.modifiers.new("Array", "ARRAY")
    arr.count = 4
    arr.relative_offset_displace = (1.5, 0.0, 0.0)
    bev = row.modifiers.new("Bevel", "BEVEL")
    bev.width = 0.04
    bev.segments = 3

    # Linked duplicates: three objects sharing one mesh.
    mb = MeshBuilder()
    for q in box_quads((-0.15, -0.15, 0.0), (0.15, 0.15, 1.6)):
        mb.quad_h(q, h / 2)
    pillar_mesh = mb.to_object("pillar_a", [m_white]).data
    pillar_mesh.name = "pillar_mesh"
    bpy.data.objects["pillar_a"].location = (1.2, 1.8, 0.0)
    for i, loc in enumerate([(1.8, 1.8, 0.0), (2.4, 1.8, 0.0)]):
        link_object(f"pillar_{'bc'[i]}", pillar_mesh).location = loc

    # Collection instance: a prop set kept out of the scene, instanced twice by empties.
    props = bpy.data.collections.new("prop_set")
    mb = MeshBuilder()
    for q in box_quads((-0.2, -0.2, 0.0), (0.2, 0.2, 0.4)):
        mb.quad(q, 2)
    mb.to_object("prop_crate", [m_yellow], collection=props)
    mb = MeshBuilder()
    for q in box_quads((-0.1, -0.1, 0.4), (0.1, 0.1, 0.6), bottom=True):
        mb.quad(q, 1)
    mb.to_object("prop_cap", [m_blue], collection=props)
    for name, loc, rot in (
        ("prop_set_instance_a", (0.2, 0.9, 0.0), 0.3),
        ("prop_set_instance_b", (0.9, 0.3, 0.0), -0.5),
    ):
        empty = link_object(name, None)
        empty.instance_type = "COLLECTION"
        empty.instance_collection = props
        empty.location = loc
        empty.rotation_euler = (0.0, 0.0, rot)

    # Geometry-nodes instancing: a 3x3 point grid, an ico sphere on each point.
    pts = MeshBuilder()
    for j in range(3):
        for i in range(3):
            pts.vert((0.4 * i, 0.4 * j, 0.12))
    scatter = pts.to_object("gn_scatter")
    scatter.location = (-2.6, -2.0, 0.0)
    mod = scatter.modifiers.new("Scatter", "NODES")
    mod.node_group = _scatter_node_group(m_blue)

    # Negative scale: an asymmetric wedge, mirrored in x.
    wedge = bpy.data.meshes.new("wedge")
    wedge.from_pydata(
        [(0, 0, 0), (0.8, 0, 0), (0, 0, 0.6), (0, 0.5, 0), (0.8, 0.5, 0), (0, 0.5, 0.6)],
        [],
        [(0, 1, 2), (3, 5, 4), (0, 3, 4, 1), (1, 4, 5, 2), (0, 2, 5, 3)],
    )
    wedge.materials.append(m_yellow)
    wobj = link_object("mirrored_wedge", wedge)
    wobj.location = (2.4, -0.9, 0.0)
    wobj.scale = (-1.0, 1.0, 1.0)

    # One mesh, two materials (top and front faces use the second slot).
    mb = MeshBuilder()
    for k, q in enumerate(box_quads((-0.3, -0.3, 0.0), (0.3, 0.3, 0.6))):
        mb.quad(q, 2, mat=1 if k in (0, 1) else 0)
    two = mb.to_object("two_materials", [m_blue, m_red])
    two.location = (-0.3, 1.4, 0.0)
    two.rotation_euler = (0.0, 0.0, 0.4)

    # No material at all.
    mb = MeshBuilder()
    for q in box_quads((-0.25, -0.25, 0.0), (0.25, 0.25, 0.5)):
        mb.quad(q, 2)
    bare = mb.to_object("no_material")
    bare.location = (1.0, -1.9, 0.0)

    add_light("point", "POINT", (1.8, -1.5, 2.2), 200.0, shadow_soft_size=0.1)
    add_camera("camera", (0.3, -6.2, 2.6), lens=32.0, target=(0.0, 0.3, 0.6))


# --------------------------------------------------------------------------- HDRI courtyard

SKY_SIZE = (512, 256)  # equirectangular pixels, float (packed as a half-float EXR)
SKY_SUN = {"elevation": 30.0, "azimuth": 255.0, "radius": 1.0, "irradiance": 3.0}


def sky_pixels(w: int, h: int) -> list[float]:
    """RGBA rows bottom-up (Blender's order) of a clear sky: horizon haze to a blue zenith,
    dim ground, and a sun spot of ``SKY_SUN['radius']`` degrees whose radiance gives
    ``SKY_SUN['irradiance']`` W/m² at normal incidence. Blender's mapping (Cycles'): pixel
    (u, v) looks along θ = π (1 - v) from +z, φ = π - 2π u."""
    el, az = math.radians(SKY_SUN["elevation"]), math.radians(SKY_SUN["azimuth"])
    sun = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
    cos_r = math.cos(math.radians(SKY_SUN["radius"]))
    rows = []
    spot_omega = 0.0
    for r in range(h):
        theta = math.pi * (1.0 - (r + 0.5) / h)
        omega = (math.cos(math.pi * (1 - (r + 1) / h)) - math.cos(math.pi * (1 - r / h)))
        omega *= 2.0 * math.pi / w
        row = []
        for c in range(w):
            phi = math.pi - 2.0 * math.pi * (c + 0.5) / w
            d = (math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                 math.cos(theta))
            is_sun = _dot(d, sun) >= cos_r
            spot_omega += omega if is_sun else 0.0
            row.append((d[2], is_sun))
        rows.append(row)
    sun_l = SKY_SUN["irradiance"] / spot_omega
    out: list[float] = []
    for row in rows:
        for z, is_sun in row:
            if is_sun:
                rgb = (sun_l, 0.95 * sun_l, 0.85 * sun_l)
            elif z > 0:
                t = math.sqrt(z)  # haze near the horizon, blue overhead
                haze, blue = (0.9, 0.85, 0.8), (0.12, 0.22, 0.45)
                rgb = tuple((1 - t) * a + t * b for a, b in zip(haze, blue, strict=True))
            else:
                rgb = (0.06, 0.055, 0.05)
            out += [*rgb, 1.0]
    return out


def set_environment(scene, w: int, h: int) -> None:
    """World = Environment Texture of ``sky_pixels`` (packed into the file) through a
    Mapping node that turns it about Z (rotation 0: artists turn the sun there)."""
    img = bpy.data.images.new("sky", w, h, float_buffer=True, alpha=False)
    img.pixels.foreach_set(sky_pixels(w, h))
    img.file_format = "OPEN_EXR"
    img.use_half_precision = True
    img.pack()
    world = bpy.data.worlds.new("world")
    world.color = (0.3, 0.35, 0.45)
    nt = _new_tree(world)
    coord = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    tex = nt.nodes.new("ShaderNodeTexEnvironment")
    tex.image = img
    bg = nt.nodes.new("ShaderNodeBackground")
    out = nt.nodes.new("ShaderNodeOutputWorld")
    nt.links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], bg.inputs["Color"])
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    scene.world = world


def build_hdri_courtyard(cuts: int) -> None:
    scene = _setup_scene("hdri_courtyard", cuts, samples=256)
    set_environment(scene, *SKY_SIZE)
    h = 10.0 / cuts
    m_ground = diffuse_material("paving", (0.5, 0.48, 0.45))
    m_wall = diffuse_material("plaster", (0.8, 0.62, 0.45))
    m_stone = diffuse_material("stone", (0.6, 0.6, 0.62))
    mb = MeshBuilder()
    mb.quad_h([(-5, -5, 0), (5, -5, 0), (5, 5, 0), (-5, 5, 0)], h / 3)  # room for shadows
    mb.to_object("ground", [m_ground])
    # an L of walls open to the sun, low in the south (-y): the pillar's shadow climbs
    # the north wall
    add_box("wall_north", (-3.0, 2.0, 0.0), (3.0, 2.4, 2.5), h / 2, [m_wall])
    add_box("wall_east", (2.6, -2.0, 0.0), (3.0, 2.0, 2.5), h / 2, [m_wall])
    add_box("bench", (-1.5, 0.8, 0.0), (0.5, 1.3, 0.45), h / 4, [m_stone])
    add_box("pillar", (0.8, -1.2, 0.0), (1.2, -0.8, 2.0), h / 4, [m_stone])
    add_camera("camera", (-6.0, -6.5, 3.2), lens=28.0, target=(0.8, 0.6, 0.7))


_BUILDERS = {
    "cornell_box": build_cornell_box,
    "window_room": build_window_room,
    "lights_showcase": build_lights_showcase,
    "instances_modifiers": build_instances_modifiers,
    "hdri_courtyard": build_hdri_courtyard,
}


# --------------------------------------------------------------------------- command line


def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="build_samples.py", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument(
        "--only", choices=SCENE_NAMES, action="append", help="build only this scene (repeatable)"
    )
    ap.add_argument(
        "--cuts",
        type=int,
        default=DEFAULT_CUTS,
        help=f"mesh density (default {DEFAULT_CUTS}); a non-default value adds "
        "_cutsN to the file names",
    )
    args = ap.parse_args(argv)
    for name in args.only or SCENE_NAMES:
        suffix = "" if args.cuts == DEFAULT_CUTS else f"_cuts{args.cuts}"
        path = os.path.join(args.out, f"{name}{suffix}.blend")
        save(name, path, cuts=args.cuts)
        nverts = sum(len(o.data.vertices) for o in bpy.context.scene.objects if o.type == "MESH")
        print(f"[build_samples] {path}: {nverts} mesh vertices (Blender {bpy.app.version_string})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
