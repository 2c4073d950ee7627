"""File ▸ Export ▸ Radiosity Bake glTF (.glb) and FBX (.fbx): the bake as the vertex
colour (glTF COLOR_0, the first FBX colour layer), ready for a game engine.

glTF vertex colours are linear like the bake but limited to [0, 1] (Blender's exporter
stores them as normalised integers and clips, or in 4.2 wraps, anything above), while the
bake is HDR. FBX stores doubles, but engines import its vertex colours as 8-bit values, so
both take the same encodings. **Overbright** picks how the light above 1 travels:

- ``CLAMP``: ``min(value, 1)``; nothing to decode.
- ``SCALE``: every colour divided by one factor ``s`` (the brightest channel of the file
  becomes 1); ``s`` is the custom property ``radiosity_color_scale`` of each exported
  object (glTF: the node's ``extras``; FBX: a user property of the model) and the engine
  multiplies the colour's rgb by it.
- ``RGBM``: ``colour = (rgb / (m·8), m)`` with ``m = max(rgb) / 8`` clamped to
  [1/255, 1] and rounded up to a multiple of 1/255 (exact in 8 bits); the engine decodes
  ``rgb · a · 8`` (light above 8 is clipped).

Only what holds the bake is exported: meshes with the attribute in place and baked copies,
never the originals a baked-copies bake hid. The scene is put back exactly afterwards,
also when the export fails, and a failed export leaves no file behind. The two operators
share that flow (``_BakeExport``); each brings its exporter, its options and the check
of the file it wrote.
"""

from __future__ import annotations

import json
import os
import struct
import uuid
from dataclasses import dataclass, field

import bpy
import numpy as np
from bpy.props import EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from . import copies, viewport
from .attributes import fit_name
from .extract import is_read_only
from .operators import can_run
from .session import EditModeGuard

SCALE_PROPERTY = "radiosity_color_scale"  # on every exported object in SCALE mode
RGBM_RANGE = 8.0
_ENCODED_SUFFIX = ".radiosity_export"  # the temporary encoded attribute
_ASIDE_SUFFIX = ".radiosity_aside"  # an attribute renamed out of the way (see _Plan)
_UNSET = object()



def overbright_items(where: str) -> tuple:
    """The Overbright choices; ``where`` says where SCALE's factor is in the file."""
    return (
        ("CLAMP", "Clamp", "Clip the light to 0…1: what is brighter than 1 is lost"),
        ("SCALE", "Scale", "Divide every color by one factor so that the brightest is 1; "
         f"the factor is {where} as radiosity_color_scale (multiply it back)"),
        ("RGBM", "RGBM", "RGB divided by a multiplier kept in alpha: decode rgb × a × 8 "
         "(range up to 8)"),
    )


OVERBRIGHT_ITEMS = overbright_items("in each node's extras")
FBX_OVERBRIGHT_ITEMS = overbright_items("a user property of each exported object")


class ExportError(Exception):
    """A problem with the scene or the file, reported as it is (no traceback)."""


# --- encoding (numpy only) ----------------------------------------------------------------


def encode_clamp(rgba: np.ndarray) -> np.ndarray:
    """``rgba`` (N, 4) clipped to [0, 1]."""
    return np.clip(rgba, 0.0, 1.0).astype(np.float32)


def scale_factor(arrays: list[np.ndarray]) -> float:
    """The brightest RGB channel of all ``arrays`` ((N, 4) each): dividing by it maps the
    brightest to 1. 1.0 when everything is black."""
    peak = max((float(a[:, :3].max()) for a in arrays if len(a)), default=0.0)
    return peak if peak > 0.0 else 1.0


