"""The Blender world -> the core's sky light, as Cycles' diffuse rays see it.

A Background colour × strength is uniform sky radiance; an equirectangular Environment
Texture is an environment map of its linear pixels × strength, turned by a Mapping node's
rotation; any other world is rendered by Cycles into one (world_probe.py).
"""

from __future__ import annotations

import numpy as np

from ..core.environment import EnvironmentMap
from ..core.scene import SunLight
from .images import image_linear_pixels
from .node_trees import Unsupported, active_output, linked_from, uses_nodes
from .report import WORLD, warn
from .world_probe import PROBE_SIZE, finite_radiance, world_environment

ENVIRONMENT_MAX_PIXELS = 2048 * 1024  # 0.18° a pixel: finer than diffuse light resolves


def world_light(
    world, warnings: list[str] | None = None
) -> tuple[np.ndarray, EnvironmentMap | None, list[SunLight]]:
    """The world as Cycles' diffuse rays see it: (uniform sky radiance RGB, environment
    map or None, sun lamps found in a rendered world).

    A Background node's plain colour × strength is uniform sky; an equirectangular
    Environment Texture on it becomes an environment map of its pixels (× strength),
    turned by a Mapping node between it and the Texture Coordinate's Generated output.
    Any other world shader (Sky Texture, mixed backgrounds, mirror balls, ...) is
    rendered by Cycles into an environment map and sun lamps (see world_probe). Without
    nodes Cycles uses ``world.color``."""
    none = np.zeros(3)
    if world is None:
        return none, None, []
    vis = getattr(world, "cycles_visibility", None)
    if vis is not None and not getattr(vis, "diffuse", True):
        return none, None, []
    tree = world.node_tree
    if not uses_nodes(world):
        return np.array(world.color[:3], dtype=np.float64), None, []
    out = active_output(tree, "ShaderNodeOutputWorld")
    if out is None:
        return none, None, []
    src = linked_from(out.inputs["Surface"])
    if src is None:
        return none, None, []
    env, suns = None, []
    try:
        sky, env = _simple_world(src.node, world, warnings)
    except Unsupported as exc:
        sky = np.zeros(3)
        try:
            env, suns, notes = world_environment(world)
        except Exception as err:  # noqa: BLE001 - any render failure: fall back, say why
            warn(warnings, WORLD, world.name,
                 f"World '{world.name}': {exc}, and rendering it failed ({err}): "
                            "using the world colour")
            sky = np.array(world.color[:3], dtype=np.float64)
        else:
            w, h = PROBE_SIZE
            warn(warnings, WORLD, world.name,
                 f"World '{world.name}': {exc}: lit by a {w} × {h} Cycles render "
                            "of the world" + "".join(f"; {n}" for n in notes))
    if not np.all(np.isfinite(sky)) or np.any(sky < 0.0):
        warn(warnings, WORLD, world.name,
             f"World '{world.name}': negative or non-finite sky set to 0")
        sky = np.where(np.isfinite(sky), np.clip(sky, 0.0, None), 0.0)
    return sky, env, suns


def _simple_world(node, world, warnings) -> tuple[np.ndarray, EnvironmentMap | None]:
    """A Background node with a plain colour or an equirectangular Environment Texture,
    read directly (exactly, and without a render); anything else raises Unsupported."""
    if node.bl_idname != "ShaderNodeBackground" or node.mute:
        raise Unsupported(f"world shader '{node.name}' ({node.bl_idname})")
    if linked_from(node.inputs["Strength"]) is not None:
        raise Unsupported("linked Background strength")
    strength = float(node.inputs["Strength"].default_value)
    csrc = linked_from(node.inputs["Color"])
    if csrc is None:
        return np.array(node.inputs["Color"].default_value[:3], np.float64) * strength, None
    tex = csrc.node
    if tex.bl_idname != "ShaderNodeTexEnvironment" or tex.projection != "EQUIRECTANGULAR":
        raise Unsupported(f"background colour from '{tex.name}'")
    if tex.mute:
        raise Unsupported(f"muted texture '{tex.name}'")
    if tex.image is None:
        raise Unsupported(f"'{tex.name}' without image")
    rgb, note = image_linear_pixels(tex.image, ENVIRONMENT_MAX_PIXELS)
    rotation = _environment_rotation(tex)
    if note:
        warn(warnings, WORLD, world.name, f"World '{world.name}': {note}")
    return np.zeros(3), EnvironmentMap(_clean(rgb * np.float32(strength), world, warnings),
                                       rotation)


def _clean(radiance: np.ndarray, world, warnings) -> np.ndarray:
    if not np.isfinite(radiance).all() or radiance.min() < 0:
        warn(warnings, WORLD, world.name,
             f"World '{world.name}': negative or non-finite environment pixels "
                        "set to 0")
    return finite_radiance(radiance)


def _environment_rotation(tex) -> np.ndarray:
    """World → map rotation of an Environment Texture: identity when its Vector is
    unlinked or the Generated coordinate (the view direction); a Mapping node's rotation
    (and uniform scale, which a direction does not see) of it. Anything else raises
    Unsupported (and the world is rendered instead)."""
    src = linked_from(tex.inputs["Vector"])
    if src is None or _is_generated(src):
        return np.eye(3)
    node = src.node
    inner = linked_from(node.inputs["Vector"]) if "Vector" in node.inputs else None
    if node.bl_idname != "ShaderNodeMapping" or inner is None or not _is_generated(inner):
        raise Unsupported(f"environment vector from '{node.name}'")
    if node.mute:  # passes the Generated coordinate through
        return np.eye(3)
    kind = node.vector_type
    sockets = [n for n in ("Location", "Rotation", "Scale") if n in node.inputs]
    linked = [n for n in sockets if linked_from(node.inputs[n]) is not None]
    loc = np.array(node.inputs["Location"].default_value[:]) if "Location" in sockets else 0
    scale = np.array(node.inputs["Scale"].default_value[:]) if "Scale" in sockets else np.ones(3)
    if (linked or kind == "NORMAL" or np.any(loc != 0) or not np.allclose(scale, scale[0])
            or scale[0] <= 0):
        raise Unsupported(f"Mapping node '{node.name}' beyond a rotation")
    from mathutils import Euler

    rot = np.array(Euler(node.inputs["Rotation"].default_value[:], "XYZ").to_matrix())
    return rot.T if kind == "TEXTURE" else rot  # TEXTURE applies the inverse


def _is_generated(socket) -> bool:
    return socket.node.bl_idname == "ShaderNodeTexCoord" and socket.name == "Generated"
