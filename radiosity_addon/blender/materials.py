"""Reduce a Blender material to what radiosity can use: diffuse albedo and emitted radiance.

Radiosity only transports diffuse light, so a node tree is read for the few shaders whose
diffuse part is well defined (Principled, Diffuse, Emission, plus Add/Mix of those).
Anything else falls back to the material's viewport colour and says so in the note, so an
artist can see why a bake does not match a render.  Node colours are scene-linear already.
"""

from __future__ import annotations

import os

import numpy as np

DEFAULT_REFLECTANCE = (0.8, 0.8, 0.8)  # Cycles' default surface for objects without material
MAX_REFLECTANCE = 0.999  # the core needs ρ < 1 so that inter-reflection converges
_MAX_IMAGE_PIXELS = 2048 * 2048  # bigger textures are averaged from a downscaled copy

_LINEAR_SPACES = {
    "Non-Color", "Linear Rec.709", "scene_linear", "Linear", "Raw", "Linear CIE-XYZ E",
}


class _Unsupported(Exception):
    """A node tree piece we cannot reduce to diffuse albedo + emission."""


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
        raise _Unsupported(f"image '{image.name}' has no pixels (missing file?)")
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


def _linked_from(socket):
    """The output socket feeding ``socket`` (through reroutes), or None if unlinked."""
    seen = 0
    while socket.is_linked and seen < 64:
        links = [lk for lk in socket.links if not lk.is_muted and lk.is_valid]
        if not links:
            return None
        out = links[0].from_socket
        node = out.node
        if node.bl_idname == "NodeReroute":
            socket = node.inputs[0]
            seen += 1
            continue
        return out
    return None


def _color_input(socket, notes: list[str]) -> np.ndarray:
    """RGB of a colour input: its default value, or the average of a linked Image Texture."""
    out = _linked_from(socket)
    if out is None:
        return np.array(socket.default_value[:3], dtype=np.float64)
    node = out.node
    if node.bl_idname == "ShaderNodeTexImage" and not node.mute and out.identifier == "Color":
        if node.image is None:
            raise _Unsupported(f"Image Texture '{node.name}' has no image")
        rgb, note = image_average_linear(node.image)
        if note:
            notes.append(note)
        return rgb
    if node.bl_idname in ("ShaderNodeRGB",) and not node.mute:
        return np.array(out.default_value[:3], dtype=np.float64)
    raise _Unsupported(f"'{socket.name}' is driven by node '{node.name}' ({node.bl_idname})")


def _float_input(socket) -> float:
    if _linked_from(socket) is not None:
        raise _Unsupported(f"'{socket.name}' is driven by a node")
    return float(socket.default_value)


def _input(node, *names):
    for name in names:
        sock = node.inputs.get(name)
        if sock is not None:
            return sock
    raise _Unsupported(f"node '{node.name}' lacks input {names[0]!r}")


