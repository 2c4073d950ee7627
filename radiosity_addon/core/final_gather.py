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

from .adaptive import (
    LIGHT_ERROR_SHARE,
    MIN_PART,
    gather_allowance,
    grown,
    is_adaptive,
    judged,
    pair_variance,
    relative,
    still_noisy,
)
from .chunks import Chunks, Stage
from .direct import DirectLight
from .element_light import ElementLight, Elements
from .gather import FinalGather, Gathered, hidden
from .geometry import luminance
from .gouraud import fill_hidden, vertex_average
from .occlusion import ambient_occlusion
from .prepare import Prepared
from .raycast import RayEngine
from .reuse import Neighbours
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
    elements: Elements, light: ElementLight, reflected: np.ndarray, tuning: Tuning,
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
            hid = hidden(light.vertex_backs[:, side], light.vertex[:, side])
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
    sol = solution_at_vertices(elements, light, reflected, tuning)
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
        tuning.adaptive_passes, tuning.reuse, tuning.threshold_holds)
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

    def at_corners(values, dtype=np.float32):
        # (the passes in float32, as their attributes hold them: half the bytes)
        got = np.asarray(values, dtype)[np.maximum(cs, 0)]
        got[cs < 0] = 0.0
        return got

    corner = at_corners(out, float)
    passes = {
        "light": at_corners(direct_l + indirect),
        "direct": at_corners(smp.reflectance * (direct_l + sky)),
        # (smoothing acts on all gathered light: what it leaves of the bounces)
        "indirect": at_corners(smp.reflectance * np.maximum(indirect - sky, 0.0)),
        # where adaptive sampling sent the rays: each point's share of its full count of
        # shadow rays (red) and gather rays (green), and their mean (blue)
        "rays": at_corners(np.column_stack([share, share.mean(axis=1)])),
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
            _subset_edges(mesh.tris, at, len(mesh.vertices)), tuning.adaptive_passes,
            tuning.reuse, tuning.threshold_holds)
        stats["element_gather_rays"] = rays_cast() - rays1
        stats["element_gather_points"] = len(at)
        ev_rad[at] = esmp.emission + esmp.reflectance * (ed + ei)
    return Output(corner, ev_rad, stats, passes)


def _rays_per_point(rays: int, shares: np.ndarray) -> dict:
    """Rays per output point, mean (exact) and 95th percentile (from each point's shares
    (n, 2) of its shadow and gather rays: its rays are not counted one by one); the mean
    shares."""
    if not len(shares):
        return {"rays_per_point_mean": 0.0, "rays_per_point_p95": 0.0}
    mean = rays / len(shares)
    share = shares.mean(axis=1)
    return {"rays_per_point_mean": mean,
            "rays_per_point_p95": mean * float(np.quantile(share, 0.95) / share.mean()),
            "light_share": float(shares[:, 0].mean()),
            "gather_share": float(shares[:, 1].mean())}


def _subset_edges(tris: np.ndarray, at: np.ndarray, n: int) -> np.ndarray:
    """(K, 2) mesh edges between the vertices ``at``, numbered by their place in it."""
    pos = np.full(n, -1)
    pos[at] = np.arange(len(at))
    return sample_edges(pos[tris], np.ones(len(tris), bool))


