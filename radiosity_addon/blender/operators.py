"""Bake and Clear operators."""

from __future__ import annotations

import time

import bpy
from bpy.props import EnumProperty

from ..core.errors import BakeCancelled, BakeInputError
from . import viewport
from .pacing import Pacing
from .properties import addon_preferences
from .session import BakeSession, EditModeGuard

STEP_BUDGET = 0.08  # seconds of solver work per timer tick, at least (see pacing.Pacing)
TIMER_INTERVAL = 0.1
DEFAULT_PREVIEW_INTERVAL = 0.25
MAX_REPORTED_WARNINGS = 5

# Events that still reach the viewport during an interactive bake, so the artist can look
# around; everything else (editing, undo, file operations) waits until the bake ends.
_NAVIGATION_EVENTS = {
    "MIDDLEMOUSE", "WHEELUPMOUSE", "WHEELDOWNMOUSE", "WHEELINMOUSE", "WHEELOUTMOUSE",
    "MOUSEMOVE", "INBETWEEN_MOUSEMOVE", "TRACKPADPAN", "TRACKPADZOOM", "MOUSEROTATE",
    "MOUSESMARTZOOM", "NDOF_MOTION", "NDOF_BUTTON_MENU", "NDOF_BUTTON_FIT",
    "NUMPAD_0", "NUMPAD_1", "NUMPAD_2", "NUMPAD_3", "NUMPAD_4", "NUMPAD_5", "NUMPAD_6",
    "NUMPAD_7", "NUMPAD_8", "NUMPAD_9", "NUMPAD_PERIOD", "NUMPAD_PLUS", "NUMPAD_MINUS",
    "WINDOW_DEACTIVATE", "TIMER_REPORT", "TIMER",
}


def _format_error(exc: BaseException) -> str:
    if isinstance(exc, BakeInputError):
        return str(exc) or "The scene cannot be baked"
    return f"Radiosity bake failed: {type(exc).__name__}: {exc}"


LAST_BAKE = "radiosity_last_bake"  # scene custom property: the last bake's summary, JSON


def _report_summary(op, summary, scene) -> None:
    """Report the summary, and keep it on the scene for scripts (and the saved file):
    ``json.loads(scene["radiosity_last_bake"])`` is ``BakeSummary.as_dict()``."""
    import json

    scene[LAST_BAKE] = json.dumps(summary.as_dict())
    for warning in summary.warnings[:MAX_REPORTED_WARNINGS]:
        op.report({"WARNING"}, str(warning))
    if len(summary.warnings) > MAX_REPORTED_WARNINGS:
        op.report({"WARNING"}, f"… and {len(summary.warnings) - MAX_REPORTED_WARNINGS} more "
                  "warnings (see the system console)")
        for warning in summary.warnings[MAX_REPORTED_WARNINGS:]:
            print(f"Radiosity Bake warning: {warning}")
    op.report({"INFO"}, summary.message())


def can_run(cls, context, action: str, running: str = "A radiosity bake is running",
            needs_settings: bool = True) -> bool:
    """The poll the add-on's operators share: the add-on is registered on the scene, no
    interactive bake is running, and Object or mesh Edit Mode (``action`` ends the hint)."""
    if needs_settings and getattr(context.scene, "radiosity", None) is None:
        return False
    if RADIOSITY_OT_bake._running:
        cls.poll_message_set(running)
        return False
    if context.mode not in {"OBJECT", "EDIT_MESH"}:
        cls.poll_message_set(f"Switch to Object Mode or mesh Edit Mode{action}")
        return False
    return True


