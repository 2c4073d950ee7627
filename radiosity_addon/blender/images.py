"""Image pixels as scene-linear RGB, and the sRGB transfer functions."""

from __future__ import annotations

import os

import numpy as np

from .node_trees import Unsupported

_MAX_IMAGE_PIXELS = 2048 * 2048  # bigger textures are averaged from a downscaled copy

_LINEAR_SPACES = {
    "Non-Color", "Linear Rec.709", "scene_linear", "Linear", "Raw", "Linear CIE-XYZ E",
}


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB EOTF (IEC 61966-2-1), the transform Blender applies to sRGB byte images."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Inverse of :func:`srgb_to_linear` (what Blender stores in BYTE_COLOR attributes)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, None)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1.0 / 2.4) - 0.055)


def image_linear_pixels(image, max_pixels: int = _MAX_IMAGE_PIXELS):
    """(H, W, 3) float32 scene-linear RGB of an image, rows bottom-up as Blender stores
    them (downscaled to at most ``max_pixels``), and a note on its colour space or None.

    Float buffers are already scene-linear in Blender; byte buffers are in the image's
    colour space."""
    note = None
    w, h = image.size[:]
    if w * h == 0:
        raise Unsupported(f"image '{image.name}' has no pixels (missing file?)")
    if w * h > max_pixels and _reloads(image):
        tmp = image.copy()  # Blender scales it without holding the whole float buffer twice
        try:
            f = (max_pixels / (w * h)) ** 0.5
            tmp.scale(max(1, int(w * f)), max(1, int(h * f)))
            rgb = _pixels(tmp)
        finally:
            import bpy

            bpy.data.images.remove(tmp)
    else:  # a copy of an unsaved image is blank: read it and average blocks of pixels
        rgb = _pixels(image)
        k = int(np.ceil((w * h / max_pixels) ** 0.5))
        if k > 1:
            rgb = _block_mean(rgb, k)
    if not image.is_float:
        space = image.colorspace_settings.name
        if space not in _LINEAR_SPACES:
            if "sRGB" not in space:
                note = f"image '{image.name}' colour space '{space}' treated as sRGB"
            rgb = srgb_to_linear(rgb).astype(np.float32)
    return np.ascontiguousarray(rgb), note


def _reloads(image) -> bool:
    """Whether a copy of ``image`` holds its pixels: a file or packed data, not edited."""
    import bpy

    if image.is_dirty or image.source not in {"FILE", "SEQUENCE", "MOVIE"}:
        return False
    return image.packed_file is not None or os.path.isfile(bpy.path.abspath(image.filepath))


def _pixels(image) -> np.ndarray:
    w, h = image.size[:]
    px = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(px)
    return px.reshape(h, w, 4)[..., :3]


def _block_mean(rgb: np.ndarray, k: int) -> np.ndarray:
    """Mean over k×k blocks (edge blocks over what they hold)."""
    h, w, _ = rgb.shape
    hh, ww = -(-h // k), -(-w // k)
    pad = np.zeros((hh * k, ww * k, 3), np.float64)
    cnt = np.zeros((hh * k, ww * k, 1))
    pad[:h, :w] = rgb
    cnt[:h, :w] = 1.0
    s = pad.reshape(hh, k, ww, k, 3).sum(axis=(1, 3))
    n = cnt.reshape(hh, k, ww, k, 1).sum(axis=(1, 3))
    return (s / n).astype(np.float32)


def image_average_linear(image) -> tuple[np.ndarray, str | None]:
    """Mean scene-linear RGB of an image (what a uniformly sampled texture averages to).

    Averaging happens after linearisation: the mean of sRGB values is too dark."""
    rgb, note = image_linear_pixels(image)
    return rgb.reshape(-1, 3).astype(np.float64).mean(axis=0), note