def encode_scale(rgba: np.ndarray, factor: float) -> np.ndarray:
    """RGB divided by ``factor`` (alpha kept), clipped to [0, 1]."""
    out = np.asarray(rgba, dtype=np.float64).copy()
    out[:, :3] /= factor
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def encode_rgbm(rgba: np.ndarray, value_range: float = RGBM_RANGE) -> np.ndarray:
    """RGBM: ``(rgb / (m·range), m)``, ``m`` = max(rgb)/range in [1/255, 1] rounded up to a
    multiple of 1/255 so that an 8-bit alpha holds it exactly. Decode: rgb · a · range."""
    rgb = np.clip(np.asarray(rgba, dtype=np.float64)[:, :3], 0.0, None)
    m = np.clip(rgb.max(axis=1) / value_range, 1.0 / 255.0, 1.0)
    m = np.ceil(m * 255.0) / 255.0
    out = np.empty((len(rgb), 4), dtype=np.float64)
    out[:, :3] = np.clip(rgb / (m * value_range)[:, None], 0.0, 1.0)
    out[:, 3] = m
    return out.astype(np.float32)


def decode_rgbm(rgba: np.ndarray, value_range: float = RGBM_RANGE) -> np.ndarray:
    """Linear RGB of RGBM-encoded ``rgba`` (N, 4)."""
    rgba = np.asarray(rgba, dtype=np.float64)
    return rgba[:, :3] * rgba[:, 3:4] * value_range


# --- the glTF exporter ----------------------------------------------------------------------


def _operator_properties(operator: str, addon: str, what: str) -> dict:
    """The options (id -> RNA property) of ``bpy.ops.export_scene.<operator>``, a bundled
    add-on's exporter; the add-on is enabled when it is off, e.g. in the bpy module."""
    try:
        rna = getattr(bpy.ops.export_scene, operator).get_rna_type()
    except Exception:  # noqa: BLE001 - not registered: try to enable it
        import addon_utils

        try:
            addon_utils.enable(addon, default_set=False)
            rna = getattr(bpy.ops.export_scene, operator).get_rna_type()
        except Exception as exc:  # noqa: BLE001
            raise ExportError(f"The {what} is not available in this Blender") from exc
    return {p.identifier: p for p in rna.properties}


def exporter_properties() -> dict:
    """The options of ``bpy.ops.export_scene.gltf`` (id -> RNA property)."""
    return _operator_properties("gltf", "io_scene_gltf2",
                                "glTF exporter (the bundled glTF 2.0 add-on)")


def _enum_ids(prop) -> set:
    return {item.identifier for item in prop.enum_items}


def has_name_mode(props: dict) -> bool:
    """True when the exporter can be told which colour attribute to export by name."""
    vc = props.get("export_vertex_color")
    return vc is not None and "NAME" in _enum_ids(vc)


def exporter_options(props: dict, *, filepath: str, color_name: str,
                     extras: bool) -> dict:
    """Keyword arguments for ``bpy.ops.export_scene.gltf``: a .glb of the selection whose
    COLOR_0 is ``color_name`` (also the active and default colour attribute), no other
    colour sets. Only options this Blender's exporter has are passed; they differ:

    - 4.5+: ``export_vertex_color='NAME'`` + ``export_vertex_color_name``. 'ACTIVE' loses
      to a material that reads a colour attribute by name (4.2-5.0), 'NAME' does not.
    - 4.2: no 'NAME': ``export_vertex_color='ACTIVE'`` (the default colour attribute); a
      material that reads another one by name is handled by renaming (see ``_Plan``);
      what it then writes is checked afterwards (``check_color_0``).
    - 4.2+: ``export_all_vertex_colors=False`` (else every colour attribute ships as
      COLOR_1, ... and the raw HDR one is clipped, or wrapped around in 4.2) and
      ``export_active_vertex_color_when_no_material=True`` (COLOR_0 without a material).
    - Older exporters: ``export_colors=True``.
    """
    options = {"filepath": filepath, "use_selection": True}
    if "export_format" in props:
        options["export_format"] = "GLB"
    vc = props.get("export_vertex_color")
    if vc is not None:
        if has_name_mode(props) and "export_vertex_color_name" in props:
            options["export_vertex_color"] = "NAME"
            options["export_vertex_color_name"] = color_name
        elif "ACTIVE" in _enum_ids(vc):
            options["export_vertex_color"] = "ACTIVE"
    if "export_all_vertex_colors" in props:
        options["export_all_vertex_colors"] = False
    if "export_active_vertex_color_when_no_material" in props:
        options["export_active_vertex_color_when_no_material"] = True
    if "export_colors" in props:
        options["export_colors"] = True
    if extras and "export_extras" in props:
        options["export_extras"] = True
    return options


