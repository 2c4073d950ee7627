"""Radiosity Bake against Cycles on a game level: the village square (issue #16).

    .venv/bin/python bench/bench_level.py              # ≈ 15 min on 2 cores, 4 min cached
    .venv/bin/python bench/bench_level.py --quick --out /tmp/q   # smoke run, about a minute

``--quick`` uses the small version of the level (``level_scene.py --small``: a few of
each kind), a few samples and cheap bake settings: it checks the machinery, not the
numbers.

What a user sees, on both sides:

* **Ours**: ``python -m radiosity_addon bake IN.blend --output OUT.blend --json`` at the
  default settings, in a subprocess (its wall time and peak RSS, from ``os.wait4``). The
  bake is the CORNER attribute ``RadiosityBake``: on each object's own mesh, or for the
  linked duplicates of a shared mesh (all but the first by name) on the object's baked
  copy (``<name>_RadiosityBake``, a copy of its own mesh, found by its
  ``radiosity_source`` property).
* **Cycles**: CPU Combined bake into a CORNER FLOAT_COLOR attribute of every mesh
  (``target VERTEX_COLORS``; each corner gets its own face's shading), one
  ``object.bake`` call for all objects, in a subprocess. Shared meshes are made
  single-user first (a vertex bake writes into the mesh, so duplicates would overwrite
  each other). 32 diffuse bounces, glossy and transmission off (the materials are purely
  diffuse anyway), no clamping, no denoising, no adaptive sampling.
* **Reference** = mean of ``--ref-runs`` Cycles runs (seeds 1, 2, ...) at
  ``--ref-samples``; their spread is its own noise, removed from errors in quadrature.
* **Curve**: Cycles at a few low sample counts (seed 0), each timed (the ``object.bake``
  call: sync, BVH, path tracing, write-back; and the process's CPU time); error = c/√spp
  fitted, time = a + b·spp by least squares through every Cycles run (the reference's
  too: single runs on a shared machine vary by up to 2×): Cycles' time at our error,
  and the equal-error speed ratio, in wall and in CPU time.
* **Error**: relative RMSE over the visible, non-emitting corners, RGB together,
  sqrt(mean((ours - ref)²)) / mean(ref), overall and per kind of object. A corner is
  *hidden* when at least half of 32 cosine-weighted rays from a point just inside its
  face (2 % of the way to the face's centre, lifted 1e-6 of the scene's diagonal along
  its normal) hit the back of a face: it lies inside or under closed geometry (crate
  bottoms on the paving, the paving under houses and crates, stacked crates' touching
  faces, wall tops under the roofs, pillar ends in the colonnade's slab). A visible
  corner is at a *contact* when a quarter of those rays hit something closer than
  ``CONTACT`` of the diagonal (another surface meets its face there); errors are also
  given over those and the other ("open") corners apart.

Every Cycles run is cached in ``--cache`` (bench/cache/), keyed by the scene builder's
source, the Blender version, samples, seed and REFERENCE_VERSION; so is the scene.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.bench_vs_cycles import (  # noqa: E402 - after the path is set
    core_fingerprint,
    fit_cycles,
    minus_noise,
    reference_noise,
    relative_rmse,
)

CACHE = REPO / "bench" / "cache"
OUT = REPO / "bench"
ATTR = "RadiosityBake"
REF_ATTR = "CyclesReference"
SOURCE_TAG = "radiosity_source"  # on a baked copy: the object it stands for
KINDS = ("paving", "houses", "roofs", "walls", "crates", "barrels", "pillars", "fountain")
# bump when the Cycles worker changes what it renders (part of the cache key)
REFERENCE_VERSION = 1
FULL = {"ref_samples": 256, "ref_runs": 3, "curve": (8, 16, 32, 64), "ours": []}
QUICK = {"ref_samples": 4, "ref_runs": 2, "curve": (1, 2, 4),
         "ours": ["--gather-rays", "32", "--light-samples", "16", "--hemicube-resolution",
                  "16", "--refinement-passes", "0"]}
# the environment before bpy is imported here: bpy sets variables (OCIO) that make a child
# Blender log to stdout before our --json document
CHILD_ENV = dict(os.environ)
PROBE_RAYS = 32
PROBE_INSET = 0.02
PROBE_LIFT = 1e-6
CONTACT = 2e-4  # of the scene diagonal: 2.3 cm on the square


# --------------------------------------------------------------------------- processes


def measured(cmd: list[str], cwd: Path = REPO) -> dict:
    """Run ``cmd``; its exit code, wall time, peak RSS (this child alone, ``wait4``) and
    output."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=cwd, stdout=out, stderr=err, env=CHILD_ENV)
        _pid, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return {"rc": proc.returncode, "wall_seconds": wall,
                "peak_rss_mb": usage.ru_maxrss / 1024,
                "cpu_seconds": usage.ru_utime + usage.ru_stime,
                "stdout": out.read().decode(errors="replace"),
                "stderr": err.read().decode(errors="replace")}


