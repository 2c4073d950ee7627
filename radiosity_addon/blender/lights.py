"""Blender lights and world -> core light sources, with Cycles' exact units.

Conventions (Cycles 5.0, ``intern/cycles/scene/light.cpp`` + ``blender/light.cpp``, and
checked numerically against Cycles bakes in ``tests/test_blender_lights.py``):

* strength S = color (× blackbody colour if ``use_temperature``) × power × 2^exposure
  × (Emission colour × strength of the light's node tree, if any).
* point / spot (radius r): Cycles' ``eval_fac = invarea / π`` with ``invarea = 1 / (4πr²)``
  (``1/4`` when r = 0) if ``normalize`` else 1.  For a normalised light this is intensity
  I = S / (4π) W/sr whatever the radius (a sphere of radiance S/(4π²r²)).
  Unnormalised: I = S/π (r = 0) or S·r² (r > 0).
  ``use_soft_falloff`` (the default) makes Cycles use an ad-hoc disk that gives
  E = I·cosθ / (d² + r²) instead of the sphere's I·cosθ / d²; the core's PointLight has
  no such mode, so the difference (r²/d² relative) is an accepted approximation.
* spot: same intensity, cone mask smoothstep((cosθ - cos(size/2)) / ((1 - cos(size/2))·blend)),
  evaluated in the light's local frame (non-uniform scale squeezes the cone).
* sun: irradiance S W/m² on a surface facing it (``normalize`` divides by the disc's
  π·sin²(angle/2), so only unnormalised suns with an angle differ).
* area: one-sided emitter along local -Z with radiance L = S / (π·A) (normalised) or S/π,
  A = size_u·|x-axis| × size_v·|y-axis| (× π/4 for DISK/ELLIPSE): total power is S.
* world: uniform sky radiance = Background colour × strength; an equirectangular
  Environment Texture is an environment map of its linear pixels × strength; any other
  world is rendered by Cycles into one (world_probe.py).
"""

from __future__ import annotations

import math

import numpy as np

from ..core.environment import EnvironmentMap
from ..core.scene import AreaLight, PointLight, SpotLight, SunLight
from .materials import (
    _linked_from,
    _Unsupported,
    active_output,
    image_linear_pixels,
    uses_nodes,
)
from .world_probe import PROBE_SIZE, finite_radiance, world_environment

ENVIRONMENT_MAX_PIXELS = 2048 * 1024  # 0.18° a pixel: finer than diffuse light resolves


def _warn(warnings: list[str] | None, msg: str) -> None:
    if warnings is not None:
        warnings.append(msg)


def _node_factor(light, warnings) -> np.ndarray:
    """Colour × strength of an Emission node feeding the light output (Cycles multiplies)."""
    one = np.ones(3)
    if not uses_nodes(light):
        return one
    tree = light.node_tree
    out = active_output(tree, "ShaderNodeOutputLight")
    if out is None:
        return one
    src = _linked_from(out.inputs["Surface"])
    if src is None:
        return np.zeros(3)
    node = src.node
    try:
        if node.bl_idname != "ShaderNodeEmission" or node.mute:
            raise _Unsupported(f"node '{node.name}' ({node.bl_idname})")
        col, strength = node.inputs["Color"], node.inputs["Strength"]
        if _linked_from(col) is not None or _linked_from(strength) is not None:
            raise _Unsupported("textured light emission")
        return np.array(col.default_value[:3], dtype=np.float64) * float(strength.default_value)
    except _Unsupported as exc:
        _warn(warnings, f"Light '{light.name}': {exc} ignored, using plain power")
        return one


def light_strength(light, warnings: list[str] | None = None) -> np.ndarray:
    """Cycles' ``strength`` (RGB): colour × power × 2^exposure × temperature × nodes."""
    color = np.array(light.color[:3], dtype=np.float64)
    if getattr(light, "use_temperature", False):
        color = color * np.array(light.temperature_color[:3], dtype=np.float64)
    exposure = float(getattr(light, "exposure", 0.0))
    return color * float(light.energy) * 2.0**exposure * _node_factor(light, warnings)


def _supports(cls, name: str) -> bool:
    return name in getattr(cls, "__dataclass_fields__", {})


