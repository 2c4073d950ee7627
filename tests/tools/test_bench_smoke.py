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
