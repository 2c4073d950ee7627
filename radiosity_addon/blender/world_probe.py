"""Any world shader as light: Cycles renders the world alone, so Sky Textures, mixed
backgrounds, mirror balls and whatever else the node tree does are seen as Cycles sees
them (by camera rays: a Light Path node that tells camera rays from diffuse ones is read
as for camera rays).

1. A coarse equirectangular panorama (camera at the origin turned (90°, 0, -90°): it
   looks along +X with +Z up, which puts the panorama in the core's mapping).
2. A sun disc is a fraction of a coarse pixel, so the panorama's few samples in it are
   noise (±10 % and worse). Each bright spot of the panorama (environment.split_suns) is
   rendered again through a narrow camera aimed at it, where the disc covers hundreds of
   pixels; its light there becomes a sun lamp, and the panorama's spot pixels take the
   sky level around it.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile

import numpy as np

from ..core.environment import SUN_CONTRAST, EnvironmentMap, split_suns
from ..core.geometry import luminance
from ..core.scene import SunLight

PROBE_SIZE = (512, 256)  # 0.7° a pixel: a sky is smooth once its suns are out
PROBE_SAMPLES = 16
CROP_PIXELS = 128  # a spot's close-up, square
CROP_SAMPLES = 16
CROP_MIN_FOV = math.radians(3.0)


def world_environment(world) -> tuple[EnvironmentMap, list[SunLight]]:
    """The world rendered as (environment map without its suns, the suns)."""
    pano = EnvironmentMap(render_world(world))
    _, coarse = split_suns(pano)
    if not coarse:
        return pano, []
    threshold = SUN_CONTRAST * float(luminance(pano.mean()))
    radiance = pano.radiance.copy()
    h, w, _ = radiance.shape
    dirs = pano.directions().reshape(-1, 3)
    suns = []
    for sun in coarse:
        fov = max(CROP_MIN_FOV, 3.0 * sun.angle + 4.0 * math.pi / h)
        close = _sun_from_crop(world, sun.direction, fov, threshold)
        if close is None:
            continue
        suns.append(close)
        # the panorama's pixels of this spot: the sky level around it
        near = dirs @ sun.direction > math.cos(fov / 2)
        spot = near & (luminance(radiance.reshape(-1, 3)) > threshold)
        ring = near & ~spot
        level = np.median(radiance.reshape(-1, 3)[ring], axis=0) if ring.any() else 0.0
        radiance.reshape(-1, 3)[spot] = level
    return EnvironmentMap(radiance), suns


def _sun_from_crop(world, axis: np.ndarray, fov: float, threshold: float) -> SunLight | None:
    """A sun lamp for the spot around ``axis`` from a close-up render: its irradiance
    Σ (L - sky)·Ω over the spot's pixels, its direction and spread as split_suns takes
    them."""
    n = CROP_PIXELS
    img = render_world(world, size=(n, n), samples=CROP_SAMPLES, aim=(axis, fov))
    half = math.tan(fov / 2)
    c = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    y, x = np.meshgrid(c * half, c * half, indexing="ij")  # rows bottom-up: y up
    q = 1.0 + x * x + y * y
    omega = (2.0 * half / n) ** 2 / q**1.5  # a plane pixel's solid angle
    local = np.stack([x, y, -np.ones_like(x)], axis=-1) / np.sqrt(q)[..., None]
    frame = _look_frame(axis)  # camera axes as columns: world = frame @ local
    dirs = local.reshape(-1, 3) @ frame.T
    lum = luminance(img).reshape(-1)
    spot = lum > threshold
    if not spot.any():
        return None
    rad = img.reshape(-1, 3).astype(np.float64)
    sky = np.median(rad[~spot], axis=0) if (~spot).any() else np.zeros(3)
    delta = np.maximum(rad[spot] - sky, 0.0)
    om = omega.reshape(-1)[spot]
    irradiance = (delta * om[:, None]).sum(axis=0)
    weight = luminance(delta) * om
    direction = (dirs[spot] * weight[:, None]).sum(axis=0)
    direction /= max(np.linalg.norm(direction), 1e-30)
    theta = np.arccos(np.clip(dirs[spot] @ direction, -1.0, 1.0))
    m2 = float((weight * theta**2).sum() / max(weight.sum(), 1e-300))
    angle = 2.0 * math.sqrt(2.0 * m2 + (2.0 * half / n) ** 2 / 3)
    return SunLight(direction=direction, irradiance=irradiance, angle=angle)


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


def has_light_path(world) -> bool:
    """Whether the world's nodes ask which kind of ray is looking (camera vs diffuse)."""
    tree = getattr(world, "node_tree", None)
    return tree is not None and any(n.bl_idname == "ShaderNodeLightPath" for n in tree.nodes)
