"""The bake as a resumable job: prepare → refine → element direct light → correct →
shoot → final gather.

``BakeJob.step(budget)`` advances for about ``budget`` seconds and returns, so a Blender
modal operator can run it on a timer and show ``preview_corners()`` between slices. Each
stage is a function of its inputs with a frozen result (see the modules named in
``_run``); the job only sequences them, keeps their results, and reports progress.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator

import numpy as np

from .chunks import Chunks
from .direct import DirectLight, Emitters
from .element_light import ElementLight, Elements, correct, element_direct
from .errors import BakeCancelled
from .final_gather import final_gather
from .gather import SkyGather
from .gouraud import vertex_average
from .light_grid import LightGrid
from .mesh import build_elements
from .prepare import Prepared, normalised, prepare, validate
from .raycast import RayEngine, make_engine
from .refine import refine_pass
from .samples import match_vertices
from .scene import SceneInput
from .settings import BakeResult, BakeSettings, Progress
from .shooting import Shooter
from .tuning import Tuning

EngineFactory = Callable[..., RayEngine]  # (corners, threads, indexed=(V, T)) -> engine


class BakeJob:
    """One bake. Construct (validates), call ``step`` until it returns True, then ``result``.

    ``tuning`` holds the method's constants; ``engine_factory`` builds the ray engines
    (``raycast.make_engine``: Embree, else Blender's BVH)."""

    def __init__(
        self,
        scene: SceneInput,
        settings: BakeSettings | None = None,
        element_output: bool | np.ndarray | None = False,
        *,
        tuning: Tuning | None = None,
        engine_factory: EngineFactory = make_engine,
    ) -> None:
        """``element_output``: also run the final gather at the refined mesh's vertices
        (for baked copies): True for all of them, or a (T,) mask of the input triangles
        whose vertices need it (None, False: none); the others get the element solution's
        smooth values."""
        self.settings = settings or BakeSettings()
        self.tuning = tuning or Tuning()
        self.engine_factory = engine_factory
        self.input = scene
        self.t0 = time.perf_counter()
        self.prepared: Prepared = prepare(scene, self.settings, self.tuning)
        t = len(self.prepared.tris)
        if element_output is None or isinstance(element_output, (bool, np.bool_)):
            self.element_output = np.full(t, True) if element_output else None
        else:
            self.element_output = np.asarray(element_output, bool)
            if self.element_output.shape != (t,):
                raise ValueError(f"element_output must be ({t},), not "
                                 f"{self.element_output.shape}")
        self.rng = np.random.default_rng(self.settings.seed)
        self.chunks = Chunks(self.rng, self.tuning.workers, self._workers())
        self.stage = "meshing"
        self.fraction = 0.0
        self.stats: dict = {"estimated_elements": self.prepared.estimated_elements,
                            "estimated_bytes": self.estimated_bytes}
        self._result: BakeResult | None = None
        self._stage_start = self.t0
        self.occluder: RayEngine | None = None  # the input triangles: whether it is blocked
        self.engine: RayEngine | None = None  # the element mesh: what a ray hits
        self.elements: Elements | None = None
        self.light: ElementLight | None = None
        self.shooter: Shooter | None = None
        self._it: Iterator[None] = self._run()

    # -- public ------------------------------------------------------------------------
    @property
    def estimated_bytes(self) -> int:
        """Memory the solve will add at its peak (from the elements the scene needs)."""
        tu = self.tuning
        return int(self.prepared.estimated_elements * tu.bytes_per_element + tu.working_bytes)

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
        now = time.perf_counter()
        return Progress(
            self.stage,
            sh.shots if sh else 0,
            float(unshot),
            now - self.t0,
            self.fraction,
            self._remaining(now),
        )

    # each stage's share of the overall fraction (the rest is quick)
    _SPANS = {"shooting": (0.2, 0.7), "gathering": (0.7, 1.0)}

    def _remaining(self, now: float) -> float | None:
        """The current stage's time left, from how far it got in how long: its work comes
        in even chunks (gather) or converges steadily in log(unshot) (shooting)."""
        span = self._SPANS.get(self.stage)
        if span is None or self.done:
            return None
        done = (self.fraction - span[0]) / (span[1] - span[0])
        if done < 0.02:
            return None
        return (now - self._stage_start) * (1.0 - done) / done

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
        prep = self.prepared
        s = prep.samples
        val = s.emission.copy()
        if self.shooter is not None:
            vr = vertex_average(self.elements.mesh, self.shooter.L[:, 0])
            amb = self.shooter.ambient()
            has = self._sample_vertex >= 0
            val[has] += vr[self._sample_vertex[has]]
            val += s.reflectance * amb
        cs = prep.corner_sample
        return np.where(cs[..., None] >= 0, val[cs], 0.0)

    def close(self) -> None:
        try:  # a cancelled bake: end the pipeline, which shuts its worker pools down
            self._it.close()
        except ValueError:  # called from inside the pipeline itself (its last step)
            pass
        if self.shooter is not None:
            self.shooter.close()
        for engine in (self.engine, self.occluder):
            if engine is not None:
                engine.close()

    # -- the pipeline ------------------------------------------------------------------
    def _run(self) -> Iterator[None]:
        prep, st, tu, chunks = self.prepared, self.settings, self.tuning, self.chunks
        # Cast shadow rays against the input triangles, fewer than the elements that
        # subdivide them; the refinement needs no engine of its own
        occ = prep.occluders
        self.occluder = self.engine_factory(
            prep.corners[occ], self._engine_threads(), indexed=(prep.scene.vertices,
                                                                 prep.tris[occ]))
        mesh = build_elements(prep.corners[occ], prep.groups[occ], prep.element_size,
                              prep.patch_size)
        yield
        self._enter("refining")
        for _ in range(max(st.refinement_passes, 0)):
            refined = yield from refine_pass(prep, mesh, self.occluder, st, tu, chunks)
            self.stats["refine_rays"] = self.stats.get("refine_rays", 0) + refined.rays
            mesh = refined.mesh
            if not refined.changed:
                break
        direct, sky_gather = self._set_elements(mesh)
        yield
        self._enter("direct")
        light = yield from element_direct(self.elements, sky_gather, tu, chunks)
        if tu.element_correction:
            light = yield from correct(self.elements, light, sky_gather, tu, chunks, self.rng)
        if light.corrected:
            self.stats["corrected_elements"] = light.corrected
        self.light = light
        self.shooter.add_reflected(light.element)
        self._enter("shooting")
        yield from self._shoot()
        self._enter("gathering")
        out = yield from final_gather(
            prep, self.elements, light, self.shooter.L, self.engine, direct, st, tu, chunks,
            element_output=self.element_output, rays_cast=self._rays_cast,
            progress=self._set_fraction,
        )
        self._finish(out)
        self._enter("done")
        self.fraction = 1.0

    def _set_elements(self, mesh) -> tuple[DirectLight, SkyGather]:
        """The final element mesh: its engine, materials, shooter and direct light."""
        prep, st, tu = self.prepared, self.settings, self.tuning
        self.engine = self.engine_factory(
            mesh.corners, self._engine_threads(), indexed=(mesh.vertices, mesh.tris)
        )
        el = self.elements = Elements.of(prep, mesh)
        self.shooter = Shooter(
            mesh, self.engine, el.reflectance, el.two_sided, st.hemicube_resolution,
            tu.ray_offset, self.rng, workers=self._workers(),
        )
        emitters = Emitters.from_elements(mesh.corners, mesh.normal, mesh.area, el.emission)
        direct = DirectLight(self.occluder, emitters, prep.scene.lights, tu.ray_offset,
                             share_samples=tu.share_light_samples,
                             grid=LightGrid.of(prep.scene.lights, mesh.vertices))
        self._sample_vertex = match_vertices(mesh, prep.samples.group,
                                             prep.samples.vertex_position)
        self.stats.update(
            elements=len(mesh),
            patches=int(mesh.patch.max()) + 1,
            element_vertices=len(mesh.vertices),
            ray_engine=self.engine.name,
        )
        sky_gather = SkyGather(mesh, self.engine, direct, el.emission, el.two_sided,
                               prep.scene.sky, tu.ray_offset, prep.scene.environment)
        return direct, sky_gather

    def _shoot(self) -> Iterator[None]:
        """Progressive refinement: the patches with the most unshot power shoot first,
        until what is left is below the convergence fraction (or a limit is reached)."""
        st, sh = self.settings, self.shooter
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
        sh.close()  # the final gather wants its memory
        self.stats["shooting_seconds"] = time.perf_counter() - t_shoot
        self.stats["shooting_rays"] = rays
        self.stats["unshot_fraction"] = (
            sh.unshot_power() / sh.initial_power if sh.initial_power > 0 else 0.0
        )

    def _finish(self, out) -> None:
        prep, sh, mesh = self.prepared, self.shooter, self.elements.mesh
        self.stats.update(out.stats)
        self.stats["gather_seconds"] = time.perf_counter() - self._stage_start
        self.stats.update(
            shots=sh.shots,
            samples=len(prep.samples),
            rays=self._rays_cast(),
            seconds=time.perf_counter() - self.t0,
        )
        self.close()
        self._result = BakeResult(
            corner_radiance=out.corner_radiance,
            element_vertices=mesh.vertices * prep.scale + prep.center,
            element_triangles=mesh.tris,
            element_source=prep.occluders[mesh.source],
            element_vertex_radiance=out.element_vertex_radiance,
            element_radiance=sh.L[:, 0] + self.elements.emission,
            stats=self.stats,
            corner_passes=out.corner_passes,
        )

    # -- helpers -----------------------------------------------------------------------
    def _enter(self, stage: str) -> None:
        """Record how long the previous stage took (stats["seconds_<stage>"])."""
        now = time.perf_counter()
        self.stats[f"seconds_{self.stage}"] = now - self._stage_start
        self._stage_start = now
        self.stage = stage

    def _set_fraction(self, fraction: float) -> None:
        self.fraction = fraction

    def _rays_cast(self) -> int:
        """Rays cast so far by both engines."""
        return sum(e.rays_cast for e in (self.engine, self.occluder) if e is not None)

    def _workers(self) -> int:
        """Threads that build, cast and sum chunks or shooting parts side by side."""
        return 1 if self._cores() == 1 else self.tuning.workers

    def _engine_threads(self) -> int:
        """Threads per engine call: one on two cores (each worker casts its own rays, no
        hand-off to a second pool); on more cores the rest of them."""
        return max(1, self._cores() // self._workers())

    def _cores(self) -> int:
        return self.settings.threads or os.cpu_count() or 1


def bake(
    scene: SceneInput,
    settings: BakeSettings | None = None,
    progress: Callable[[Progress], bool | None] | None = None,
    *,
    tuning: Tuning | None = None,
    engine_factory: EngineFactory = make_engine,
) -> BakeResult:
    """Run a whole bake; ``progress`` returning False cancels with BakeCancelled."""
    job = BakeJob(scene, settings, tuning=tuning, engine_factory=engine_factory)
    try:
        while not job.step(0.25):
            if progress is not None and progress(job.progress) is False:
                raise BakeCancelled("cancelled")
        if progress is not None:
            progress(job.progress)
        return job.result()
    finally:
        job.close()


__all__ = ["BakeJob", "bake", "normalised", "validate"]
