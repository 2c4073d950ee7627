"""The element solution's direct light, made exact where it is stored (no bpy).

Shadow rays from sample points on emitters and light sources to every element vertex
(Wallace, Elmquist & Haines 1989), weighted by MIS against a small cosine gather that
also brings in the sky. Elements take the mean of their vertices, corrected to their area
average where the vertices disagree, and shoot it on; emitters never shoot their own
emission.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .chunks import Chunks, Stage
from .gather import SkyGather
from .geometry import luminance, uniform_barycentric
from .mesh import ElementMesh
from .prepare import Prepared
from .refine import element_materials
from .samples import element_vertex_samples
from .scene import SceneInput
from .tuning import Tuning

# points per chunk: a vertex takes few rays, so a small chunk is mostly the fixed cost of
# choosing its lights (with many lamps, more than its rays); twice this held 50 MB more
# at the peak of a million triangles for no more speed
CHUNK = 2048


@dataclass(frozen=True)
class Elements:
    """The receivers' materials, per element (E) of the final element mesh."""

    mesh: ElementMesh
    reflectance: np.ndarray  # (E, 3) 0 where the object bounces no light
    emission: np.ndarray  # (E, 3) front side
    two_sided: np.ndarray  # (E,) bool

    @classmethod
    def of(cls, prep: Prepared, mesh: ElementMesh) -> Elements:
        rho, emit, flags = element_materials(prep, mesh)
        reflects = (flags & SceneInput.REFLECTS) > 0
        two_sided = (flags & SceneInput.TWO_SIDED) > 0
        return cls(mesh, rho * reflects[:, None], emit, two_sided)

    def two_sided_vertices(self) -> np.ndarray:
        """(N,) element vertices of a two-sided element: they have a back to light."""
        two = np.zeros(len(self.mesh.vertices), bool)
        two[self.mesh.tris[self.two_sided].reshape(-1)] = True
        return two


@dataclass(frozen=True)
class ElementLight:
    """Direct light of the element solution, per element vertex (N) and element (E),
    per side (0 front, 1 back): reflected radiance ρ E / π, sky included."""

    vertex: np.ndarray  # (N, 2, 3) at element vertices, exact
    vertex_sky: np.ndarray  # (N, 2, 3) the part of it the sky gives
    # (N, 2) bool: every gather ray of the vertex met the back of a surface (or nothing),
    # kept instead of the rays' rows, which would take 32 times the bytes
    vertex_backs: np.ndarray
    element: np.ndarray  # (E, 2, 3) per element: vertex mean + correction
    shift: np.ndarray  # (E, 2, 3) the correction: element - vertex mean
    corrected: int  # elements whose mean was corrected


def element_direct(
    elements: Elements, gather: SkyGather, tuning: Tuning, chunks: Chunks
) -> Stage[ElementLight]:
    """Direct light at every element vertex (both sides of two-sided ones)."""
    mesh = elements.mesh
    nv = len(mesh.vertices)
    rays = tuning.element_gather_rays
    vdirect = np.zeros((nv, 2, 3))
    smp = element_vertex_samples(mesh, elements.reflectance, elements.emission,
                                 tuning.sample_nudge)
    two = elements.two_sided_vertices()
    backs = np.ones((nv, 2), bool)  # a one-sided vertex's back sees nothing
    vsky = np.zeros((nv, 2, 3))

    def work(sl: slice, rng: np.random.Generator) -> None:
        idx = np.arange(nv)[sl]
        for side in (0, 1):
            if side == 1:
                idx = idx[two[idx]]
                if not len(idx):
                    continue
            sign = 1.0 - 2.0 * side
            got = gather.gather(
                smp.position[idx],
                smp.normal[idx] * sign,
                smp.geo_normal[idx] * sign,
                rays,
                tuning.element_light_samples,
                rng,
            )
            vdirect[idx, side] = smp.reflectance[idx] * (got.direct + got.indirect)
            vsky[idx, side] = smp.reflectance[idx] * got.indirect  # sky seen by the gather
            backs[idx, side] = gather.hits.backs_only(got.rows)

    yield from chunks.run(nv, CHUNK, work)
    element = vdirect[mesh.tris].mean(axis=1)
    return ElementLight(vdirect, vsky, backs, element, np.zeros_like(element), 0)


def correct(
    elements: Elements,
    light: ElementLight,
    gather: SkyGather,
    tuning: Tuning,
    chunks: Chunks,
    rng: np.random.Generator,
) -> Stage[ElementLight]:
    """Make each element's direct light its area average where its vertices disagree.

    The mean of three vertex values is the average of their linear interpolant, which
    misses the curvature of the light across the element: near edges and contacts the
    exposure to sky and bounce is concave, at shadow edges anything. One uniform point x
    per such element gives the unbiased control-variate estimate
    mean(vertices) + L(x) − interpolant(x)."""
    mesh = elements.mesh
    lum = luminance(light.vertex)[mesh.tris]  # (E, 3 corners, 2 sides)
    hi, lo = lum.max(axis=1), lum.min(axis=1)
    uneven = (hi - lo) > tuning.element_spread * np.maximum(hi, 1e-30)  # (E, 2)
    uneven[:, 1] &= elements.two_sided
    elems, sides = np.nonzero(uneven)
    if not len(elems):
        return light
    u = rng.random((2, len(elems)))
    bary = uniform_barycentric(u[0], u[1])  # (K, 3), uniform in area
    x = np.einsum("ek,ekc->ec", bary, mesh.corners[elems])
    sign = (1.0 - 2.0 * sides)[:, None]
    nrm = mesh.normal[elems] * sign
    rho = elements.reflectance[elems]
    at_x = np.zeros((len(elems), 3))

    def work(sl: slice, rng: np.random.Generator) -> None:
        got = gather.gather(
            x[sl], nrm[sl], nrm[sl], tuning.element_gather_rays,
            tuning.element_light_samples, rng,
        )
        at_x[sl] = rho[sl] * (got.direct + got.indirect)

    yield from chunks.run(len(elems), CHUNK, work)
    corners = light.vertex[mesh.tris[elems], sides[:, None]]  # (K, 3, 3)
    interp = np.einsum("ek,ekc->ec", bary, corners)
    element = light.element.copy()
    shift = light.shift.copy()
    cur = element[elems, sides]
    new = np.maximum(cur + at_x - interp, 0.0)
    element[elems, sides] = new
    shift[elems, sides] = new - cur
    return ElementLight(light.vertex, light.vertex_sky, light.vertex_backs, element, shift,
                        len(elems))
