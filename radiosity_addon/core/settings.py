"""Settings and result of a bake (no bpy)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class BakeSettings:
    """What an artist can tune. Sizes are in scene units; 0 means "choose from the scene"."""

    # top face R×R pixels, sides R×R/2; one ray per pixel. 128, not 64: the bounce light
    # is only as clean as the shots that carry it (figures in bench/README.md)
    hemicube_resolution: int = 128
    max_element_size: float = 0.0  # longest element edge; 0 = scene diagonal / 20
    max_patch_size: float = 0.0  # shooter size; 0 = 4 × element size
    min_element_size: float = 0.0  # adaptive subdivision stops here; 0 = element size / 8
    adaptive_threshold: float = 0.15  # relative jump between neighbours that splits them
    refinement_passes: int = 1  # solve → subdivide → re-solve rounds (0 = off)
    # most elements the mesh may grow to; 0 = automatic: 200,000, or twice the input's
    # triangles where it has more (every triangle is at least one element)
    element_budget: int = 0
    # stop when unshot power < this × the power first put in; lower than 1e-3 because a
    # sunlit outside can hold most of that power and is shot out first
    convergence: float = 1e-4
    max_shots: int = 0  # 0 = no limit
    time_limit: float = 0.0  # seconds, 0 = no limit
    # shadow rays per output point for the emitters and for the lamp that gives it the
    # most light (the others in proportion). 1024, not 512: the direct light's noise is
    # most of the error, and shadow rays are the bake's cheapest
    light_samples: int = 1024
    # final-gather rays per output point (indirect light). 1024, not 512: less noise in
    # the bounce light, and a better speed-up over Cycles at equal error
    gather_rays: int = 1024
    # adaptive sampling: a point stops taking rays once the standard error of its light,
    # relative to √(its light × the scene's mean), is below this (Light Samples and
    # Gather Rays are then the most it takes; past a quarter of its gather rays the
    # gather's threshold grows with them, adaptive.grown); 0 = every point takes them
    # all. 0.005, not 0.01: the Cornell box keeps its error (figures in bench/README.md)
    noise_threshold: float = 0.005
    smoothing_passes: int = 0  # pool gathered indirect light with mesh neighbours (0 = off)
    smoothing_radius: float = 0.1  # × the distance to what a vertex sees
    # radians: corners whose shading normals differ by more keep separate values. 1°
    # follows the mesh's own shading (smooth faces share, flat faces and sharp edges do
    # not), as Blender shows it and Cycles bakes it; larger blends flat facets too
    crease_angle: float = 0.017453
    seed: int = 0
    threads: int = 0  # 0 = all cores
    # ambient occlusion within this distance (scene units) as its own pass; 0 = none
    ao_distance: float = 0.0
    ao_rays: int = 256  # rays per output point for the occlusion pass


@dataclass
class BakeResult:
    """Outgoing radiance (W·sr⁻¹·m⁻², linear RGB) where the caller stores it.

    ``corner_radiance[t, k]`` is the value at corner k of input triangle t.
    The element mesh (``element_*``) is the refined receiver mesh; ``element_source``
    maps each element to its input triangle; ``element_vertex_radiance`` holds smooth
    (Gouraud) values at ``element_vertices``.
    """

    corner_radiance: np.ndarray  # (T, 3, 3)
    element_vertices: np.ndarray  # (N, 3)
    element_triangles: np.ndarray  # (E, 3)
    element_source: np.ndarray  # (E,)
    element_vertex_radiance: np.ndarray  # (N, 3)
    element_radiance: np.ndarray  # (E, 3)
    stats: dict = field(default_factory=dict)
    # the corner values split up, each (T, 3, 3), for passes of their own:
    #   "light": the light reaching the surface, without its own colour (what a white
    #   surface would send back: E / π); "direct": albedo × the light straight from
    #   lamps, emitters and sky; "indirect": albedo × the light from other surfaces, so
    #   emission + direct + indirect = corner_radiance; "ao" (with ao_distance): the
    #   open share of the hemisphere, in all three channels; "rays": the share of Light
    #   Samples (R) and of Gather Rays (G) adaptive sampling spent there (1 = all of
    #   them), and their mean (B)
    corner_passes: dict = field(default_factory=dict)


@dataclass
class Progress:
    """What a progress callback sees after each slice of work."""

    stage: str  # "meshing", "direct", "shooting", "refining", "gathering", "done"
    shots: int
    unshot_fraction: float  # unshot power / emitted power (1 at start, 0 converged)
    elapsed: float  # seconds
    fraction: float  # rough overall completion in [0, 1]
    remaining: float | None = None  # seconds the current stage still needs, once known
