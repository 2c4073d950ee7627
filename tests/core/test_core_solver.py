"""Progressive shooting against closed forms, conservation laws and full-matrix gathering."""

from dataclasses import replace

import numpy as np
import pytest
from reference_gathering import form_factor_rows, gather_solve
from scenes import assemble, closed_box, cornell_box

from radiosity_addon.core.errors import BakeCancelled, BakeInputError
from radiosity_addon.core.job import BakeJob, bake
from radiosity_addon.core.raycast import make_engine
from radiosity_addon.core.scene import SceneInput
from radiosity_addon.core.settings import BakeSettings
from radiosity_addon.core.tuning import Tuning

COARSE = BakeSettings(max_element_size=0.25, refinement_passes=0, gather_rays=256)


def face_means(job, values, faces):
    """Area-weighted mean of element values per input face group (2 triangles per cell)."""
    m = job.elements.mesh
    f = faces[job.prepared.occluders[m.source]]
    w = m.area
    return np.stack(
        [(values[f == k] * w[f == k, None]).sum(0) / w[f == k].sum() for k in range(f.max() + 1)]
    )


def run(scene, settings, tuning=None):
    job = BakeJob(scene, settings, tuning=tuning)
    while not job.step(1.0):
        pass
    return job, job.result()


def test_white_furnace():
    # closed enclosure, uniform ρ and E everywhere: L = E / (1 - ρ)
    # Every surface is an emitter here, so the 16 + 32 rays per element vertex of the
    # first bounce leave ≈ 0.4 % rms per vertex and a 1.0–1.3 % worst vertex (16 seeds);
    # 128 + 256 bring the worst of 16 seeds to 0.84 %, which the 1 % bound can hold.
    rho, e = 0.6, 1.0
    more = Tuning(element_light_samples=128, element_gather_rays=256)
    # (every point all its rays: the noise is that of the counts, not of a threshold)
    job, res = run(closed_box(cuts=2, rho=rho, emission=e), replace(COARSE, noise_threshold=0),
                   more)
    want = e / (1 - rho)
    # the output (vertex values) everywhere; the element solution per face
    assert np.allclose(res.corner_radiance, want, rtol=0.01)
    faces = np.repeat(np.arange(6), 8)
    assert np.allclose(face_means(job, res.element_radiance, faces), want, rtol=0.01)


def test_energy_is_conserved_in_a_closed_box():
    # emitted flux = absorbed flux once converged (nothing escapes a closed box)
    sc = closed_box(cuts=4, rho=0.5, emission=0.0)
    sc.reflectance = np.array([[0.5, 0.5, 0.5], [0.8, 0.3, 0.1], [0.7, 0.7, 0.7]])
    sc.emission = np.array([[0, 0, 0], [0, 0, 0], [10.0, 10.0, 10.0]])
    sc.tri_material = np.zeros(len(sc.triangles), np.int64)
    sc.tri_material[32:64] = 1  # second face coloured
    sc.tri_material[:2] = 2  # one small cell emits
    job, res = run(sc, BakeSettings(max_element_size=0.2, convergence=1e-5))
    m = job.elements.mesh
    rho = job.elements.reflectance
    emit = job.elements.emission
    refl = res.element_radiance - emit
    emitted = np.pi * (emit * m.area[:, None]).sum(0)
    # light arriving straight from the emitter (it enters the solution at the vertices)
    incident = (np.pi * job.light.element[:, 0] / rho * m.area[:, None]).sum(0)
    absorbed = (np.pi * refl / np.maximum(rho, 1e-9) * (1 - rho) * m.area[:, None]).sum(0)
    # shooting loses nothing: everything that arrived is finally absorbed
    assert absorbed == pytest.approx(incident, rel=0.005)
    # and what arrived is what the emitter sent (up to vertex quadrature and sampling)
    assert incident == pytest.approx(emitted, rel=0.02)


