"""Any world shader as light: Cycles renders the world alone, so Sky Textures, mixed
backgrounds, mirror balls and whatever else the node tree does are seen as Cycles sees
them. The render looks at a copy of the world as a diffuse ray would: camera visibility
on, and a Light Path node's outputs (at the top of the tree) set to a diffuse bounce's.

1. A coarse equirectangular panorama (camera at the origin turned (90°, 0, -90°): it
   looks along +X with +Z up, which puts the panorama in the core's mapping).
2. A sun disc is a fraction of a coarse pixel, so the panorama's few samples in it are
   noise (±10 % and worse). Each compact bright spot (environment.find_spots) is rendered
   again through a narrow camera aimed at it, where the disc covers hundreds of pixels.
   The close-up's pixels that fall in the spot's own panorama pixels become a sun lamp
   (their light above the sky around them), and those panorama pixels take that sky
   level: the spot's light is counted once. Wider bright regions stay in the panorama,
   where the core's split_suns turns them into suns of exactly their light.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile

import numpy as np

from ..core.environment import EnvironmentMap, find_spots, spot_threshold, sun_of
from ..core.geometry import luminance
from ..core.scene import SunLight
from .node_trees import all_nodes

PROBE_SIZE = (512, 256)  # 0.7° a pixel: a sky is smooth once its suns are out
PROBE_SAMPLES = 16
CROP_PIXELS = 128  # a spot's close-up, square
CROP_SAMPLES = 16
CROP_MIN_FOV = math.radians(3.0)
COMPACT = math.radians(3.0)  # spots reaching further from their axis are left as they are

# a diffuse bounce off a surface, as Light Path reports it
_DIFFUSE_RAY = {
    "Is Camera Ray": 0.0, "Is Shadow Ray": 0.0, "Is Diffuse Ray": 1.0, "Is Glossy Ray": 0.0,
    "Is Singular Ray": 0.0, "Is Reflection Ray": 1.0, "Is Transmission Ray": 0.0,
    "Is Volume Scatter Ray": 0.0, "Ray Depth": 1.0, "Diffuse Depth": 1.0,
    "Glossy Depth": 0.0, "Transparent Depth": 0.0, "Transmission Depth": 0.0,
}


def world_environment(world) -> tuple[EnvironmentMap, list[SunLight], list[str]]:
    """The world rendered as (environment map without its compact suns, those suns,
    notes for the report). Raises RuntimeError where the render would not be the light
    Cycles bakes with (an image without pixels renders magenta)."""
    import bpy

    world = getattr(world, "original", world)  # an evaluated copy cannot go into a scene
    _check_images(world.node_tree)
    notes = []
    view = world.copy()
    try:
        if _as_diffuse_ray(view.node_tree):
            notes.append("its Light Path node read as for a diffuse bounce")
        if _in_groups(view.node_tree, "ShaderNodeLightPath"):
            notes.append("a Light Path node inside a group is read as for camera rays")
        vis = getattr(view, "cycles_visibility", None)
        if vis is not None:
            vis.camera = True
        pano = EnvironmentMap(finite_radiance(render_world(view)))
        suns = []
        radiance = pano.radiance.copy()
        h, w, _ = radiance.shape
        threshold = spot_threshold(pano)
        for px in find_spots(pano):
            dirs = pano.directions_of(px // w, px % w)
            axis = dirs.mean(axis=0)
            axis /= np.linalg.norm(axis)
            reach = float(np.arccos(np.clip(dirs @ axis, -1.0, 1.0)).max()) + math.pi / h
            if reach > COMPACT:
                continue  # a wide light: the core splits it from the panorama exactly
            fov = max(CROP_MIN_FOV, 2.0 * reach + 6.0 * math.pi / h)
            try:
                got = _sun_from_crop(view, pano, px, axis, fov, threshold)
            except Exception:  # noqa: BLE001 - this spot stays in the panorama
                continue
            if got is None:
                continue
            sun, sky = got
            suns.append(sun)
            radiance.reshape(-1, 3)[px] = sky
        return EnvironmentMap(radiance), suns, notes
    finally:
        bpy.data.worlds.remove(view)


def _sun_from_crop(world, pano: EnvironmentMap, px: np.ndarray, axis, fov: float,
                   threshold: float):
    """(sun lamp, sky radiance around it) from a close-up of the spot with panorama
    pixels ``px``, or None where the close-up shows nothing above the threshold."""
    n = CROP_PIXELS
    img = finite_radiance(render_world(world, size=(n, n), samples=CROP_SAMPLES, aim=(axis, fov)))
    half = math.tan(fov / 2)
    c = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    y, x = np.meshgrid(c * half, c * half, indexing="ij")  # rows bottom-up: y up
    q = 1.0 + x * x + y * y
    omega = ((2.0 * half / n) ** 2 / q**1.5).reshape(-1)  # a plane pixel's solid angle
    local = np.stack([x, y, -np.ones_like(x)], axis=-1) / np.sqrt(q)[..., None]
    dirs = local.reshape(-1, 3) @ _look_frame(axis).T
    rad = img.reshape(-1, 3).astype(np.float64)
    mine = np.isin(pano.pixel_index(dirs), px)  # where the panorama had this spot
    bright = mine & (luminance(rad) > threshold)
    if not bright.any():
        return None
    around = ~mine & (luminance(rad) <= threshold)
    sky = np.median(rad[around], axis=0) if around.any() else np.zeros(3)
    delta = np.maximum(rad[bright] - sky, 0.0)
    sun = sun_of(dirs[bright], delta, omega[bright], 2.0 * half / n)
    # the spot's area also held sky: it stays in the panorama (its pixels take `sky`)
    # while the sun takes the rest; both from the close-up, counted once
    if not (np.isfinite(sun.irradiance).all() and np.isfinite(sun.direction).all()):
        return None
    return sun, sky.astype(np.float32)


def finite_radiance(radiance: np.ndarray) -> np.ndarray:
    """float32 radiance with non-finite and negative values set to 0."""
    return np.where(np.isfinite(radiance), np.maximum(radiance, 0.0), 0.0).astype(np.float32)


def _check_images(tree) -> None:
    """An image node without pixels renders Cycles' magenta: not the artist's light."""
    for node in all_nodes(tree):
        if node.bl_idname in ("ShaderNodeTexEnvironment", "ShaderNodeTexImage"):
            img = node.image
            if img is None or 0 in tuple(img.size):
                name = f"'{img.name}'" if img is not None else "no image"
                raise RuntimeError(f"'{node.name}' has {name} without pixels (missing file?)")


def _in_groups(tree, kind: str) -> bool:
    """Whether a node of type ``kind`` sits inside a group node of ``tree``."""
    return any(
        getattr(n, "node_tree", None) is not None
        and any(m.bl_idname == kind for m in all_nodes(n.node_tree))
        for n in tree.nodes
    )


def _as_diffuse_ray(tree) -> bool:
    """Replace the links out of the tree's own Light Path nodes by a diffuse bounce's
    values; True if there were any."""
    found = False
    for node in [n for n in tree.nodes if n.bl_idname == "ShaderNodeLightPath"]:
        found = True
        for out in node.outputs:
            for link in list(out.links):
                value = tree.nodes.new("ShaderNodeValue")
                value.outputs[0].default_value = _DIFFUSE_RAY.get(out.name, 1e10)
                tree.links.new(value.outputs[0], link.to_socket)
    return found


def _look_frame(axis: np.ndarray) -> np.ndarray:
    """Columns: the camera's x (right), y (up) and z (backwards) in world space for a
    camera looking along ``axis``, up toward +Z (or +Y looking straight up or down)."""
    fwd = np.asarray(axis, float) / np.linalg.norm(axis)
    up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.99 else np.array([0.0, 1.0, 0.0])
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(right, fwd), -fwd], axis=1)


def render_world(world, size: tuple[int, int] = PROBE_SIZE, samples: int = PROBE_SAMPLES,
                 aim: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """(H, W, 3) float32 scene-linear radiance of ``world``, rows bottom-up: the whole
    sphere as an equirectangular panorama, or with ``aim`` = (direction, field of view)
    a square perspective close-up. Everything it adds to the file (a scene, a camera, an
    image) is removed again, also on failure."""
    import bpy
    from mathutils import Matrix

    world = getattr(world, "original", world)  # an evaluated copy cannot go into a scene
    w, h = size
    tmpdir = tempfile.mkdtemp(prefix="radiosity_world_")
    scene = bpy.data.scenes.new("radiosity_world_probe")
    cam_data = bpy.data.cameras.new("radiosity_world_probe")
    cam = bpy.data.objects.new("radiosity_world_probe", cam_data)
    image = None
    results = {im.name for im in bpy.data.images if im.type == "RENDER_RESULT"}
    try:
        scene.world = world
        scene.collection.objects.link(cam)
        scene.camera = cam
        if aim is None:
            cam_data.type = "PANO"
            cam_data.panorama_type = "EQUIRECTANGULAR"
            cam.rotation_euler = (math.pi / 2, 0.0, -math.pi / 2)
        else:
            cam_data.type = "PERSP"
            cam_data.sensor_fit = "HORIZONTAL"
            cam_data.angle = aim[1]
            m = np.eye(4)
            m[:3, :3] = _look_frame(aim[0])
            cam.matrix_world = Matrix(m.tolist())
        r = scene.render
        r.engine = "CYCLES"
        r.resolution_x, r.resolution_y, r.resolution_percentage = w, h, 100
        r.film_transparent = False
        r.use_compositing = False
        r.use_sequencer = False
        r.image_settings.file_format = "OPEN_EXR"
        r.image_settings.color_depth = "32"
        cy = scene.cycles
        cy.device = "CPU"
        cy.samples = samples
        cy.use_adaptive_sampling = False
        cy.use_denoising = False
        cy.seed = 0
        scene.view_settings.view_transform = "Standard"  # EXR stores linear anyway
        path = os.path.join(tmpdir, "world.exr")
        r.filepath = path
        bpy.ops.render.render(write_still=True, scene=scene.name)
        image = bpy.data.images.load(path)
        px = np.empty(w * h * 4, np.float32)
        image.pixels.foreach_get(px)
        return np.ascontiguousarray(px.reshape(h, w, 4)[..., :3])
    finally:
        if image is not None:
            bpy.data.images.remove(image)
        for im in [im for im in bpy.data.images if im.type == "RENDER_RESULT"]:
            if im.name not in results:  # the render made it: not the artist's
                bpy.data.images.remove(im)
        # in one call: scenes.remove() after a render crashed Blender 4.3 under `-c`
        bpy.data.batch_remove([cam, cam_data, scene])
        shutil.rmtree(tmpdir, ignore_errors=True)
