"""One bake over one scene: the piece shared by the modal operator, the blocking operator
and the command line.

Life cycle::

    session = BakeSession.from_context(context)   # or BakeSession(scene, view_layer)
    session.start()              # snapshot, leave Edit Mode, extraction, BakeJob
    while not session.step(0.08):
        session.update_preview()  # temporary attribute "<name>_preview", Solid view
    summary = session.finish()   # final attribute / baked copies, preview removed
    # or, at any point after start():
    session.cancel()             # scene exactly as before start()

``run()`` does the whole thing blocking (background mode, Python, CLI). Any failure inside
``start``/``finish``/``run`` leaves the scene as it was and re-raises; core input problems
arrive as :class:`core.errors.BakeInputError` whose message is meant for an artist.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core.errors import BakeCancelled, BakeInputError
from ..core.settings import BakeSettings
from . import (
    attributes,
    copies,
    extract,
    light_groups,
    memory,
    properties,
    relight,
    report,
    scope,
    viewport,
)
from .properties import DEFAULT_ATTRIBUTE_NAME, DEFAULT_COPIES_COLLECTION

PREVIEW_SUFFIX = "_preview"
# passes written beside the bake (core BakeResult.corner_passes), and their suffixes
PASS_SUFFIXES = {"light": "_Light", "direct": "_Direct", "indirect": "_Indirect",
                 "rays": "_Rays", "ao": "_AO"}
_STAGE_NAMES = {
    "meshing": "Meshing", "refining": "Refining mesh", "direct": "Direct light",
    "shooting": "Shooting", "gathering": "Final gather", "done": "Done",
}


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{max(seconds, 1.0):.0f} s"
    return f"{seconds // 60:.0f} min {seconds % 60:02.0f} s"


@dataclass
class BakeOptions:
    """What to bake and where to put it (the Blender side of the panel)."""

    scope: str = "VISIBLE"
    collection: object = None  # bpy.types.Collection for scope COLLECTION
    output_mode: str = "ATTRIBUTE"  # or "COPIES"
    attribute_name: str = DEFAULT_ATTRIBUTE_NAME
    data_type: str = "FLOAT_COLOR"
    exposure: float = 0.0
    include_lights: bool = True
    include_world: bool = True
    copies_collection: str = DEFAULT_COPIES_COLLECTION
    preview_material: bool = False
    byte_dither: bool = True  # BYTE_COLOR: dithered against banding
    copies_topology: str = "AUTO"  # SOURCE, REFINED, AUTO (refined for Output: Copies)
    passes: tuple = ()  # of PASS_SUFFIXES' keys: more attributes beside the bake
    light_groups: bool = False  # a layer per light group, <Attribute>_LG_<group>

    @property
    def exposure_factor(self) -> float:
        """``exposure`` is in stops; the writers take a linear factor."""
        return 2.0 ** self.exposure

    @classmethod
    def from_props(cls, props) -> BakeOptions:
        return cls(
            scope=props.scope,
            collection=props.collection,
            output_mode=props.output_mode,
            attribute_name=props.attribute_name.strip() or DEFAULT_ATTRIBUTE_NAME,
            data_type=props.data_type,
            exposure=props.exposure,
            include_lights=props.include_lights,
            include_world=props.include_world,
            copies_collection=props.copies_collection.strip() or DEFAULT_COPIES_COLLECTION,
            preview_material=props.preview_material,
            byte_dither=props.byte_dither,
            copies_topology=props.copies_topology,
            passes=tuple(k for k in PASS_SUFFIXES if getattr(props, f"pass_{k}")),
            light_groups=props.light_groups,
        )

    def pass_names(self) -> dict:
        """{pass: attribute name} of the chosen passes (<Attribute>_Light, ...)."""
        from .attributes import fit_name

        return {k: fit_name(self.attribute_name, PASS_SUFFIXES[k]) for k in self.passes}


@dataclass
class BakeSummary:
    """What a finished bake did, for the report, the command line and scripts."""

    objects: int
    elements: int
    shots: int
    seconds: float
    output_mode: str
    attribute_name: str
    written: list = field(default_factory=list)  # meshes written in place, copies made
    warnings: list = field(default_factory=list)  # report.BakeWarning items
    stats: dict = field(default_factory=dict)  # the core's figures (rays, stage seconds)

    def as_dict(self) -> dict:
        """Plain data (JSON-ready): the summary, its warnings as items, the core's stats."""
        out = {k: getattr(self, k) for k in ("objects", "elements", "shots", "seconds",
                                             "output_mode", "attribute_name", "written")}
        out["warnings"] = [w.as_dict() for w in self.warnings]
        out["stats"] = {k: v for k, v in self.stats.items()
                        if isinstance(v, (int, float, str, bool))}
        return out

    def message(self) -> str:
        where = (
            f'attribute "{self.attribute_name}"'
            if self.output_mode == "ATTRIBUTE"
            else f"{len(self.written)} baked copies"
        )
        text = (
            f"Radiosity baked {self.objects} object{'s' if self.objects != 1 else ''} "
            f"into {where} in {self.seconds:.1f} s: {self.elements:,} elements, "
            f"{self.shots:,} shots"
        )
        if self.warnings:
            text += f", {len(self.warnings)} warning{'s' if len(self.warnings) != 1 else ''}"
        return text


