"""The method's own constants, in one object that a bake is given (no bpy).

An artist never sets these (that is :class:`settings.BakeSettings`); tests and the bench
vary them by passing another ``Tuning`` instead of patching module constants. The switches
at the end turn a stage of the method off, to show what it is for.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tuning:
    # ray origins leave their surface by this much (normalised units: diagonal = 1)
    ray_offset: float = 1e-5
    # output samples on an open border move this far into their own faces
    sample_nudge: float = 2e-4
    # chunks and shooting parts in flight at once. Fixed, not the core count, so a seed
    # gives the same bake on any machine; more cores go to Embree's own threads.
    workers: int = 2
    # shadow rays per element vertex and light when deciding where to refine
    refine_light_samples: int = 16
    # shadow rays and gather rays per element vertex of the element solution's direct light
    element_light_samples: int = 16
    element_gather_rays: int = 32
    # relative spread of an element's vertex direct light that earns an area correction
    element_spread: float = 0.1
    # peak memory a bake adds: per element the scene needs before refinement (refinement
    # grows them), plus the chunks in flight; for the estimate shown before a bake
    # (fitted to measured peaks, bench/README.md)
    bytes_per_element: int = 1700
    working_bytes: int = 100_000_000
    # adaptive sampling's passes, as slices of a point's rays (see adaptive.py): eighths
    # after the first quarter, so a point that is nearly clean stops soon after it is,
    # not at the next doubling (finer still, the pair estimates' own noise stops points
    # early: bench/README.md)
    adaptive_passes: tuple[float, ...] = (0.0, 1 / 16, 1 / 8, 1 / 4, 3 / 8, 1 / 2, 5 / 8,
                                          3 / 4, 7 / 8, 1.0)
    # the gather's noise threshold holds until a point took this share of its rays,
    # then grows with the root of its rays (adaptive.grown: rays in proportion to a
    # point's standard deviation); 1 = one threshold throughout
    threshold_holds: float = 1 / 4
    # neighbours pool their gathered indirect light within Ward's ε below this (reuse.py);
    # 0 = each point keeps its own
    reuse: float = 0.1
    # bright parts of an environment map taken out as sun lights, at most
    max_suns: int = 16
    # stages that can be switched off (for tests that show what each is for)
    element_correction: bool = True  # area-average direct light of uneven elements
    contact_handling: bool = True  # fill hidden vertices; evaluate gather hits on contacts
    share_light_samples: bool = True  # lights share shadow rays by their contribution
