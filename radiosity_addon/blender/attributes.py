"""Write bake results into the original meshes as corner colour attributes.

Writes are all-or-nothing: every array is validated and computed before Blender data is
touched, and an existing attribute of the same name is only replaced once the new one is
complete.  Values are linear radiance (× ``exposure``), what a Cycles Combined bake stores.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.arrays import sum_rows
from ..core.errors import BakeInputError
from . import report, viewport
from .extract import Extraction, Target, is_read_only
from .images import linear_to_srgb, srgb_to_linear

COLOR_TYPES = ("FLOAT_COLOR", "BYTE_COLOR")
_TMP_SUFFIX = ".radiosity_tmp"
_OLD_SUFFIX = ".radiosity_old"
# Longest attribute name Blender stores, in UTF-8 bytes (MAX_CUSTOMDATA_LAYER_NAME is 68 with
# the terminating NUL since 4.0); ``color_attributes.new`` returns None for longer names.
MAX_NAME_BYTES = 67
# Attributes every baked copy has (``_build_mesh``): a colour attribute cannot take these.


def fit_name(base: str, suffix: str = "") -> str:
    """``base + suffix``, with ``base`` cut at a character boundary so that the whole fits
    an attribute name (temporary and preview names of a long attribute name)."""
    room = MAX_NAME_BYTES - len(suffix.encode())
    raw = base.encode()
    if len(raw) > room:
        base = raw[:room].decode("utf-8", "ignore")
    return base + suffix


def check_name(name: str) -> None:
    if not isinstance(name, str) or not name.strip() or name.startswith("."):
        raise BakeInputError(f"Invalid attribute name {name!r}")
    if len(name.encode()) > MAX_NAME_BYTES:
        raise BakeInputError(f"Attribute name {name[:20]!r}… is too long: Blender keeps at "
                             f"most {MAX_NAME_BYTES} bytes")


def check_storable(values: np.ndarray) -> None:
    """Float32 overflow (enormous emission × exposure) would store inf."""
    if not np.all(np.isfinite(values)):
        raise BakeInputError("The baked light is too bright to store as 32-bit floats "
                             "(enormous emission or exposure): lower the exposure")


def check_exposure(exposure: float) -> float:
    exposure = float(exposure)
    if not math.isfinite(exposure) or exposure < 0.0:
        raise BakeInputError(f"Exposure must be a finite number ≥ 0, not {exposure}")
    return exposure


def corner_values(target: Target, corner_radiance: np.ndarray, exposure: float = 1.0
                  ) -> np.ndarray:
    """(loop_count, 4) RGBA per evaluated corner of ``target``.

    A corner used by several triangles of an n-gon gets their mean; a corner no kept
    triangle covers (its face was degenerate) takes the mean of the vertex's other corners."""
    n = target.loop_count
    loops = target.loops.reshape(-1)
    vals = np.asarray(corner_radiance[target.triangles()], dtype=np.float64).reshape(-1, 3)
    cnt = np.bincount(loops, minlength=n).astype(np.float64)
    acc = sum_rows(loops, vals, n)
    missing = cnt == 0
    rgb = acc / np.maximum(cnt, 1.0)[:, None]
    if np.any(missing):
        verts = target.loop_verts
        nv = int(verts.max()) + 1 if len(verts) else 0
        have = ~missing
        vcnt = np.bincount(verts[have], minlength=nv).astype(np.float64)
        vacc = sum_rows(verts[have], rgb[have], nv)
        vmean = vacc / np.maximum(vcnt, 1.0)[:, None]
        rgb[missing] = vmean[verts[missing]]
    out = np.ones((n, 4), dtype=np.float32)
    with np.errstate(over="ignore"):  # inf is refused by the writer (check_storable)
        out[:, :3] = rgb * exposure
    return out


def _edit_loop_count(mesh) -> int:
    import bmesh

    bm = bmesh.from_edit_mesh(mesh)
    return sum(len(f.loops) for f in bm.faces)