def test_a_mesh_larger_than_a_batch_conserves_energy_and_keeps_its_patch_power():
    """Over 2 × BATCH_RAYS element sides a part sums only the sides it hits and the
    patches' unshot power is kept as shots zero and land it (not summed again per
    batch): nothing is lost, and the running sums stay the elements' own."""
    from radiosity_addon.core.shooting import BATCH_RAYS

    sc = closed_box(cuts=2, rho=0.5, emission=0.0)
    sc.emission = np.array([[0.0, 0.0, 0.0], [10.0, 10.0, 10.0]])
    sc.reflectance = np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]])
    sc.tri_material = np.zeros(len(sc.triangles), np.int64)
    sc.tri_material[:2] = 1  # a quarter of the floor emits
    job = BakeJob(sc, BakeSettings(max_element_size=0.012, refinement_passes=0,
                                   convergence=1e-3, gather_rays=16, light_samples=16))
    while job.stage != "shooting":
        job.step(0.05)
    sh = job.shooter
    assert 2 * len(job.elements.mesh) > BATCH_RAYS
    for _ in range(5):
        sh.shoot_batch()
        np.testing.assert_allclose(sh.patch_power(), sh._summed_patch_power(),
                                   rtol=1e-9, atol=1e-12 * sh.initial_power)
    while sh.shoot_batch() and sh.unshot_power() > 1e-4 * sh.initial_power:
        pass
    m, rho = job.elements.mesh, job.elements.reflectance
    emit = job.elements.emission
    incident = (np.pi * job.light.element[:, 0] / rho * m.area[:, None]).sum(0)
    # what arrived is absorbed ((1 - ρ) of all that ever arrived, π L A / ρ) or still
    # unshot (closed: nothing escapes)
    absorbed = (np.pi * sh.L[:, 0] * (1 - rho) / rho * m.area[:, None]).sum(0)
    unshot = (np.pi * sh.unshot[:, 0] * m.area[:, None]).sum(0)
    assert emit.max() > 0
    assert absorbed + unshot == pytest.approx(incident, rel=0.005)
    job.close()


def small_room():
    """Open-fronted box, red and green sides, a ceiling emitter: small enough to gather."""
    s = 1.0
    quads = [
        ([(0, 0, 0), (0, 0, s), (s, 0, s), (s, 0, 0)], "white", 2),  # floor y=0 up
        ([(0, s, 0), (s, s, 0), (s, s, s), (0, s, s)], "white", 2),  # ceiling down
        ([(0, 0, s), (0, s, s), (s, s, s), (s, 0, s)], "white", 2),  # back z=s, faces -z
        ([(0, 0, 0), (0, s, 0), (0, s, s), (0, 0, s)], "red", 2),  # x=0 faces +x
        ([(s, 0, 0), (s, 0, s), (s, s, s), (s, s, 0)], "green", 2),  # x=s faces -x
        ([(0.4, 0.99, 0.4), (0.6, 0.99, 0.4), (0.6, 0.99, 0.6), (0.4, 0.99, 0.6)], "light", 1),
    ]
    mats = {
        "white": ((0.7, 0.7, 0.7), (0, 0, 0)),
        "red": ((0.7, 0.1, 0.1), (0, 0, 0)),
        "green": ((0.1, 0.7, 0.1), (0, 0, 0)),
        "light": ((0.0, 0.0, 0.0), (20.0, 20.0, 20.0)),
    }
    sc = assemble(quads, mats)
    faces = np.repeat(np.arange(6), [8, 8, 8, 8, 8, 2])
    return sc, faces


def test_shooting_equals_gathering():
    # Both solve L = L_direct + ρ F L on the same elements: progressive shooting with
    # random hemi-cubes against Gauss–Seidel on a separately ray-cast full F matrix.
    sc, faces = small_room()
    job, res = run(
        sc,
        BakeSettings(
            max_element_size=0.2, refinement_passes=0, convergence=1e-6, hemicube_resolution=64
        ),
    )
    m = job.elements.mesh
    f = form_factor_rows(
        m, make_engine(m.corners), np.arange(len(m)), 64, 8, np.random.default_rng(5)
    )
    ref = gather_solve(f, job.elements.reflectance, job.light.element[:, 0])
    got = face_means(job, job.shooter.L[:, 0], faces)
    want = face_means(job, ref, faces)
    assert np.allclose(got[:5], want[:5], rtol=0.01)
    # and the light really went round: bounced light is a sizeable part of the total
    direct = face_means(job, job.light.element[:, 0], faces)
    assert (got[:5].sum() - direct[:5].sum()) > 0.3 * direct[:5].sum()


