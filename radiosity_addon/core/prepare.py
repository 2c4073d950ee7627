"""The first stage: check the input, normalise it, find the output samples (no bpy).

Work happens in normalised coordinates (scene centred, diagonal 1) so that ray offsets
and float32 ray casting behave the same for a 1 mm and a 10 km scene.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .environment import EnvironmentMap, split_suns
from .errors import BakeInputError
from .geometry import triangle_areas_normals
from .mesh import MAX_SPLIT, plane_groups
from .samples import Samples, corner_samples
from .scene import AreaLight, PointLight, SceneInput, SpotLight, SunLight, Texture
from .settings import BakeSettings
from .tuning import Tuning


def validate(scene: SceneInput) -> None:
    """Refuse input the core cannot bake, with a message an artist can act on."""
    v = np.asarray(scene.vertices, float)
    t = np.asarray(scene.triangles)
    if t.size == 0:
        raise BakeInputError("Nothing to bake: the scene has no faces")
    if v.ndim != 2 or v.shape[1] != 3 or t.ndim != 2 or t.shape[1] != 3:
        raise BakeInputError("Vertices must be (V, 3) and triangles (T, 3)")
    if not np.isfinite(v).all():
        raise BakeInputError("The scene has vertices with non-finite (NaN or inf) coordinates")
    if t.min() < 0 or t.max() >= len(v):
        raise BakeInputError("A triangle refers to a vertex that does not exist")
    m = len(scene.reflectance)
    mat = np.asarray(scene.tri_material)
    if len(mat) != len(t) or mat.min() < 0 or mat.max() >= m or len(scene.emission) != m:
        raise BakeInputError("Every triangle needs a material with reflectance and emission")
    for name, arr in (("reflectance", scene.reflectance), ("emission", scene.emission)):
        if not np.isfinite(np.asarray(arr, float)).all():
            raise BakeInputError(f"A material has a non-finite {name}")
    _validate_surface(scene, len(t))
    env = scene.environment
    if env is not None:
        if not isinstance(env, EnvironmentMap):
            raise BakeInputError("The environment must be an EnvironmentMap")
        if not np.isfinite(env.radiance).all() or env.radiance.min() < 0:
            raise BakeInputError("The environment map has negative or non-finite pixels")
        if not env.is_rotation():
            raise BakeInputError("The environment rotation is not a rotation matrix")


def _validate_surface(scene: SceneInput, t: int) -> None:
    """Per-corner and texture values: shapes that fit the triangles, finite numbers."""
    cr, ce, tex = scene.corner_reflectance, scene.corner_emission, scene.texture
    if (cr is None) != (ce is None):
        raise BakeInputError("Corner reflectance and corner emission come together")
    if cr is None:
        if tex is not None:
            raise BakeInputError("A texture needs corner reflectance and emission")
        return
    for name, arr in (("reflectance", cr), ("emission", ce)):
        arr = np.asarray(arr, float)
        if arr.shape != (t, 3, 3):
            raise BakeInputError(f"Corner {name} must be (T, 3, 3)")
        if not np.isfinite(arr).all():
            raise BakeInputError(f"A corner has a non-finite {name}")
    if tex is None:
        return
    cuts = np.asarray(tex.cuts)
    if cuts.shape != (t,) or (len(cuts) and (cuts.min() < 0 or cuts.max() > MAX_SPLIT)):
        raise BakeInputError(f"Texture cuts must be (T,) in [0, {MAX_SPLIT}]")
    k = int(tex.offsets()[-1])
    for name, arr in (("reflectance", tex.reflectance), ("emission", tex.emission)):
        arr = np.asarray(arr, float)
        if arr.shape != (k, 3):
            raise BakeInputError(f"Texture {name} must be (Σ cuts², 3)")
        if not np.isfinite(arr).all():
            raise BakeInputError(f"A texture sample has a non-finite {name}")


def _clipped_surface(sc: SceneInput):
    """(corner reflectance, corner emission, texture) as the core uses them: reflectance
    in [0, 0.999], emission ≥ 0; Nones where the scene has none."""
    if sc.corner_reflectance is None:
        return None, None, None
    cr = np.clip(np.asarray(sc.corner_reflectance, float), 0.0, 0.999)
    ce = np.maximum(np.asarray(sc.corner_emission, float), 0.0)
    tex = sc.texture
    if tex is not None:
        tex = Texture(
            np.asarray(tex.cuts, np.int64),
            np.clip(np.asarray(tex.reflectance, float), 0.0, 0.999),
            np.maximum(np.asarray(tex.emission, float), 0.0),
        )
    return cr, ce, tex


def normalised(
    scene: SceneInput, max_suns: int = Tuning.max_suns
) -> tuple[SceneInput, np.ndarray, float]:
    """Scene moved and scaled to a unit diagonal; light intensities follow (I / s²)."""
    v = np.asarray(scene.vertices, float)
    lo, hi = v.min(axis=0), v.max(axis=0)
    center = (lo + hi) / 2
    scale = float(np.linalg.norm(hi - lo))
    if not scale > 0:
        raise BakeInputError("The scene has no extent: all vertices are at one point")

    def pos(p):
        return (np.asarray(p, float) - center) / scale

    lights = []
    for light in scene.lights:
        if isinstance(light, (PointLight, SpotLight)):  # W/sr: irradiance I/r² scales 1/s²
            lights.append(
                replace(
                    light,
                    position=pos(light.position),
                    intensity=np.asarray(light.intensity, float) / scale**2,
                    radius=light.radius / scale,
                )
            )
        elif isinstance(light, AreaLight):
            lights.append(
                replace(
                    light,
                    center=pos(light.center),
                    size_u=light.size_u / scale,
                    size_v=light.size_v / scale,
                )
            )
        elif isinstance(light, SunLight):
            lights.append(light)
        else:
            raise BakeInputError(f"Unknown light type {type(light).__name__}")
    env = scene.environment
    if env is not None:  # a sun in the map becomes a sun light: shadow rays, not speckle
        env, suns = split_suns(env, max_suns)
        lights += suns
    out = replace(scene, vertices=(v - center) / scale, lights=lights, environment=env)
    return out, center, scale


@dataclass(frozen=True)
class Prepared:
    """The input, normalised, with what every later stage reads of it."""

    scene: SceneInput  # normalised: centred, diagonal 1
    center: np.ndarray  # (3,) scene units
    scale: float  # scene units per normalised unit
    tris: np.ndarray  # (T, 3) int64
    corners: np.ndarray  # (T, 3, 3) normalised corner positions
    tri_normal: np.ndarray  # (T, 3)
    valid: np.ndarray  # (T,) non-degenerate triangles
    flags: np.ndarray  # (T,) uint8 SceneInput flags
    material: np.ndarray  # (T,) int64
    reflectance: np.ndarray  # (M, 3) clipped below 1
    emission: np.ndarray  # (M, 3) clipped at 0
    corner_reflectance: np.ndarray | None  # (T, 3, 3) clipped below 1, or None
    corner_emission: np.ndarray | None  # (T, 3, 3) clipped at 0, or None
    texture: Texture | None  # values inside the triangles, clipped alike
    groups: np.ndarray  # (T,) coplanar group of one material
    occluders: np.ndarray  # (K,) valid triangles that cast shadows: the element mesh's
    samples: Samples  # output samples
    corner_sample: np.ndarray  # (T, 3) sample of each input corner
    element_size: float  # normalised: longest element edge
    patch_size: float
    min_size: float
    estimated_elements: int
    element_budget: int  # most elements the refinement may grow the mesh to


def prepare(
    scene: SceneInput, settings: BakeSettings, tuning: Tuning | None = None
) -> Prepared:
    """Check and normalise the input; refuse a scene that cannot be baked or that would
    need more elements than the budget, with a message an artist can act on."""
    tuning = tuning or Tuning()
    validate(scene)
    sc, center, scale = normalised(scene, tuning.max_suns)
    st = settings
    tris = np.asarray(sc.triangles, np.int64)
    corners = sc.vertices[tris]
    area, normal = triangle_areas_normals(corners)
    valid = area > 1e-14  # degenerate triangles get their vertices' values
    flags = (
        sc.tri_flags
        if sc.tri_flags is not None
        else np.full(len(tris), SceneInput.OCCLUDER | SceneInput.REFLECTS, np.uint8)
    )
    flags = np.asarray(flags, np.uint8)
    rho_m = np.clip(np.asarray(sc.reflectance, float), 0.0, 0.999)
    emit_m = np.maximum(np.asarray(sc.emission, float), 0.0)
    mat = np.asarray(sc.tri_material, np.int64)
    groups = plane_groups(corners, mat, flags)
    corner_rho, corner_emit, texture = _clipped_surface(sc)
    if not valid.any():
        has_light = False
    elif corner_emit is None:
        has_light = emit_m[mat[valid]].max() > 0
    else:  # they replace the materials' values
        has_light = corner_emit[valid].max() > 0 or (
            texture is not None and texture.emission.max(initial=0.0) > 0)
    env_light = sc.environment is not None and sc.environment.radiance.max() > 0
    if not (has_light or sc.lights or np.max(sc.sky) > 0 or env_light):
        raise BakeInputError(
            "Nothing emits light: add an emissive material, a light, or a world color"
        )
    if not valid.any():
        raise BakeInputError("Nothing to bake: every face has zero area")
    if not (valid & (flags & SceneInput.OCCLUDER > 0)).any():
        raise BakeInputError(
            "No surface casts shadows or receives light: let at least one object cast "
            "shadows (Object ▸ Radiosity ▸ Casts Shadows, and Visibility ▸ Ray Visibility "
            "▸ Shadow)"
        )
    h = st.max_element_size / scale if st.max_element_size > 0 else 1.0 / 20
    h_patch = st.max_patch_size / scale if st.max_patch_size > 0 else 4 * h
    h_min = st.min_element_size / scale if st.min_element_size > 0 else h / 8
    cn = sc.corner_normals
    ok = np.nonzero(valid)[0]
    samples, cs = corner_samples(
        sc.vertices,
        tris[ok],
        normal[ok],
        groups[ok],
        mat[ok],
        rho_m,
        emit_m,
        None if cn is None else np.asarray(cn, float)[ok],
        st.crease_angle,
        tuning.sample_nudge,
        corner_reflectance=None if corner_rho is None else corner_rho[ok],
        corner_emission=None if corner_emit is None else corner_emit[ok],
    )
    # corners of zero-area faces take the value of a real corner at the same vertex
    by_vertex = np.full(len(sc.vertices), -1, np.int64)
    by_vertex[tris[ok].reshape(-1)] = cs.reshape(-1)
    corner_sample = by_vertex[tris]
    corner_sample[ok] = cs
    estimate = _estimate_elements(corners[valid], h)
    faces = int(valid.sum())
    budget = st.element_budget or max(200_000, 2 * faces)
    if faces > budget:
        raise BakeInputError(
            f"The scene has {faces:,} triangles, more than the element budget of "
            f"{budget:,} (each is at least one element): raise the budget, or set it to "
            "0 (automatic)"
        )
    if estimate > budget:
        need = estimate * tuning.bytes_per_element
        size = f"{need / 2**30:.1f} GiB" if need >= 2**30 else f"{need / 2**20:.0f} MiB"
        raise BakeInputError(
            f"The mesh would need about {estimate:,} elements (≈{size}), over the "
            f"element budget of {budget:,}: raise the element size "
            "or the budget"
        )
    return Prepared(
        scene=sc,
        center=center,
        scale=scale,
        tris=tris,
        corners=corners,
        tri_normal=normal,
        valid=valid,
        flags=flags,
        material=mat,
        reflectance=rho_m,
        emission=emit_m,
        corner_reflectance=corner_rho,
        corner_emission=corner_emit,
        texture=texture,
        groups=groups,
        occluders=np.nonzero(valid & (flags & SceneInput.OCCLUDER > 0))[0],
        samples=samples,
        corner_sample=corner_sample,
        element_size=h,
        patch_size=h_patch,
        min_size=h_min,
        estimated_elements=estimate,
        element_budget=budget,
    )


def _estimate_elements(corners: np.ndarray, h: float) -> int:
    """Elements the uniform meshing makes of ``corners`` (T, 3, 3) at edge length ``h``."""
    edges = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
    k = np.clip(np.ceil(edges / h), 1, 256)
    return int((k * k).sum())
