"""Where Radiosity Bake's error against the Cycles reference comes from (small scene).

    .venv/bin/python bench/error_sources.py        # needs bench_vs_cycles.py's cache

Bakes variants of the default settings (more light samples, more gather rays, finer
hemi-cubes, finer elements, no refinement, "high"), each with seeds 0 and 1, and splits
the relative RMSE into edge / interior vertices, faces (material + normal) and the
vertex rows where the blocks stand on the floor.  The last variant is a diagnostic: the
core's output-sample nudge (Tuning.sample_nudge) 10x larger.
noise = RMS difference of the two seeds / √2 (one bake's own noise); bias ≈ what is left
of the error after our noise and the reference's noise in quadrature.
Writes bench/error_sources.json.
"""

from __future__ import annotations

import glob
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from bench.bench_vs_cycles import (  # noqa: E402
    CACHE,
    REFERENCE,
    REFERENCE_VERSION,
    _edge_vertices,
    core_fingerprint,
    read_scene,
    reference_noise,
    relative_rmse,
    vertex_values,
)

VARIANTS = {  # each baked with seeds 0 and 1
    "default": {},
    "light_samples 1024": {"light_samples": 1024},
    "gather_rays 2048": {"gather_rays": 2048},
    "hemicube 256": {"hemicube_resolution": 256},
    "max_element_size 0.024 m": {"max_element_size": 0.024},
    "no refinement": {"refinement_passes": 0},
    "high": {"hemicube_resolution": 128, "gather_rays": 1024, "light_samples": 1024},
    "high + light 1024 + gather 4096": {"hemicube_resolution": 128, "gather_rays": 4096,
                                        "light_samples": 1024},
    # diagnostic, not a setting: output samples nudged 10x further into their faces
    "diagnostic: high + light 1024 + gather 4096, sample_nudge x10": (
        {"hemicube_resolution": 128, "gather_rays": 4096, "light_samples": 1024},
        {"sample_nudge": 2e-3}),
}


