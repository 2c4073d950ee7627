"""How the core scales with the element count (no Blender needed).

    .venv/bin/python bench/bench_scaling.py [--targets 1000,10000,100000] [--repeats 3]

The Cornell box of tests/scenes.py (``cornell_box(cuts=8)``) is baked with default
settings except ``max_element_size``, which is chosen (bisection on the job's own
element estimate) so the uniform element mesh has about the target count; adaptive
refinement then adds some.  Each bake runs in a fresh subprocess so its peak RSS
(``ru_maxrss``) is its own.  Prints a table and writes bench/scaling.json.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
for p in (REPO, REPO / "tests"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

TARGETS = (1_000, 10_000, 100_000)
CUTS = 8
OUT = REPO / "bench" / "scaling.json"


def _scene():
    from scenes import cornell_box

    return cornell_box(CUTS)


def element_size_for(target: int) -> float:
    """max_element_size (scene units) whose uniform mesh has ≈ ``target`` elements."""
    from radiosity_addon.core.job import BakeJob
    from radiosity_addon.core.settings import BakeSettings

    sc = _scene()

    def estimate(h: float) -> int:
        job = BakeJob(sc, BakeSettings(max_element_size=h, element_budget=10**9))
        return job.stats["estimated_elements"]

    lo, hi = 1e-4, 1.0  # metres: estimate(lo) > target > estimate(hi)
    for _ in range(40):
        mid = (lo * hi) ** 0.5
        if estimate(mid) > target:
            lo = mid
        else:
            hi = mid
    return hi


def worker(h: float) -> None:
    import embreex  # noqa: F401

    from radiosity_addon.core.job import bake
    from radiosity_addon.core.settings import BakeSettings

    sc = _scene()
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    res = bake(sc, BakeSettings(max_element_size=h))
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = ru1.ru_utime - ru0.ru_utime + ru1.ru_stime - ru0.ru_stime
    st = {k: v for k, v in res.stats.items() if isinstance(v, int | float | str)}
    print(json.dumps({"seconds": wall, "cores_busy": cpu / wall,
                      "peak_rss_mb": ru1.ru_maxrss / 1024, "stats": st}))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--targets", default=",".join(str(t) for t in TARGETS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--worker", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker is not None:
        worker(args.worker)
        return 0
    rows = []
    for target in (int(t) for t in args.targets.split(",")):
        h = element_size_for(target)
        runs = []
        for k in range(args.repeats):
            p = subprocess.run([sys.executable, __file__, "--worker", repr(h)],
                               capture_output=True, text=True)
            if p.returncode:
                raise RuntimeError(p.stderr[-3000:])
            runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
            print(f"  target {target}: run {k + 1}: {runs[-1]['seconds']:.1f} s", flush=True)
        st = runs[0]["stats"]
        med = statistics.median(r["seconds"] for r in runs)
        rows.append({
            "target_elements": target,
            "max_element_size_m": h,
            "elements": st.get("elements"),
            "estimated_elements": st.get("estimated_elements"),
            "patches": st.get("patches"),
            "element_vertices": st.get("element_vertices"),
            "shots": st.get("shots"),
            "rays": st.get("rays"),
            "shooting_rays": st.get("shooting_rays"),
            "gather_rays": st.get("gather_rays"),
            "seconds_median": med,
            "seconds_runs": [r["seconds"] for r in runs],
            "shooting_seconds": st.get("shooting_seconds"),
            "gather_seconds": st.get("gather_seconds"),
            "mrays_per_s": st.get("rays", 0) / med / 1e6,
            "peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in runs),
            "cores_busy": statistics.median(r["cores_busy"] for r in runs),
        })
    lines = ["| target | elements | patches | shots | rays | time (median) | shooting | gather "
             "| Mrays/s | peak RSS | cores busy |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        lines.append(
            f"| {r['target_elements']:,} | {r['elements']:,} | {r['patches']:,} | {r['shots']:,} "
            f"| {r['rays']:,} | {r['seconds_median']:.1f} s | {r['shooting_seconds']:.1f} s "
            f"| {r['gather_seconds']:.1f} s | {r['mrays_per_s']:.2f} | {r['peak_rss_mb']:.0f} MB "
            f"| {r['cores_busy']:.2f} |")
    text = "\n".join(lines)
    print(text)
    Path(args.out).write_text(json.dumps({"scene": f"tests/scenes.py cornell_box({CUTS})",
                                          "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