def test_jacobi_and_gauss_seidel_agree():
    sc, _ = small_room()
    job = BakeJob(sc, BakeSettings(max_element_size=0.25, refinement_passes=0))
    while job.elements is None:
        job.step(0.001)
    m = job.elements.mesh
    f = form_factor_rows(
        m, make_engine(m.corners), np.arange(len(m)), 16, 1, np.random.default_rng(0)
    )
    # both run to full convergence (the default stop is relative to the brightest
    # element, which leaves dim ones at ~1e-4 of their own value)
    rho, emit = job.elements.reflectance, job.elements.emission
    a = gather_solve(f, rho, emit, method="jacobi", iterations=2000, tol=1e-13)
    b = gather_solve(f, rho, emit, method="gauss-seidel", iterations=2000, tol=1e-13)
    assert np.allclose(a, b, rtol=1e-5)


def test_colour_bleeds_from_the_walls():
    sc = cornell_box(cuts=8)
    _, res = run(sc, BakeSettings(max_element_size=0.05))
    v = sc.vertices[sc.triangles]  # corner positions, metres, y up; red wall at x≈0.556
    floor = np.abs(v[..., 1]) < 1e-6
    red_side = floor & (v[..., 0] > 0.45)
    green_side = floor & (v[..., 0] < 0.1)
    c = res.corner_radiance
    red_ratio = c[red_side][:, 0].mean() / c[red_side][:, 1].mean()
    green_ratio = c[green_side][:, 0].mean() / c[green_side][:, 1].mean()
    assert red_ratio > 1.15 * green_ratio


