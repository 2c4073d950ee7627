"""Small scenes as core arrays, built from known numbers (no bpy)."""

from __future__ import annotations

import numpy as np

from radiosity_addon.core.scene import SceneInput

# Cornell box (Cornell University Program of Computer Graphics), millimetres, +y up.
CORNELL_QUADS = {
    "floor": ([(552.8, 0, 0), (0, 0, 0), (0, 0, 559.2), (549.6, 0, 559.2)], "white"),
    "ceiling": ([(556, 548.8, 0), (556, 548.8, 559.2), (0, 548.8, 559.2), (0, 548.8, 0)], "white"),
    "back": ([(549.6, 0, 559.2), (0, 0, 559.2), (0, 548.8, 559.2), (556, 548.8, 559.2)], "white"),
    "right": ([(0, 0, 559.2), (0, 0, 0), (0, 548.8, 0), (0, 548.8, 559.2)], "green"),
    "left": ([(552.8, 0, 0), (549.6, 0, 559.2), (556, 548.8, 559.2), (556, 548.8, 0)], "red"),
    "light": (
        [(343, 548.3, 227), (343, 548.3, 332), (213, 548.3, 332), (213, 548.3, 227)],
        "light",
    ),
}
SHORT_BLOCK = [
    [(130, 165, 65), (82, 165, 225), (240, 165, 272), (290, 165, 114)],
    [(290, 0, 114), (290, 165, 114), (240, 165, 272), (240, 0, 272)],
    [(130, 0, 65), (130, 165, 65), (290, 165, 114), (290, 0, 114)],
    [(82, 0, 225), (82, 165, 225), (130, 165, 65), (130, 0, 65)],
    [(240, 0, 272), (240, 165, 272), (82, 165, 225), (82, 0, 225)],
]
TALL_BLOCK = [
    [(423, 330, 247), (265, 330, 296), (314, 330, 456), (472, 330, 406)],
    [(423, 0, 247), (423, 330, 247), (472, 330, 406), (472, 0, 406)],
    [(472, 0, 406), (472, 330, 406), (314, 330, 456), (314, 0, 456)],
    [(314, 0, 456), (314, 330, 456), (265, 330, 296), (265, 0, 296)],
    [(265, 0, 296), (265, 330, 296), (423, 330, 247), (423, 0, 247)],
]
MATERIALS = {
    "white": ((0.725, 0.71, 0.68), (0, 0, 0)),
    "red": ((0.63, 0.065, 0.05), (0, 0, 0)),
    "green": ((0.14, 0.45, 0.091), (0, 0, 0)),
    "light": ((0.78, 0.78, 0.78), (17.0, 12.0, 4.0)),
}