def _shader(out, notes: list[str], depth: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(reflectance, emission) of the closure produced by output socket ``out``."""
    if depth > 32:
        raise _Unsupported("shader tree too deep")
    node = out.node
    if node.mute:
        raise _Unsupported(f"node '{node.name}' is muted")
    kind = node.bl_idname
    zero = np.zeros(3)
    if kind == "ShaderNodeBsdfPrincipled":
        base = _color_input(_input(node, "Base Color"), notes)
        metallic = min(max(_float_input(_input(node, "Metallic")), 0.0), 1.0)
        trans_sock = _input(node, "Transmission Weight", "Transmission")
        trans = min(max(_float_input(trans_sock), 0.0), 1.0)
        # Metal and glass lobes are not diffuse; what is left of the base colour is.
        refl = base * (1.0 - metallic) * (1.0 - trans)
        em_sock = node.inputs.get("Emission Color") or node.inputs.get("Emission")
        em = zero
        if em_sock is not None:
            strength = _float_input(_input(node, "Emission Strength"))
            em = _color_input(em_sock, notes) * strength if strength != 0.0 else zero
        alpha = node.inputs.get("Alpha")
        if alpha is not None and (_linked_from(alpha) is not None or alpha.default_value < 1.0):
            notes.append("alpha (transparency) is ignored")
        return refl, em
    if kind == "ShaderNodeBsdfDiffuse":
        return _color_input(_input(node, "Color"), notes), zero
    if kind == "ShaderNodeEmission":
        strength = _float_input(_input(node, "Strength"))
        return zero, _color_input(_input(node, "Color"), notes) * strength
    if kind == "ShaderNodeAddShader":
        parts = [_closure_of(s, notes, depth) for s in node.inputs[:2]]
        return parts[0][0] + parts[1][0], parts[0][1] + parts[1][1]
    if kind == "ShaderNodeMixShader":
        fac = min(max(_float_input(node.inputs[0]), 0.0), 1.0)
        a = _closure_of(node.inputs[1], notes, depth)
        b = _closure_of(node.inputs[2], notes, depth)
        return a[0] * (1 - fac) + b[0] * fac, a[1] * (1 - fac) + b[1] * fac
    raise _Unsupported(f"shader node '{node.name}' ({kind}) is not supported")


def _closure_of(socket, notes, depth):
    out = _linked_from(socket)
    if out is None:
        return np.zeros(3), np.zeros(3)  # an unlinked shader input is no closure (black)
    return _shader(out, notes, depth + 1)


def nodes_always_on(idblock) -> bool:
    """Whether ``idblock``'s type always renders from its node tree: ``use_nodes`` is
    deprecated and reads True (materials and worlds from Blender 5.0, lights from 5.1).
    Asked of RNA, so the flag itself is never read where it only warns."""
    prop = type(idblock).bl_rna.properties.get("use_nodes")
    return prop is None or bool(getattr(prop, "is_deprecated", False))


def uses_nodes(idblock) -> bool:
    """Whether Cycles renders ``idblock`` (material/world/light) from its node tree."""
    if idblock.node_tree is None:
        return False
    return nodes_always_on(idblock) or bool(idblock.use_nodes)


def enable_nodes(idblock):
    """Give ``idblock`` a node tree that Cycles renders; returns the tree."""
    if not nodes_always_on(idblock) or idblock.node_tree is None:
        idblock.use_nodes = True
    return idblock.node_tree


def active_output(node_tree, idname: str = "ShaderNodeOutputMaterial"):
    """The output node Cycles renders: the active one among targets ALL/CYCLES."""
    outs = [n for n in node_tree.nodes if n.bl_idname == idname and n.target in ("ALL", "CYCLES")]
    for n in outs:
        if n.is_active_output:
            return n
    return outs[0] if outs else None


def material_response(material) -> tuple[np.ndarray, np.ndarray, str | None]:
    """(reflectance rgb, emitted radiance rgb, note) of ``material`` for the radiosity core.

    ``note`` is None when the material was understood exactly; otherwise it names the
    material and what was approximated (fallback to viewport colour, clamping, ...)."""
    if material is None:
        return np.array(DEFAULT_REFLECTANCE), np.zeros(3), None
    notes: list[str] = []
    tree = material.node_tree
    use_nodes = uses_nodes(material)
    try:
        if not use_nodes or tree is None:
            # Cycles renders a node-less material as a diffuse BSDF of the viewport colour.
            refl, em = np.array(material.diffuse_color[:3], dtype=np.float64), np.zeros(3)
        else:
            out = active_output(tree)
            if out is None:
                raise _Unsupported("no Material Output node")
            surf = _linked_from(out.inputs["Surface"])
            if surf is None:
                raise _Unsupported("nothing connected to the Material Output surface")
            refl, em = _shader(surf, notes)
    except _Unsupported as exc:
        notes.append(f"{exc}; using the viewport display colour")
        refl, em = np.array(material.diffuse_color[:3], dtype=np.float64), np.zeros(3)
    refl = np.asarray(refl, dtype=np.float64)
    em = np.asarray(em, dtype=np.float64)
    if not (np.all(np.isfinite(refl)) and np.all(np.isfinite(em))):
        notes.append("non-finite colour replaced by defaults")
        refl = np.where(np.isfinite(refl), refl, DEFAULT_REFLECTANCE[0])
        em = np.where(np.isfinite(em), em, 0.0)
    if np.any(refl >= 1.0) or np.any(refl < 0.0):
        notes.append(f"reflectance {np.round(refl, 3).tolist()} clamped to [0, {MAX_REFLECTANCE}]")
    refl = np.clip(refl, 0.0, MAX_REFLECTANCE)
    if np.any(em < 0.0):
        notes.append("negative emission set to 0")
        em = np.clip(em, 0.0, None)
    note = f"Material '{material.name}': " + "; ".join(notes) if notes else None
    return refl, em, note