def _check(run: dict, what: str) -> None:
    if run["rc"] != 0:
        raise RuntimeError(f"{what} failed ({run['rc']}):\n{run['stderr'][-3000:]}")


def scene_key() -> str:
    src = (REPO / "bench" / "level_scene.py").read_bytes()
    return hashlib.sha1(src).hexdigest()[:10]


def scene_file(cache: Path, small: bool = False, rebuild: bool = False) -> Path:
    """The level's .blend in the cache (``small``: the smoke-run version), built when
    missing or when its builder changed."""
    path = cache / f"level_{scene_key()}{'_small' if small else ''}.blend"
    if rebuild or not path.exists():
        cache.mkdir(parents=True, exist_ok=True)
        run = measured([sys.executable, str(REPO / "bench" / "level_scene.py"), str(path),
                        *(["--small"] if small else [])])
        _check(run, "level_scene.py")
    return path


# --------------------------------------------------------------------------- our bake


def bake_ours(scene: Path, out: Path, extra: list[str]) -> dict:
    """Our CLI bake as a user runs it; wall time, peak RSS and the --json summary."""
    run = measured([sys.executable, "-m", "radiosity_addon", "bake", str(scene),
                    "--output", str(out), "--json", "--quiet", *extra])
    _check(run, "radiosity_addon bake")
    text = run["stdout"]
    doc = json.loads(text[text.index("{"):])  # (anything Blender logged before it)
    if not doc.get("ok"):
        raise RuntimeError(f"bake not ok: {doc}")
    summary = doc["files"][0]["summary"]
    return {"wall_seconds": run["wall_seconds"], "peak_rss_mb": run["peak_rss_mb"],
            "cpu_seconds": run["cpu_seconds"], "summary": summary, "options": extra}


def read_ours(path: Path, layout: dict) -> np.ndarray:
    """(C, 3) our bake at every corner of the layout, each object from its own mesh or,
    for a linked duplicate, from its baked copy."""
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(path))
    copies = {o.get(SOURCE_TAG): o for o in bpy.data.objects if o.get(SOURCE_TAG)}
    out = np.zeros((layout["corners"], 3))
    for name, (a, b) in zip(layout["names"], layout["ranges"], strict=True):
        obj = copies.get(name) or bpy.data.objects[name]
        attr = obj.data.attributes.get(ATTR)
        if attr is None or attr.domain != "CORNER" or len(attr.data) != b - a:
            raise RuntimeError(f"{obj.name}: no CORNER attribute {ATTR} of {b - a} corners")
        buf = np.zeros((b - a) * 4, np.float32)
        attr.data.foreach_get("color", buf)
        out[a:b] = buf.reshape(-1, 4)[:, :3]
    return out


# --------------------------------------------------------------------------- Cycles