def convert_light(obj, light, matrix_world, warnings: list[str] | None = None):
    """Core light reproducing Cycles' direct light of ``light`` placed at ``matrix_world``.

    ``obj`` is the (evaluated) light object, used for ray visibility; returns None for
    lights that cannot light a diffuse surface in Cycles (zero power, portals, hidden from
    diffuse rays).  Approximations are appended to ``warnings``."""
    name = getattr(obj, "name", light.name)
    if obj is not None and not getattr(obj, "visible_diffuse", True):
        return None
    # Add-on settings (IDProperties) do not tag the depsgraph: read them from the original.
    cyc = getattr(getattr(light, "original", None) or light, "cycles", None)
    if light.type == "AREA" and cyc is not None and getattr(cyc, "is_portal", False):
        return None
    strength = light_strength(light, warnings)
    if not np.all(np.isfinite(strength)):
        _warn(warnings, f"Light '{name}': non-finite power, skipped")
        return None
    if np.any(strength < 0.0):
        _warn(warnings, f"Light '{name}': negative power is not physical, skipped")
        return None
    if not np.any(strength > 0.0):
        return None
    linking = getattr(obj, "light_linking", None)
    if linking is not None and (linking.receiver_collection or linking.blocker_collection):
        _warn(warnings, f"Light '{name}': light linking is ignored, it lights everything")
    if not light.use_shadow:
        _warn(warnings, f"Light '{name}': 'Cast Shadow' off is not supported, it casts shadows")
    m = np.array(matrix_world, dtype=np.float64).reshape(4, 4)
    if not np.all(np.isfinite(m)):
        _warn(warnings, f"Light '{name}': non-finite transform, skipped")
        return None
    cols = m[:3, :3]
    pos = m[:3, 3].copy()
    z = cols[:, 2]
    zlen = float(np.linalg.norm(z))
    normalize = bool(getattr(light, "normalize", True))

    if light.type in ("POINT", "SPOT"):
        r = max(float(light.shadow_soft_size), 0.0)
        if normalize:
            intensity = strength / (4.0 * math.pi)
        else:
            intensity = strength * (r * r if r > 0.0 else 1.0 / math.pi)
        if light.type == "POINT":
            kw = {}
            if _supports(PointLight, "soft_falloff"):
                kw["soft_falloff"] = bool(getattr(light, "use_soft_falloff", True))
            return PointLight(position=pos, intensity=intensity, radius=r, **kw)
        if zlen == 0.0:
            _warn(warnings, f"Spot '{name}': zero scale, skipped")
            return None
        direction = -z / zlen
        half = 0.5 * float(light.spot_size)
        blend = float(light.spot_blend)
        su, sv = float(np.linalg.norm(cols[:, 0])), float(np.linalg.norm(cols[:, 1]))
        if not (math.isclose(su, zlen, rel_tol=1e-3) and math.isclose(sv, zlen, rel_tol=1e-3)):
            # Cycles evaluates the cone in local space, so a world angle θ has
            # tan(θ_local) = tan(θ)·|z|/|x|.  Map both edges of the blend band to world
            # angles; the smoothstep between them is then close to Cycles'.
            if not math.isclose(su, sv, rel_tol=1e-3):
                _warn(warnings, f"Spot '{name}': non-uniform scale makes an elliptic cone; "
                                "using a round one")
            s = math.sqrt(su * sv) / zlen

            def to_world(a: float) -> float:
                return math.atan(math.tan(a) * s) if a < math.pi / 2 else a

            cos_in = min(math.cos(half) + (1.0 - math.cos(half)) * blend, 1.0)
            inner = to_world(math.acos(cos_in))
            half = to_world(half)
            if half > 0.0:
                blend = (math.cos(inner) - math.cos(half)) / (1.0 - math.cos(half))
        kw = {}
        if _supports(SpotLight, "soft_falloff"):
            kw["soft_falloff"] = bool(getattr(light, "use_soft_falloff", True))
        return SpotLight(position=pos, direction=direction, intensity=intensity,
                         cos_half_angle=math.cos(half), blend=blend,
                         radius=r, **kw)

    if light.type == "SUN":
        if zlen == 0.0:
            _warn(warnings, f"Sun '{name}': zero scale, skipped")
            return None
        angle = float(light.angle)
        irr = strength
        if not normalize and angle > 0.0:
            irr = strength * math.pi * math.sin(0.5 * angle) ** 2
        return SunLight(direction=z / zlen, irradiance=irr, angle=angle)

    if light.type == "AREA":
        u, v = cols[:, 0], cols[:, 1]
        lu, lv = float(np.linalg.norm(u)), float(np.linalg.norm(v))
        round_shape = light.shape in ("DISK", "ELLIPSE")
        size_u = float(light.size) * lu
        size_v = float(light.size_y if light.shape in ("RECTANGLE", "ELLIPSE") else light.size) * lv
        area = size_u * size_v * (math.pi / 4.0 if round_shape else 1.0)
        if area <= 0.0 or zlen == 0.0:
            return None  # Cycles drops zero-size area lights as well
        spread = float(getattr(light, "spread", math.pi))
        if spread < math.pi - 1e-4:
            _warn(warnings, f"Area light '{name}': spread {math.degrees(spread):.0f}° is not "
                            "supported, emitting as a full Lambertian (180°)")
        radiance = strength / (math.pi * (area if normalize else 1.0))
        if abs(float(np.dot(u / lu, v / lv))) > 1e-3:
            _warn(warnings, f"Area light '{name}': sheared transform treated as rectangular")
        return AreaLight(center=pos, normal=-z / zlen, axis_u=u / lu, axis_v=v / lv,
                         size_u=size_u, size_v=size_v, radiance=radiance,
                         shape="DISK" if round_shape else "RECTANGLE")

    _warn(warnings, f"Light '{name}': type {light.type} not supported, skipped")
    return None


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
    src = _linked_from(out.inputs["Surface"])
    if src is None:
        return none, None, []
    env, suns = None, []
    try:
        sky, env = _simple_world(src.node, world, warnings)
    except _Unsupported as exc:
        sky = np.zeros(3)
        try:
            env, suns, notes = world_environment(world)
        except Exception as err:  # noqa: BLE001 - any render failure: fall back, say why
            _warn(warnings, f"World '{world.name}': {exc}, and rendering it failed ({err}): "
                            "using the world colour")
            sky = np.array(world.color[:3], dtype=np.float64)
        else:
            w, h = PROBE_SIZE
            _warn(warnings, f"World '{world.name}': {exc}: lit by a {w} × {h} Cycles render "
                            "of the world" + "".join(f"; {n}" for n in notes))
    if not np.all(np.isfinite(sky)) or np.any(sky < 0.0):
        _warn(warnings, f"World '{world.name}': negative or non-finite sky set to 0")
        sky = np.where(np.isfinite(sky), np.clip(sky, 0.0, None), 0.0)
    return sky, env, suns