class RADIOSITY_OT_bake(bpy.types.Operator):
    """Bake diffuse global illumination (radiosity) into the meshes' color attributes"""

    bl_idname = "radiosity.bake"
    bl_label = "Bake Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(
        name="Mode",
        items=(
            ("AUTO", "Auto", "Interactive with live preview when run from the interface, "
             "blocking otherwise"),
            ("MODAL", "Interactive", "Bake in the background of the interface with a live "
             "preview; Esc cancels"),
            ("BLOCKING", "Blocking", "Bake to completion before returning"),
        ),
        default="AUTO",
        options={"SKIP_SAVE", "HIDDEN"},
    )

    _running = False  # one interactive bake at a time (class level, shared)

    @classmethod
    def poll(cls, context):
        return can_run(cls, context, " to bake", "A radiosity bake is already running")

    # --- blocking ---------------------------------------------------------------------

    def execute(self, context):
        session = BakeSession.from_context(context, show_in_viewport=not bpy.app.background)
        wm = context.window_manager
        interactive = not bpy.app.background and context.window is not None
        if interactive:
            wm.progress_begin(0, 1000)

        def on_progress(s):
            if interactive:
                p = s.progress
                if p is not None:
                    wm.progress_update(int(1000 * max(0.0, min(1.0, p.fraction))))

        try:
            summary = session.run(on_progress, budget_seconds=0.5)
        except BakeCancelled:
            self.report({"WARNING"}, "Radiosity bake cancelled")
            return {"CANCELLED"}
        except Exception as exc:  # noqa: BLE001 - every failure becomes a message
            self.report({"ERROR"}, _format_error(exc))
            return {"CANCELLED"}
        finally:
            if interactive:
                wm.progress_end()
        _report_summary(self, summary, context.scene)
        return {"FINISHED"}

    # --- interactive ------------------------------------------------------------------

    def invoke(self, context, event):
        # No event loop in background mode: the bake has to finish inside this call.
        if self.mode == "BLOCKING" or bpy.app.background or context.window is None:
            return self.execute(context)
        self._session = BakeSession.from_context(context)
        try:
            self._session.start()
        except Exception as exc:  # noqa: BLE001
            self.report({"ERROR"}, _format_error(exc))
            return {"CANCELLED"}
        prefs = addon_preferences(context)
        self._live_preview = prefs.live_preview if prefs is not None else True
        self._pace = Pacing(
            TIMER_INTERVAL,
            STEP_BUDGET,
            prefs.preview_interval if prefs is not None else DEFAULT_PREVIEW_INTERVAL,
        )
        self._workspace = context.workspace
        self._wm = context.window_manager
        self._timer = self._wm.event_timer_add(TIMER_INTERVAL, window=context.window)
        self._wm.progress_begin(0, 1000)
        self._wm.modal_handler_add(self)
        type(self)._running = True
        self._set_status()
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type in {"ESC", "RIGHTMOUSE"} and event.value == "PRESS":
            self._end(cancelled=True)
            self.report({"WARNING"}, "Radiosity bake cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"} if event.type in _NAVIGATION_EVENTS else {"RUNNING_MODAL"}
        session = self._session
        pace = self._pace
        pace.begin(time.perf_counter())
        try:
            done = session.step(pace.budget)
            if done:
                summary = session.finish()
                self._end(cancelled=False)
                _report_summary(self, summary, session.scene)
                return {"FINISHED"}
            now = time.perf_counter()
            if self._live_preview and pace.preview_due(now):
                session.update_preview()
                written = time.perf_counter()
                pace.previewed(written, written - now)
        except Exception as exc:  # noqa: BLE001
            self._end(cancelled=True)
            self.report({"ERROR"}, _format_error(exc))
            return {"CANCELLED"}
        self._set_status()
        pace.end(time.perf_counter())
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        """Called by Blender when the modal bake is aborted from outside (file load,
        window closed)."""
        self._end(cancelled=True)

    def _set_status(self) -> None:
        session = self._session
        try:
            self._workspace.status_text_set(session.status_text())
        except ReferenceError:
            pass
        p = session.progress
        if p is not None:
            self._wm.progress_update(int(1000 * max(0.0, min(1.0, p.fraction))))

    def _end(self, *, cancelled: bool) -> None:
        """Stop the timer, clear status text and progress; restore the scene on cancel."""
        type(self)._running = False
        wm = getattr(self, "_wm", None)
        if getattr(self, "_timer", None) is not None and wm is not None:
            try:
                wm.event_timer_remove(self._timer)
                wm.progress_end()
                self._workspace.status_text_set(None)
            except ReferenceError:  # window or workspace went away (file load, quit)
                pass
            self._timer = None
        if cancelled and getattr(self, "_session", None) is not None:
            self._session.cancel()
        try:
            viewport.tag_redraw(wm)
        except ReferenceError:
            pass


