"""The last stage: radiance at the output samples (no bpy).

At every stored point: emission + albedo × (exact direct light by shadow rays + a
cosine-weighted gather of the element solution for the bounced light). The element
solution is read as exact direct light at element vertices plus the smoothed bounces
after it; vertices nothing sees (under or inside other geometry) are left out of the
averages and filled from their visible neighbours, so no contact darkens what is seen.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .adaptive import DARK, is_adaptive, relative_error, still_noisy
from .chunks import Chunks, Stage
from .direct import DirectLight
from .element_light import ElementLight, Elements
from .gather import FinalGather, HitTable
from .geometry import luminance
from .gouraud import fill_hidden, vertex_average
from .occlusion import ambient_occlusion
from .prepare import Prepared
from .raycast import RayEngine
from .samples import Samples, element_vertex_samples, sample_edges
from .settings import BakeSettings
from .smoothing import smooth_indirect
from .strata import Strata
from .tuning import Tuning


@dataclass(frozen=True)
class Output:
    corner_radiance: np.ndarray  # (T, 3, 3) at each input corner
    element_vertex_radiance: np.ndarray  # (N, 3) at the element mesh's vertices
    stats: dict  # hidden_vertices, contact_elements, gather_rays, element_gather_rays
    corner_passes: dict  # (T, 3, 3) each: light, direct, indirect, rays (and ao)


@dataclass(frozen=True)
class SolutionAtVertices:
    """The element solution as the final gather reads it, per element vertex and side."""

    reflected: np.ndarray  # (N, 2, 3) exact direct + smoothed indirect
    indirect: np.ndarray  # (N, 2, 3) what is not lamp or emitter light (bounces, sky)
    contact: np.ndarray | None  # (E, 2) elements partly under other geometry
    hidden: int  # vertices nothing sees


def solution_at_vertices(
    elements: Elements, light: ElementLight, reflected: np.ndarray, hits: HitTable,
    tuning: Tuning,
) -> SolutionAtVertices:
    """Element vertex values of the element solution (``reflected`` (E, 2, 3): what the
    shooting left on each element side)."""
    mesh = elements.mesh
    indirect_e = reflected - light.element
    vi = np.zeros_like(light.vertex)
    vd = np.zeros_like(light.vertex)
    vs = np.zeros_like(light.vertex)
    count = 0
    contact = np.zeros((len(mesh), 2), bool)
    two = elements.two_sided_vertices()
    for side in (0, 1):
        if tuning.contact_handling:
            hid = hits.hidden(light.vertex_rows[:, side], light.vertex[:, side])
            if side == 1:  # one-sided vertices have no back to hide
                hid &= two
        else:
            hid = np.zeros(len(mesh.vertices), bool)
        under = hid[mesh.tris]
        contact[:, side] = under.any(axis=1) & ~under.all(axis=1)
        keep = 1.0 - under.all(axis=1)  # elements wholly hidden drop out
        vi[:, side] = fill_hidden(mesh, vertex_average(mesh, indirect_e[:, side], keep), hid)
        vd[:, side] = fill_hidden(mesh, light.vertex[:, side], hid)
        vs[:, side] = fill_hidden(mesh, light.vertex_sky[:, side], hid)
        count += int(hid.sum())
    return SolutionAtVertices(vd + vi, vi + vs, contact if tuning.contact_handling else None,
                              count)


def final_gather(
    prep: Prepared,
    elements: Elements,
    light: ElementLight,
    reflected: np.ndarray,  # (E, 2, 3) the shooting's solution per element side
    engine: RayEngine,
    direct: DirectLight,
    settings: BakeSettings,
    tuning: Tuning,
    chunks: Chunks,
    *,
    element_output: np.ndarray | None,
    rays_cast: Callable[[], int],
    progress: Callable[[float], None],
) -> Stage[Output]:
    """Radiance at the output samples; ``element_output`` (T,) marks the input triangles
    whose element vertices are gathered too (baked copies show them); the other element
    vertices get the element solution's smooth values."""
    st = settings
    mesh = elements.mesh
    sol = solution_at_vertices(elements, light, reflected, HitTable(len(mesh)), tuning)
    contact = sol.contact if sol.contact is not None else np.zeros((len(mesh), 2), bool)
    gather = FinalGather(
        mesh, engine, direct, elements.emission, elements.two_sided, prep.scene.sky,
        tuning.ray_offset, prep.scene.environment,
        vertex_reflected=sol.reflected,
        # what a short hit interpolates besides its exact lamp and emitter light
        vertex_indirect=sol.indirect,
        reflectance=elements.reflectance,
        # contact elements are evaluated where hit; their filled corners stay as they are
        element_offset=np.where(contact[..., None], 0.0, light.shift),
        contact=sol.contact,
    )
    stats = {"hidden_vertices": sol.hidden, "contact_elements": int(contact.any(axis=1).sum())}
    smp = prep.samples
    ev_rad = sol.reflected[:, 0] + vertex_average(mesh, elements.emission)
    at = np.zeros(0, np.int64)
    if element_output is not None:  # the element vertices of the marked triangles
        marked = np.asarray(element_output, bool)[prep.occluders[mesh.source]]
        at = np.unique(mesh.tris[marked].reshape(-1))
    # progress moves forward across both gathers, in proportion to their points
    split = 0.7 + 0.3 * len(smp) / max(len(smp) + len(at), 1)
    rays0 = rays_cast()
    edges = sample_edges(prep.corner_sample, prep.valid)
    direct_l, indirect, hmean, sky, share = yield from _gather_at(
        gather, smp, st, chunks, lambda f: progress(0.7 + (split - 0.7) * f), edges,
        tuning.adaptive_passes)
    if st.smoothing_passes > 0:
        indirect = smooth_indirect(
            indirect,
            hmean,
            smp.vertex_position,
            edges,
            st.smoothing_radius,
            st.smoothing_passes,
        )
    out = smp.emission + smp.reflectance * (direct_l + indirect)
    stats["gather_rays"] = rays_cast() - rays0
    stats.update(_rays_per_point(stats["gather_rays"], share))
    cs = prep.corner_sample

    def at_corners(values):
        return np.where(cs[..., None] >= 0, values[cs], 0.0)

    corner = at_corners(out)
    passes = {
        "light": at_corners(direct_l + indirect),
        "direct": at_corners(smp.reflectance * (direct_l + sky)),
        # (smoothing acts on all gathered light: what it leaves of the bounces)
        "indirect": at_corners(smp.reflectance * np.maximum(indirect - sky, 0.0)),
        # where adaptive sampling sent the rays: each point's share of its full count
        "rays": at_corners(np.repeat(share[:, None], 3, axis=1)),
    }
    if st.ao_distance > 0:
        ao = np.zeros(len(smp))
        dist = st.ao_distance / prep.scale

        def occlusion(sl: slice, rng: np.random.Generator) -> None:
            ao[sl] = ambient_occlusion(direct.engine, smp.position[sl], smp.normal[sl],
                                       smp.geo_normal[sl], st.ao_rays, dist,
                                       tuning.ray_offset, rng)

        yield from chunks.run(len(smp), 2048, occlusion)
        passes["ao"] = at_corners(np.repeat(ao[:, None], 3, axis=1))
    if len(at):
        esmp = element_vertex_samples(mesh, elements.reflectance, elements.emission,
                                      tuning.sample_nudge).subset(at)
        rays1 = rays_cast()
        ed, ei, _, _, _ = yield from _gather_at(
            gather, esmp, st, chunks, lambda f: progress(split + (1.0 - split) * f),
            _subset_edges(mesh.tris, at, len(mesh.vertices)), tuning.adaptive_passes)
        stats["element_gather_rays"] = rays_cast() - rays1
        stats["element_gather_points"] = len(at)
        ev_rad[at] = esmp.emission + esmp.reflectance * (ed + ei)
    return Output(corner, ev_rad, stats, passes)