def _simple_world(node, world, warnings) -> tuple[np.ndarray, EnvironmentMap | None]:
    """A Background node with a plain colour or an equirectangular Environment Texture,
    read directly (exactly, and without a render); anything else raises _Unsupported."""
    if node.bl_idname != "ShaderNodeBackground" or node.mute:
        raise _Unsupported(f"world shader '{node.name}' ({node.bl_idname})")
    if _linked_from(node.inputs["Strength"]) is not None:
        raise _Unsupported("linked Background strength")
    strength = float(node.inputs["Strength"].default_value)
    csrc = _linked_from(node.inputs["Color"])
    if csrc is None:
        return np.array(node.inputs["Color"].default_value[:3], np.float64) * strength, None
    tex = csrc.node
    if tex.bl_idname != "ShaderNodeTexEnvironment" or tex.projection != "EQUIRECTANGULAR":
        raise _Unsupported(f"background colour from '{tex.name}'")
    if tex.mute:
        raise _Unsupported(f"muted texture '{tex.name}'")
    if tex.image is None:
        raise _Unsupported(f"'{tex.name}' without image")
    rgb, note = image_linear_pixels(tex.image, ENVIRONMENT_MAX_PIXELS)
    rotation = _environment_rotation(tex)
    if note:
        _warn(warnings, f"World '{world.name}': {note}")
    return np.zeros(3), EnvironmentMap(_clean(rgb * np.float32(strength), world, warnings),
                                       rotation)


def _clean(radiance: np.ndarray, world, warnings) -> np.ndarray:
    if not np.isfinite(radiance).all() or radiance.min() < 0:
        _warn(warnings, f"World '{world.name}': negative or non-finite environment pixels "
                        "set to 0")
    return finite_radiance(radiance)


def _environment_rotation(tex) -> np.ndarray:
    """World → map rotation of an Environment Texture: identity when its Vector is
    unlinked or the Generated coordinate (the view direction); a Mapping node's rotation
    (and uniform scale, which a direction does not see) of it. Anything else raises
    _Unsupported (and the world is rendered instead)."""
    src = _linked_from(tex.inputs["Vector"])
    if src is None or _is_generated(src):
        return np.eye(3)
    node = src.node
    inner = _linked_from(node.inputs["Vector"]) if "Vector" in node.inputs else None
    if node.bl_idname != "ShaderNodeMapping" or inner is None or not _is_generated(inner):
        raise _Unsupported(f"environment vector from '{node.name}'")
    if node.mute:  # passes the Generated coordinate through
        return np.eye(3)
    kind = node.vector_type
    sockets = [n for n in ("Location", "Rotation", "Scale") if n in node.inputs]
    linked = [n for n in sockets if _linked_from(node.inputs[n]) is not None]
    loc = np.array(node.inputs["Location"].default_value[:]) if "Location" in sockets else 0
    scale = np.array(node.inputs["Scale"].default_value[:]) if "Scale" in sockets else np.ones(3)
    if (linked or kind == "NORMAL" or np.any(loc != 0) or not np.allclose(scale, scale[0])
            or scale[0] <= 0):
        raise _Unsupported(f"Mapping node '{node.name}' beyond a rotation")
    from mathutils import Euler

    rot = np.array(Euler(node.inputs["Rotation"].default_value[:], "XYZ").to_matrix())
    return rot.T if kind == "TEXTURE" else rot  # TEXTURE applies the inverse


def _is_generated(socket) -> bool:
    return socket.node.bl_idname == "ShaderNodeTexCoord" and socket.name == "Generated"