def _fill_edit_layer(mesh, layer_name: str, data_type: str, values: np.ndarray) -> None:
    """Edit mode: the BMesh is the truth (Mesh data is overwritten on leaving edit mode),
    and attribute arrays are not accessible, so corners are set through bmesh in mesh
    corner order (faces in order, each from its first loop)."""
    import bmesh

    bm = bmesh.from_edit_mesh(mesh)
    if data_type == "FLOAT_COLOR":
        layer = bm.loops.layers.float_color[layer_name]
        vals = values
    else:  # bmesh byte colours are the stored (sRGB-encoded) values
        layer = bm.loops.layers.color[layer_name]
        vals = values.copy()
        vals[:, :3] = linear_to_srgb(values[:, :3])
    rows = vals.tolist()
    i = 0
    for face in bm.faces:
        for loop in face.loops:
            loop[layer] = rows[i]
            i += 1
    bmesh.update_edit_mesh(mesh, loop_triangles=False, destructive=False)


def _write_tmp(mesh, tmp: str, data_type: str, values: np.ndarray) -> None:
    """Fill a fresh CORNER attribute ``tmp`` with ``values`` (linear RGBA per corner)."""
    stale = mesh.attributes.get(tmp)
    if stale is not None:
        mesh.attributes.remove(stale)
    attr = mesh.color_attributes.new(tmp, data_type, "CORNER")
    if attr is None:
        raise BakeInputError(f"Blender refused to add attribute {tmp!r} to mesh '{mesh.name}'")
    if mesh.is_editmode:
        _fill_edit_layer(mesh, tmp, data_type, values)
    else:
        # ``color`` is linear for both types: Blender encodes BYTE_COLOR to sRGB itself.
        attr.data.foreach_set("color", values.ravel())


def dither_to_bytes(values: np.ndarray, loop_verts: np.ndarray) -> np.ndarray:
    """Linear RGBA ``values`` (per corner) moved by up to half an 8-bit sRGB step, so that
    Blender's rounding to bytes leaves no bands on smooth gradients: the error stays
    below one step and averages out over neighbouring vertices. The offset is a
    low-discrepancy (golden-ratio) sequence over the vertex index, the same for every
    corner of a vertex (no seams) and the same on every bake."""
    phase = (np.asarray(loop_verts, np.float64) * 0.6180339887498949) % 1.0
    offset = ((phase - 0.5) / 255.0)[:, None]
    out = values.copy()
    rgb = np.clip(out[:, :3].astype(np.float64), 0.0, 1.0)
    out[:, :3] = srgb_to_linear(np.clip(linear_to_srgb(rgb) + offset, 0.0, 1.0))
    return out