class RADIOSITY_OT_clear(bpy.types.Operator):
    """Remove the baked color attribute (and baked copies) made by Bake Radiosity"""

    bl_idname = "radiosity.clear"
    bl_label = "Clear Radiosity Bake"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return can_run(cls, context, "")

    def execute(self, context):
        from . import copies, scope

        props = context.scene.radiosity
        name = props.attribute_name.strip() or "RadiosityBake"
        guard = EditModeGuard(context.view_layer)
        try:
            objects = scope.collect_objects(
                context.scene, context.view_layer, props.scope, collection=props.collection
            )
            guard.leave()
            removed = copies.clear_bake(objects, name)
            coll = bpy.data.collections.get(props.copies_collection.strip())
            if (removed and coll is not None and coll.library is None and not coll.objects
                    and not coll.children):
                bpy.data.collections.remove(coll)  # the bake made it; now it is empty
        except Exception as exc:  # noqa: BLE001
            guard.restore()
            self.report({"ERROR"}, _format_error(exc))
            return {"CANCELLED"}
        guard.restore()
        if not removed:
            self.report({"INFO"}, f'Nothing to clear: no "{name}" bake in the scope')
            return {"CANCELLED"}
        self.report({"INFO"}, f"Cleared radiosity bake ({removed} item"
                    f"{'s' if removed != 1 else ''})")
        return {"FINISHED"}


def modifiers_to_apply(objects, depsgraph) -> tuple[list, list]:
    """(objects whose modifiers change the topology and whose mesh is theirs alone,
    those among them whose mesh other objects share too): a bake can only put the light
    in place on the first kind once the modifiers are applied."""
    own, shared = [], []
    for obj in objects:
        if obj.type != "MESH" or not any(m.show_render for m in obj.modifiers):
            continue
        evaluated = obj.evaluated_get(depsgraph).data
        if (len(evaluated.loops), len(evaluated.polygons)) == (len(obj.data.loops),
                                                               len(obj.data.polygons)):
            continue  # the same corners: the bake goes in place already
        (own if obj.data.users == 1 and obj.data.library is None else shared).append(obj)
    return own, shared


class RADIOSITY_OT_apply_and_bake(bpy.types.Operator):
    """Apply the modifiers that change the topology of the meshes to bake (so that the
    light goes into them, not into baked copies), then bake. One undo step takes both
    back"""

    bl_idname = "radiosity.apply_and_bake"
    bl_label = "Apply Modifiers, then Bake"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return RADIOSITY_OT_bake.poll(context) and context.mode == "OBJECT"

    def execute(self, context):
        from . import scope

        props = context.scene.radiosity
        objects = scope.collect_objects(context.scene, context.view_layer, props.scope,
                                        collection=props.collection)
        depsgraph = context.evaluated_depsgraph_get()
        own, shared = modifiers_to_apply(objects, depsgraph)
        for obj in own:
            old = obj.data
            mesh = bpy.data.meshes.new_from_object(obj.evaluated_get(depsgraph),
                                                   preserve_all_data_layers=True,
                                                   depsgraph=depsgraph)
            obj.modifiers.clear()
            obj.data = mesh
            name = old.name
            if old.users == 0:
                bpy.data.meshes.remove(old)
            mesh.name = name
        if shared:
            self.report({"WARNING"}, f"{len(shared)} object(s) share their mesh and keep "
                        "their modifiers (they get baked copies): "
                        + ", ".join(o.name for o in shared[:5]))
        if own:
            self.report({"INFO"}, f"Applied the modifiers of {len(own)} object(s): "
                        + ", ".join(o.name for o in own[:5]))
        if context.window is not None and not bpy.app.background:
            return bpy.ops.radiosity.bake("INVOKE_DEFAULT")
        return bpy.ops.radiosity.bake()


CLASSES = (RADIOSITY_OT_bake, RADIOSITY_OT_clear, RADIOSITY_OT_apply_and_bake)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister() -> None:
    RADIOSITY_OT_bake._running = False
    for cls in reversed(CLASSES):
        if cls.is_registered:
            bpy.utils.unregister_class(cls)
