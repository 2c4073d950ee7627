"""Relight: the output attribute as Σ strength · tint · layer over the light groups'
layers of the last bake, rewritten live as a strength or tint changes (no new bake).

The layers are read once (``foreach_get``) into numpy arrays and kept; each change is a
weighted sum and one ``foreach_set`` per mesh. The cache is dropped when a bake writes
new layers, a file is loaded, or undo/redo may have replaced the meshes' data.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np
from bpy.app.handlers import persistent


@dataclass
class _MeshLayers:
    layers: np.ndarray  # (3, L, G) float64: per channel, a matrix-vector product mixes
    out: np.ndarray  # (L, 4) float32 buffer, alpha 1
    loop_verts: np.ndarray | None  # (L,) for dithering byte outputs


_cache: dict = {}  # (scene name, attribute, layer names) -> {mesh name: _MeshLayers}
_muted = False  # set while the add-on itself sets strengths and tints


def invalidate() -> None:
    """Forget the cached layers (a bake wrote new ones, the file or undo changed them)."""
    _cache.clear()


def _read(attr, n: int) -> np.ndarray:
    buf = np.empty(n * 4, np.float32)
    attr.data.foreach_get("color", buf)
    return buf.reshape(n, 4)[:, :3]


def _meshes(scene) -> dict:
    """The cached layers of every mesh that holds the output attribute and all layers."""
    props = scene.radiosity
    names = tuple(g.attribute for g in props.relight_groups)
    key = (scene.name, props.relight_attribute, names)
    found = _cache.get(key)
    if found is not None:
        return found
    found = {}
    for mesh in bpy.data.meshes:
        if mesh.library is not None or mesh.is_editmode:
            continue
        attrs = mesh.attributes
        out = attrs.get(props.relight_attribute)
        layers = [attrs.get(n) for n in names]
        if out is None or out.domain != "CORNER" or any(
                a is None or a.domain != "CORNER" or a.data_type != "FLOAT_COLOR"
                for a in layers):
            continue
        n = len(mesh.loops)
        verts = None
        if out.data_type == "BYTE_COLOR":
            verts = np.empty(n, np.int32)
            mesh.loops.foreach_get("vertex_index", verts)
        stacked = np.stack([_read(a, n) for a in layers])  # (G, L, 3)
        found[mesh.name] = _MeshLayers(
            np.ascontiguousarray(stacked.transpose(2, 1, 0), np.float64),
            np.ones((n, 4), np.float32), verts)
    _cache.clear()
    _cache[key] = found
    return found


def weights(scene) -> np.ndarray:
    """(G, 3) strength × tint of each group."""
    groups = scene.radiosity.relight_groups
    return np.array([[g.strength * c for c in g.tint] for g in groups],
                    np.float64).reshape(-1, 3)


def mix(layers: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
    """``out[:, c] = Σ_g w[g, c] · layers[c, :, g]``, in float64 (a sum of a few float32
    layers is then exact: with unit weights the output is their sum, rounded once)."""
    for c in range(3):
        out[:, c] = layers[c] @ w[:, c]


def apply(scene) -> list[str]:
    """Write the mix into the output attribute of every mesh holding the layers; returns
    the meshes written."""
    props = scene.radiosity
    if not props.relight_groups or not props.relight_attribute:
        return []
    from .attributes import dither_to_bytes

    w = weights(scene)
    written = []
    for name, cached in _meshes(scene).items():
        mesh = bpy.data.meshes.get(name)
        attr = None if mesh is None else mesh.attributes.get(props.relight_attribute)
        if attr is None or len(mesh.loops) != len(cached.out):
            invalidate()  # the mesh changed: read the layers again next time
            continue
        out = cached.out
        mix(cached.layers, w, out)
        if cached.loop_verts is not None and attr.data_type == "BYTE_COLOR" and (
                props.byte_dither):
            values = dither_to_bytes(out, cached.loop_verts)
        else:
            values = out
        attr.data.foreach_set("color", values.ravel())
        mesh.update()
        written.append(name)
    return written


def on_change(scene) -> None:
    """A strength or tint changed (property update): relight, unless a bake is running
    (its own attributes are being written)."""
    from .operators import RADIOSITY_OT_bake

    if _muted or scene is None or RADIOSITY_OT_bake._running:
        return
    apply(scene)


def set_groups(scene, attribute: str, layers: list) -> None:
    """Record a bake's layers ((group, attribute) pairs) at strength 1 and white: the mix
    is then the bake."""
    props = scene.radiosity
    props.relight_groups.clear()
    props.relight_attribute = attribute if layers else ""
    for group, attr in layers:
        item = props.relight_groups.add()  # defaults: strength 1, white
        item.group, item.attribute = group, attr
        item.name = group
    invalidate()


class RADIOSITY_OT_relight_reset(bpy.types.Operator):
    """Put every light group back to strength 1 and white: the output is the bake again"""

    bl_idname = "radiosity.relight_reset"
    bl_label = "Reset Relight"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        props = getattr(context.scene, "radiosity", None)
        return props is not None and len(props.relight_groups) > 0

    def execute(self, context):
        global _muted
        scene = context.scene
        _muted = True  # each assignment would relight: set them all, then mix once
        try:
            for g in scene.radiosity.relight_groups:
                g.strength, g.tint = 1.0, (1.0, 1.0, 1.0)
        finally:
            _muted = False
        apply(scene)
        return {"FINISHED"}


def draw(layout, context) -> None:
    """The Relight panel: a strength and a tint per light group of the last bake."""
    props = getattr(context.scene, "radiosity", None)
    if props is None:
        return
    if not props.relight_groups:
        layout.label(text="Bake with Output ▸ Light Groups on", icon="INFO")
        return
    layout.use_property_split = False
    col = layout.column(align=True)
    for g in props.relight_groups:
        row = col.row(align=True)
        row.label(text=g.group or "No Group")
        row.prop(g, "strength", text="")
        row.prop(g, "tint", text="")
    layout.operator(RADIOSITY_OT_relight_reset.bl_idname, text="Reset", icon="LOOP_BACK")


@persistent
def _forget(*_args) -> None:
    invalidate()


_HANDLERS = ("load_post", "undo_post", "redo_post")
CLASSES = (RADIOSITY_OT_relight_reset,)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    for name in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if _forget not in handlers:
            handlers.append(_forget)


def unregister() -> None:
    for name in _HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        while _forget in handlers:
            handlers.remove(_forget)
    invalidate()
    for cls in reversed(CLASSES):
        if cls.is_registered:
            bpy.utils.unregister_class(cls)