def main() -> int:
    from radiosity_addon.core.job import bake
    from radiosity_addon.core.settings import BakeSettings

    scene_file = sorted(glob.glob(str(CACHE / "scene_small_cuts16_*.npz")))[-1]
    h = Path(scene_file).stem.split("_")[-1]
    sc = read_scene(Path(scene_file))
    n, seeds = REFERENCE["small"]
    runs = [np.load(glob.glob(str(CACHE / f"cycles_small_cuts16_*_n{n}_seed{s}_{h}"
                                            f"_v{REFERENCE_VERSION}.npz"))[0])["colors"]
            for s in seeds]
    ref = np.mean(runs, axis=0)
    nv = len(sc.vertices)
    tri = np.asarray(sc.triangles)
    emit = np.zeros(nv, bool)
    emit[tri[sc.emission[sc.tri_material].max(1) > 0].reshape(-1)] = True
    mask = ~emit
    ref_noise = reference_noise(runs, mask)
    edge = _edge_vertices(sc)
    # face label per vertex: material + rounded face normal (block faces, walls)
    v = np.asarray(sc.vertices)
    fn = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
    fn = np.round(fn / np.linalg.norm(fn, axis=1, keepdims=True), 1)
    face = {}
    for t in range(len(tri)):
        for k in tri[t]:
            face.setdefault(int(k), set()).add(tuple(fn[t]))
    labels = np.array([str(sorted(face.get(i, {(0, 0, 0)}))[:60]) for i in range(nv)])
    out = {"core": core_fingerprint()}
    mref = ref[mask].mean()
    # block side faces where they stand on the floor: z = 0, a horizontal normal, away
    # from the walls
    vn = np.zeros((nv, 3))
    np.add.at(vn, tri.reshape(-1), np.repeat(fn, 3, axis=0))
    lo, hi = v.min(0), v.max(0)
    inside = ((v[:, :2] > lo[:2] + 0.01) & (v[:, :2] < hi[:2] - 0.01)).all(1)  # not a wall
    contact = (mask & inside & (np.abs(v[:, 2]) < 1e-4) & (np.abs(vn[:, 2]) < 1e-6)
               & (vn[:, :2] != 0).any(1))
    from radiosity_addon.core.tuning import Tuning

    for name, spec in VARIANTS.items():
        kw, patch = spec if isinstance(spec, tuple) else (spec, {})
        tuning = Tuning(**patch)
        t0 = time.perf_counter()
        res = bake(sc, BakeSettings(**kw), tuning=tuning)
        sec = time.perf_counter() - t0
        ours = vertex_values(res.corner_radiance, tri, nv)
        other = vertex_values(bake(sc, BakeSettings(**dict(kw, seed=1)), tuning=tuning)
                              .corner_radiance, tri, nv)
        d = ours - ref
        dn = ours - other

        def rel(x, m):
            return float(np.sqrt(np.mean(x[m] ** 2)) / mref)

        row = {
            "settings": kw,
            "patched": patch,
            "seconds": sec,
            "elements": res.stats["elements"],
            "error": relative_rmse(ours, ref, mask),
            "noise": rel(dn, mask) / np.sqrt(2),  # one bake's seed noise
            "error_mean_of_2_seeds": relative_rmse((ours + other) / 2, ref, mask),
            "edge": rel(d, mask & edge),
            "interior": rel(d, mask & ~edge),
            "noise_edge": rel(dn, mask & edge) / np.sqrt(2),
            "noise_interior": rel(dn, mask & ~edge) / np.sqrt(2),
            "edge_share": float(np.sum(d[mask & edge] ** 2) / np.sum(d[mask] ** 2)),
            "bias_interior_rgb": (d[mask & ~edge].mean(0) / ref[mask & ~edge].mean(0)).tolist(),
            "bias_edge_rgb": (d[mask & edge].mean(0) / ref[mask & edge].mean(0)).tolist(),
        }
        row["contact_rows"] = {
            "vertices": int(contact.sum()),
            "mean_rel_diff": float(d[contact].mean() / ref[contact].mean()),
            "share_of_sq_error": float(np.sum(d[contact] ** 2) / np.sum(d[mask] ** 2)),
            "error_without": relative_rmse(ours, ref, mask & ~contact),
        }
        row["bias_estimate"] = float(np.sqrt(max(row["error"] ** 2 - row["noise"] ** 2
                                                 - ref_noise ** 2, 0.0)))
        faces = {}
        for lab in np.unique(labels[mask]):
            m = mask & (labels == lab)
            if m.sum() >= 10:
                faces[lab] = {"n": int(m.sum()),
                              "share": float(np.sum(d[m] ** 2) / np.sum(d[mask] ** 2)),
                              "noise_share": float(np.sum(dn[m] ** 2) / np.sum(dn[mask] ** 2)),
                              "bias": float(d[m].mean() / ref[m].mean())}
        row["faces_top"] = dict(sorted(faces.items(), key=lambda kv: -kv[1]["share"])[:8])
        out[name] = row
        print(f"{name:40s} {sec:6.1f} s  err {100 * row['error']:.2f} %  noise "
              f"{100 * row['noise']:.2f} %  bias≈{100 * row['bias_estimate']:.2f} %  "
              f"(2 seeds {100 * row['error_mean_of_2_seeds']:.2f} %)  edge "
              f"{100 * row['edge']:.2f} / interior {100 * row['interior']:.2f} %, edge share "
              f"{row['edge_share']:.2f}; block contact rows "
              f"{100 * row['contact_rows']['mean_rel_diff']:+.1f} %, "
              f"{row['contact_rows']['share_of_sq_error']:.2f} of the error, without them "
              f"{100 * row['contact_rows']['error_without']:.2f} %", flush=True)
    (REPO / "bench" / "error_sources.json").write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