def test_deterministic_for_a_seed():
    sc = cornell_box(cuts=4)
    s = BakeSettings(max_element_size=0.08, seed=3)
    a = bake(sc, s).corner_radiance
    b = bake(sc, s).corner_radiance
    c = bake(sc, BakeSettings(max_element_size=0.08, seed=4)).corner_radiance
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_same_bake_on_one_core_two_and_eight():
    """Work is split into the same chunks and parts whatever the thread count, each with
    its own generator, so a farm machine and a laptop bake the same colors."""
    sc = cornell_box(cuts=4)
    one, two, eight = (
        bake(sc, BakeSettings(max_element_size=0.08, seed=5, threads=t)).corner_radiance
        for t in (1, 2, 8)
    )
    np.testing.assert_allclose(one, two, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(one, eight, rtol=1e-6, atol=1e-9)


def test_cancel_and_partial_preview():
    sc = cornell_box(cuts=4)
    calls = []

    def progress(p):
        calls.append(p)
        return False  # cancel at the first report (after 0.25 s of a ~0.8 s bake)

    with pytest.raises(BakeCancelled):
        bake(sc, BakeSettings(max_element_size=0.03), progress)
    assert len(calls) == 1 and calls[0].stage != "done"
    job = BakeJob(sc, BakeSettings(max_element_size=0.05))
    first = job.preview_corners()
    for _ in range(6):
        job.step(0.05)
        pv = job.preview_corners()
        assert pv.shape == (len(sc.triangles), 3, 3)
        assert np.isfinite(pv).all() and (pv >= 0).all()
    assert job.progress.unshot_fraction <= 1.0
    assert not np.array_equal(first, pv)
    job.close()


def test_ambient_term_brings_partial_solutions_close():
    sc = cornell_box(cuts=4)
    settings = BakeSettings(max_element_size=0.05)
    final = bake(sc, settings).corner_radiance
    job = BakeJob(sc, settings)
    while job.stage != "shooting":
        job.step(0.01)
    job.step(0.05)
    with_ambient = job.preview_corners()
    amb = job.shooter.ambient()
    prep = job.prepared
    without = with_ambient - prep.samples.reflectance[prep.corner_sample] * amb
    err = lambda x: np.abs(x - final).mean()  # noqa: E731
    assert err(with_ambient) < err(without)
    job.close()


def test_a_closed_shooter_keeps_its_solution_and_lets_go_of_the_rest():
    # the final gather gets the memory shooting held; previews and progress still read
    # the solution, its unshot power and its ambient term
    job = BakeJob(cornell_box(cuts=4), BakeSettings(max_element_size=0.05))
    while job.stage != "shooting":
        job.step(0.01)
    job.step(0.05)
    sh = job.shooter
    assert sh.shots > 0 and sh.unshot_power() > 0
    before = (sh.L.copy(), sh.unshot_power(), sh.ambient(), job.preview_corners())
    sh.close()
    assert sh.unshot is None and sh._axes32 is None
    after = (sh.L, sh.unshot_power(), sh.ambient(), job.preview_corners())
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
    assert 0 < job.progress.unshot_fraction < 1
    job.close()


@pytest.mark.parametrize("bad", ["nan", "nolight", "empty"])
def test_bad_input_is_refused_with_a_message(bad):
    sc = cornell_box(cuts=2)
    if bad == "nan":
        sc.vertices = sc.vertices.copy()
        sc.vertices[3, 1] = np.nan
    elif bad == "nolight":
        sc.emission = np.zeros_like(sc.emission)
    else:
        sc = SceneInput(
            np.zeros((0, 3)),
            np.zeros((0, 3), np.int64),
            np.zeros(0, np.int64),
            np.zeros((1, 3)),
            np.zeros((1, 3)),
        )
    with pytest.raises(BakeInputError) as e:
        BakeJob(sc)
    assert len(str(e.value)) > 10


def test_same_picture_at_any_scale():
    # 1 mm and 10 km across: precision and ray offsets scale with the scene
    base = cornell_box(cuts=4)
    s = BakeSettings(seed=1)
    out = []
    for scale in (1e-3 / 0.56, 1.0, 1e4 / 0.56):
        sc = cornell_box(cuts=4)
        sc.vertices = base.vertices * scale + 5.0 * scale
        out.append(bake(sc, s).corner_radiance)
    for other in (out[0], out[2]):
        rel = np.sqrt(((other - out[1]) ** 2).mean()) / out[1].mean()
        assert rel < 0.03  # same picture up to sampling noise
        assert other.mean() == pytest.approx(out[1].mean(), rel=0.005)


def test_ray_count_is_every_ray_the_engines_cast():
    """stats["rays"] (the benchmark's throughput numerator) counts each ray cast by either
    of the bake's engines (the elements', and the input triangles' for shadow rays) once;
    rays bounded to nothing (tfar <= 0) are not cast and not counted."""
    from radiosity_addon.core.raycast import EmbreeEngine

    seen = []

    class Counted(EmbreeEngine):  # the bake's engines, counted from outside
        def intersect(self, origins, dirs, tfar=None):
            seen.append(len(origins) if tfar is None else int(np.count_nonzero(tfar > 0)))
            return super().intersect(origins, dirs, tfar)

        def first_hit(self, origins, dirs):
            seen.append(len(origins))
            return super().first_hit(origins, dirs)

        def occluded(self, origins, dirs, tfar):
            seen.append(int(np.count_nonzero(tfar > 0)))
            return super().occluded(origins, dirs, tfar)

    res = bake(cornell_box(cuts=4), BakeSettings(max_element_size=0.1, refinement_passes=1),
               engine_factory=Counted)
    assert res.stats["refine_rays"] > 0
    assert res.stats["rays"] == sum(seen)


def test_the_batch_plan_is_the_head_of_a_full_sort():
    """The next batch's patch sides are taken from the largest few (a partition), in the
    order a stable sort of all of them gives: ties by index, zeros never."""
    from radiosity_addon.core.shooting import _largest_first

    rng = np.random.default_rng(2)
    flat = rng.choice([0.0, 0.5, 1.0, 2.0, 3.0], 5000) * rng.choice([1.0, 1.0, 0.0], 5000)
    full = np.argsort(-flat, kind="stable")
    full = full[flat[full] > 0]
    for k in (1, 7, 300, 10_000):
        head = _largest_first(flat, k)
        assert len(head) >= min(k, len(full))
        np.testing.assert_array_equal(head, full[: len(head)])
    assert len(_largest_first(np.zeros(10), 3)) == 0