def cycles_worker(scene: str, samples: int, seed: int, out: str) -> None:
    """In a fresh process: the Cycles CORNER bake of every mesh object; ``out`` gets the
    colours per object and the bake call's seconds."""
    import bpy

    bpy.ops.wm.open_mainfile(filepath=scene)
    sc = bpy.context.scene
    objs = sorted((o for o in sc.objects if o.type == "MESH"), key=lambda o: o.name)
    for o in objs:  # one mesh each: the bake writes into the mesh
        if o.data.users > 1:
            o.data = o.data.copy()
        me = o.data
        attr = me.color_attributes.new(REF_ATTR, "FLOAT_COLOR", "CORNER")
        me.color_attributes.active_color = attr
    sc.render.engine = "CYCLES"
    cy = sc.cycles
    cy.device = "CPU"
    cy.samples = samples
    cy.seed = seed
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.max_bounces = 32
    cy.diffuse_bounces = 32
    cy.glossy_bounces = 0
    cy.transmission_bounces = 0
    cy.transparent_max_bounces = 0
    cy.caustics_reflective = False
    cy.caustics_refractive = False
    cy.sample_clamp_direct = 0.0
    cy.sample_clamp_indirect = 0.0
    bake = sc.render.bake
    bake.target = "VERTEX_COLORS"
    bake.use_pass_direct = bake.use_pass_indirect = True
    bake.use_pass_diffuse = bake.use_pass_emit = True
    bake.use_pass_glossy = bake.use_pass_transmission = False
    vl = bpy.context.view_layer
    for o in vl.objects:
        o.select_set(o.type == "MESH")
    vl.objects.active = objs[0]
    t0 = time.perf_counter()
    bpy.ops.object.bake(type="COMBINED", target="VERTEX_COLORS")
    bake_seconds = time.perf_counter() - t0
    arrays = {}
    for o in objs:
        attr = o.data.color_attributes[REF_ATTR]
        buf = np.zeros(len(attr.data) * 4, np.float32)
        attr.data.foreach_get("color", buf)
        arrays[o.name] = buf.reshape(-1, 4)[:, :3]
    np.savez(out, bake_seconds=bake_seconds, names=np.array(list(arrays)), **{
        f"c{i}": a for i, a in enumerate(arrays.values())})


def cycles_run(scene: Path, layout: dict, samples: int, seed: int, cache: Path,
               log=print) -> dict:
    """One Cycles bake (from the cache when it is there): (C, 3) colours, bake call
    seconds, process wall seconds and peak RSS."""
    import bpy

    blender = bpy.app.version_string.split(" ")[0]
    key = (f"cycles_{scene.stem}_blender{blender}_n{samples}_seed{seed}"
           f"_v{REFERENCE_VERSION}")
    npz, meta = cache / f"{key}.npz", cache / f"{key}.json"
    if not (npz.exists() and meta.exists()):
        log(f"  cycles: {samples} spp, seed {seed} ...")
        tmp = cache / f"{key}.tmp.npz"
        run = measured([sys.executable, str(Path(__file__).resolve()), "--cycles-worker",
                        str(scene), str(samples), str(seed), str(tmp)])
        _check(run, "Cycles bake")
        os.replace(tmp, npz)
        meta.write_text(json.dumps({k: run[k] for k in ("wall_seconds", "peak_rss_mb",
                                                         "cpu_seconds")}
                                   | {"load_average": os.getloadavg()[0]}))
    d = np.load(npz)
    m = json.loads(meta.read_text())
    per = {str(n): d[f"c{i}"] for i, n in enumerate(d["names"])}
    colors = np.zeros((layout["corners"], 3))
    for name, (a, b) in zip(layout["names"], layout["ranges"], strict=True):
        colors[a:b] = per[name]
    return {"samples": samples, "seed": seed, "colors": colors,
            "bake_seconds": float(d["bake_seconds"]), **m}


# --------------------------------------------------------------------------- corners