@dataclass(frozen=True)
class OutputPlan:
    """Where a bake's result goes, decided once from the extraction and the options."""

    in_place: tuple  # original meshes that hold the result (or, while baking, the preview)
    copies: bool  # some occurrences (all, with Output: Baked Copies) get baked copies
    copies_only_where_needed: bool  # Output: Color Attribute, with some copies needed
    copy_triangles: np.ndarray | None  # (T,) core triangles a refined copy shows
    topology: str  # of the copies: SOURCE (the object's own mesh) or REFINED

    @classmethod
    def of(cls, extraction, options: BakeOptions) -> OutputPlan:
        receiving = extraction.receiving_targets()
        needed = any(t.needs_copy for t in receiving)
        meshes = []
        for t in receiving:
            mesh = None if t.needs_copy else t.mesh()
            if mesh is not None and mesh not in meshes:
                meshes.append(mesh)
        all_copies = options.output_mode == "COPIES"
        topology = options.copies_topology
        if topology == "AUTO":  # copies asked for show the refined mesh; needed ones not
            topology = "REFINED" if all_copies else "SOURCE"
        mask = None
        if all_copies or needed:
            mask = np.zeros(len(extraction.scene.triangles), bool)
            for t in receiving:
                if all_copies or t.needs_copy:
                    mask[t.triangles()] = True
        if topology == "SOURCE":  # (a copy that falls back to refined uses the element
            mask = None           # solution's smooth values there)
        return cls(tuple(meshes), all_copies or needed, needed and not all_copies, mask,
                   topology)


def _target_objects(extraction) -> list:
    """Objects that receive the bake."""
    out = []
    for t in extraction.receiving_targets():
        obj = t.object()
        if obj is not None and obj not in out:
            out.append(obj)
    return out


def _check_name_is_free(plan: OutputPlan, opts: BakeOptions, more: tuple = ()) -> None:
    """Refuse, before solving, an output name (or a pass's) that a mesh already uses for
    something that is not a colour (``position``, a UV map, a weight...), or that Blender
    reserves on the baked copies."""
    name = opts.attribute_name
    if plan.copies and name in copies.COPY_BUILTIN_NAMES:
        raise BakeInputError(f"'{name}' is an attribute Blender keeps on every mesh; choose "
                             "another attribute name")
    if opts.output_mode == "COPIES":
        return
    for mesh in plan.in_place:
        for attr in (name, *opts.pass_names().values(), *more):
            old = mesh.attributes.get(attr)
            if old is not None and old.data_type not in attributes.COLOR_TYPES:
                raise BakeInputError(f"Mesh '{mesh.name}' already has a non-colour attribute "
                                     f"'{attr}' ({old.data_type}); choose another attribute "
                                     "name")


def _is_copy(obj) -> bool:
    return obj.get(copies.COPY_TAG) is not None


