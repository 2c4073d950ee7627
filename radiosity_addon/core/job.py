"""The bake pipeline as a resumable job: mesh → refine → direct → shoot → gather.

``BakeJob.step(budget)`` advances for about ``budget`` seconds and returns, so a Blender
modal operator can run it on a timer and show ``preview_corners()`` between slices.
Work happens in normalised coordinates (scene centred, diagonal 1) so that ray offsets
and float32 ray casting behave the same for a 1 mm and a 10 km scene.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import replace

import numpy as np

from .arrays import unique_rows
from .direct import DirectLight, Emitters
from .environment import EnvironmentMap, split_suns
from .errors import BakeCancelled, BakeInputError
from .geometry import luminance, triangle_areas_normals, uniform_barycentric
from .mesh import ElementMesh, build_elements, plane_groups, split
from .raycast import RayEngine, make_engine
from .scene import AreaLight, PointLight, SceneInput, SpotLight, SunLight
from .settings import BakeResult, BakeSettings, Progress
from .shooting import Shooter
from .vertex import (
    Gatherer,
    Samples,
    corner_samples,
    element_vertex_samples,
    fill_hidden,
    hidden_vertices,
    match_vertices,
    smooth_indirect,
    vertex_average,
)

EPS = 1e-5  # ray offset, normalised units
WORKERS = 2  # chunks (and shooting parts) in flight at once; more cores go to Embree
REFINE_LIGHT_SAMPLES = 16
ELEMENT_LIGHT_SAMPLES = 16
ELEMENT_GATHER_RAYS = 32
ELEMENT_SPREAD = 0.1  # relative spread of an element's vertex light that earns a correction
BYTES_PER_ELEMENT = 1200  # measured peak of the pipeline per element, for the estimate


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
    env = scene.environment
    if env is not None:
        if not isinstance(env, EnvironmentMap):
            raise BakeInputError("The environment must be an EnvironmentMap")
        if not np.isfinite(env.radiance).all() or env.radiance.min() < 0:
            raise BakeInputError("The environment map has negative or non-finite pixels")
        if not env.is_rotation():
            raise BakeInputError("The environment rotation is not a rotation matrix")


def normalised(scene: SceneInput) -> tuple[SceneInput, np.ndarray, float]:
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
        env, suns = split_suns(env)
        lights += suns
    out = replace(scene, vertices=(v - center) / scale, lights=lights, environment=env)
    return out, center, scale


class BakeJob:
    """One bake. Construct (validates), call ``step`` until it returns True, then ``result``."""

    def __init__(
        self, scene: SceneInput, settings: BakeSettings | None = None, element_output: bool = False
    ) -> None:
        """``element_output``: also run the final gather at the refined mesh's vertices
        (for baked copies); otherwise they get the element solution's smooth values."""
        validate(scene)
        self.element_output = element_output
        self.settings = settings or BakeSettings()
        self.input = scene
        self.scene, self.center, self.scale = normalised(scene)
        self.rng = np.random.default_rng(self.settings.seed)
        self.t0 = time.perf_counter()
        self.stage = "meshing"
        self.fraction = 0.0
        self.stats: dict = {}
        self._result: BakeResult | None = None
        self._prep_input()
        self._estimate_memory()
        self._it: Iterator[None] = self._run()
        self.engine: RayEngine | None = None  # the element mesh: what a ray hits
        self.occluder: RayEngine | None = None  # the input triangles: whether it is blocked
        self.shooter: Shooter | None = None

    # -- public ------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self._result is not None

    @property
    def progress(self) -> Progress:
        sh = self.shooter
        unshot = 1.0
        if sh is not None and sh.initial_power > 0:
            unshot = sh.unshot_power() / sh.initial_power
        if self.done:
            unshot = self.stats.get("unshot_fraction", 0.0)
        return Progress(
            self.stage,
            sh.shots if sh else 0,
            float(unshot),
            time.perf_counter() - self.t0,
            self.fraction,
        )

    def step(self, budget: float = 0.1) -> bool:
        end = time.perf_counter() + budget
        while not self.done:
            next(self._it, None)
            if time.perf_counter() >= end:
                break
        return self.done

    def result(self) -> BakeResult:
        if self._result is None:
            raise RuntimeError("the bake has not finished")
        return self._result

    def preview_corners(self) -> np.ndarray:
        """Corner radiance of the partial solution with the ambient term (cheap)."""
        if self.done:
            return self._result.corner_radiance
        s = self.samples
        val = s.emission.copy()
        if self.shooter is not None:
            vr = vertex_average(self.mesh, self.shooter.L[:, 0])
            amb = self.shooter.ambient()
            has = self.sample_vertex >= 0
            val[has] += vr[self.sample_vertex[has]]
            val += s.reflectance * amb
        return np.where(self.corner_sample[..., None] >= 0, val[self.corner_sample], 0.0)

    def close(self) -> None:
        try:  # a cancelled bake: end the pipeline, which shuts its worker pools down
            self._it.close()
        except ValueError:  # called from inside the pipeline itself (its last step)
            pass
        if getattr(self, "shooter", None) is not None:
            self.shooter.close()
        for engine in (self.engine, self.occluder):
            if engine is not None:
                engine.close()

    # -- setup -------------------------------------------------------------------------
    def _prep_input(self) -> None:
        sc = self.scene
        st = self.settings
        self.tris = np.asarray(sc.triangles, np.int64)
        corners = sc.vertices[self.tris]
        area, normal = triangle_areas_normals(corners)
        self.valid = area > 1e-14  # degenerate triangles get their vertices' values
        flags = (
            sc.tri_flags
            if sc.tri_flags is not None
            else np.full(len(self.tris), SceneInput.OCCLUDER | SceneInput.REFLECTS, np.uint8)
        )
        self.flags = np.asarray(flags, np.uint8)
        self.rho_m = np.clip(np.asarray(sc.reflectance, float), 0.0, 0.999)
        self.emit_m = np.maximum(np.asarray(sc.emission, float), 0.0)
        mat = np.asarray(sc.tri_material, np.int64)
        self.groups = plane_groups(corners, mat, self.flags)
        has_light = self.emit_m[mat[self.valid]].max() > 0 if self.valid.any() else False
        env_light = sc.environment is not None and sc.environment.radiance.max() > 0
        if not (has_light or sc.lights or np.max(sc.sky) > 0 or env_light):
            raise BakeInputError(
                "Nothing emits light: add an emissive material, a light, or a world color"
            )
        if not self.valid.any():
            raise BakeInputError("Nothing to bake: every face has zero area")
        if not (self.valid & (self.flags & SceneInput.OCCLUDER > 0)).any():
            raise BakeInputError(
                "No surface casts shadows or receives light: enable 'Casts Shadows' on at "
                "least one object"
            )
        self.h = st.max_element_size / self.scale if st.max_element_size > 0 else 1.0 / 20
        self.h_patch = st.max_patch_size / self.scale if st.max_patch_size > 0 else 4 * self.h
        self.h_min = st.min_element_size / self.scale if st.min_element_size > 0 else self.h / 8
        cn = sc.corner_normals
        ok = np.nonzero(self.valid)[0]
        self.samples, cs = corner_samples(
            sc.vertices,
            self.tris[ok],
            normal[ok],
            self.groups[ok],
            mat[ok],
            self.rho_m,
            self.emit_m,
            None if cn is None else np.asarray(cn, float)[ok],
            st.crease_angle,
        )
        # corners of zero-area faces take the value of a real corner at the same vertex
        by_vertex = np.full(len(sc.vertices), -1, np.int64)
        by_vertex[self.tris[ok].reshape(-1)] = cs.reshape(-1)
        self.corner_sample = by_vertex[self.tris]
        self.corner_sample[ok] = cs
        self.tri_normal = normal
        self.corners_in = corners
        self.mat = mat

    def _estimate_memory(self) -> None:
        corners = self.corners_in[self.valid]
        edges = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)
        k = np.clip(np.ceil(edges / self.h), 1, 256)
        estimate = int((k * k).sum())
        self.stats["estimated_elements"] = estimate
        if estimate > self.settings.element_budget:
            need = estimate * BYTES_PER_ELEMENT
            size = f"{need / 2**30:.1f} GiB" if need >= 2**30 else f"{need / 2**20:.0f} MiB"
            raise BakeInputError(
                f"The mesh would need about {estimate:,} elements (≈{size}), over the "
                f"element budget of {self.settings.element_budget:,}: raise the element size "
                "or the budget"
            )

    # -- pipeline ----------------------------------------------------------------------
    def _enter(self, stage: str) -> None:
        """Record how long the previous stage took (stats["seconds_<stage>"])."""
        now = time.perf_counter()
        start = getattr(self, "_stage_start", self.t0)
        self.stats[f"seconds_{self.stage}"] = now - start
        self._stage_start = now
        self.stage = stage

    def _run(self) -> Iterator[None]:
        st = self.settings
        sel = np.nonzero(self.valid & (self.flags & SceneInput.OCCLUDER > 0))[0]
        self._sel = sel
        # shadow rays need no element: they are cast against the input triangles, fewer
        # than the elements that subdivide them (on the small Cornell box 8k against 30k,
        # 19 % faster per ray), and the refinement needs no engine of its own
        self.occluder = make_engine(
            self.corners_in[sel],
            self._engine_threads(),
            indexed=(self.scene.vertices, self.tris[sel]),
        )
        mesh = build_elements(self.corners_in[sel], self.groups[sel], self.h, self.h_patch)
        yield
        self._enter("refining")
        for _ in range(max(st.refinement_passes, 0)):
            mesh, changed = yield from self._refine(mesh)
            if not changed:
                break
        self._set_mesh(mesh)
        yield
        self._enter("direct")
        yield from self._element_direct()
        self._enter("shooting")
        sh = self.shooter
        rays = 0
        t_shoot = time.perf_counter()
        while True:
            if sh.initial_power <= 0 or sh.unshot_power() <= st.convergence * sh.initial_power:
                break
            if st.max_shots and sh.shots >= st.max_shots:
                break
            if st.time_limit and time.perf_counter() - self.t0 > st.time_limit:
                break
            n = sh.shoot_batch()
            if n == 0:
                break
            rays += n
            frac = sh.unshot_power() / sh.initial_power
            self.fraction = 0.2 + 0.5 * min(1.0, np.log(max(frac, 1e-12)) / np.log(st.convergence))
            yield
        self.stats["shooting_seconds"] = time.perf_counter() - t_shoot
        self.stats["shooting_rays"] = rays
        self.stats["unshot_fraction"] = (
            sh.unshot_power() / sh.initial_power if sh.initial_power > 0 else 0.0
        )
        self._enter("gathering")
        yield from self._final()
        self._enter("done")
        self.fraction = 1.0

    def _element_props(self, mesh: ElementMesh):
        src = self._sel[mesh.source]
        return self.rho_m[self.mat[src]], self.emit_m[self.mat[src]], self.flags[src]

    def _refine(self, mesh: ElementMesh):
        """Split elements where direct light, exact at their vertices, varies by more than
        the threshold; then close T-junctions. Returns (mesh, changed)."""
        st = self.settings
        rho, emit, _ = self._element_props(mesh)
        direct = DirectLight(
            self.occluder,
            Emitters.from_elements(mesh.corners, mesh.normal, mesh.area, emit),
            self.scene.lights,
            EPS,
        )
        smp = element_vertex_samples(mesh, rho, emit)
        lum = np.zeros(len(smp))

        def work(sl: slice, rng: np.random.Generator) -> None:
            e = direct.irradiance(
                smp.position[sl], smp.normal[sl], smp.geo_normal[sl], REFINE_LIGHT_SAMPLES, rng
            )
            lum[sl] = luminance(smp.reflectance[sl] * e / np.pi)

        rays0 = self.occluder.rays_cast
        yield from self._in_chunks(len(smp), 4096, work)
        self.stats["refine_rays"] = (
            self.stats.get("refine_rays", 0) + self.occluder.rays_cast - rays0
        )
        v = lum[mesh.tris]
        floor = 0.02 * max(float(np.mean(lum)), 1e-30)
        jump = (v.max(axis=1) - v.min(axis=1)) / (v.max(axis=1) + floor)
        mark = (jump > st.adaptive_threshold) & (mesh.size > 2 * self.h_min)
        room = (st.element_budget - len(mesh)) // 3
        if room <= 0 or not mark.any():
            return mesh, False
        idx = np.nonzero(mark)[0]
        if len(idx) > room:
            idx = idx[np.argsort(-jump[idx])[:room]]
            mark = np.zeros(len(mesh), bool)
            mark[idx] = True
        return split(mesh, mark), True

    def _set_mesh(self, mesh: ElementMesh) -> None:
        st = self.settings
        self.mesh = mesh
        self.engine = make_engine(
            mesh.corners, self._engine_threads(), indexed=(mesh.vertices, mesh.tris)
        )
        rho, emit, flags = self._element_props(mesh)
        reflects = (flags & SceneInput.REFLECTS) > 0
        self.two_sided = (flags & SceneInput.TWO_SIDED) > 0
        self.rho_e = rho * reflects[:, None]
        self.emit_e = emit
        self.shooter = Shooter(
            mesh,
            self.engine,
            self.rho_e,
            self.two_sided,
            st.hemicube_resolution,
            EPS,
            self.rng,
            workers=self._workers(),
        )
        self.emitters = Emitters.from_elements(mesh.corners, mesh.normal, mesh.area, emit)
        self.direct = DirectLight(self.occluder, self.emitters, self.scene.lights, EPS)
        self.sample_vertex = match_vertices(mesh, self.samples.group, self.samples.vertex_position)
        self.stats.update(
            elements=len(mesh),
            patches=int(mesh.patch.max()) + 1,
            element_vertices=len(mesh.vertices),
            ray_engine=self.engine.name,
        )

    def _element_direct(self) -> Iterator[None]:
        """Direct light enters the element solution exactly where it is stored: shadow rays
        from sample points on emitters and light sources to every element vertex (Wallace,
        Elmquist & Haines 1989), weighted by MIS against a small cosine gather that also
        brings in the sky. Elements take the mean of their vertices and shoot it on;
        emitters never shoot their own emission."""
        mesh, sh = self.mesh, self.shooter
        nv = len(mesh.vertices)
        vdirect = np.zeros((nv, 2, 3))
        smp = element_vertex_samples(mesh, self.rho_e, self.emit_e)
        two = np.zeros(nv, bool)
        two[mesh.tris[self.two_sided].reshape(-1)] = True
        gather = Gatherer(
            mesh,
            self.engine,
            self.direct,
            np.zeros((nv, 2, 3)),
            self.emit_e,
            self.two_sided,
            self.scene.sky,
            EPS,
            environment=self.scene.environment,
        )
        rows = np.full((nv, 2, ELEMENT_GATHER_RAYS), gather.zero_row, np.int32)
        vsky = np.zeros((nv, 2, 3))

        def work(sl: slice, rng: np.random.Generator) -> None:
            idx = np.arange(nv)[sl]
            for side in (0, 1):
                if side == 1:
                    idx = idx[two[idx]]
                    if not len(idx):
                        continue
                sign = 1.0 - 2.0 * side
                direct, indirect, _, hit = gather.parts(
                    smp.position[idx],
                    smp.normal[idx] * sign,
                    smp.geo_normal[idx] * sign,
                    ELEMENT_GATHER_RAYS,
                    ELEMENT_LIGHT_SAMPLES,
                    rng,
                )
                vdirect[idx, side] = smp.reflectance[idx] * (direct + indirect)
                vsky[idx, side] = smp.reflectance[idx] * indirect  # sky seen by the gather
                rows[idx, side] = hit

        yield from self._in_chunks(nv, 1024, work)
        self.vertex_direct = vdirect
        self._vertex_rows = rows  # what each vertex's gather rays hit, for hidden_vertices
        self.vertex_sky = vsky
        self.two_sided_vertex = two
        self.element_direct = vdirect[mesh.tris].mean(axis=1)
        self.element_shift = np.zeros_like(self.element_direct)
        yield from self._element_correction(gather)
        sh.add_reflected(self.element_direct)

    def _element_correction(self, gather: Gatherer) -> Iterator[None]:
        """Make each element's direct light its area average where its vertices disagree.

        The mean of three vertex values is the average of their linear interpolant, which
        misses the curvature of the light across the element: near edges and contacts the
        exposure to sky and bounce is concave, at shadow edges anything (on the window room
        the vertex means held 1.9 % less direct power than random interior points). One
        uniform point x per such element gives the unbiased control-variate estimate
        mean(vertices) + L(x) − interpolant(x)."""
        mesh = self.mesh
        lum = luminance(self.vertex_direct)[mesh.tris]  # (E, 3 corners, 2 sides)
        hi, lo = lum.max(axis=1), lum.min(axis=1)
        uneven = (hi - lo) > ELEMENT_SPREAD * np.maximum(hi, 1e-30)  # (E, 2)
        uneven[:, 1] &= self.two_sided
        elems, sides = np.nonzero(uneven)
        if not len(elems):
            return
        u = self.rng.random((2, len(elems)))
        bary = uniform_barycentric(u[0], u[1])  # (K, 3), uniform in area
        x = np.einsum("ek,ekc->ec", bary, mesh.corners[elems])
        sign = (1.0 - 2.0 * sides)[:, None]
        nrm = mesh.normal[elems] * sign
        rho = self.rho_e[elems]
        at_x = np.zeros((len(elems), 3))

        def work(sl: slice, rng: np.random.Generator) -> None:
            d, i, _, _ = gather.parts(
                x[sl], nrm[sl], nrm[sl], ELEMENT_GATHER_RAYS, ELEMENT_LIGHT_SAMPLES, rng
            )
            at_x[sl] = rho[sl] * (d + i)

        yield from self._in_chunks(len(elems), 1024, work)
        corners = self.vertex_direct[mesh.tris[elems], sides[:, None]]  # (K, 3, 3)
        interp = np.einsum("ek,ekc->ec", bary, corners)
        cur = self.element_direct[elems, sides]
        new = np.maximum(cur + at_x - interp, 0.0)
        self.element_direct[elems, sides] = new
        self.element_shift[elems, sides] = new - cur
        self.stats["corrected_elements"] = len(elems)

    def _final(self) -> Iterator[None]:
        st = self.settings
        mesh, sh = self.mesh, self.shooter
        # exact direct light at vertices, smoothed element solution for the bounces after it
        # hidden vertices (under or inside other geometry) are left out of the averages
        # and filled from their visible neighbours, so no contact darkens what is seen
        indirect_e = sh.L - self.element_direct
        vi = np.zeros_like(self.vertex_direct)
        vd = np.zeros_like(self.vertex_direct)
        vs = np.zeros_like(self.vertex_direct)
        count = 0
        contact = np.zeros((len(mesh), 2), bool)
        for side in (0, 1):
            hid = hidden_vertices(
                self._vertex_rows[:, side], len(mesh), self.vertex_direct[:, side]
            )
            if side == 1:  # one-sided vertices have no back to hide
                hid &= self.two_sided_vertex
            under = hid[mesh.tris]
            contact[:, side] = under.any(axis=1) & ~under.all(axis=1)
            keep = 1.0 - under.all(axis=1)  # elements wholly hidden drop out
            vi[:, side] = fill_hidden(mesh, vertex_average(mesh, indirect_e[:, side], keep), hid)
            vd[:, side] = fill_hidden(mesh, self.vertex_direct[:, side], hid)
            vs[:, side] = fill_hidden(mesh, self.vertex_sky[:, side], hid)
            count += int(hid.sum())
        self.stats["hidden_vertices"] = count
        self.stats["contact_elements"] = int(contact.any(axis=1).sum())
        vr = vd + vi
        gatherer = Gatherer(
            mesh,
            self.engine,
            self.direct,
            vr,
            self.emit_e,
            self.two_sided,
            self.scene.sky,
            EPS,
            environment=self.scene.environment,
            # what a short hit interpolates besides its exact lamp and emitter light:
            # the bounce light and the sky's first bounce
            vertex_indirect=vi + vs,
            reflectance=self.rho_e,
            contact=contact,
            # contact elements are evaluated where hit; their filled corners stay as they are
            element_offset=np.where(contact[..., None], 0.0, self.element_shift),
        )
        smp = self.samples
        t_g = time.perf_counter()
        rays0 = self._rays_cast()
        direct, indirect, hmean = yield from self._gather_at(gatherer, smp, 0.7, 0.3)
        if st.smoothing_passes > 0:  # (its edge list alone is 16 ms on the window room)
            indirect = smooth_indirect(
                indirect,
                hmean,
                smp.vertex_position,
                self._sample_edges(),
                st.smoothing_radius,
                st.smoothing_passes,
            )
        out = smp.emission + smp.reflectance * (direct + indirect)
        self.stats["gather_seconds"] = time.perf_counter() - t_g
        self.stats["gather_rays"] = self._rays_cast() - rays0
        corner = np.where(self.corner_sample[..., None] >= 0, out[self.corner_sample], 0.0)
        if self.element_output:
            esmp = element_vertex_samples(mesh, self.rho_e, self.emit_e)
            rays1 = self._rays_cast()
            ed, ei, _ = yield from self._gather_at(gatherer, esmp, 0.95, 0.05)
            self.stats["element_gather_rays"] = self._rays_cast() - rays1
            ev_rad = esmp.emission + esmp.reflectance * (ed + ei)
        else:
            ev_rad = self.emit_e_vertex(vr)
        self.stats.update(
            shots=sh.shots,
            samples=len(smp),
            rays=self._rays_cast(),
            seconds=time.perf_counter() - self.t0,
        )
        self.close()
        self._result = BakeResult(
            corner_radiance=corner,
            element_vertices=mesh.vertices * self.scale + self.center,
            element_triangles=mesh.tris,
            element_source=self._sel[mesh.source],
            element_vertex_radiance=ev_rad,
            element_radiance=sh.L[:, 0] + self.emit_e,
            stats=self.stats,
        )

    def _gather_at(self, gatherer: Gatherer, smp: Samples, start: float, span: float):
        """Direct light and final gather at samples, in chunks (a generator: yields between
        slices; returns (direct, indirect, harmonic mean hit distance))."""
        st = self.settings
        n = len(smp)
        direct, indirect, hmean = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)

        def work(sl: slice, rng: np.random.Generator) -> None:
            direct[sl], indirect[sl], hmean[sl], _ = gatherer.parts(
                smp.position[sl],
                smp.normal[sl],
                smp.geo_normal[sl],
                st.gather_rays,
                st.light_samples,
                rng,
            )

        yield from self._in_chunks(n, 512, work, start, span)
        return direct, indirect, hmean

    def _in_chunks(self, n: int, chunk: int, work, start: float | None = None, span: float = 0):
        """Run ``work(slice, rng)`` over ``n`` items in chunks on worker threads, keeping
        ``WORKERS`` chunks in flight (a generator: yields as each one finishes).

        Numpy on one chunk overlaps Embree on the other (both release the GIL), which
        keeps both cores busy; a new chunk starts the moment one ends, so no core waits
        for the slower of a pair. One generator per chunk, drawn in order: the same seed
        gives the same bake however the threads interleave."""
        # equal chunks of at most ``chunk``, a multiple of WORKERS of them: with nine of
        # 512 and a stub, the gather's last chunk ran alone for 10 % of the stage.
        # WORKERS, not the cores, so that a seed gives the same bake on any machine.
        k = -(-n // chunk)
        k += -k % WORKERS
        edges = sorted({n * i // k for i in range(k + 1)}) if n else []
        starts = edges[:-1]
        seeds = self.rng.integers(0, 2**63, size=len(starts))
        workers = self._workers()

        def run(k: int) -> None:
            work(slice(edges[k], edges[k + 1]), np.random.default_rng(seeds[k]))

        with ThreadPoolExecutor(workers) as pool:
            flying = {pool.submit(run, k) for k in range(min(workers, len(starts)))}
            queued = len(flying)
            finished = 0
            while flying:
                done, flying = wait(flying, return_when=FIRST_COMPLETED)
                for f in done:
                    f.result()  # a worker's exception surfaces here
                finished += len(done)
                while queued < len(starts) and len(flying) < workers:
                    flying.add(pool.submit(run, queued))
                    queued += 1
                if start is not None:
                    self.fraction = start + span * min(1.0, finished / max(len(starts), 1))
                yield

    def _rays_cast(self) -> int:
        """Rays cast so far by both engines."""
        return sum(e.rays_cast for e in (self.engine, self.occluder) if e is not None)

    def _workers(self) -> int:
        """Threads that build, cast and sum chunks or shooting parts side by side."""
        return 1 if self._cores() == 1 else WORKERS

    def _engine_threads(self) -> int:
        """Threads per engine call: one on two cores (each worker casts its own rays, no
        hand-off to a second pool); on more cores the rest of them."""
        return max(1, self._cores() // self._workers())

    def _cores(self) -> int:
        return self.settings.threads or os.cpu_count() or 1

    def _sample_edges(self) -> np.ndarray:
        """Pairs of output samples joined by an edge of an input triangle."""
        cs = self.corner_sample[self.valid]
        e = np.concatenate([cs[:, [0, 1]], cs[:, [1, 2]], cs[:, [2, 0]]])
        e = np.sort(e, axis=1)
        e = e[(e[:, 0] != e[:, 1]) & (e[:, 0] >= 0)]
        return unique_rows(e)[0]

    def emit_e_vertex(self, vr: np.ndarray) -> np.ndarray:
        return vr[:, 0] + vertex_average(self.mesh, self.emit_e)


def bake(
    scene: SceneInput,
    settings: BakeSettings | None = None,
    progress: Callable[[Progress], bool | None] | None = None,
) -> BakeResult:
    """Run a whole bake; ``progress`` returning False cancels with BakeCancelled."""
    job = BakeJob(scene, settings)
    try:
        while not job.step(0.25):
            if progress is not None and progress(job.progress) is False:
                raise BakeCancelled("cancelled")
        if progress is not None:
            progress(job.progress)
        return job.result()
    finally:
        job.close()


__all__ = ["BakeJob", "bake"]
