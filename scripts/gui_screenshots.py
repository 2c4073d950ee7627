"""Take the README's GUI screenshots in a real Blender 4.3.2 window.

Run by scripts/gui_screenshots.sh (which starts Blender on a private Xvfb display):

    blender sample_blends/cornell_box.blend --factory-startup --enable-event-simulate \
        --python scripts/gui_screenshots.py -- REPO OUT_DIR [--gather-rays N] \
        [--light-samples N] [--hemicube N] [--smoothing N]

Drives the extension installed from its zip (``--installed MODULE``, which
scripts/gui_screenshots.sh sets up), or registers the add-on from the repo; shows
Properties ▸ Render ▸ Radiosity Bake and the 3D View sidebar tab "Radiosity", then starts
the interactive bake (``bpy.ops.radiosity.bake('INVOKE_DEFAULT')``) and writes, with
ImageMagick's ``import -window root``:

    OUT_DIR/gui_panel.png   before the bake: the panel, the scene in Solid mode
    OUT_DIR/gui_baking.png  during the bake: status bar progress, live preview
    OUT_DIR/gui_baked.png   after the bake: the baked color attribute, flat lighting

Everything is driven by timers (Blender's event loop keeps running); mouse and keys are
simulated with ``Window.event_simulate`` (hence --enable-event-simulate). Writes a log
(OUT_DIR/gui_screenshots.log.json) and exits Blender with status 1 if something failed.
"""

import argparse
import json
import os
import subprocess
import sys
import time
import traceback

import bpy

ap = argparse.ArgumentParser(prog="gui_screenshots.py")
ap.add_argument("repo")
ap.add_argument("out")
# unset: the add-on's own defaults (what an artist gets)
ap.add_argument("--gather-rays", type=int)
ap.add_argument("--light-samples", type=int)
ap.add_argument("--hemicube", type=int)
ap.add_argument("--smoothing", type=int, help="Bounce Smoothing passes")
ap.add_argument("--installed", metavar="MODULE",
                help="drive this installed, enabled extension (bl_ext.REPO.radiosity_bake) "
                     "instead of registering the add-on from REPO")
ARGS = ap.parse_args(sys.argv[sys.argv.index("--") + 1:])
REPO, OUT = ARGS.repo, ARGS.out
TIMEOUT = 240.0  # seconds for the whole run

if ARGS.installed:  # as installed from the zip, with its bundled embreex wheels
    import importlib

    addon = importlib.import_module(ARGS.installed)
    session_mod = importlib.import_module(ARGS.installed + ".blender.session")
    RADIOSITY_OT_bake = importlib.import_module(
        ARGS.installed + ".blender.operators").RADIOSITY_OT_bake
else:
    sys.path.insert(0, REPO)
    import radiosity_addon as addon
    from radiosity_addon.blender import session as session_mod
    from radiosity_addon.blender.operators import RADIOSITY_OT_bake

    addon.register()
bpy.context.preferences.view.show_splash = False
try:
    import embreex  # noqa: F401  (the installed extension's bundled wheel)

    RAY_ENGINE = "embree"
except ImportError:
    RAY_ENGINE = "mathutils-bvh (no embreex here)"
print("gui_screenshots: ray engine:", RAY_ENGINE)

# Watch the running bake's progress: remember the session whose status text the operator
# shows (only for choosing the moment of the mid-bake screenshot).
_SESSION = [None]
_status_text = session_mod.BakeSession.status_text


def _spy_status_text(self):
    _SESSION[0] = self
    return _status_text(self)


session_mod.BakeSession.status_text = _spy_status_text

scene = bpy.context.scene
p = scene.radiosity
for name, value in (("gather_rays", ARGS.gather_rays), ("light_samples", ARGS.light_samples),
                    ("hemicube_resolution", ARGS.hemicube),
                    ("smoothing_passes", ARGS.smoothing)):
    if value is not None:
        setattr(p, name, value)

log = {"events": [], "shots": {}, "errors": []}
T0 = time.time()


def save_log():
    with open(os.path.join(OUT, "gui_screenshots.log.json"), "w") as f:
        json.dump(log, f, indent=1)


def fail(msg):
    log["errors"].append(msg)
    print("gui_screenshots: ERROR:", msg, file=sys.stderr)
    save_log()
    os._exit(1)  # quit_blender() would wait for the running modal operator


def guarded(fn):
    """Timer callbacks: any exception ends the run with an error."""
    def wrapper():
        try:
            if time.time() - T0 > TIMEOUT:
                fail(f"timed out after {TIMEOUT:.0f} s")
            return fn()
        except Exception:  # noqa: BLE001
            fail(traceback.format_exc())
    return wrapper


def window():
    return bpy.context.window_manager.windows[0]


def area(kind):
    return next(a for a in window().screen.areas if a.type == kind)


def region(a, kind):
    return next(r for r in a.regions if r.type == kind)


def screenshot(name):
    path = os.path.join(OUT, name)
    subprocess.run(["import", "-window", "root", path], check=True)
    log["shots"][name] = round(time.time() - T0, 1)
    print(f"gui_screenshots: wrote {path}")


def simulate(win, type_, value, **kw):
    win.event_simulate(type=type_, value=value, **kw)


# --- 1. layout --------------------------------------------------------------------------