def _run_exporter(**options) -> set:
    """The exporter call (one place, so that tests can make it fail)."""
    return bpy.ops.export_scene.gltf(**options)


def color_0_types(path: str) -> dict:
    """Mesh name -> the accessor types ('VEC3', 'VEC4') of COLOR_0 in its primitives
    (None where a primitive has none), read from the JSON chunk of a .glb."""
    try:
        with open(path, "rb") as f:
            magic, _version, _length, size, kind = struct.unpack("<4sIII4s", f.read(20))
            if magic != b"glTF" or kind != b"JSON":
                raise ValueError("not a glTF binary")
            doc = json.loads(f.read(size))
        types: dict = {}
        for mesh in doc.get("meshes", []):
            for prim in mesh.get("primitives", []):
                index = prim.get("attributes", {}).get("COLOR_0")
                kind = None if index is None else doc["accessors"][index].get("type")
                types.setdefault(mesh.get("name", "?"), []).append(kind)
    except (struct.error, ValueError, KeyError, IndexError, TypeError) as exc:
        raise ExportError(f"glTF export failed: the file written is not readable ({exc})") from exc
    return types


def check_color_0(path: str, mode: str) -> None:
    """The written file has COLOR_0 everywhere, with alpha where RGBM keeps its multiplier:
    the exporter decides this from the materials, differently in each version."""
    types = color_0_types(path)
    missing = sorted(m for m, kinds in types.items() if None in kinds)
    if missing:
        raise ExportError(f"The glTF exporter wrote no COLOR_0 for {', '.join(missing[:5])}: "
                          "this Blender's exporter follows what their materials read; let "
                          "them read the bake or the active color attribute")
    no_alpha = sorted(m for m, kinds in types.items() if any(k != "VEC4" for k in kinds))
    if mode == "RGBM" and no_alpha:
        raise ExportError(
            f"This Blender's glTF exporter leaves out COLOR_0's alpha for "
            f"{', '.join(no_alpha[:5])} (an opaque material reads the color attribute by "
            "name into Base Color) and RGBM keeps its multiplier there: choose Scale, or "
            "export from Blender 4.5 or newer")


