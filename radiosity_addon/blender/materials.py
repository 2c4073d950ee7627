"""Reduce a Blender material to what radiosity can use: diffuse albedo and emitted radiance.

Radiosity only transports diffuse light, so a node tree is read for the few shaders whose
diffuse part is well defined (Principled, Diffuse, Emission, plus Add/Mix of those) with
plain values: ``plain_response``. Anything else (textures, Mix or Color Ramp nodes,
attributes, groups) Cycles evaluates over the surfaces (material_bake.py); where it
cannot, ``material_response`` reduces an image to its average and anything else to the
material's viewport colour, and says so in the note, so an artist can see why a bake
does not match a render.  Node colours are scene-linear already.
"""

from __future__ import annotations

import numpy as np

from .images import image_average_linear
from .node_trees import Unsupported, active_output, linked_from, uses_nodes

DEFAULT_REFLECTANCE = (0.8, 0.8, 0.8)  # Cycles' default surface for objects without material
MAX_REFLECTANCE = 0.999  # the core needs ρ < 1 so that inter-reflection converges


class _Notes(list):
    """The notes of one reading, and whether it may average images (``plain`` not)."""

    def __init__(self, plain: bool = False):
        super().__init__()
        self.plain = plain


def _color_input(socket, notes: _Notes) -> np.ndarray:
    """RGB of a colour input: its default value, or the average of a linked Image Texture."""
    out = linked_from(socket)
    if out is None:
        return np.array(socket.default_value[:3], dtype=np.float64)
    node = out.node
    if (node.bl_idname == "ShaderNodeTexImage" and not node.mute and out.identifier == "Color"
            and not notes.plain):
        if node.image is None:
            raise Unsupported(f"Image Texture '{node.name}' has no image")
        rgb, note = image_average_linear(node.image)
        if note:
            notes.append(note)
        return rgb
    if node.bl_idname in ("ShaderNodeRGB",) and not node.mute:
        return np.array(out.default_value[:3], dtype=np.float64)
    raise Unsupported(f"'{socket.name}' is driven by node '{node.name}' ({node.bl_idname})")


def _float_input(socket) -> float:
    if linked_from(socket) is not None:
        raise Unsupported(f"'{socket.name}' is driven by a node")
    return float(socket.default_value)


def _input(node, *names):
    for name in names:
        sock = node.inputs.get(name)
        if sock is not None:
            return sock
    raise Unsupported(f"node '{node.name}' lacks input {names[0]!r}")


def _shader(out, notes: _Notes, depth: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(reflectance, emission) of the closure produced by output socket ``out``."""
    if depth > 32:
        raise Unsupported("shader tree too deep")
    node = out.node
    if node.mute:
        raise Unsupported(f"node '{node.name}' is muted")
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
        if alpha is not None and (linked_from(alpha) is not None or alpha.default_value < 1.0):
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
    raise Unsupported(f"shader node '{node.name}' ({kind}) is not supported")


def _closure_of(socket, notes, depth):
    out = linked_from(socket)
    if out is None:
        return np.zeros(3), np.zeros(3)  # an unlinked shader input is no closure (black)
    return _shader(out, notes, depth + 1)


def _read(material, notes: _Notes) -> tuple[np.ndarray, np.ndarray]:
    """(reflectance, emission) of the material's surface; raises Unsupported."""
    tree = material.node_tree
    if not uses_nodes(material) or tree is None:
        # Cycles renders a node-less material as a diffuse BSDF of the viewport colour.
        return np.array(material.diffuse_color[:3], dtype=np.float64), np.zeros(3)
    out = active_output(tree)
    if out is None:
        raise Unsupported("no Material Output node")
    surf = linked_from(out.inputs["Surface"])
    if surf is None:
        raise Unsupported("nothing connected to the Material Output surface")
    return _shader(surf, notes)


def plain_response(material) -> tuple[np.ndarray, np.ndarray, str | None] | None:
    """``material_response`` where the material is plain values only (every colour and
    factor a number, no texture or other node feeding them): exact, and the same on
    every point of its surfaces. None where Cycles has to evaluate it."""
    if material is None:
        return material_response(None)
    notes = _Notes(plain=True)
    try:
        refl, em = _read(material, notes)
    except Unsupported:
        return None
    return _finish(material, refl, em, notes)


def material_response(material) -> tuple[np.ndarray, np.ndarray, str | None]:
    """(reflectance rgb, emitted radiance rgb, note) of ``material`` for the radiosity core,
    one value for all its surfaces: an image is its average.

    ``note`` is None when the material was understood exactly; otherwise it names the
    material and what was approximated (fallback to viewport colour, clamping, ...)."""
    if material is None:
        return np.array(DEFAULT_REFLECTANCE), np.zeros(3), None
    notes = _Notes()
    try:
        refl, em = _read(material, notes)
    except Unsupported as exc:
        notes.append(f"{exc}; using the viewport display colour")
        refl, em = np.array(material.diffuse_color[:3], dtype=np.float64), np.zeros(3)
    return _finish(material, refl, em, notes)


def _finish(material, refl, em, notes: list[str]) -> tuple[np.ndarray, np.ndarray, str | None]:
    """Values the core can take (finite, reflectance below 1), and the note."""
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