def corner_layout(scene: Path) -> dict:
    """Every mesh object's corners in one array (objects sorted by name): their kind,
    whether they emit, and whether they are visible (see the module docstring)."""
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(scene))
    objs = sorted((o for o in bpy.context.scene.objects if o.type == "MESH"),
                  key=lambda o: o.name)
    names, kinds, ranges, probes, normals, emit = [], [], [], [], [], []
    tris = []
    start = 0
    for o in objs:
        me = o.data
        m = np.array(o.matrix_world)
        nm = np.linalg.inv(m[:3, :3]).T
        co = np.zeros(len(me.vertices) * 3)
        me.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
        lv = np.zeros(len(me.loops), np.int64)
        me.loops.foreach_get("vertex_index", lv)
        fs = np.zeros(len(me.polygons), np.int64)
        fn = np.zeros(len(me.polygons) * 3)
        fc = np.zeros(len(me.polygons) * 3)
        fmat = np.zeros(len(me.polygons), np.int64)
        me.polygons.foreach_get("loop_total", fs)
        me.polygons.foreach_get("normal", fn)
        me.polygons.foreach_get("center", fc)
        me.polygons.foreach_get("material_index", fmat)
        fn = fn.reshape(-1, 3) @ nm.T
        fn /= np.linalg.norm(fn, axis=1, keepdims=True)
        fc = fc.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
        face = np.repeat(np.arange(len(fs)), fs)
        pos = co[lv]
        probes.append(pos + PROBE_INSET * (fc[face] - pos))
        normals.append(fn[face])
        emits = np.array([_emits(s.material) for s in o.material_slots] or [False])
        emit.append(emits[np.minimum(fmat[face], len(emits) - 1)])
        me.calc_loop_triangles()
        lt = np.zeros(len(me.loop_triangles) * 3, np.int64)
        me.loop_triangles.foreach_get("vertices", lt)
        tris.append(co[lt.reshape(-1, 3)])
        names.append(o.name)
        kinds.append(o.get("bench_kind", "other"))
        ranges.append((start, start + len(lv)))
        start += len(lv)
    corners = np.concatenate(tris)
    diag = float(np.linalg.norm(corners.reshape(-1, 3).max(0) - corners.reshape(-1, 3).min(0)))
    probe = np.concatenate(probes)
    normal = np.concatenate(normals)
    hidden, contact = probe_corners(corners, probe + PROBE_LIFT * diag * normal, normal,
                                    CONTACT * diag)
    kind = np.concatenate([np.full(b - a, k, object) for k, (a, b) in zip(kinds, ranges,
                                                                           strict=True)])
    h = hashlib.sha1(np.ascontiguousarray(probe, np.float32).tobytes()).hexdigest()[:10]
    return {"names": names, "kinds": kinds, "ranges": ranges, "corners": start,
            "kind": kind.astype(str), "emitting": np.concatenate(emit),
            "visible": ~hidden, "contact": contact & ~hidden, "triangles": len(corners), "hash": h}


def _emits(mat) -> bool:
    """A Principled or Emission node with emission (no material emits in this scene; the
    metric leaves emitters out as bench_vs_cycles does)."""
    if mat is None or mat.node_tree is None:
        return False
    for node in mat.node_tree.nodes:
        if node.bl_idname == "ShaderNodeEmission":
            return node.inputs["Strength"].default_value > 0
        if node.bl_idname == "ShaderNodeBsdfPrincipled":
            return (node.inputs["Emission Strength"].default_value > 0
                    and max(node.inputs["Emission Color"].default_value[:3]) > 0)
    return False