def _exporter_message(exc: BaseException) -> str:
    """One line out of the exporter's error (its RuntimeError may carry a traceback)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    if not lines:
        return type(exc).__name__
    line = lines[-1] if any("Traceback" in ln for ln in lines) else lines[0]
    return line.removeprefix("Error:").strip() or type(exc).__name__


# --- the FBX exporter -----------------------------------------------------------------------


def fbx_exporter_properties() -> dict:
    """The options of ``bpy.ops.export_scene.fbx`` (id -> RNA property)."""
    return _operator_properties("fbx", "io_scene_fbx", "FBX exporter (the bundled FBX add-on)")


def fbx_exporter_options(props: dict, *, filepath: str, extras: bool) -> dict:
    """Keyword arguments for ``bpy.ops.export_scene.fbx``: the selected meshes, whose first
    colour layer is their active colour attribute, in linear values. Only options this
    Blender's exporter has are passed (4.2-5.3 have the same):

    - ``colors_type='LINEAR'``: the floats as Blender holds them, not sRGB-encoded (the
      exporter writes doubles: no clipping, no rounding). Without it: refused.
    - ``prioritize_active_color=True``: the active colour attribute becomes layer 0 (else
      the first in the mesh's order); every other colour attribute follows as a further
      layer, the exporter cannot leave them out. What it wrote is checked afterwards
      (``check_fbx_colors``).
    - ``use_mesh_modifiers=False``: the bake is per corner of the mesh itself (as glTF's
      default ``export_apply=False``).
    - ``use_custom_props`` with ``extras`` (SCALE): the objects' custom properties, so
      ``radiosity_color_scale``, become user properties of their FBX models (a double).
      Unity hands them to ``AssetPostprocessor.OnPostprocessGameObjectWithUserProperties
      (go, names, values)``; Unreal keeps them as the imported asset's metadata with
      *Import Meta Data* on; Blender's importer makes them custom properties again.
    """
    colors = props.get("colors_type")
    if colors is None or "LINEAR" not in _enum_ids(colors):
        raise ExportError("This Blender's FBX exporter cannot write linear vertex colors "
                          "(no Colors ▸ Linear option): export glTF instead")
    options = {"filepath": filepath, "use_selection": True, "colors_type": "LINEAR"}
    if "prioritize_active_color" in props:
        options["prioritize_active_color"] = True
    if "use_mesh_modifiers" in props:
        options["use_mesh_modifiers"] = False
    if extras and "use_custom_props" in props:
        options["use_custom_props"] = True
    return options


def _run_fbx_exporter(**options) -> set:
    """The FBX exporter call (one place, so that tests can make it fail)."""
    return bpy.ops.export_scene.fbx(**options)


def fbx_first_colors(path: str) -> dict:
    """Geometry name -> the name of its colour layer 0 (None without colour layers), read
    with the FBX add-on's own parser."""
    try:
        from io_scene_fbx import parse_fbx

        root, _version = parse_fbx.parse(path)
        layers: dict = {}
        for objects in (e for e in root.elems if e.id == b"Objects"):
            for geom in (e for e in objects.elems if e.id == b"Geometry"):
                if len(geom.props) < 3 or geom.props[2] != b"Mesh":
                    continue
                mesh_name = geom.props[1].split(b"\x00\x01")[0].decode("utf-8", "replace")
                first = None
                for layer in (e for e in geom.elems if e.id == b"LayerElementColor"):
                    if layer.props and layer.props[0] == 0:
                        names = [e.props[0] for e in layer.elems if e.id == b"Name"]
                        first = names[0].decode("utf-8", "replace") if names else ""
                layers[mesh_name] = first
    except ImportError:
        return {}  # no parser to check with: the exporter's word is all there is
    except Exception as exc:  # noqa: BLE001 - any parse failure means an unreadable file
        raise ExportError(f"FBX export failed: the file written is not readable ({exc})") from exc
    return layers


def check_fbx_colors(path: str, color_names: set) -> None:
    """Every mesh of the written file has one of ``color_names`` as colour layer 0."""
    wrong = sorted(m for m, first in fbx_first_colors(path).items() if first not in color_names)
    if wrong:
        raise ExportError(f"The FBX exporter did not write the bake as the first color layer "
                          f"of {', '.join(wrong[:5])} (this Blender's exporter cannot be told "
                          "which one comes first): export glTF instead")


# --- what to export -------------------------------------------------------------------------


def holds_bake(obj, name: str) -> bool:
    """A mesh object whose mesh has the colour attribute ``name``, or a baked copy of the
    bake ``name``; never an original that a baked-copies bake hid."""
    if obj.type != "MESH" or obj.data is None or obj.get(copies.HIDDEN_TAG) == name:
        return False
    return obj.data.color_attributes.get(name) is not None


def bake_holders(view_layer, name: str) -> tuple[list, list]:
    """(objects to export, objects that hold the bake but are hidden and so left out)."""
    shown, hidden = [], []
    for obj in view_layer.objects:
        if holds_bake(obj, name):
            (shown if obj.visible_get(view_layer=view_layer) else hidden).append(obj)
    return shown, hidden


def corner_colors(mesh, name: str) -> np.ndarray:
    """The colour attribute ``name`` per corner, (loops, 4) float32, linear (also for byte
    colours: ``.color`` converts them)."""
    attr = mesh.color_attributes[name]
    values = np.empty(len(attr.data) * 4, dtype=np.float32)
    attr.data.foreach_get("color", values)
    values = values.reshape(-1, 4)
    if attr.domain == "POINT":
        loop_vertex = np.empty(len(mesh.loops), dtype=np.int64)
        mesh.loops.foreach_get("vertex_index", loop_vertex)
        values = values[loop_vertex]
    return values


def _node_trees(tree, seen=None):
    seen = set() if seen is None else seen
    if tree is None or tree.as_pointer() in seen:
        return
    seen.add(tree.as_pointer())
    yield tree
    for node in tree.nodes:
        if node.type == "GROUP":
            yield from _node_trees(node.node_tree, seen)


def material_color_names(objects, mesh) -> set:
    """Colour attributes that the materials of ``objects`` (users of ``mesh``) read by name
    through Color Attribute (or Attribute) nodes."""
    names = set()
    for obj in objects:
        for slot in obj.material_slots:
            mat = slot.material
            for tree in _node_trees(mat.node_tree if mat is not None else None):
                for node in tree.nodes:
                    if node.type == "VERTEX_COLOR" and node.layer_name:
                        names.add(node.layer_name)
                    elif (node.type == "ATTRIBUTE" and node.attribute_type == "GEOMETRY"
                          and mesh.color_attributes.get(node.attribute_name) is not None):
                        names.add(node.attribute_name)
    return names


@dataclass
class _Plan:
    """One mesh: its values, what COLOR_0 is made from, and how to undo it.

    ``color_name`` is the attribute the exporter gets: ``name`` itself (CLAMP with nothing
    out of range) or a new encoded one. Without the glTF exporter's 'NAME' mode (4.2) a
    material that reads an attribute by name makes the exporter take that one, so the
    encoded attribute then gets that name and the one holding it is renamed aside
    meanwhile; for FBX the encoded one always takes the bake's name that way."""

    mesh: object
    objects: list
    values: np.ndarray
    state: viewport.MeshAttributeState
    color_name: str = ""
    itself: bool = False  # COLOR_0 is the attribute ``name`` as it is (CLAMP, in range)
    created: bool = False
    aside: tuple | None = None  # (temporary name, original name) of a renamed attribute
    props: list = field(default_factory=list)


def _free_name(meshes, base: str, suffix: str) -> str:
    """``base + suffix`` (numbered if needed) that no mesh of ``meshes`` uses yet."""
    candidate, n = fit_name(base, suffix), 1
    while any(m.attributes.get(candidate) is not None for m in meshes):
        candidate = fit_name(base, f"{suffix}.{n:03d}")
        n += 1
    return candidate


def _restore(plans: list, errors: list) -> None:
    for plan in reversed(plans):
        mesh = plan.mesh
        try:
            if plan.created:
                attr = mesh.attributes.get(plan.color_name)
                if attr is not None:
                    mesh.attributes.remove(attr)
                plan.created = False
            if plan.aside is not None:
                mesh.attributes[plan.aside[0]].name = plan.aside[1]
                plan.aside = None
            plan.state.restore(mesh)
            mesh.update()
        except Exception as exc:  # noqa: BLE001 - restore the rest, then report
            errors.append(f"mesh '{mesh.name}': {exc}")


# --- the operators ---------------------------------------------------------------------------


class _BakeExport(ExportHelper):
    """The flow both operators share: find the holders, encode, select, run the exporter
    into a temporary file, check it, move it over the target, always restore. A subclass
    brings the format: ``format_name``, ``channel`` (where the bake goes, for messages),
    ``filename_ext`` and the hooks ``_exporter_properties``, ``_name_colors``,
    ``_options``, ``_run`` and ``_check_file``."""

    format_name = ""
    channel = ""

    attribute: StringProperty(
        name="Attribute",
        description="Color attribute that holds the bake, shipped as the vertex color "
        "(empty: the scene's Radiosity Bake attribute)",
        default="", maxlen=63,
    )

    @classmethod
    def poll(cls, context):
        return can_run(cls, context, " to export", needs_settings=False)

    def invoke(self, context, event):
        if not self.attribute:
            self.attribute = self._scene_attribute(context)
        return ExportHelper.invoke(self, context, event)

    @staticmethod
    def _scene_attribute(context) -> str:
        props = getattr(context.scene, "radiosity", None)
        name = props.attribute_name.strip() if props is not None else ""
        return name or "RadiosityBake"

    def execute(self, context):
        name = self.attribute.strip() or self._scene_attribute(context)
        guard = EditModeGuard(context.view_layer)
        try:
            guard.leave()  # edits are flushed to the meshes the exporter reads
            count = self._export(context, name)
        except ExportError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        except Exception as exc:  # noqa: BLE001 - every failure becomes a message
            self.report({"ERROR"}, f"{self.format_name} export failed: "
                        f"{type(exc).__name__}: {exc}")
            return {"CANCELLED"}
        finally:
            guard.restore()
        self.report({"INFO"}, f'Exported {count} object{"s" if count != 1 else ""} with '
                    f'"{name}" as {self.channel} ({self.overbright.lower()}) to '
                    f"{self.filepath}")
        return {"FINISHED"}

    # --- the format's hooks -------------------------------------------------------------

    def _exporter_properties(self) -> dict:
        raise NotImplementedError

    def _name_colors(self, plans: list, props: dict, name: str, mode: str,
                     in_range: bool) -> None:
        """Set ``color_name`` (and ``itself``) of every plan."""
        raise NotImplementedError

    def _options(self, props: dict, plans: list, mode: str) -> dict:
        raise NotImplementedError

    def _run(self, options: dict) -> set:
        raise NotImplementedError

    def _check_file(self, path: str, mode: str, plans: list) -> None:
        raise NotImplementedError

    # --- steps ------------------------------------------------------------------------

    def _target(self) -> str:
        if not self.filepath:
            raise ExportError("No file name given")
        path = bpy.path.abspath(self.filepath)
        path = bpy.path.ensure_ext(path, self.filename_ext)
        if os.path.isdir(path):
            raise ExportError(f"'{path}' is a folder; give a file name")
        folder = os.path.dirname(path) or "."
        if not os.path.isdir(folder):
            raise ExportError(f"The folder '{folder}' does not exist")
        self.filepath = path
        return path

    def _export(self, context, name: str) -> int:
        view_layer = context.view_layer
        path = self._target()
        objects, hidden = bake_holders(view_layer, name)
        read_only = [o for o in objects if is_read_only(o.data)]
        objects = [o for o in objects if o not in read_only]
        if not objects:
            where = " that is shown" if hidden or read_only else ""
            raise ExportError(f'Nothing to export: no object{where} holds the "{name}" bake '
                              "(bake first, or set Attribute to the name the bake used)")
        if hidden:
            self.report({"WARNING"}, f"{len(hidden)} hidden object(s) with the bake are not "
                        f"exported: {', '.join(o.name for o in hidden[:5])}")
        if read_only:
            self.report({"WARNING"}, "Linked from a library (cannot take the encoding), not "
                        f"exported: {', '.join(o.name for o in read_only[:5])}")
        props = self._exporter_properties()

        # 1. Read and check everything before the scene is touched.
        meshes: dict[int, _Plan] = {}
        for obj in objects:
            plan = meshes.get(obj.data.as_pointer())
            if plan is None:
                values = corner_colors(obj.data, name)
                if not np.all(np.isfinite(values)):
                    raise ExportError(f"The \"{name}\" attribute of mesh '{obj.data.name}' "
                                      "holds NaN or infinite values; bake again")
                plan = _Plan(obj.data, [], values, viewport.MeshAttributeState.take(obj.data))
                meshes[obj.data.as_pointer()] = plan
            plan.objects.append(obj)
        plans = list(meshes.values())
        mode = self.overbright
        factor = scale_factor([p.values for p in plans]) if mode == "SCALE" else 1.0
        in_range = all(not len(p.values) or (p.values.min() >= 0.0 and p.values.max() <= 1.0)
                       for p in plans)
        self._name_colors(plans, props, name, mode, in_range)
        options = self._options(props, plans, mode)
        selection = [(o, o.select_get(view_layer=view_layer)) for o in view_layer.objects]
        active = view_layer.objects.active
        # Written beside the target and moved over it at the end: no partial file. Not
        # mkstemp: the exporter creates it, so it gets the usual permissions.
        folder, base = os.path.split(path)
        if not os.access(folder, os.W_OK):
            raise ExportError(f"Cannot write into the folder '{folder}'")
        tmp = os.path.join(folder, f".{base}.{os.getpid()}-{uuid.uuid4().hex[:8]}"
                           f"{self.filename_ext}")
        options["filepath"] = tmp

        # 2. Encode, select, export; 3. always put everything back.
        failed = f"{self.format_name} export failed"
        errors: list[str] = []
        try:
            for plan in plans:
                self._prepare(plan, mode, factor)
            for obj, was in selection:
                if was:
                    obj.select_set(False, view_layer=view_layer)
            for obj in objects:
                obj.select_set(True, view_layer=view_layer)
            lost = [o.name for o in objects if not o.select_get(view_layer=view_layer)]
            if lost:
                raise ExportError(f"Cannot select {', '.join(lost[:5])} for the export")
            try:
                result = self._run(options)
            except Exception as exc:  # noqa: BLE001 - the exporter's own error
                raise ExportError(f"{failed}: {_exporter_message(exc)}") from exc
            if "FINISHED" not in result:
                raise ExportError(f"{failed}: the {self.format_name} exporter was cancelled")
            if not os.path.isfile(tmp) or os.path.getsize(tmp) == 0:
                raise ExportError(f"{failed}: the exporter wrote no file")
            self._check_file(tmp, mode, plans)
            os.replace(tmp, path)
        finally:
            _restore(plans, errors)
            for plan in plans:
                for obj, old in plan.props:
                    try:
                        if old is _UNSET:
                            del obj[SCALE_PROPERTY]
                        else:
                            obj[SCALE_PROPERTY] = old
                    except Exception as exc:  # noqa: BLE001
                        errors.append(f"object '{obj.name}': {exc}")
                plan.props.clear()
            for obj, was in selection:  # only what changed: hidden objects stay as they are
                try:
                    if obj.select_get(view_layer=view_layer) != was:
                        obj.select_set(was, view_layer=view_layer)
                except (ReferenceError, RuntimeError) as exc:
                    errors.append(str(exc))
            view_layer.objects.active = active
            if os.path.exists(tmp):
                os.remove(tmp)
        if errors:
            raise ExportError("The file was written but the scene could not be fully put "
                              f"back: {'; '.join(errors)}")
        return len(objects)

    def _prepare(self, plan: _Plan, mode: str, factor: float) -> None:
        """Make ``plan.color_name`` hold the encoded bake and be the active and default
        colour."""
        mesh = plan.mesh
        if not plan.itself:
            if mode == "CLAMP":
                encoded = encode_clamp(plan.values)
            elif mode == "SCALE":
                encoded = encode_scale(plan.values, factor)
            else:
                encoded = encode_rgbm(plan.values)
            existing = mesh.attributes.get(plan.color_name)
            if existing is not None:  # the name is taken (see _Plan): rename that aside
                aside = _free_name([mesh], plan.color_name, _ASIDE_SUFFIX)
                existing.name = aside
                plan.aside = (aside, plan.color_name)
            attr = mesh.color_attributes.new(plan.color_name, "FLOAT_COLOR", "CORNER")
            if attr is None or attr.name != plan.color_name:
                if attr is not None:
                    mesh.color_attributes.remove(attr)
                raise ExportError(f"Cannot make the attribute {plan.color_name!r} on mesh "
                                  f"'{mesh.name}'")
            plan.created = True
            attr.data.foreach_set("color", encoded.ravel())
        viewport.set_active_color(mesh, plan.color_name)
        mesh.update()
        if mode == "SCALE":
            for obj in plan.objects:
                old = obj.get(SCALE_PROPERTY, _UNSET)
                if hasattr(old, "to_dict"):
                    old = old.to_dict()
                elif hasattr(old, "to_list"):
                    old = old.to_list()
                plan.props.append((obj, old))
                obj[SCALE_PROPERTY] = factor


class RADIOSITY_OT_export_gltf(bpy.types.Operator, _BakeExport):
    """Export the baked meshes and baked copies as glTF binary with the bake as COLOR_0"""

    bl_idname = "radiosity.export_gltf"
    bl_label = "Radiosity Bake glTF (.glb)"
    bl_options = {"REGISTER"}

    format_name = "glTF"
    channel = "COLOR_0"
    filename_ext = ".glb"
    filter_glob: StringProperty(default="*.glb", options={"HIDDEN"})
    overbright: EnumProperty(
        name="Overbright", description="How light brighter than 1 is stored",
        items=OVERBRIGHT_ITEMS, default="SCALE",
    )

    def _exporter_properties(self) -> dict:
        return exporter_properties()

    def _name_colors(self, plans, props, name, mode, in_range) -> None:
        by_name = has_name_mode(props)
        encoded_name = _free_name([p.mesh for p in plans], name, _ENCODED_SUFFIX)
        for plan in plans:
            wanted = material_color_names(plan.objects, plan.mesh) if not by_name else set()
            if len(wanted) > 1:
                raise ExportError(
                    f"The materials of '{plan.objects[0].name}' read several color "
                    f"attributes by name ({', '.join(sorted(wanted))}): this Blender's glTF "
                    "exporter would ship one of them instead of the bake. Let them read one "
                    "(or the active one), or export from Blender 4.5 or newer")
            if mode == "CLAMP" and in_range and (by_name or wanted <= {name}):
                plan.color_name, plan.itself = name, True
            else:
                plan.color_name = wanted.pop() if wanted else encoded_name

    def _options(self, props, plans, mode) -> dict:
        # With 'NAME' every mesh has the same colour name (all ``name`` or all encoded).
        return exporter_options(props, filepath="", color_name=plans[0].color_name,
                                extras=mode == "SCALE")

    def _run(self, options) -> set:
        return _run_exporter(**options)

    def _check_file(self, path, mode, plans) -> None:
        check_color_0(path, mode)


class RADIOSITY_OT_export_fbx(bpy.types.Operator, _BakeExport):
    """Export the baked meshes and baked copies as FBX with the bake as the first color
    layer, in linear values"""

    bl_idname = "radiosity.export_fbx"
    bl_label = "Radiosity Bake FBX (.fbx)"
    bl_options = {"REGISTER"}

    format_name = "FBX"
    channel = "the first color layer"
    filename_ext = ".fbx"
    filter_glob: StringProperty(default="*.fbx", options={"HIDDEN"})
    overbright: EnumProperty(
        name="Overbright", description="How light brighter than 1 is stored",
        items=FBX_OVERBRIGHT_ITEMS, default="SCALE",
    )

    def _exporter_properties(self) -> dict:
        return fbx_exporter_properties()

    def _name_colors(self, plans, props, name, mode, in_range) -> None:
        # Layer 0 carries the bake's own name: the encoded values take it and the raw
        # attribute is renamed aside meanwhile (materials do not steer the FBX exporter).
        for plan in plans:
            plan.color_name = name
            plan.itself = mode == "CLAMP" and in_range

    def _options(self, props, plans, mode) -> dict:
        return fbx_exporter_options(props, filepath="", extras=mode == "SCALE")

    def _run(self, options) -> set:
        return _run_fbx_exporter(**options)

    def _check_file(self, path, mode, plans) -> None:
        check_fbx_colors(path, {p.color_name for p in plans})


def menu_func(self, context) -> None:
    self.layout.operator(RADIOSITY_OT_export_gltf.bl_idname,
                         text=RADIOSITY_OT_export_gltf.bl_label)
    self.layout.operator(RADIOSITY_OT_export_fbx.bl_idname,
                         text=RADIOSITY_OT_export_fbx.bl_label)


CLASSES = (RADIOSITY_OT_export_gltf, RADIOSITY_OT_export_fbx)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_export.append(menu_func)


def unregister() -> None:
    bpy.types.TOPBAR_MT_file_export.remove(menu_func)
    for cls in reversed(CLASSES):
        if cls.is_registered:
            bpy.utils.unregister_class(cls)