def _rays_per_point(rays: int, share: np.ndarray) -> dict:
    """Rays per output point, mean (exact) and 95th percentile (from each point's share
    of the passes: its shadow rays are not counted one by one)."""
    if not len(share):
        return {"rays_per_point_mean": 0.0, "rays_per_point_p95": 0.0}
    mean = rays / len(share)
    return {"rays_per_point_mean": mean,
            "rays_per_point_p95": mean * float(np.quantile(share, 0.95) / share.mean()),
            "gather_share": float(share.mean())}


def _subset_edges(tris: np.ndarray, at: np.ndarray, n: int) -> np.ndarray:
    """(K, 2) mesh edges between the vertices ``at``, numbered by their place in it."""
    pos = np.full(n, -1)
    pos[at] = np.arange(len(at))
    return sample_edges(pos[tris], np.ones(len(tris), bool))


def _gather_at(gather: FinalGather, smp: Samples, st: BakeSettings, chunks: Chunks, done,
               edges: np.ndarray | None, bounds: tuple[float, ...]):
    """(direct, indirect, harmonic mean hit distance, sky part of indirect, each point's
    share of its rays taken) at samples, in chunks, pass by pass where adaptive sampling
    is on (see adaptive.py); ``edges`` join neighbouring samples."""
    n = len(smp)
    full = (st.gather_rays, st.light_samples)
    everyone = np.arange(n)
    if not is_adaptive(*full, st.noise_threshold):
        got = yield from _one_pass(gather, smp, everyone, *full, chunks, done, 1, None)
        return got + (np.ones(n),)
    # Give each point its patterns and turn for all of its passes
    strata = Strata(int(chunks.rng.integers(2**62)), 0.0, 0.0,
                    chunks.rng.integers(0, 2**62, size=n))
    direct, indirect, inv_d = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
    sky, share = np.zeros((n, 3)), np.zeros(n)
    floor = level = 1e-30
    active = np.ones(n, bool)
    spent = 0.0  # work done in earlier passes, in shares of a point's rays
    passes = len(bounds) - 1
    for i in range(passes):
        idx = np.flatnonzero(active)
        w = bounds[i + 1] - bounds[i]
        cost, left = w * len(idx), (1.0 - bounds[i + 1]) * len(idx)

        def report(f, spent=spent, cost=cost, left=left):
            # done / (done + what is left if every active point takes every later pass):
            # only ever grows, as points stop what is left shrinks
            d = spent + f * cost
            done(d / max(d + (1.0 - f) * cost + left, 1e-30))

        got = yield from _one_pass(gather, smp, idx, *full, chunks, report, int(1 / w),
                                   strata.subset(idx).with_slice(bounds[i], bounds[i + 1]))
        spent += cost
        new = luminance(got[0] + got[1])
        if i == 0:
            level = max(float(new.mean()), 1e-30) if n else level
            floor = DARK * level
        else:
            before = luminance(direct[idx] + indirect[idx]) / share[idx]
            err2 = np.zeros(n)
            err2[idx] = relative_error(before, new, share[idx], w, floor, level)
        direct[idx] += w * got[0]
        indirect[idx] += w * got[1]
        inv_d[idx] += w / np.maximum(got[2], 1e-12)
        sky[idx] += w * got[3]
        share[idx] += w
        if 0 < i < passes - 1:
            active = still_noisy(err2, active, edges, st.noise_threshold)
    return (direct / share[:, None], indirect / share[:, None], share / np.maximum(inv_d, 1e-12),
            sky / share[:, None], share)


def _one_pass(gather: FinalGather, smp: Samples, idx: np.ndarray, rays: int,
              light_samples: int, chunks: Chunks, done, scale: int, strata: Strata | None):
    """One pass of the gather at samples ``idx``: (direct, indirect, hit distance, sky)."""
    m = len(idx)
    direct, indirect, hit = np.zeros((m, 3)), np.zeros((m, 3)), np.zeros(m)
    sky = np.zeros((m, 3))

    def work(sl: slice, rng: np.random.Generator) -> None:
        at = idx[sl]
        got = gather.gather(
            smp.position[at], smp.normal[at], smp.geo_normal[at], rays, light_samples, rng,
            strata.subset(sl) if strata is not None else None,
        )
        direct[sl], indirect[sl], hit[sl] = got.direct, got.indirect, got.hit_distance
        sky[sl] = got.sky

    # points per chunk grow as the pass's share of the rays shrinks: the same rays per chunk
    yield from chunks.run(m, min(512 * scale, 8192), work, done)
    return direct, indirect, hit, sky