@guarded
def layout():
    win = window()
    v3d, props, outliner = area("VIEW_3D"), area("PROPERTIES"), area("OUTLINER")
    # Wider right column, taller Properties editor (outliner shrunk to a few rows).
    with bpy.context.temp_override(window=win, area=v3d):
        bpy.ops.screen.area_move(x=props.x - 1, y=props.y + props.height // 2, delta=-150)
    with bpy.context.temp_override(window=win, area=props):
        bpy.ops.screen.area_move(x=outliner.x + outliner.width // 2, y=outliner.y - 1,
                                 delta=130)
    props.spaces.active.context = "RENDER"
    space = v3d.spaces.active
    space.region_3d.view_perspective = "CAMERA"
    space.show_region_ui = True
    overlay = space.overlay
    overlay.show_floor = overlay.show_axis_x = overlay.show_axis_y = False
    overlay.show_cursor = False
    for obj in bpy.context.selected_objects:
        obj.select_set(False)
    bpy.app.timers.register(after_layout, first_interval=0.5)


@guarded
def after_layout():
    win = window()
    v3d = area("VIEW_3D")
    with bpy.context.temp_override(window=win, area=v3d, region=region(v3d, "WINDOW")):
        bpy.ops.view3d.view_center_camera()
    # Properties: scroll to the end of the Render tab, where the add-on's panel is.
    props = area("PROPERTIES")
    with bpy.context.temp_override(window=win, area=props, region=region(props, "WINDOW")):
        for _ in range(40):
            bpy.ops.view2d.scroll_down(deltay=100)
        bpy.ops.view2d.scroll_up(deltay=40)  # back to the panel's header
    select_sidebar_tab.tries = 0
    bpy.app.timers.register(select_sidebar_tab, first_interval=0.3)


@guarded
def select_sidebar_tab():
    """Click down the sidebar's tab strip (right edge) until "Radiosity" is active."""
    v3d = area("VIEW_3D")
    ui = region(v3d, "UI")
    if ui.active_panel_category == "Radiosity":
        win = window()
        simulate(win, "MOUSEMOVE", "NOTHING", x=v3d.x + 10, y=v3d.y + 10)
        bpy.app.timers.register(shot_panel, first_interval=1.0)
        return None
    y = ui.y + ui.height - 20 - 12 * select_sidebar_tab.tries
    select_sidebar_tab.tries += 1
    if y < ui.y:
        fail(f"sidebar tab stays {ui.active_panel_category!r}")
    win, x = window(), ui.x + ui.width - 9
    simulate(win, "MOUSEMOVE", "NOTHING", x=x, y=y)
    simulate(win, "LEFTMOUSE", "PRESS", x=x, y=y)
    simulate(win, "LEFTMOUSE", "RELEASE", x=x, y=y)
    return 0.1


# --- 2. before the bake -------------------------------------------------------------------

@guarded
def shot_panel():
    screenshot("gui_panel.png")
    win, v3d = window(), area("VIEW_3D")
    v3d.spaces.active.show_region_ui = False  # it would hide the green wall
    # Mouse over the viewport (the sidebar would keep it hidden under the pointer).
    simulate(win, "MOUSEMOVE", "NOTHING", x=v3d.x + v3d.width // 3, y=v3d.y + v3d.height // 2)
    log["before"] = {"attrs": sorted(bpy.data.objects["floor"].data.attributes.keys())}
    with bpy.context.temp_override(window=win, area=v3d, region=region(v3d, "WINDOW")):
        log["invoke"] = sorted(bpy.ops.radiosity.bake("INVOKE_DEFAULT"))
    if log["invoke"] != ["RUNNING_MODAL"]:
        fail(f"bake did not start: {log['invoke']}")
    watch.t_start = time.time()
    watch.t_preview = None
    bpy.app.timers.register(watch, first_interval=0.2)


# --- 3. during and after the bake ---------------------------------------------------------

def preview_shown():
    return any(a.endswith("_preview") for a in bpy.data.objects["floor"].data.attributes.keys())


@guarded
def watch():
    s = _SESSION[0]
    pr = s.progress if s is not None else None
    now = time.time() - watch.t_start
    ev = {"t": round(now, 2), "running": RADIOSITY_OT_bake._running,
          "preview": preview_shown(),
          "stage": getattr(pr, "stage", None), "fraction": getattr(pr, "fraction", None)}
    log["events"].append(ev)
    if ev["preview"] and watch.t_preview is None:
        watch.t_preview = now
    # Mid-bake: light shooting under way (or, on a fast machine, already the final
    # gather), the preview on screen for a moment.
    if ("gui_baking.png" not in log["shots"] and RADIOSITY_OT_bake._running
            and watch.t_preview is not None and now - watch.t_preview > 1.0
            and ((ev["stage"] == "shooting" and (ev["fraction"] or 0) >= 0.35)
                 or ev["stage"] == "gathering")):
        screenshot("gui_baking.png")
    if not RADIOSITY_OT_bake._running:
        log["bake_seconds"] = round(now, 1)
        bpy.app.timers.register(shot_baked, first_interval=1.5)
        return None
    return 0.2


@guarded
def shot_baked():
    log["ray_engine"] = RAY_ENGINE
    if ARGS.installed and RAY_ENGINE != "embree":
        fail("the installed extension's embreex wheel did not load: the bake used " + RAY_ENGINE)
    if "gui_baking.png" not in log["shots"]:
        fail("the bake ended before a mid-bake screenshot could be taken")
    floor = bpy.data.objects["floor"].data
    sh = area("VIEW_3D").spaces.active.shading
    log["after"] = {"attrs": sorted(floor.attributes.keys()),
                    "active_color": floor.color_attributes.active_color_name,
                    "shading": [sh.type, sh.color_type, sh.light]}
    if log["after"]["active_color"] != p.attribute_name:
        fail(f"bake did not finish: {log['after']}")
    screenshot("gui_baked.png")
    stages = {}
    for ev in log["events"]:
        stages.setdefault(ev["stage"], ev["t"])
    print("gui_screenshots: bake stages start at (s):", stages)
    save_log()
    bpy.ops.wm.quit_blender()


bpy.app.timers.register(layout, first_interval=1.5)