def _gather_at(gather: FinalGather, smp: Samples, st: BakeSettings, chunks: Chunks, done,
               edges: np.ndarray | None, bounds: tuple[float, ...], reuse: float,
               holds: float):
    """(direct, indirect, harmonic mean hit distance, sky part of indirect, each point's
    share of its shadow and gather rays taken (n, 2)) at samples, in chunks, pass by
    pass where adaptive sampling is on (see adaptive.py); ``edges`` join neighbouring
    samples, which pool what their gather rays bring where it is smooth (``reuse``, see
    reuse.py); the gather's threshold holds until a point took ``holds`` of its rays,
    then grows with them (``grown``)."""
    n = len(smp)
    full = (st.gather_rays, st.light_samples)
    if not is_adaptive(*full, st.noise_threshold):
        got = yield from _one_pass(gather, smp, np.arange(n), *full, chunks, done, 1, None)
        one = np.ones(n)
        near = Neighbours.within(smp.position, smp.normal, got.hit_distance, edges, reuse)
        return (got.direct, near.pooled(got.indirect, one), got.hit_distance,
                near.pooled(got.sky, one), np.ones((n, 2)))
    # Give each point its patterns and turn for all of its passes
    strata = Strata(int(chunks.rng.integers(2**62)), 0.0, 0.0,
                    chunks.rng.integers(0, 2**62, size=n))
    # Keep two estimates per point, each with its share of its rays: the shadow rays'
    # direct light ("lit") and what the gather rays bring ("got": the emitters they see,
    # "seen", and bounces and sky); each part stops on its own error. Only the bounces
    # and sky are pooled: the emitters seen are direct light, with its sharp changes
    lit_sum, seen_sum, got_sum, sky_sum = (np.zeros((n, 3)) for _ in range(4))
    inv_d = np.zeros(n)
    share_lit, share_got = np.zeros(n), np.zeros(n)
    var_lit, var_seen, var_got = np.zeros(n), np.zeros(n), np.zeros(n)  # squared std. errors
    lit, bounced = np.ones(n, bool), np.ones(n, bool)
    level = 1e-30
    spent = 0.0  # work done in earlier passes, in shares of a point's rays (both parts)
    passes = len(bounds) - 1
    for i in range(passes):
        idx = np.flatnonzero(lit | bounced)
        w = bounds[i + 1] - bounds[i]
        parts = 0.5 * (lit[idx].sum() + bounced[idx].sum())
        cost, left = w * parts, (1.0 - bounds[i + 1]) * parts

        def report(f, spent=spent, cost=cost, left=left):
            # done / (done + what is left if every active point takes every later pass):
            # only ever grows, as points stop what is left shrinks
            d = spent + f * cost
            done(d / max(d + (1.0 - f) * cost + left, 1e-30))

        got = yield from _one_pass(gather, smp, idx, *full, chunks, report, int(1 / w),
                                   strata.subset(idx).with_slice(bounds[i], bounds[i + 1]),
                                   lit[idx], bounced[idx])
        spent += cost
        a, b = lit[idx], bounced[idx]
        ia, ib = idx[a], idx[b]
        new_lit = got.direct[a] - got.emitted[a]
        if i == 0:
            level = max(float(luminance(got.direct + got.indirect).mean()), 1e-30) if n else 1.0
        else:
            s = share_lit[ia]
            var_lit[ia] = pair_variance(luminance(lit_sum[ia]) / s, luminance(new_lit), s, w)
            s = share_got[ib]
            var_seen[ib] = pair_variance(luminance(seen_sum[ib]) / s,
                                         luminance(got.emitted[b]), s, w)
            var_got[ib] = pair_variance(luminance(got_sum[ib]) / s, luminance(got.indirect[b]),
                                        s, w)
        lit_sum[ia] += w * new_lit
        share_lit[ia] += w
        seen_sum[ib] += w * got.emitted[b]
        got_sum[ib] += w * got.indirect[b]
        sky_sum[ib] += w * got.sky[b]
        inv_d[ib] += w / np.maximum(got.hit_distance[b], 1e-12)
        share_got[ib] += w
        if 0 < i < passes - 1:
            # Judge each point's light as it will be kept: its own direct light, the
            # bounces its gather rays brought pooled with its neighbours where smooth
            near = Neighbours.within(smp.position, smp.normal,
                                     share_got / np.maximum(inv_d, 1e-12), edges, reuse)
            light = luminance(lit_sum) / share_lit + luminance(seen_sum) / share_got + (
                luminance(near.pooled(got_sum, share_got)))
            lit_err2 = relative(var_lit, light, level)
            if st.light_samples >= MIN_PART:
                lit = still_noisy(lit_err2, lit, edges,
                                  st.noise_threshold * np.sqrt(LIGHT_ERROR_SHARE))
            if st.gather_rays >= MIN_PART:
                spare = gather_allowance(judged(lit_err2, np.ones(n, bool), edges),
                                         st.noise_threshold)
                bounced = still_noisy(
                    relative(var_seen + near.pooled_variance(var_got, share_got), light,
                             level),
                    bounced, edges, grown(np.sqrt(spare), share_got, holds))
    hmean = share_got / np.maximum(inv_d, 1e-12)
    near = Neighbours.within(smp.position, smp.normal, hmean, edges, reuse)
    direct = lit_sum / share_lit[:, None] + seen_sum / share_got[:, None]
    return (direct, near.pooled(got_sum, share_got), hmean, near.pooled(sky_sum, share_got),
            np.column_stack([share_lit, share_got]))


def _one_pass(gather: FinalGather, smp: Samples, idx: np.ndarray, rays: int,
              light_samples: int, chunks: Chunks, done, scale: int, strata: Strata | None,
              lit: np.ndarray | None = None, bounced: np.ndarray | None = None):
    """One pass of the gather at samples ``idx`` (the ``lit`` of them casting shadow rays
    and the ``bounced`` gather rays, default all): their ``Gathered``."""
    m = len(idx)
    parts = {k: np.zeros((m, 3)) for k in ("direct", "indirect", "sky", "emitted")}
    hit = np.zeros(m)
    lit = None if lit is None or lit.all() else lit
    bounced = None if bounced is None or bounced.all() else bounced

    def work(sl: slice, rng: np.random.Generator) -> None:
        at = idx[sl]
        got = gather.gather(
            smp.position[at], smp.normal[at], smp.geo_normal[at], rays, light_samples, rng,
            strata.subset(sl) if strata is not None else None,
            lit=None if lit is None else lit[sl],
            bounced=None if bounced is None else bounced[sl],
        )
        for k, v in parts.items():
            v[sl] = getattr(got, k)
        hit[sl] = got.hit_distance

    # points per chunk grow as the pass's share of the rays shrinks: the same rays per chunk
    yield from chunks.run(m, min(512 * scale, 8192), work, done)
    return Gathered(parts["direct"], parts["indirect"], hit, np.zeros((m, 0), np.int64),
                    parts["sky"], parts["emitted"])
