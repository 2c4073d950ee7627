"""Element values at element vertices: the smooth (Gouraud) display of the solution, and
the vertices nothing sees (no bpy)."""

from __future__ import annotations

import numpy as np

from .arrays import sum_rows
from .mesh import ElementMesh


def vertex_average(
    mesh: ElementMesh, values: np.ndarray, weight: np.ndarray | None = None
) -> np.ndarray:
    """Area-weighted mean of element values at element vertices (Gouraud display);
    ``weight`` (E,) scales each element's area (0 leaves it out)."""
    n = len(mesh.vertices)
    vid = mesh.tris.reshape(-1)
    w = np.repeat(mesh.area if weight is None else mesh.area * weight, 3)
    flat = values.reshape(len(mesh), -1)
    out = sum_rows(vid, w[:, None] * np.repeat(flat, 3, axis=0), n)
    wsum = np.bincount(vid, w, minlength=n)
    return (out / np.maximum(wsum, 1e-30)[:, None]).reshape((n,) + values.shape[1:])


def fill_hidden(mesh: ElementMesh, values: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """Values at hidden vertices that share an edge with visible ones replaced by the
    mean of those visible neighbours.

    Nothing sees a hidden vertex, but the elements it shares with visible surface
    interpolate it: a 0 there darkens the visible strip beside a contact (the floor next
    to a box standing on it), the contact-shadow leak of Gouraud radiosity. One ring is
    all that interpolation reaches (like dilating a light map's texels one step past its
    chart borders); deeper hidden vertices keep their values."""
    n = len(mesh.vertices)
    known = ~hidden
    if known.all() or not known.any():
        return values
    t = mesh.tris
    a = np.concatenate([t[:, 0], t[:, 1], t[:, 2], t[:, 1], t[:, 2], t[:, 0]])
    b = np.concatenate([t[:, 1], t[:, 2], t[:, 0], t[:, 0], t[:, 1], t[:, 2]])
    src = known[b] & ~known[a]  # edges from a visible vertex into a hidden one
    out = values.copy()
    flat = out.reshape(n, -1)
    cnt = np.bincount(a[src], minlength=n)
    new = cnt > 0
    acc = sum_rows(a[src], flat[b[src]], n)
    flat[new] = acc[new] / cnt[new, None]
    return out