class HiddenOriginals:
    """Objects hidden by an earlier Baked Copies bake, made visible again for the
    duration of the extraction and hidden again right after (nothing else changes)."""

    def __init__(self, view_layer):
        self.saved = []
        self.view_layer = view_layer
        self.candidates = [o for o in view_layer.objects
                           if o.get(copies.HIDDEN_TAG) is not None]

    def show(self) -> None:
        for obj in self.candidates:
            prev = obj.get(copies.PREV_HIDE_TAG)
            want = (bool(prev[0]), bool(prev[1])) if prev is not None and len(prev) == 2 else (
                False, False)
            now = (obj.hide_viewport, obj.hide_render)
            if now != want:
                self.saved.append((obj, now))
                obj.hide_viewport, obj.hide_render = want
        if self.saved:
            self.view_layer.update()

    def restore(self) -> None:
        if not self.saved:
            return
        for obj, (hide_viewport, hide_render) in self.saved:
            try:
                obj.hide_viewport, obj.hide_render = hide_viewport, hide_render
            except ReferenceError:
                pass
        self.saved = []
        self.view_layer.update()


class ShownForTheBake:
    """Objects that take part in the bake but are hidden in the viewport (eye icon,
    Disable in Viewports, on them or on a collection above them), made visible while the
    scene is extracted, since the viewport's depsgraph leaves them out, and hidden again
    right after. Nothing else changes."""

    def __init__(self, view_layer):
        self.view_layer = view_layer
        self.saved: list = []  # (owner, property or None for the eye icon, old value)

    def show(self, objects) -> None:
        vl = self.view_layer
        parents = _layer_collections_of(vl.layer_collection)
        for obj in objects:
            if obj.visible_get(view_layer=vl):
                continue
            for lc in parents.get(obj.session_uid, []):
                for owner in (lc, lc.collection):
                    if owner.hide_viewport:
                        self.saved.append((owner, "hide_viewport", True))
                        owner.hide_viewport = False
            if obj.hide_viewport:
                self.saved.append((obj, "hide_viewport", True))
                obj.hide_viewport = False
            if obj.hide_get(view_layer=vl):
                self.saved.append((obj, None, True))
                obj.hide_set(False, view_layer=vl)
        if self.saved:
            vl.update()

    def restore(self) -> None:
        if not self.saved:
            return
        for owner, prop, old in reversed(self.saved):
            try:
                if prop is None:
                    owner.hide_set(old, view_layer=self.view_layer)
                else:
                    setattr(owner, prop, old)
            except (ReferenceError, RuntimeError):
                pass
        self.saved = []
        self.view_layer.update()


def _layer_collections_of(root) -> dict:
    """session_uid of each object -> the layer collections on its paths from ``root``."""
    out: dict = {}

    def walk(lc, path):
        here = path + [lc]
        for obj in lc.collection.objects:
            known = out.setdefault(obj.session_uid, [])
            known.extend(x for x in here if x not in known)
        for child in lc.children:
            if not child.exclude:
                walk(child, here)

    walk(root, [])
    return out


class EditModeGuard:
    """Leaves Edit Mode for the bake (edit data is flushed to the meshes) and goes back
    into it with the same objects, active object and selection afterwards."""

    def __init__(self, view_layer):
        self.view_layer = view_layer
        self.objects = [o for o in view_layer.objects if o.mode == "EDIT"]
        self.active = view_layer.objects.active
        self.left = False

    def leave(self) -> None:
        if not self.objects or self.active is None:
            return
        bpy.ops.object.mode_set(mode="OBJECT")
        self.left = True

    def restore(self) -> None:
        if not self.left:
            return
        self.left = False
        vl = self.view_layer
        try:
            selection = {o.name: o.select_get(view_layer=vl) for o in vl.objects}
            for o in vl.objects:
                o.select_set(o in self.objects, view_layer=vl)
            vl.objects.active = self.active
            bpy.ops.object.mode_set(mode="EDIT")
            for o in vl.objects:
                o.select_set(selection.get(o.name, False), view_layer=vl)
        except (ReferenceError, RuntimeError):
            pass  # objects were removed meanwhile: stay in Object Mode


