"""The benchmark's error metric and fits, and a --quick end-to-end run of bench_vs_cycles."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench import bench_vs_cycles as bvc

REPO = Path(__file__).resolve().parents[2]


def test_relative_rmse_identical_is_zero():
    ref = np.random.default_rng(0).random((50, 3)) + 0.1
    assert bvc.relative_rmse(ref, ref) == 0.0


def test_relative_rmse_known_scale():
    ref = np.random.default_rng(1).random((200, 3)) + 0.5
    # ours = 1.1 ref: RMSE = 0.1 · rms(ref), so the relative RMSE is 0.1 rms/mean
    ratio = np.sqrt(np.mean(ref**2)) / np.mean(ref)
    assert bvc.relative_rmse(1.1 * ref, ref) == pytest.approx(0.1 * ratio, rel=1e-12)
    const = np.full((10, 3), 2.0)
    assert bvc.relative_rmse(1.1 * const, const) == pytest.approx(0.1, rel=1e-12)
    assert bvc.relative_rmse(0.9 * const, const) == pytest.approx(0.1, rel=1e-12)


def test_relative_rmse_mask_and_rgb_together():
    ref = np.ones((4, 3))
    ours = ref.copy()
    ours[0] = 100.0  # an emitter: masked out
    ours[1, 0] = 1.3  # one channel of one vertex off by 0.3
    mask = np.array([False, True, True, True])
    assert bvc.relative_rmse(ours, ref, mask) == pytest.approx(np.sqrt(0.09 / 9), rel=1e-12)


def test_vertex_values_average_corners():
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    corners = np.zeros((2, 3, 3))
    corners[0, :, :] = 1.0
    corners[1, :, :] = 3.0
    v = bvc.vertex_values(corners, tris, 5)
    np.testing.assert_allclose(v[:, 0], [2.0, 1.0, 2.0, 3.0, 0.0])


def test_reference_noise_and_fits():
    rng = np.random.default_rng(2)
    truth = np.full((20000, 3), 1.0)
    a = truth + rng.normal(0, 0.04, truth.shape)
    b = truth + rng.normal(0, 0.04, truth.shape)
    # each run has 4 % noise; their mean 4 % / √2
    assert bvc.reference_noise([a, b]) == pytest.approx(0.04 / np.sqrt(2), rel=0.03)
    assert bvc.minus_noise(0.05, 0.03) == pytest.approx(0.04)
    assert bvc.minus_noise(0.01, 0.03) == 0.0
    n = np.array([16, 64, 256])
    fit = bvc.fit_cycles(n, 0.4 / np.sqrt(n), 1.0 + 0.01 * n)
    assert fit["c"] == pytest.approx(0.4)
    assert (fit["a"], fit["b"]) == pytest.approx((1.0, 0.01))
    samples, seconds = bvc.cycles_match(fit, 0.01)
    assert samples == pytest.approx(1600)
    assert seconds == pytest.approx(17.0)  # beyond the runs: the last segment's slope
    assert bvc.cycles_time(fit, 32) == pytest.approx(1.32)  # between runs: linear in n
    assert bvc.cycles_time(fit, 8) == pytest.approx(1.16 / 2)  # below: ∝ n


def test_png_writer(tmp_path):
    cv = bvc.Canvas(40, 20)
    cv.line(0, 0, 39, 19, (255, 0, 0))
    cv.text(2, 2, "1.5%", scale=1)
    cv.png(tmp_path / "p.png")
    data = (tmp_path / "p.png").read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and b"IEND" in data


@pytest.mark.skipif(importlib.util.find_spec("bpy") is None
                    or importlib.util.find_spec("embreex") is None,
                    reason="needs bpy and embreex")
def test_quick_run_writes_table(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, str(REPO / "bench" / "bench_vs_cycles.py"), "--quick",
         "--out", str(out), "--cache", str(tmp_path / "cache")],
        capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, (proc.stdout[-1500:], proc.stderr[-3000:])
    res = json.loads((out / "results.json").read_text())
    tiny = res["scenes"]["tiny"]
    ours = tiny["radiosity"]["default"]
    assert ours["elements"] > 0 and ours["rays"] > 0 and ours["peak_rss_mb"] > 0
    assert 0 < ours["error"] < 1.0  # cheap settings, but in the right ballpark
    assert [c["samples"] for c in tiny["cycles"]] == list(bvc.CYCLES_SAMPLES["tiny"])
    errs = [c["error"] for c in tiny["cycles"]]
    assert errs[0] > errs[-1] > 0  # Cycles converges with samples
    table = (out / "results.md").read_text()
    assert "| Radiosity Bake default |" in table and "| Cycles 16 spp |" in table
    assert (out / "bench_error_vs_time.png").read_bytes().startswith(b"\x89PNG")


def test_replay_recasts_every_ray_the_bake_cast():
    """The throughput baseline: with room for all of them, the replay holds exactly the
    rays the bake counted (the mix of queries is the bake's), and casts them again."""
    pytest.importorskip("embreex")
    from scenes import cornell_box

    from radiosity_addon.core.job import bake
    from radiosity_addon.core.settings import BakeSettings

    settings = BakeSettings(max_element_size=0.1, gather_rays=32, light_samples=16)
    rays = bake(cornell_box(cuts=4), settings).stats["rays"]
    out = bvc.replayed_embree(cornell_box(cuts=4), settings, rays)
    assert out["replay_rays"] == rays
    assert out["replay_kinds"] == out["bake_kinds"]
    assert all(out["replay_kinds"][k] > 0 for k in ("intersect", "first_hit", "occluded"))
    kinds = [out[f"replay_1t_{k}_mrays_s"] for k in out["bake_kinds"]]
    # Embree alone on the bake's mix: the ray-weighted harmonic mean of the kinds' rates
    assert min(kinds) <= out["replay_1t_mrays_s"] <= max(kinds)


def test_replay_of_a_sample_of_calls_keeps_the_bake_s_own_mix():
    """With room for a tenth of the rays, whole calls are kept at random, but the rates
    are combined with the bake's count of every kind of query, all of them."""
    pytest.importorskip("embreex")
    from scenes import cornell_box

    from radiosity_addon.core.job import bake
    from radiosity_addon.core.settings import BakeSettings

    settings = BakeSettings(max_element_size=0.1, gather_rays=32, light_samples=16)
    rays = bake(cornell_box(cuts=4), settings).stats["rays"]
    out = bvc.replayed_embree(cornell_box(cuts=4), settings, rays, keep_rays=rays // 10)
    assert sum(out["bake_kinds"].values()) == rays
    assert 0 < out["replay_rays"] < rays
    assert out["replay_1t_mrays_s"] > 0


@pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy")
def test_level_scene_has_what_it_claims(tmp_path):
    """bench/level_scene.py: the village square of issue #16, as the bench describes it."""
    path = tmp_path / "level.blend"
    proc = subprocess.run(
        [sys.executable, str(REPO / "bench" / "level_scene.py"), str(path), "--describe"],
        capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    d = json.loads(proc.stdout[proc.stdout.index("{"):])
    assert path.exists()
    assert d["objects"] >= 150 and d["vertices"] >= 50_000
    assert d["shared_meshes"]["crate"] >= 90  # linked duplicates of one mesh
    assert {"barrel_large", "barrel_small"} <= d["shared_meshes"].keys()
    assert d["lights"]["SUN"] == 1 and d["sun_angle_deg"] == [2.0]
    local = d["lights"]["POINT"] + d["lights"]["SPOT"] + d["lights"]["AREA"]
    assert local >= 6 and d["lights"]["AREA"] == 2 and d["lights"]["SPOT"] >= 1
    assert d["world"]["strength"] == pytest.approx(1.0)
    r, g, b = d["world"]["color"]
    assert b > g > r > 0.3  # a pale blue sky
    kinds = d["kinds"]
    assert set(kinds) == {"paving", "houses", "roofs", "walls", "crates", "barrels",
                          "pillars", "fountain"}
    assert kinds["crates"]["objects"] >= 90 and kinds["houses"]["objects"] >= 24
    for faceted in ("pillars", "barrels", "crates", "houses"):  # flat as a user shades them
        assert kinds[faceted]["smooth_faces"] == 0, faceted
    assert kinds["fountain"]["flat_faces"] == 0  # smooth where meant


def test_level_scene_geometry_is_closed():
    """The builder's meshes are watertight (the bench's hidden-corner test needs that)."""
    pytest.importorskip("bpy")
    from bench import level_scene as ls

    for parts in (ls.box((0, 0, 0), (2, 1, 3), 0.4), ls.slab(-2, 2, -1, 1, -0.3, 0, 0.5),
                  ls.prism_roof(0, 4, 0, 3, 2, 1.5, 0.5), ls.cylinder([0.3] * 4, [0, 1, 2, 3]),
                  ls.ring(1.0, 1.2, 0.5, 24, 2)):
        verts, faces = parts.mesh_arrays()
        assert ls.closed(faces)
        # outward: the divergence theorem gives the (positive) enclosed volume
        vol = sum(np.dot(verts[f[0]], np.cross(verts[f[k]], verts[f[k + 1]]))
                  for f in faces for k in range(1, len(f) - 1)) / 6
        assert vol > 0


def test_probe_corners_hidden_and_contact():
    """A corner probe inside a closed box, or pressed under it, is hidden; one beside it
    is not, and at its foot it is at a contact."""
    pytest.importorskip("embreex")
    pytest.importorskip("bpy")
    from bench import level_scene as ls
    from bench.bench_level import probe_corners

    tris = []
    for parts in (ls.slab(-5, 5, -5, 5, -0.3, 0.0, 1.0), ls.box((-1, -1, 0), (1, 1, 2), 0.5)):
        verts, faces = parts.mesh_arrays()
        tris += [[verts[f[0]], verts[f[k]], verts[f[k + 1]]]
                 for f in faces for k in range(1, len(f) - 1)]
    tris = np.array(tris)
    up, down = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)
    origins = np.array([(0.5, 0.5, 1e-4),  # paving under the box
                        (0.5, 0.5, -1e-4),  # the box's bottom, pressed on the paving
                        (3.0, 0.5, 1e-4),  # paving away from the box
                        (1.001, 0.5, 1e-4),  # paving at the box's foot
                        (0.5, 0.5, 2.0001)])  # the box's top
    normals = np.array([up, down, up, up, up])
    hidden, contact = probe_corners(tris, origins, normals, contact_distance=0.02)
    np.testing.assert_array_equal(hidden, [True, True, False, False, False])
    np.testing.assert_array_equal(contact[~hidden], [False, True, False])


def test_rays_per_point_prefers_the_core_s_figures():
    from bench.bench_level import rays_per_point

    assert rays_per_point({"rays_per_point_mean": 900.0, "rays_per_point_p95": 1500.0,
                           "gather_rays": 1, "samples": 1}) == {
        "mean": 900.0, "p95": 1500.0, "source": "core"}
    assert rays_per_point({"gather_rays": 2000, "samples": 4})["mean"] == 500.0
