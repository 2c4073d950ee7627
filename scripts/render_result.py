"""Render a radiosity-baked .blend file so the bake can be looked at (and compared).

    python scripts/render_result.py BAKED.blend --out baked.png \\
        [--attribute NAME] [--reference ORIGINAL.blend] [--side-by-side both.png]

Needs ``bpy`` (``.venv/bin/python`` from ``scripts/setup.sh``). Inside Blender:
``blender -b --python scripts/render_result.py -- BAKED.blend --out baked.png``.

* ``--out``: the baked file rendered by Cycles on the CPU with every mesh that has the
  color attribute shown as emission (Color Attribute -> Emission, strength 1): no lights,
  a black world and no bounces, so each pixel is the baked radiance itself
  (``--background world`` keeps the file's world as the backdrop where no mesh is seen,
  e.g. sky through a window; it lights nothing). Meshes without the attribute render
  black (they are listed).
* ``--reference``: the same camera path-traced by Cycles from that (unbaked) file with its
  own materials, lights and world (``--reference-samples``, light clamping off, no
  denoising), written to ``--reference-out`` (default ``<out>_reference.png``), and the
  two side by side (baked left, path-traced right) to ``--side-by-side`` (default
  ``<out>_side_by_side.png``).

Both renders use the view transform Standard with look None and exposure 0 (``--exposure``
applies the same number of stops to both), so a PNG value is the sRGB encoding of the
scene-linear radiance and the two images can be compared pixel for pixel.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

DEFAULT_ATTRIBUTE = "RadiosityBake"  # the add-on's default attribute name
GAP = 8  # pixels of black between the two halves of the side-by-side image


def _argv(argv):
    if argv is not None:
        return list(argv)
    if "--" in sys.argv:  # blender -b --python render_result.py -- ARGS
        return sys.argv[sys.argv.index("--") + 1:]
    return sys.argv[1:]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="render_result.py",
        description="Render a radiosity-baked .blend (color attribute as emission) with "
        "Cycles, optionally next to a Cycles path-traced reference of the original.",
    )
    p.add_argument("baked", metavar="BAKED.blend")
    p.add_argument("--out", required=True, metavar="PNG", help="render of the baked file")
    p.add_argument("--attribute", metavar="NAME",
                   help=f"color attribute to show (default: {DEFAULT_ATTRIBUTE!r})")
    p.add_argument("--reference", metavar="ORIGINAL.blend",
                   help="also path-trace this file from the same camera")
    p.add_argument("--reference-out", metavar="PNG",
                   help="path-traced render (default: <out>_reference.png)")
    p.add_argument("--side-by-side", metavar="PNG",
                   help="baked | path-traced in one image (default: <out>_side_by_side.png)")
    p.add_argument("--scene", metavar="NAME", help="scene to render (default: the active one)")
    p.add_argument("--resolution", type=int, default=512, metavar="PX",
                   help="width in pixels; the height follows the scene's aspect (512)")
    p.add_argument("--samples", type=int, default=16,
                   help="Cycles samples per pixel for the baked render (anti-aliasing "
                   "only; 16)")
    p.add_argument("--reference-samples", type=int, default=128,
                   help="Cycles samples per pixel for the path-traced reference (128)")
    p.add_argument("--bounces", type=int, default=12,
                   help="max (and diffuse) bounces of the reference (12)")
    p.add_argument("--exposure", type=float, default=0.0, metavar="STOPS",
                   help="film exposure for both renders (0)")
    p.add_argument("--background", choices=("black", "world"), default="black",
                   help="what the camera sees where no mesh is, in the baked render: "
                   "black, or the file's world (a backdrop only: emission-only meshes "
                   "reflect nothing); use 'world' to compare scenes where sky is seen "
                   "(default: black)")
    p.add_argument("--threads", type=int, default=0, help="CPU threads (0 = all)")
    return p


def _stem(path: str) -> str:
    root, ext = os.path.splitext(path)
    return root if ext.lower() == ".png" else path


# --- scene preparation ------------------------------------------------------------------

def _open(path: str, scene_name: str | None):
    import bpy

    if not os.path.isfile(path):
        raise SystemExit(f"render_result.py: error: {path}: no such file")
    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path), load_ui=False,
                             use_scripts=False)
    if scene_name is not None:
        scene = bpy.data.scenes.get(scene_name)
        if scene is None:
            raise SystemExit(f"render_result.py: error: {path}: no scene {scene_name!r}")
        if bpy.context.window is not None:
            bpy.context.window.scene = scene
        return scene
    return bpy.context.scene


def _common_settings(scene, ns, samples: int) -> None:
    if scene.camera is None:
        raise SystemExit("render_result.py: error: the scene has no camera")
    r = scene.render
    r.engine = "CYCLES"
    aspect = (r.resolution_y * r.pixel_aspect_y) / max(r.resolution_x * r.pixel_aspect_x, 1)
    r.resolution_x = ns.resolution
    r.resolution_y = max(1, round(ns.resolution * aspect))
    r.resolution_percentage = 100
    r.film_transparent = False
    r.use_border = False
    r.threads_mode = "FIXED" if ns.threads > 0 else "AUTO"
    if ns.threads > 0:
        r.threads = ns.threads
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGB"
    r.image_settings.color_depth = "8"
    c = scene.cycles
    c.device = "CPU"
    c.samples = samples
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.seed = 0
    v = scene.view_settings
    v.view_transform = "Standard"
    v.look = "None"
    v.exposure = ns.exposure
    v.gamma = 1.0
    v.use_curve_mapping = False
    scene.display_settings.display_device = "sRGB"
    scene.sequencer_colorspace_settings.name = "sRGB"


def _new_node_tree(idblock):
    import bpy

    if bpy.app.version < (5, 0, 0):  # always node-based from 5.0 on (deprecated flag)
        idblock.use_nodes = True
    nt = idblock.node_tree
    nt.nodes.clear()
    return nt


def _black_world():
    import bpy

    world = bpy.data.worlds.new("render_result black")
    nt = _new_node_tree(world)
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    bg.inputs["Strength"].default_value = 0.0
    out = nt.nodes.new("ShaderNodeOutputWorld")
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    world.color = (0.0, 0.0, 0.0)
    return world


def _emission_material(name: str, attribute: str | None):
    """Color Attribute -> Emission (strength 1); ``attribute=None``: black."""
    import bpy

    mat = bpy.data.materials.new(name)
    nt = _new_node_tree(mat)
    emission = nt.nodes.new("ShaderNodeEmission")
    emission.inputs["Strength"].default_value = 1.0
    if attribute is None:
        emission.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    else:
        attr = nt.nodes.new("ShaderNodeVertexColor")
        attr.layer_name = attribute
        nt.links.new(attr.outputs["Color"], emission.inputs["Color"])
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.target = "ALL"
    nt.links.new(emission.outputs["Emission"], out.inputs["Surface"])
    return mat


def _set_materials(obj, mat) -> None:
    if len(obj.material_slots) == 0:
        obj.data.materials.append(mat)
        return
    for slot in obj.material_slots:
        slot.material = mat  # the slot's own link (object or data) decides where


def prepare_baked(scene, attribute: str, background: str = "black") -> tuple[list, list]:
    """Show ``attribute`` as emission on every mesh that has it; lights off, world black
    (``background="world"``: the file's world stays, seen only where no mesh is, since
    emission-only surfaces reflect nothing and no ray bounces).

    Returns (names shown, visible meshes without the attribute)."""
    shown_mat = _emission_material(f"render_result {attribute}", attribute)
    black_mat = _emission_material("render_result black", None)
    shown, missing = [], []
    for obj in scene.objects:
        if obj.hide_render:
            continue
        if obj.type == "LIGHT":
            obj.hide_render = True
        elif obj.type == "MESH":
            if obj.data.color_attributes.get(attribute) is not None:
                _set_materials(obj, shown_mat)
                shown.append(obj.name)
            else:
                _set_materials(obj, black_mat)
                missing.append(obj.name)
        elif obj.type in {"CURVE", "SURFACE", "META", "FONT", "CURVES", "POINTCLOUD",
                          "VOLUME"}:
            obj.hide_render = True  # not baked (the add-on bakes them into copies)
            missing.append(obj.name)
    if background == "black" or scene.world is None:
        scene.world = _black_world()
    c = scene.cycles
    c.max_bounces = 0  # emission seen by the camera only: the bake is the answer
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    return shown, missing


def prepare_reference(scene, bounces: int) -> None:
    c = scene.cycles
    c.max_bounces = bounces
    c.diffuse_bounces = bounces
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0  # clamping would darken the reference (biased)


def render(scene, path: str) -> float:
    import bpy

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    scene.render.filepath = os.path.abspath(path)
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True, scene=scene.name)
    if not os.path.isfile(path):
        raise SystemExit(f"render_result.py: error: Cycles did not write {path}")
    return time.perf_counter() - t0


# --- images -----------------------------------------------------------------------------

def load_png(path: str) -> np.ndarray:
    """(H, W, 4) float RGBA in [0, 1] (sRGB-encoded values, top row first)."""
    import bpy

    img = bpy.data.images.load(os.path.abspath(path), check_existing=False)
    try:
        w, h = img.size
        px = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(px)
    finally:
        bpy.data.images.remove(img)
    return px.reshape(h, w, 4)[::-1]


def save_png(pixels: np.ndarray, path: str) -> None:
    """Write (H, W, 4) float RGBA in [0, 1] (top row first) as an 8-bit PNG."""
    import bpy

    h, w = pixels.shape[:2]
    img = bpy.data.images.new("render_result side by side", w, h, alpha=False)
    try:
        img.pixels.foreach_set(np.ascontiguousarray(pixels[::-1], np.float32).reshape(-1))
        img.filepath_raw = os.path.abspath(path)
        img.file_format = "PNG"
        img.save()
    finally:
        bpy.data.images.remove(img)


def side_by_side(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    h = max(left.shape[0], right.shape[0])
    out = np.zeros((h, left.shape[1] + GAP + right.shape[1], 4), np.float32)
    out[..., 3] = 1.0
    out[: left.shape[0], : left.shape[1]] = left
    out[: right.shape[0], left.shape[1] + GAP:] = right
    return out


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def mean_linear(pixels: np.ndarray) -> np.ndarray:
    """Mean scene-linear RGB of a Standard-view PNG (exact below 1, clipped above)."""
    return srgb_to_linear(pixels[..., :3]).reshape(-1, 3).mean(axis=0)


# --- main -------------------------------------------------------------------------------

def main(argv=None) -> int:
    ns = build_parser().parse_args(_argv(argv))
    try:
        import bpy  # noqa: F401
    except ImportError:
        sys.stderr.write("render_result.py: error: needs bpy: run it with .venv/bin/python "
                         "(scripts/setup.sh) or blender -b --python\n")
        return 1
    attribute = ns.attribute or DEFAULT_ATTRIBUTE
    stem = _stem(ns.out)

    scene = _open(ns.baked, ns.scene)
    _common_settings(scene, ns, ns.samples)
    shown, missing = prepare_baked(scene, attribute, ns.background)
    if not shown:
        sys.stderr.write(f"render_result.py: error: {ns.baked}: no visible mesh has a color "
                         f"attribute {attribute!r} (bake it first, or pass --attribute)\n")
        return 1
    if missing:
        print(f"render_result: without {attribute!r} (rendered black or hidden): "
              + ", ".join(sorted(missing)))
    seconds = render(scene, ns.out)
    print(f"render_result: baked render ({len(shown)} meshes, {ns.samples} spp, "
          f"{seconds:.1f} s): {ns.out}")
    if ns.reference is None:
        return 0

    ref_out = ns.reference_out or f"{stem}_reference.png"
    both_out = ns.side_by_side or f"{stem}_side_by_side.png"
    scene = _open(ns.reference, ns.scene)
    _common_settings(scene, ns, ns.reference_samples)
    prepare_reference(scene, ns.bounces)
    seconds = render(scene, ref_out)
    print(f"render_result: path-traced reference ({ns.reference_samples} spp, "
          f"{ns.bounces} bounces, {seconds:.1f} s): {ref_out}")

    left, right = load_png(ns.out), load_png(ref_out)
    save_png(side_by_side(left, right), both_out)
    mb, mr = mean_linear(left), mean_linear(right)
    ratio = mb.mean() / max(mr.mean(), 1e-12)
    print(f"render_result: side by side (baked | path-traced): {both_out}")
    fmt = " ".join(f"{x:.4f}" for x in mb), " ".join(f"{x:.4f}" for x in mr)
    print(f"render_result: mean linear RGB baked ({fmt[0]}), path-traced ({fmt[1]}), "
          f"ratio {ratio:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