class BakeSession:
    """Runs one bake of ``scene``/``view_layer`` with core ``settings`` and ``options``."""

    def __init__(
        self,
        scene,
        view_layer=None,
        settings: BakeSettings | None = None,
        options: BakeOptions | None = None,
        *,
        window_manager=None,
        show_in_viewport: bool = True,
        engine_factory=None,
    ):
        """``engine_factory``: the core's ray engines (default: Embree, else Blender's
        BVH; see core.raycast.make_engine)."""
        from ..core.raycast import make_engine

        self.engine_factory = engine_factory or make_engine
        self.scene = scene
        self.view_layer = view_layer or bpy.context.view_layer
        props = getattr(scene, "radiosity", None)
        if settings is None:
            settings = properties.core_settings(props) if props is not None else BakeSettings()
        if options is None:
            options = BakeOptions.from_props(props) if props is not None else BakeOptions()
        if "ao" not in options.passes:
            settings = dataclasses.replace(settings, ao_distance=0.0)  # no rays for it
        elif settings.ao_distance <= 0:  # the world's, as Cycles
            light = getattr(getattr(scene, "world", None), "light_settings", None)
            settings = dataclasses.replace(
                settings, ao_distance=float(getattr(light, "distance", 10.0)) or 10.0)
        self.settings = settings
        self.options = options
        self.window_manager = window_manager or bpy.context.window_manager
        self.show_in_viewport = show_in_viewport

        self.extraction = None
        self.job = None
        self.peak_estimate: int | None = None  # bytes the process will hold at the peak
        self.targets: list = []
        self.meshes: list = []
        self.preview_name: str | None = None
        self._attr_states: dict = {}
        self._shading = None
        self._edit = None
        self._preview_written = False
        self._started_at = 0.0
        # light groups (Options.light_groups): the groups, the scene of each group that
        # emits, solved one after the other; None: one solve of all light
        self.groups: light_groups.Membership | None = None
        self._notes: list = []  # warnings of the session itself
        self._solves: list = []  # group indices, in solving order
        self._solved: list = []  # their BakeResults so far
        self._shots_before = 0
        self.state = "NEW"  # NEW, RUNNING, FINISHED, CANCELLED

    @classmethod
    def from_context(cls, context, **kwargs) -> BakeSession:
        return cls(context.scene, context.view_layer, window_manager=context.window_manager,
                   **kwargs)

    # --- life cycle -------------------------------------------------------------------

    def start(self) -> None:
        """Collect, extract and set up the solver. Raises BakeInputError for a scene that
        cannot be baked; the scene is then unchanged."""
        from ..core.job import BakeJob

        if self.state != "NEW":
            raise RuntimeError("a BakeSession can only be started once")
        opts = self.options
        if opts.scope == "COLLECTION" and opts.collection is None:
            raise BakeInputError("Choose a collection to bake, or change Bake to Visible")
        attributes.check_name(opts.attribute_name)  # before a long solve, not after it
        self._started_at = time.perf_counter()
        self._edit = EditModeGuard(self.view_layer)
        hidden = HiddenOriginals(self.view_layer)
        shown = ShownForTheBake(self.view_layer)
        try:
            # Originals that an earlier "Baked Copies" bake hid are the real scene: show
            # them to the collection and extraction for a moment, and leave every baked
            # copy out of the light simulation.
            hidden.show()
            objects, receivers = self._collect()
            if not receivers:
                raise BakeInputError(self._nothing_to_bake())
            extract.flush_edit_mode(objects)
            self._edit.leave()
            shown.show(objects)
            depsgraph = self.view_layer.depsgraph
            depsgraph.update()
            extraction = extract.extract_scene(
                depsgraph, objects, receivers=receivers,
                include_lights=opts.include_lights, include_world=opts.include_world,
            )
            groups = self._light_groups(extraction, depsgraph)
            shown.restore()
            hidden.restore()
            targets = _target_objects(extraction)
            if not targets:
                raise BakeInputError(self._nothing_to_bake())
            plan = OutputPlan.of(extraction, opts)
            if groups is not None and plan.copy_triangles is not None:
                self._note("Light groups need the light in place or on copies of the "
                           "objects' own mesh (Copy Mesh: Refined Mesh keeps one layer)")
                groups = None
            layer_names = () if groups is None else tuple(
                light_groups.layer_name(opts.attribute_name, g) for g in groups.groups)
            _check_name_is_free(plan, opts, layer_names)
            if groups is not None:
                self._solves = [g for g in range(len(groups.groups))
                                if light_groups.emits(
                                    light_groups.group_scene(extraction.scene, groups, g))]
                if not self._solves:  # nothing emits: the solve says so, as without groups
                    groups = None
            self.groups = groups
            # refined copies show the element mesh's vertices: gather at theirs as well
            job = BakeJob(self._scene_of(0, extraction), self.settings,
                          element_output=plan.copy_triangles,
                          engine_factory=self.engine_factory)
        except BaseException:
            shown.restore()
            hidden.restore()
            self._edit.restore()
            self.groups = None
            raise
        self.extraction = extraction
        self.targets = targets
        self.plan = plan
        self.meshes = list(plan.in_place)
        self._attr_states = {m.name: viewport.MeshAttributeState.take(m) for m in self.meshes}
        self.preview_name = self._free_preview_name()
        if self.show_in_viewport:
            self._shading = viewport.ShadingSnapshot.take(
                list(viewport.view3d_spaces(self.window_manager))
            )
        self.job = job
        now = memory.resident_bytes()
        # what the process will hold at the bake's peak: now, plus what the solve adds
        self.peak_estimate = None if now is None else now + job.estimated_bytes
        self.state = "RUNNING"

    def step(self, budget_seconds: float) -> bool:
        """Advance the solve by about ``budget_seconds``; True once it has finished (with
        light groups: every group's solve, one after the other)."""
        from ..core.job import BakeJob

        self._require("RUNNING")
        end = time.perf_counter() + budget_seconds
        while True:
            if not self.job.step(max(end - time.perf_counter(), 0.0)):
                return False
            if len(self._solved) + 1 >= max(len(self._solves), 1):
                return True
            result = self.job.result()
            self._solved.append(result)
            self._shots_before += int(result.stats.get("shots", 0))
            self._close_job()
            self.job = BakeJob(self._scene_of(len(self._solved)), self.settings,
                               element_output=self.plan.copy_triangles,
                               engine_factory=self.engine_factory)
            if time.perf_counter() >= end:
                return False

    @property
    def progress(self):
        if self.job is None:
            return None
        p = self.job.progress
        n = len(self._solves)
        if n <= 1:
            return p
        i = len(self._solved)  # whole solves done: the fraction only grows
        return dataclasses.replace(
            p, fraction=(i + p.fraction) / n, shots=self._shots_before + p.shots,
            remaining=p.remaining if i == n - 1 else None)

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self._started_at if self._started_at else 0.0

    def status_text(self) -> str:
        p = self.progress
        if p is None:
            return "Radiosity: preparing…"
        stage = _STAGE_NAMES.get(p.stage, str(p.stage).capitalize())
        left = f" · about {_duration(p.remaining)} left" if p.remaining is not None else ""
        mem = f" · ≈{memory.format_bytes(self.peak_estimate)}" if self.peak_estimate else ""
        return (
            f"Radiosity: {100.0 * p.fraction:.0f}% · {stage}{left} · {p.shots:,} shots · "
            f"unshot {100.0 * p.unshot_fraction:.2f}%{mem} · {self.elapsed:.1f} s · "
            "Esc to cancel"
        )

    def update_preview(self) -> None:
        """Write the partial solution into the temporary preview attribute and show it."""
        self._require("RUNNING")
        corners = self.job.preview_corners()
        for done in self._solved:
            corners = corners + done.corner_radiance
        attributes.write_corner_colors(
            self.extraction, corners, name=self.preview_name, data_type="FLOAT_COLOR",
            exposure=self.options.exposure_factor, warnings=[],  # warned once, at the end
        )
        for mesh in self.meshes:
            viewport.set_active_color(mesh, self.preview_name, render=False)
            mesh.update()
        if self.show_in_viewport and not self._preview_written:
            viewport.show_attribute_in_spaces(list(viewport.view3d_spaces(self.window_manager)))
        self._preview_written = True
        if self.show_in_viewport:
            viewport.tag_redraw(self.window_manager)

    def cancel(self) -> None:
        """Undo everything since start(): preview attributes, active attributes, viewport
        shading, Edit Mode."""
        if self.state != "RUNNING":
            return
        self.state = "CANCELLED"
        self._close_job()
        try:
            self._remove_preview()
            for mesh in self.meshes:
                state = self._attr_states.get(mesh.name)
                if state is not None:
                    state.restore(mesh)
        except ReferenceError:  # the file was replaced meanwhile: nothing left to restore
            return
        if self._shading is not None:
            self._shading.restore()
            try:
                viewport.tag_redraw(self.window_manager)
            except ReferenceError:
                pass
        self._edit.restore()

    def finish(self) -> BakeSummary:
        """Write the final result (attribute or baked copies) and show it."""
        self._require("RUNNING")
        opts = self.options
        name = opts.attribute_name
        warnings = list(self.extraction.warnings) + self._notes
        backups = []  # attributes the new bake replaced, kept until everything is written
        pass_backups: list = []  # (attribute, its backups) per pass
        try:
            result, layers = self._results()
            if result.stats.get("ray_engine") not in (None, "embree"):
                report.warn(warnings, report.ENGINE, "",
                            "Embree (embreex) is not available: rays were cast by Blender's "
                            "BVH one at a time, many times slower; install the extension "
                            "from its zip for this platform")
            self._remove_preview()
            for mesh in self.meshes:
                self._attr_states[mesh.name].restore(mesh)
            if opts.output_mode == "COPIES":
                made = copies.write_baked_copies(
                    self.extraction, result, name=name,
                    collection_name=opts.copies_collection, exposure=opts.exposure_factor,
                    scene=self.scene, warnings=warnings, topology=self.plan.topology,
                )
                written = [o.name for o in made]
                if opts.passes:
                    report.warn(warnings, report.COPY, "",
                                "Passes are written in place only: baked copies carry the "
                                "combined light (set Output to Color Attribute for passes)")
            else:
                # Copies of an earlier Baked Copies bake of these objects go: the
                # attribute on the originals replaces them (and they are shown again).
                copy_tag, source_tag = copies.COPY_TAG, copies.SOURCE_TAG
                sources = {t.name for t in self.targets}
                old = [o.name for o in bpy.data.objects
                       if o.get(copy_tag) == name and o.get(source_tag) in sources]
                in_place_warnings = []
                written = list(attributes.write_corner_colors(
                    self.extraction, result.corner_radiance, name=name,
                    data_type=opts.data_type, exposure=opts.exposure_factor,
                    warnings=in_place_warnings, backups=backups, dither=opts.byte_dither,
                ))
                for key, attr in opts.pass_names().items():
                    pass_backups.append((attr, []))
                    attributes.write_corner_colors(
                        self.extraction, result.corner_passes[key], name=attr,
                        data_type=opts.data_type,
                        exposure=1.0 if key == "ao" else opts.exposure_factor,
                        warnings=[], backups=pass_backups[-1][1], dither=opts.byte_dither,
                    )
                for _group, attr, corners in layers:  # float: Relight mixes them
                    pass_backups.append((attr, []))
                    attributes.write_corner_colors(
                        self.extraction, corners, name=attr, data_type="FLOAT_COLOR",
                        exposure=opts.exposure_factor, warnings=[],
                        backups=pass_backups[-1][1],
                    )
                # Instances, topology-changing modifiers, shared meshes: baked copies.
                made = []
                if self.plan.copies_only_where_needed:
                    made = copies.write_baked_copies(
                        self.extraction, result, name=name,
                        collection_name=opts.copies_collection,
                        exposure=opts.exposure_factor, only_needs_copy=True,
                        scene=self.scene, warnings=warnings, topology=self.plan.topology,
                    )
                    # they are made: what the in-place writer said of them no longer holds
                    in_place_warnings = [w for w in in_place_warnings if w.kind != report.COPY]
                    written += [o.name for o in made]
                warnings += in_place_warnings
                # (by name: making the new copies may already have replaced some)
                old = [o for o in map(bpy.data.objects.get, old)
                       if o is not None and o.get(copy_tag) == name and o not in made]
                if old:
                    copies.clear_bake(old, name)
                for mesh in self.meshes:
                    if mesh.color_attributes.get(name) is not None:
                        viewport.set_active_color(mesh, name, render=False)
                        mesh.update()
            if made and opts.preview_material and opts.output_mode == "COPIES":
                viewport.assign_preview_material(made, name)
        except BaseException:
            try:
                for attr, kept in reversed(pass_backups):
                    attributes.rollback_backups(kept, attr)
                attributes.rollback_backups(backups, name)
            except ReferenceError:
                pass
            self.cancel()
            raise
        attributes.commit_backups(backups)
        for _attr, kept in pass_backups:
            attributes.commit_backups(kept)
        if opts.output_mode == "ATTRIBUTE":
            self._keep_layers([(g, attr) for g, attr, _ in layers])
        self.state = "FINISHED"
        self._close_job()
        if self.show_in_viewport:
            viewport.show_attribute_in_spaces(list(viewport.view3d_spaces(self.window_manager)))
            viewport.tag_redraw(self.window_manager)
        self._edit.restore()
        p = self.progress
        return BakeSummary(
            objects=len(self.targets),
            elements=int(len(result.element_triangles)),
            shots=int(p.shots) if p is not None else int(result.stats.get("shots", 0)),
            seconds=self.elapsed,
            output_mode=opts.output_mode,
            attribute_name=opts.attribute_name,
            written=written,
            warnings=warnings,
            stats=dict(result.stats, estimated_peak_bytes=self.peak_estimate,
                       peak_bytes=memory.peak_bytes()),
        )

    def run(self, progress_callback=None, budget_seconds: float = 0.25) -> BakeSummary:
        """Blocking bake. ``progress_callback(session)`` is called after each slice;
        returning False cancels (the scene is restored and BakeCancelled raised)."""
        if self.state == "NEW":
            self.start()
        try:
            while not self.step(budget_seconds):
                if progress_callback is not None and progress_callback(self) is False:
                    raise BakeCancelled("cancelled")
            if progress_callback is not None:
                progress_callback(self)
        except BaseException:
            self.cancel()
            raise
        return self.finish()

    # --- helpers ----------------------------------------------------------------------

    def _note(self, text: str) -> None:
        report.warn(self._notes, report.LIGHT_GROUPS, "", text)

    def _light_groups(self, extraction, depsgraph) -> light_groups.Membership | None:
        """The light groups to bake a layer each of, or None (with a note why not)."""
        opts = self.options
        if not opts.light_groups:
            return None
        if opts.output_mode == "COPIES":
            self._note("Light group layers are written in place only: baked copies carry "
                       "all the light (set Output to Color Attribute for layers)")
            return None
        if not light_groups.view_layer_groups(self.view_layer):
            self._note("Light Groups is on, but the view layer has no light groups (View "
                       "Layer ▸ Light Groups): baked without layers")
            return None
        return light_groups.membership(
            extraction, depsgraph, self.view_layer, self.scene.world,
            include_lights=opts.include_lights, include_world=opts.include_world)

    def _scene_of(self, i: int, extraction=None):
        """The core input of solve ``i``: one light group's light, or all light."""
        scene = (extraction or self.extraction).scene
        if self.groups is None:
            return scene
        return light_groups.group_scene(scene, self.groups, self._solves[i])

    def _results(self) -> tuple:
        """(the result with all light, [(group, layer attribute, corner radiance)]): with
        light groups the all-light corners are the sum of the groups' (radiosity is
        linear in emission), as are the Light, Direct and Indirect passes; AO and Rays are
        the first solve's."""
        last = self.job.result()
        if self.groups is None:
            return last, []
        results = self._solved + [last]
        by_group = dict(zip(self._solves, results, strict=True))
        shape = last.corner_radiance.shape
        layers = [(group, light_groups.layer_name(self.options.attribute_name, group),
                   by_group[g].corner_radiance if g in by_group else np.zeros(shape))
                  for g, group in enumerate(self.groups.groups)]
        passes = dict(results[0].corner_passes)
        for key in ("light", "direct", "indirect"):
            if key in passes:
                passes[key] = sum(r.corner_passes[key] for r in results)
        stats = dict(last.stats, light_group_solves=len(results))
        for key in ("shots", "rays", "seconds"):
            if key in stats:
                stats[key] = sum(r.stats.get(key, 0) for r in results)
        return dataclasses.replace(
            last, corner_radiance=sum(r.corner_radiance for r in results),
            corner_passes=passes, stats=stats), layers

    def _keep_layers(self, layers: list) -> None:
        """After an in-place bake: drop the meshes' light group layers of an earlier bake
        of this attribute that this one did not write (they no longer add up to it), hand
        the new ones to Relight, and write the output as their exact sum, as Relight at
        strength 1 does."""
        name = self.options.attribute_name
        prefix = light_groups.layer_name(name, "")
        keep = {attr for _g, attr in layers}
        for mesh in self.meshes:
            try:
                stale = [a.name for a in mesh.attributes
                         if a.name.startswith(prefix) and a.name not in keep]
                for attr in stale:
                    mesh.attributes.remove(mesh.attributes[attr])
            except ReferenceError:
                continue
        props = getattr(self.scene, "radiosity", None)
        if props is None:
            return
        if layers:
            relight.set_groups(self.scene, name, layers)
            relight.apply(self.scene)
        elif props.relight_attribute == name:
            relight.set_groups(self.scene, "", [])
        else:
            relight.invalidate()

    def _require(self, state: str) -> None:
        if self.state != state:
            raise RuntimeError(f"bake session is {self.state}, expected {state}")

    def _nothing_to_bake(self) -> str:
        scope = self.options.scope
        if scope == "SELECTED":
            return "Nothing to bake: select the meshes to bake (Bake: Selected)"
        if scope == "COLLECTION":
            name = getattr(self.options.collection, "name", "?")
            return (f"Nothing to bake: collection '{name}' has no mesh in this view layer "
                    "that receives the bake")
        return ("Nothing to bake: no visible, renderable mesh receives the bake (check "
                "Receives Bake in Object ▸ Radiosity)")

    def _collect(self):
        """(objects in the light simulation, objects that receive the bake). Every scope
        bakes in the light of what a render shows: objects enabled for rendering cast
        shadows and bounce light even when hidden in the viewport; the scope chooses
        only who receives. Baked copies are never part of a bake (their originals are)."""
        opts = self.options
        receivers = [o for o in scope.collect_objects(
            self.scene, self.view_layer, opts.scope, collection=opts.collection
        ) if not _is_copy(o)]
        held = {o.session_uid for o in scope.holdouts(self.view_layer, receivers)}
        for o in receivers:
            if o.session_uid in held:
                report.warn(self._notes, report.SKIPPED, o.name,
                            f"{o.name}: a holdout, which renders (and Cycles bakes) black: "
                            "it casts shadows and bounces light but is not baked")
        receivers = [o for o in receivers if o.session_uid not in held]
        objects = [o for o in scope.rendered_objects(self.view_layer) if not _is_copy(o)]
        seen = {o.session_uid for o in objects}
        objects += [o for o in receivers if o.session_uid not in seen]
        return objects, receivers

    def _close_job(self) -> None:
        if self.job is not None:
            try:
                self.job.close()
            except Exception:  # noqa: BLE001 - releasing ray-tracing memory only
                pass

    def _free_preview_name(self) -> str:
        taken = set()
        for state in self._attr_states.values():
            taken.update(state.names)
        from .attributes import fit_name

        base = self.options.attribute_name
        name, i = fit_name(base, PREVIEW_SUFFIX), 1
        while name in taken or name == base:
            name = fit_name(base, f"{PREVIEW_SUFFIX}.{i:03d}")
            i += 1
        return name

    def _remove_preview(self) -> None:
        if not self.preview_name:
            return
        for mesh in self.meshes:
            state = self._attr_states.get(mesh.name)
            if state is not None and self.preview_name in state.names:
                continue  # existed before the bake: never ours
            attr = mesh.attributes.get(self.preview_name)
            if attr is not None:
                mesh.attributes.remove(attr)
                mesh.update()