def grid_quad(quad, cuts: int) -> tuple[np.ndarray, np.ndarray]:
    """A planar quad cut cuts×cuts, as vertices and triangles (same winding)."""
    q = np.asarray(quad, float)
    s = np.linspace(0, 1, cuts + 1)
    u, v = np.meshgrid(s, s, indexing="ij")
    p = (
        ((1 - u) * (1 - v))[..., None] * q[0]
        + (u * (1 - v))[..., None] * q[1]
        + (u * v)[..., None] * q[2]
        + ((1 - u) * v)[..., None] * q[3]
    )
    idx = np.arange((cuts + 1) ** 2).reshape(cuts + 1, cuts + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    tris = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    return p.reshape(-1, 3), tris


def assemble(parts, materials) -> SceneInput:
    """parts: list of (quad corners, material name, cuts)."""
    names = list(materials)
    verts, tris, mats = [], [], []
    off = 0
    for quad, mat, cuts in parts:
        v, t = grid_quad(quad, cuts)
        verts.append(v)
        tris.append(t + off)
        mats.append(np.full(len(t), names.index(mat)))
        off += len(v)
    rho = np.array([materials[n][0] for n in names], float)
    emit = np.array([materials[n][1] for n in names], float)
    return SceneInput(np.concatenate(verts), np.concatenate(tris), np.concatenate(mats), rho, emit)


def cornell_box(cuts: int = 8, metres: bool = True) -> SceneInput:
    parts = [(q, m, cuts) for q, m in CORNELL_QUADS.values()]
    parts[-1] = (parts[-1][0], "light", max(1, cuts // 4))
    parts += [(q, "white", max(1, cuts // 2)) for q in SHORT_BLOCK + TALL_BLOCK]
    sc = assemble(parts, MATERIALS)
    if metres:
        sc.vertices = sc.vertices / 1000.0
    return sc


def closed_box(size=1.0, cuts: int = 2, rho=0.5, emission=1.0) -> SceneInput:
    """Inward-facing cube with one material everywhere (white furnace)."""
    s = size
    quads = [
        [(0, 0, 0), (s, 0, 0), (s, s, 0), (0, s, 0)],  # z=0 facing +z
        [(0, 0, s), (0, s, s), (s, s, s), (s, 0, s)],  # z=s facing -z
        [(0, 0, 0), (0, s, 0), (0, s, s), (0, 0, s)],  # x=0 facing +x
        [(s, 0, 0), (s, 0, s), (s, s, s), (s, s, 0)],  # x=s facing -x
        [(0, 0, 0), (0, 0, s), (s, 0, s), (s, 0, 0)],  # y=0 facing +y
        [(0, s, 0), (s, s, 0), (s, s, s), (0, s, s)],  # y=s facing -y
    ]
    mats = {"m": ((rho, rho, rho), (emission, emission, emission))}
    return assemble([(q, "m", cuts) for q in quads], mats)


def uv_sphere(radius=0.5, segments=32, rings=16, center=(0.0, 0.0, 0.0)):
    """A closed UV sphere like Blender's: a fan of triangles round each pole and quads
    (split in two) between the rings. (vertices, triangles facing out, radial normals)."""
    theta = np.pi * np.arange(1, rings) / rings  # ring latitudes from the top
    phi = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack(
        [
            np.sin(theta)[:, None] * np.cos(phi),
            np.sin(theta)[:, None] * np.sin(phi),
            np.repeat(np.cos(theta)[:, None], segments, 1),
        ],
        -1,
    ).reshape(-1, 3)
    unit = np.concatenate([ring, [[0, 0, 1.0], [0, 0, -1.0]]])
    top, bottom = len(ring), len(ring) + 1
    idx = np.arange(len(ring)).reshape(rings - 1, segments)
    nxt = np.roll(idx, -1, axis=1)
    tris = [np.stack([np.full(segments, top), idx[0], nxt[0]], -1)]
    a, b, c, d = idx[:-1], idx[1:], nxt[1:], nxt[:-1]
    tris += [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    tris.append(np.stack([np.full(segments, bottom), nxt[-1], idx[-1]], -1))
    tris = np.concatenate(tris)
    v = np.asarray(center, float) + radius * unit
    c = v[tris]
    assert (np.einsum("ij,ij->i", np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]),
                      c.mean(1) - center) > 0).all()
    return v, tris, unit


def no_emitters():
    """Emitters with none in them: a ``DirectLight`` of light sources alone."""
    from radiosity_addon.core.direct import Emitters

    z3 = np.zeros((0, 3))
    return Emitters.from_elements(np.zeros((0, 3, 3)), z3, np.zeros(0), z3)


def counting_engine(corners: np.ndarray, counted: list):
    """An Embree engine over ``corners`` (one thread) that appends to ``counted`` how
    many rays each occlusion query casts: the shadow rays."""
    from radiosity_addon.core.raycast import make_engine

    eng = make_engine(corners, 1)
    occluded = eng.occluded

    def counting(origins, dirs, tfar):
        counted.append(int(np.count_nonzero(tfar > 0)))
        return occluded(origins, dirs, tfar)

    eng.occluded = counting
    return eng