def write_corner_colors(extraction: Extraction, corner_radiance, *, name: str,
                        data_type: str = "FLOAT_COLOR", exposure: float = 1.0,
                        warnings: list[str] | None = None,
                        backups: list | None = None, dither: bool = False) -> list[str]:
    """Store ``corner_radiance`` (T, 3, 3) as a CORNER colour attribute ``name`` on every
    receiving target that can hold it in place; returns the names of the meshes written.

    FLOAT_COLOR keeps linear values as they are.  BYTE_COLOR is written through the
    attribute's linear ``color`` property, so Blender stores the sRGB encoding and both
    types display alike (values clip to [0, 1]; lower ``exposure`` to fit).
    The attribute becomes the active (shown) colour; the default (render) colour, which
    materials and exporters read when they name none, stays the user's.  Targets that need baked
    copies, and library meshes, are skipped with a warning (in ``warnings``, default the
    extraction's); a mesh shared by several targets is written once.

    With a ``backups`` list, a replaced attribute is kept under a backup name and
    ``(mesh, backup_name or None)`` is appended per written mesh, so that the caller can
    still ``rollback_backups`` (a later step failed) or ``commit_backups``."""
    warn = extraction.warnings if warnings is None else warnings
    check_name(name)
    if data_type not in COLOR_TYPES:
        raise BakeInputError(f"data_type must be one of {COLOR_TYPES}, not {data_type!r}")
    exposure = check_exposure(exposure)
    cr = np.asarray(corner_radiance, dtype=np.float64)
    t_count = len(extraction.scene.triangles)
    if cr.shape != (t_count, 3, 3):
        raise BakeInputError(f"corner_radiance has shape {cr.shape}, expected {(t_count, 3, 3)}")
    if not np.all(np.isfinite(cr)):
        raise BakeInputError("corner_radiance contains NaN or infinite values")

    # 1. Validate and compute everything.
    plans = []
    seen = set()
    for t in extraction.targets:
        if not t.receives:
            continue
        if t.needs_copy:
            report.warn(warn, report.COPY, t.object_name,
                        f"{t.label} not written in place: {t.copy_reason} (needs a baked copy)")
            continue
        if t.mesh_key in seen:
            continue
        mesh = t.mesh()
        if mesh is None:
            raise BakeInputError(f"The mesh of {t.label} no longer exists; bake again")
        if is_read_only(mesh):
            report.warn(warn, report.LIBRARY, mesh.name,
                        f"Mesh '{mesh.name}' is linked from a library (read-only): skipped")
            continue
        nloops = _edit_loop_count(mesh) if mesh.is_editmode else len(mesh.loops)
        if nloops != t.loop_count:
            raise BakeInputError(f"Mesh '{mesh.name}' changed since the bake started; "
                                 "bake again")
        old = mesh.attributes.get(name)
        if old is not None and old.data_type not in COLOR_TYPES:
            raise BakeInputError(f"Mesh '{mesh.name}' already has a non-colour attribute "
                                 f"'{name}'; choose another name")
        seen.add(t.mesh_key)
        values = corner_values(t, cr, exposure)
        check_storable(values)
        if dither and data_type == "BYTE_COLOR":
            values = dither_to_bytes(values, t.loop_verts)
        plans.append((mesh, values))

    # 2. Write into temporary attributes; on any failure remove them all.
    tmp = fit_name(name, _TMP_SUFFIX)
    written = []
    try:
        for mesh, values in plans:
            written.append(mesh)
            _write_tmp(mesh, tmp, data_type, values)
    except Exception:
        for mesh in written:
            stale = mesh.attributes.get(tmp)
            if stale is not None:
                mesh.attributes.remove(stale)
        raise

    # 3. Swap in: only now is an existing attribute replaced.
    for mesh in written:
        old = mesh.attributes.get(name)
        if old is not None and backups is not None:
            backup = fit_name(name, _OLD_SUFFIX)
            stale = mesh.attributes.get(backup)
            if stale is not None:
                mesh.attributes.remove(stale)
            old.name = backup
            backups.append((mesh, backup))
        elif old is not None:
            mesh.attributes.remove(old)
        elif backups is not None:
            backups.append((mesh, None))
        mesh.attributes[tmp].name = name
        viewport.set_active_color(mesh, name, render=False)  # the default stays the user's
        if not mesh.is_editmode:
            mesh.update()
    return [m.name for m in written]


def commit_backups(backups: list) -> None:
    """Drop the attributes ``write_corner_colors(..., backups=...)`` kept."""
    while backups:
        mesh, backup = backups.pop()
        old = mesh.attributes.get(backup) if backup is not None else None
        if old is not None:
            mesh.attributes.remove(old)


def rollback_backups(backups: list, name: str) -> None:
    """Undo ``write_corner_colors(..., backups=...)``: remove the new attribute ``name`` and
    give the kept one its name (and place) back."""
    while backups:
        mesh, backup = backups.pop()
        new = mesh.attributes.get(name)
        if new is not None:
            mesh.attributes.remove(new)
        old = mesh.attributes.get(backup) if backup is not None else None
        if old is not None:
            old.name = name
        if not mesh.is_editmode:
            mesh.update()
