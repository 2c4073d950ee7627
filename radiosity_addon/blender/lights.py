"""Blender lights -> core light sources, with Cycles' exact units.

Conventions (Cycles 5.0, ``intern/cycles/scene/light.cpp`` + ``blender/light.cpp``, and
checked numerically against Cycles bakes in ``tests/blender/test_blender_lights.py``):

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

The world is read in world.py.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.scene import AreaLight, PointLight, SpotLight, SunLight
from .node_trees import Unsupported, active_output, linked_from, uses_nodes
from .report import LIGHT, warn


def _node_factor(light, warnings) -> np.ndarray:
    """Colour × strength of an Emission node feeding the light output (Cycles multiplies)."""
    one = np.ones(3)
    if not uses_nodes(light):
        return one
    tree = light.node_tree
    out = active_output(tree, "ShaderNodeOutputLight")
    if out is None:
        return one
    src = linked_from(out.inputs["Surface"])
    if src is None:
        return np.zeros(3)
    node = src.node
    try:
        if node.bl_idname != "ShaderNodeEmission" or node.mute:
            raise Unsupported(f"node '{node.name}' ({node.bl_idname})")
        col, strength = node.inputs["Color"], node.inputs["Strength"]
        if linked_from(col) is not None or linked_from(strength) is not None:
            raise Unsupported("textured light emission")
        return np.array(col.default_value[:3], dtype=np.float64) * float(strength.default_value)
    except Unsupported as exc:
        warn(warnings, LIGHT, light.name, f"Light '{light.name}': {exc} ignored, using plain power")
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
        warn(warnings, LIGHT, name, f"Light '{name}': non-finite power, skipped")
        return None
    if np.any(strength < 0.0):
        warn(warnings, LIGHT, name, f"Light '{name}': negative power is not physical, skipped")
        return None
    if not np.any(strength > 0.0):
        return None
    linking = getattr(obj, "light_linking", None)
    if linking is not None and (linking.receiver_collection or linking.blocker_collection):
        warn(warnings, LIGHT, name,
             f"Light '{name}': light linking is ignored, it lights everything")
    if not light.use_shadow:
        warn(warnings, LIGHT, name,
             f"Light '{name}': 'Cast Shadow' off is not supported, it casts shadows")
    m = np.array(matrix_world, dtype=np.float64).reshape(4, 4)
    if not np.all(np.isfinite(m)):
        warn(warnings, LIGHT, name, f"Light '{name}': non-finite transform, skipped")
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
            warn(warnings, LIGHT, name, f"Spot '{name}': zero scale, skipped")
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
                warn(warnings, LIGHT, name,
                     f"Spot '{name}': non-uniform scale makes an elliptic cone; "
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
            warn(warnings, LIGHT, name, f"Sun '{name}': zero scale, skipped")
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
            warn(warnings, LIGHT, name,
                 f"Area light '{name}': spread {math.degrees(spread):.0f}° is not "
                            "supported, emitting as a full Lambertian (180°)")
        radiance = strength / (math.pi * (area if normalize else 1.0))
        if abs(float(np.dot(u / lu, v / lv))) > 1e-3:
            warn(warnings, LIGHT, name,
                 f"Area light '{name}': sheared transform treated as rectangular")
        return AreaLight(center=pos, normal=-z / zlen, axis_u=u / lu, axis_v=v / lv,
                         size_u=size_u, size_v=size_v, radiance=radiance,
                         shape="DISK" if round_shape else "RECTANGLE")

    warn(warnings, LIGHT, name, f"Light '{name}': type {light.type} not supported, skipped")
    return None
