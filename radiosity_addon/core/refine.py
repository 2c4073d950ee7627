"""Adaptive subdivision: cut elements finer where the direct light changes fast (no bpy)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .chunks import Chunks, Stage
from .direct import DirectLight, Emitters
from .geometry import luminance
from .light_grid import LightGrid
from .mesh import ElementMesh, split
from .prepare import Prepared
from .raycast import RayEngine
from .samples import element_vertex_samples
from .settings import BakeSettings
from .surface import element_surface
from .tuning import Tuning


@dataclass(frozen=True)
class Refined:
    mesh: ElementMesh
    changed: bool  # False: nothing needed cutting (or the budget is spent)
    rays: int  # shadow rays this pass cast


def element_materials(prep: Prepared, mesh: ElementMesh):
    """(reflectance, emission, flags) of each element, from its input triangle: its
    material's, or the mean of the per-corner and texture values over it."""
    src = prep.occluders[mesh.source]
    if prep.corner_reflectance is not None:
        rho, emit = element_surface(prep, mesh)
        return rho, emit, prep.flags[src]
    mat = prep.material[src]
    return prep.reflectance[mat], prep.emission[mat], prep.flags[src]


def refine_pass(
    prep: Prepared,
    mesh: ElementMesh,
    occluder: RayEngine,
    settings: BakeSettings,
    tuning: Tuning,
    chunks: Chunks,
) -> Stage[Refined]:
    """Split elements 1 → 4 where direct light, exact at their vertices, jumps by more
    than the threshold across them; ``split`` closes the T-junctions."""
    rho, emit, _ = element_materials(prep, mesh)
    direct = DirectLight(
        occluder,
        Emitters.from_elements(mesh.corners, mesh.normal, mesh.area, emit),
        prep.scene.lights,
        tuning.ray_offset,
        share_samples=tuning.share_light_samples,
        grid=LightGrid.of(prep.scene.lights, mesh.vertices),
    )
    smp = element_vertex_samples(mesh, rho, emit, tuning.sample_nudge)
    # A texture's albedo changes from element to element: it is the light's jumps that
    # call for smaller elements, on whatever reflects at all
    weight = smp.reflectance
    if prep.corner_reflectance is not None:
        weight = np.where(smp.reflectance.max(axis=1, keepdims=True) > 0, 1.0, 0.0)
    lum = np.zeros(len(smp))

    def work(sl: slice, rng: np.random.Generator) -> None:
        e = direct.irradiance(
            smp.position[sl], smp.normal[sl], smp.geo_normal[sl],
            tuning.refine_light_samples, rng,
        )
        lum[sl] = luminance(weight[sl] * e / np.pi)

    rays0 = occluder.rays_cast
    yield from chunks.run(len(smp), 4096, work)
    rays = occluder.rays_cast - rays0
    v = lum[mesh.tris]
    floor = 0.02 * max(float(np.mean(lum)), 1e-30)
    jump = (v.max(axis=1) - v.min(axis=1)) / (v.max(axis=1) + floor)
    mark = (jump > settings.adaptive_threshold) & (mesh.size > 2 * prep.min_size)
    room = (prep.element_budget - len(mesh)) // 3
    if room <= 0 or not mark.any():
        return Refined(mesh, False, rays)
    idx = np.nonzero(mark)[0]
    if len(idx) > room:
        idx = idx[np.argsort(-jump[idx])[:room]]
        mark = np.zeros(len(mesh), bool)
        mark[idx] = True
    return Refined(split(mesh, mark), True, rays)
