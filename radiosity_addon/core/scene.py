"""Input description of a scene for the radiosity core (no bpy).

Units: positions in scene units (metres in Blender); radiance in W·sr⁻¹·m⁻²
(scene-linear, the quantity Cycles writes); reflectance is the diffuse albedo.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .environment import EnvironmentMap


@dataclass
class PointLight:
    """Isotropic point (or spherical) light. ``intensity`` is W/sr per RGB channel
    (Blender power P in W gives P / (4π))."""

    position: np.ndarray
    intensity: np.ndarray
    radius: float = 0.0


@dataclass
class SpotLight:
    """Point light restricted to a cone around ``direction`` (unit vector the light points
    along). Attenuation is Cycles': smoothstep(0, 1, (cosθ - cos_half_angle) / smooth)
    where ``smooth = (1 - cos_half_angle) * blend``."""

    position: np.ndarray
    direction: np.ndarray
    intensity: np.ndarray
    cos_half_angle: float
    blend: float = 0.0
    radius: float = 0.0


@dataclass
class SunLight:
    """Distant light. ``direction`` points from the scene toward the sun; ``irradiance`` is
    W/m² on a surface facing it; ``angle`` is the sun disc's angular diameter (radians)."""

    direction: np.ndarray
    irradiance: np.ndarray
    angle: float = 0.0


@dataclass
class AreaLight:
    """One-sided planar emitter that is not scene geometry (a Blender area light).

    Emits ``radiance`` from the side ``normal`` faces. Shape 'RECTANGLE' spans
    center ± axis_u*size_u/2 ± axis_v*size_v/2; 'DISK' is the inscribed ellipse."""

    center: np.ndarray
    normal: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    size_u: float
    size_v: float
    radiance: np.ndarray
    shape: str = "RECTANGLE"


Light = PointLight | SpotLight | SunLight | AreaLight


@dataclass
class Texture:
    """Albedo and emission that vary inside triangles, as one sample per sub-triangle:
    triangle t is cut ``cuts[t]`` times per edge into the ``cuts[t]²`` sub-triangles of
    ``mesh.lattice`` and its samples are rows ``offsets[t]`` … ``offsets[t + 1] - 1`` of
    ``reflectance`` and ``emission`` in that order. A sample is the value at a point
    drawn uniformly in its sub-triangle (stratified: the mean over a surface is unbiased
    for any texture). ``cuts[t] == 0``: the triangle's corner values, interpolated."""

    cuts: np.ndarray  # (T,) int64 >= 0
    reflectance: np.ndarray  # (K, 3), K = Σ cuts²
    emission: np.ndarray  # (K, 3)

    def offsets(self) -> np.ndarray:
        """(T + 1,) first sample row of each triangle, and the total."""
        k = np.asarray(self.cuts, np.int64)
        return np.concatenate([[0], np.cumsum(k * k)])


@dataclass
class SceneInput:
    """World-space triangles grouped into materials, plus light sources and sky.

    ``tri_material`` indexes the per-material arrays. Patches (shooters) are built by the
    core from coplanar triangles of one material; the caller does not have to group them.
    ``tri_flags`` holds OCCLUDER / REFLECTS / TWO_SIDED bits per triangle.
    ``corner_normals`` (optional, (T,3,3)) are shading normals for output samples.
    ``corner_reflectance`` and ``corner_emission`` (optional, (T,3,3), both or neither)
    replace the material's values where they vary over a surface (textures, vertex
    colours): output samples take the corner's own, elements the area mean over them
    (from ``texture`` where given, else the corners' linear interpolation).
    """

    vertices: np.ndarray  # (V, 3) float64
    triangles: np.ndarray  # (T, 3) int64, counter-clockwise seen from the front
    tri_material: np.ndarray  # (T,) int64
    reflectance: np.ndarray  # (M, 3) diffuse albedo in [0, 1)
    emission: np.ndarray  # (M, 3) emitted radiance, front side only
    tri_flags: np.ndarray | None = None  # (T,) uint8, default OCCLUDER | REFLECTS
    corner_normals: np.ndarray | None = None
    lights: list[Light] = field(default_factory=list)
    sky: np.ndarray = field(default_factory=lambda: np.zeros(3))  # uniform sky radiance
    environment: EnvironmentMap | None = None  # radiance from every direction, on top of sky
    corner_reflectance: np.ndarray | None = None  # (T, 3, 3) albedo at each corner
    corner_emission: np.ndarray | None = None  # (T, 3, 3) emitted radiance at each corner
    texture: Texture | None = None  # inside the triangles (needs the corner values)

    OCCLUDER = 1  # blocks and receives light (in the ray scene)
    REFLECTS = 2  # takes part in inter-reflection (else its light stops there)
    TWO_SIDED = 4  # back side is a diffuse surface too (Cycles treats every face so)