def probe_corners(tri_corners: np.ndarray, origins: np.ndarray, normals: np.ndarray,
                  contact_distance: float, rays: int = PROBE_RAYS, chunk: int = 8192
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(hidden, contact) per corner from ``rays`` cosine-weighted rays about ``normals``
    from ``origins``: hidden where at least half of them hit the back of a triangle
    (inside or under closed geometry); contact where at least a quarter hit something
    closer than ``contact_distance`` (a corner where another surface meets its face)."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(tri_corners, np.float32))
    tn = np.cross(tri_corners[:, 1] - tri_corners[:, 0], tri_corners[:, 2] - tri_corners[:, 0])
    rng = np.random.default_rng(0)
    hidden = np.zeros(len(origins), bool)
    contact = np.zeros(len(origins), bool)
    for s in range(0, len(origins), chunk):
        o, n = origins[s:s + chunk], normals[s:s + chunk]
        t = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        t = np.cross(n, t)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        b = np.cross(n, t)
        u1, u2 = rng.random((2, len(o), rays))
        r, phi = np.sqrt(u1), 2 * np.pi * u2
        d = (r * np.cos(phi))[..., None] * t[:, None] + (r * np.sin(phi))[..., None] * b[:, None]
        d += np.sqrt(np.maximum(1 - u1, 0))[..., None] * n[:, None]
        d = d.reshape(-1, 3)
        hit = scene.run(np.repeat(o, rays, axis=0).astype(np.float32), d.astype(np.float32),
                        output=1)
        prim, dist = hit["primID"], hit["tfar"]
        back = (prim >= 0) & (np.einsum("ij,ij->i", d, tn[np.maximum(prim, 0)]) > 0)
        near = (prim >= 0) & (dist < contact_distance)
        hidden[s:s + chunk] = back.reshape(-1, rays).mean(axis=1) >= 0.5
        contact[s:s + chunk] = near.reshape(-1, rays).mean(axis=1) >= 0.25
    return hidden, contact


# --------------------------------------------------------------------------- report


def errors(values: np.ndarray, ref: np.ndarray, noise: dict, layout: dict) -> dict:
    """Relative RMSE (raw, and with the reference's noise removed) overall and per kind;
    also over the contact corners and the open ones apart, and the contact corners'
    share of the squared error."""
    mask = layout["visible"] & ~layout["emitting"]
    contact = layout["contact"]
    sq = ((values - ref) ** 2).sum(axis=1)
    out = {}
    for k in ("all", *KINDS):
        m = mask if k == "all" else mask & (layout["kind"] == k)
        if not m.any():
            continue
        e = relative_rmse(values, ref, m)
        row = {"error": e, "error_corr": minus_noise(e, noise[k]),
               "mean_ratio": float(values[m].mean() / ref[m].mean()),
               "contact_corners": int((m & contact).sum()),
               "contact_share": float(sq[m & contact].sum() / max(sq[m].sum(), 1e-300))}
        for name, sub in (("contact", m & contact), ("open", m & ~contact)):
            if sub.any():
                row[f"error_{name}"] = relative_rmse(values, ref, sub)
                row[f"mean_ratio_{name}"] = float(values[sub].mean() / ref[sub].mean())
        out[k] = row
    return out


def time_model(runs: list[dict], key: str) -> dict:
    """Least-squares time = a + b · spp through every Cycles run (curve and reference):
    per-object overhead plus path tracing; one line through all runs evens out the
    shared machine's load better than segments between single runs."""
    n = np.array([r["samples"] for r in runs], float)
    t = np.array([r[key] for r in runs], float)
    b, a = np.polyfit(n, t, 1) if len(set(n)) > 1 else (t.mean() / n.mean(), 0.0)
    return {"a": float(a), "b": float(b), "key": key}


def model_time(model: dict, n: float) -> float:
    return model["a"] + model["b"] * n


def rays_per_point(stats: dict) -> dict:
    """The final gather's rays per output point: the core's own figures when it has them,
    else gather_rays / samples."""
    if "rays_per_point_mean" in stats:
        return {"mean": stats["rays_per_point_mean"],
                "p95": stats.get("rays_per_point_p95"), "source": "core"}
    return {"mean": stats.get("gather_rays", 0) / max(stats.get("samples", 1), 1),
            "p95": None, "source": "gather_rays / samples"}


def stage_seconds(stats: dict) -> dict:
    keys = [k for k in stats if k.startswith("seconds_")]
    out = {k.removeprefix("seconds_"): stats[k] for k in keys}
    for k in ("shooting_seconds", "gather_seconds"):
        if k in stats:
            out[k] = stats[k]
    return out


def fmt_time(s: float) -> str:
    return f"{s:.1f} s" if s < 120 else f"{s / 60:.1f} min"


def table(r: dict) -> str:
    o, ref, eq = r["ours"], r["reference"], r["equal_error"]
    e = o["errors"]["all"]
    sc = r["scene"]
    lines = [
        f"**Village square** ({sc['objects']} mesh objects, {sc['vertices']:,} vertices, "
        f"{sc['corners']:,} corners of which {100 * sc['visible_fraction']:.0f} % visible; "
        f"reference {ref['runs']} × {ref['samples']} spp, noise {100 * ref['noise']['all']:.2f} %)",
        "",
        "| renderer | time (CPU) | peak RSS | err | err corr | Cycles at equal error "
        "| **speed-up** (CPU) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        f"| Radiosity Bake, default | {fmt_time(o['seconds'])} ({fmt_time(o['cpu_seconds'])}) "
        f"| {o['peak_rss_mb']:.0f} MB | {100 * e['error']:.2f} % | {100 * e['error_corr']:.2f} % "
        f"| {fmt_time(eq['cycles_seconds'])} ({fmt_time(eq['cycles_cpu_seconds'])}), "
        f"{eq['cycles_samples']:.0f} spp | **{eq['ratio']:.1f}×** ({eq['ratio_cpu']:.1f}×) |",
    ]
    c = r["cycles"]
    lines.append(
        "| Cycles " + " / ".join(str(x["samples"]) for x in c) + " spp | "
        + " / ".join(f"{x['bake_seconds']:.0f}" for x in c) + " s ("
        + " / ".join(f"{x['cpu_seconds']:.0f}" for x in c) + " s) | "
        + f"{max(x['peak_rss_mb'] for x in c):.0f} MB | "
        + " / ".join(f"{100 * x['error']:.1f}" for x in c) + " % | "
        + " / ".join(f"{100 * x['error_corr']:.1f}" for x in c) + " % | | |")
    lines += ["", "| kind | corners (visible, contact) | err | err corr | err open / contact "
              "| contact share of sq. err | mean ours / ref (contact) |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for k in ("all", *KINDS):
        if k not in o["errors"]:
            continue
        x = o["errors"][k]
        n = sc["kinds"][k] if k != "all" else {"corners": sc["corners"],
                                                "visible": sc["visible"]}
        lines.append(
            f"| {k} | {n['corners']:,} ({n['visible']:,}, {x['contact_corners']:,}) | "
            f"{100 * x['error']:.2f} % | {100 * x['error_corr']:.2f} % | "
            f"{100 * x.get('error_open', 0):.1f} / "
            + (f"{100 * x['error_contact']:.1f} % | " if "error_contact" in x else "– | ")
            + f"{100 * x['contact_share']:.0f} % | {x['mean_ratio']:.3f} "
            + (f"({x['mean_ratio_contact']:.2f}) |" if "mean_ratio_contact" in x else "|"))
    rp = o["rays_per_point"]
    p95 = f", p95 {rp['p95']:.0f}" if rp.get("p95") is not None else ""
    lines += ["", "Our stages: " + ", ".join(f"{k} {v:.1f} s" for k, v in o["stages"].items()
                                             if not k.endswith("_seconds"))
              + f"; final gather {rp['mean']:.0f} rays per output point{p95} "
              f"({o['summary']['stats'].get('samples', 0):,} points, "
              f"{o['summary']['elements']:,} elements). Peak RSS of a Cycles run "
              f"{max(x['peak_rss_mb'] for x in c):.0f} MB; load average "
              + " / ".join(f"{x:.1f}" for x in r["load"]) + " (ours, Cycles runs)."]
    return "\n".join(lines)


# --------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="the small level, a few spp, cheap bake settings: a smoke run "
                         "of about a minute")
    ap.add_argument("--ref-runs", type=int, default=0, help="Cycles runs in the reference")
    ap.add_argument("--ref-samples", type=int, default=0, help="spp of each reference run")
    ap.add_argument("--curve", default="", help="comma-separated spp of the Cycles curve")
    ap.add_argument("--ours", default="", metavar="OPTIONS",
                    help="bake options for our run, e.g. '--noise-threshold 0.02'")
    ap.add_argument("--repeats", type=int, default=1,
                    help="our bakes (times: the median; error: the first)")
    ap.add_argument("--cache", default=str(CACHE), help="scene and Cycles runs")
    ap.add_argument("--out", default=None,
                    help="directory for level.json and level.md (default bench/; "
                         "with --quick <cache>/quick)")
    ap.add_argument("--rebuild", action="store_true", help="build the scene again")
    ap.add_argument("--cycles-worker", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.cycles_worker:
        scene, samples, seed, out = args.cycles_worker
        cycles_worker(scene, int(samples), int(seed), out)
        return 0

    cfg = dict(QUICK if args.quick else FULL)
    cfg["ref_runs"] = args.ref_runs or cfg["ref_runs"]
    cfg["ref_samples"] = args.ref_samples or cfg["ref_samples"]
    cfg["ours"] = cfg["ours"] + args.ours.split()
    if args.curve:
        cfg["curve"] = tuple(int(x) for x in args.curve.split(","))
    cache = Path(args.cache)
    out_dir = Path(args.out) if args.out else (cache / "quick" if args.quick else OUT)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    scene = scene_file(cache, args.quick, args.rebuild)
    print(f"scene {scene}")
    layout = corner_layout(scene)
    vis = layout["visible"]
    print(f"  {len(layout['names'])} mesh objects, {layout['corners']:,} corners, "
          f"{vis.mean():.1%} visible, {layout['contact'].mean():.1%} at a contact")

    print("ours: python -m radiosity_addon bake (default settings"
          + (", quick overrides" if cfg["ours"] else "") + ") ...")
    bakes = []
    with tempfile.TemporaryDirectory() as tmp:
        baked = Path(tmp) / "level_baked.blend"
        for i in range(max(args.repeats, 1)):
            bakes.append(bake_ours(scene, baked, cfg["ours"]))
            bakes[-1]["load_average"] = os.getloadavg()[0]
            if i == 0:
                ours_values = read_ours(baked, layout)
            print(f"  bake {bakes[-1]['summary']['seconds']:.1f} s (CPU "
                  f"{bakes[-1]['cpu_seconds']:.1f} s), CLI wall {bakes[-1]['wall_seconds']:.1f} s,"
                  f" peak RSS {bakes[-1]['peak_rss_mb']:.0f} MB")
    np.savez_compressed(cache / f"ours_{scene.stem}.npz", values=ours_values)  # to look into
    ours = dict(bakes[0])
    for key in ("wall_seconds", "cpu_seconds", "peak_rss_mb"):
        ours[key] = float(np.median([b[key] for b in bakes]))
    ours["seconds"] = float(np.median([b["summary"]["seconds"] for b in bakes]))
    ours["seconds_all"] = [b["summary"]["seconds"] for b in bakes]
    stats = ours["summary"]["stats"]
    ours["stages"] = stage_seconds(stats)
    ours["rays_per_point"] = rays_per_point(stats)

    refs = [cycles_run(scene, layout, cfg["ref_samples"], seed, cache)
            for seed in range(1, cfg["ref_runs"] + 1)]
    ref = np.mean([r["colors"] for r in refs], axis=0)
    mask = vis & ~layout["emitting"]
    noise = {k: reference_noise([r["colors"] for r in refs],
                                mask if k == "all" else mask & (layout["kind"] == k))
             for k in ("all", *KINDS)}
    print(f"  reference {cfg['ref_runs']} × {cfg['ref_samples']} spp, noise "
          f"{noise['all']:.2%} (bake calls " + ", ".join(f"{r['bake_seconds']:.0f}"
                                                      for r in refs) + " s)")

    ours["errors"] = errors(ours_values, ref, noise, layout)
    curve = []
    for spp in cfg["curve"]:
        c = cycles_run(scene, layout, spp, 0, cache)
        e = relative_rmse(c["colors"], ref, mask)
        curve.append({k: c[k] for k in ("samples", "bake_seconds", "wall_seconds",
                                        "cpu_seconds", "peak_rss_mb", "load_average")}
                     | {"error": e, "error_corr": minus_noise(e, noise["all"])})
        print(f"  cycles {spp:4d} spp: {c['bake_seconds']:6.1f} s (CPU {c['cpu_seconds']:.0f}"
              f" s, {c['peak_rss_mb']:.0f} MB, load {c['load_average']:.1f}), err {e:.2%}, "
              f"corr {curve[-1]['error_corr']:.2%}")
    fit = fit_cycles([c["samples"] for c in curve], [c["error_corr"] for c in curve],
                     [c["bake_seconds"] for c in curve])
    timed = curve + [{k: r[k] for k in ("samples", "bake_seconds", "cpu_seconds")}
                     for r in refs]
    wall_model, cpu_model = time_model(timed, "bake_seconds"), time_model(timed, "cpu_seconds")
    e_ours = ours["errors"]["all"]["error_corr"]
    n_eq = (fit["c"] / e_ours) ** 2 if e_ours > 0 else float("inf")
    equal = {"cycles_samples": n_eq, "cycles_seconds": model_time(wall_model, n_eq),
             "cycles_cpu_seconds": model_time(cpu_model, n_eq),
             "fit_c": fit["c"], "wall_model": wall_model, "cpu_model": cpu_model}
    equal["ratio"] = equal["cycles_seconds"] / ours["seconds"]
    equal["ratio_cpu"] = equal["cycles_cpu_seconds"] / ours["cpu_seconds"]

    kinds = {}
    for k in KINDS:
        m = layout["kind"] == k
        kinds[k] = {"corners": int(m.sum()), "visible": int((m & vis).sum()),
                    "objects": layout["kinds"].count(k)}
    import bpy

    results = {
        "scene": {"file": scene.name, "objects": len(layout["names"]),
                  "vertices": _vertices(scene), "corners": layout["corners"],
                  "visible": int(vis.sum()), "visible_fraction": float(vis.mean()),
                  "kinds": kinds, "hash": layout["hash"]},
        "ours": ours,
        "reference": {"runs": cfg["ref_runs"], "samples": cfg["ref_samples"], "noise": noise,
                      "bake_seconds": [r["bake_seconds"] for r in refs],
                      "cpu_seconds": [r["cpu_seconds"] for r in refs]},
        "cycles": curve,
        "fit": fit,
        "equal_error": equal,
        "load": [float(np.mean([b["load_average"] for b in bakes])),
                 float(np.mean([r["load_average"] for r in refs + curve]))],
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "blender": bpy.app.version_string, "date": time.strftime("%Y-%m-%d %H:%M"),
                    "load_average_at_end": os.getloadavg(), "core": core_fingerprint(),
                    "quick": args.quick},
        "bench_seconds": time.perf_counter() - t_start,
    }
    print(f"ours: err {e_ours:.2%} corr (raw {ours['errors']['all']['error']:.2%}); Cycles "
          f"needs {n_eq:.0f} spp for it: {fmt_time(equal['cycles_seconds'])} (CPU "
          f"{fmt_time(equal['cycles_cpu_seconds'])}), ours {equal['ratio']:.1f}× faster "
          f"(CPU {equal['ratio_cpu']:.1f}×)")
    for k in ("all", *KINDS):
        if k in ours["errors"]:
            x = ours["errors"][k]
            print(f"  {k:<9} err {x['error']:.2%} corr {x['error_corr']:.2%}, open "
                  f"{x.get('error_open', 0):.2%}, contact {x.get('error_contact', 0):.2%} "
                  f"({x['contact_share']:.0%} of the sq. error), mean ours/ref "
                  f"{x['mean_ratio']:.3f}")
    rp = ours["rays_per_point"]
    print(f"  rays per output point: mean {rp['mean']:.0f}"
          + (f", p95 {rp['p95']:.0f}" if rp.get("p95") is not None else "")
          + f" ({rp['source']})")
    print("  stages: " + ", ".join(f"{k} {v:.1f} s" for k, v in ours["stages"].items()))
    (out_dir / "level.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
    text = table(results)
    (out_dir / "level.md").write_text(text + "\n")
    print(text)
    print(f"wrote {out_dir / 'level.json'}, {out_dir / 'level.md'} "
          f"({fmt_time(results['bench_seconds'])} in all)")
    return 0


def _vertices(scene: Path) -> int:
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(scene))
    return sum(len(o.data.vertices) for o in bpy.context.scene.objects if o.type == "MESH")


if __name__ == "__main__":
    sys.exit(main())
