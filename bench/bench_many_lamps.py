"""A street of houses under many lamps: what sharing shadow rays among lamps buys (no Blender).

    .venv/bin/python bench/bench_many_lamps.py [--lamps 12] [--houses 40] [--seeds 2]

A ground grid with rows of box houses, point lamps (radius 0.1 m) along the street, a
low sun and a sky, baked at default settings with the lamps sharing each point's shadow
rays by what they give it (Tuning.share_light_samples, the default) and with every lamp
getting all of them. For each: seconds, shadow rays per output sample, the bake's own
noise (RMS difference of two seeds / √2, relative) and the mean against the other mode.
Writes bench/many_lamps.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
for p in (REPO, REPO / "tests"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

OUT = REPO / "bench" / "many_lamps.json"


def street(houses: int, lamps: int):
    from scenes import assemble

    from radiosity_addon.core.scene import PointLight, SunLight

    rng = np.random.default_rng(0)
    quads = [([(-30, -30, 0), (30, -30, 0), (30, 30, 0), (-30, 30, 0)], "paving", 60)]
    per_row = max(1, houses // 2)
    for i in range(houses):
        x0 = -25 + (i % per_row) * (50 / per_row)
        y0 = 4.0 if i < per_row else -10.0
        w, d, h = 4.0, 6.0, float(rng.uniform(4, 9))
        x1, y1 = x0 + w, y0 + d
        quads += [
            ([(x0, y0, h), (x1, y0, h), (x1, y1, h), (x0, y1, h)], "roof", 4),
            ([(x0, y0, 0), (x1, y0, 0), (x1, y0, h), (x0, y0, h)], "wall", 4),
            ([(x1, y1, 0), (x0, y1, 0), (x0, y1, h), (x1, y1, h)], "wall", 4),
            ([(x0, y1, 0), (x0, y0, 0), (x0, y0, h), (x0, y1, h)], "wall", 4),
            ([(x1, y0, 0), (x1, y1, 0), (x1, y1, h), (x1, y0, h)], "wall", 4),
        ]
    sc = assemble(quads, {"paving": ((0.4, 0.4, 0.38), (0, 0, 0)),
                          "wall": ((0.7, 0.6, 0.5), (0, 0, 0)),
                          "roof": ((0.5, 0.2, 0.15), (0, 0, 0))})
    xs = np.linspace(-26, 26, lamps)
    sc.lights = [PointLight(np.array([x, 0.0 if k % 2 else -3.0, 3.5]),
                            np.array([30.0, 25.0, 18.0]) / (4 * np.pi), radius=0.1)
                 for k, x in enumerate(xs)]
    sun = np.array([0.4, -0.3, 0.25])
    sc.lights.append(SunLight(sun / np.linalg.norm(sun), np.array([1.5, 1.3, 1.0]), 0.02))
    sc.sky = np.array([0.05, 0.07, 0.1])
    return sc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lamps", type=int, default=12)
    ap.add_argument("--houses", type=int, default=40)
    ap.add_argument("--seeds", type=int, default=2)
    args = ap.parse_args(argv)

    from radiosity_addon.core.job import bake
    from radiosity_addon.core.raycast import EmbreeEngine
    from radiosity_addon.core.settings import BakeSettings
    from radiosity_addon.core.tuning import Tuning

    shadow = []

    class Counted(EmbreeEngine):
        def occluded(self, origins, dirs, tfar):
            shadow.append(int(np.count_nonzero(tfar > 0)))
            return super().occluded(origins, dirs, tfar)

    sc = street(args.houses, args.lamps)
    rows = {}
    for share in (True, False):
        runs = []
        for seed in range(args.seeds):
            shadow.clear()
            t0 = time.perf_counter()
            res = bake(sc, BakeSettings(seed=seed), tuning=Tuning(share_light_samples=share),
                       engine_factory=Counted)
            runs.append((time.perf_counter() - t0, sum(shadow), res))
        values = [r[2].corner_radiance for r in runs]
        noise = (float(np.sqrt(np.mean((values[0] - values[1]) ** 2)) / np.sqrt(2)
                 / values[0].mean()) if len(values) > 1 else float("nan"))
        rows["shared" if share else "every lamp all rays"] = {
            "seconds": [round(r[0], 2) for r in runs],
            "samples": int(runs[0][2].stats["samples"]),
            "shadow_rays_per_sample": round(runs[0][1] / runs[0][2].stats["samples"], 1),
            "rays_total": int(runs[0][2].stats["rays"]),
            "noise": round(noise, 5),
            "mean": float(np.mean(values)),
        }
    a, b = rows["shared"], rows["every lamp all rays"]
    a["mean_vs_other"] = round(a["mean"] / b["mean"], 5)
    print(f"street: {args.houses} houses, {args.lamps} lamps + sun + sky, "
          f"{a['samples']:,} output samples")
    for name, r in rows.items():
        print(f"  {name:<20} {min(r['seconds']):7.1f} s  shadow rays/sample "
              f"{r['shadow_rays_per_sample']:8.1f}  noise {100 * r['noise']:.2f} %")
    print(f"  mean shared / every lamp all rays: {a['mean_vs_other']}")
    OUT.write_text(json.dumps({"lamps": args.lamps, "houses": args.houses, "rows": rows},
                              indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
