"""A box standing on a floor under a uniform sky: the floor under the box is hidden and
must not darken what is seen.

The floor is one grid running under the box, so its elements straddle the footprint and
their vertices under the box are hidden (the usual way scenes are built). The box's
bottom vertex rows look straight at the floor beside the box; their radiance is checked
against a brute-force path tracer (tests/pathtrace.py), which knows nothing of elements."""

from dataclasses import replace

import numpy as np
from pathtrace import outgoing_radiance

from radiosity_addon.core.job import bake
from radiosity_addon.core.scene import SceneInput
from radiosity_addon.core.settings import BakeSettings
from radiosity_addon.core.tuning import Tuning

LO, HI = 0.13, 1.13  # box footprint, not on the floor grid lines
FLOOR = 2.0


def rect(x0, x1, y0, y1, nx, ny, z=0.0):
    xs, ys = np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1)
    x, y = np.meshgrid(xs, ys, indexing="ij")
    v = np.stack([x, y, np.full_like(x, z)], -1).reshape(-1, 3)
    i = np.arange(len(v)).reshape(nx + 1, ny + 1)
    a, b, c, d = i[:-1, :-1], i[1:, :-1], i[1:, 1:], i[:-1, 1:]
    t = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    return v, t  # faces +z


def box_sides(n=4):
    """Four walls and a top, outward, each n×n."""
    parts = []
    s = np.linspace(0, 1, n + 1)
    for axis, pos, sign in ((0, LO, -1), (0, HI, 1), (1, LO, -1), (1, HI, 1)):
        u, w = np.meshgrid(LO + (HI - LO) * s, s, indexing="ij")
        p = np.zeros(u.shape + (3,))
        p[..., axis], p[..., 1 - axis], p[..., 2] = pos, u, w
        v = p.reshape(-1, 3)
        i = np.arange(len(v)).reshape(n + 1, n + 1)
        a, b, c, d = i[:-1, :-1], i[1:, :-1], i[1:, 1:], i[:-1, 1:]
        t = np.concatenate(
            [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
        )
        nrm = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        want = np.zeros(3)
        want[axis] = sign
        if (nrm @ want).mean() < 0:
            t = t[:, ::-1]
        parts.append((v, t))
    parts.append(rect(LO, HI, LO, HI, n, n, z=1.0))
    return parts


def scene(floor_parts: list) -> tuple[SceneInput, int]:
    parts = box_sides() + floor_parts
    verts, tris, off = [], [], 0
    for v, t in parts:
        verts.append(v)
        tris.append(t + off)
        off += len(v)
    n_box = sum(len(v) for v, _ in box_sides())
    tris = np.concatenate(tris)
    sc = SceneInput(
        np.concatenate(verts),
        tris,
        np.zeros(len(tris), np.int64),
        np.array([[0.5, 0.5, 0.5]]),
        np.zeros((1, 3)),
        # Blender's meshes are two-sided: the box is seen from inside by its back faces
        tri_flags=np.full(
            len(tris), SceneInput.OCCLUDER | SceneInput.REFLECTS | SceneInput.TWO_SIDED, np.uint8
        ),
        sky=np.array([1.0, 1.0, 1.0]),
    )
    return sc, n_box


def floor_grid():  # 0.25 m cells, under the box too
    return [rect(-FLOOR, FLOOR, -FLOOR, FLOOR, 16, 16)]


def bottom_row(sc, n_box):
    """Box vertices on the floor, not on the box's vertical edges, and their normals."""
    v = sc.vertices[:n_box]
    on = np.abs(v[:, 2]) < 1e-9
    nrm = np.zeros_like(v)
    for axis, pos, sign in ((0, LO, -1), (0, HI, 1), (1, LO, -1), (1, HI, 1)):
        nrm[np.isclose(v[:, axis], pos), axis] = sign
    flat = on & (np.abs(nrm).sum(axis=1) == 1)
    return np.flatnonzero(flat), nrm[flat]


def radiance_at(sc, res, idx):
    c = res.corner_radiance.reshape(-1, 3)
    vid = sc.triangles.reshape(-1)
    return np.stack([c[vid == i].mean(axis=0) for i in idx])


SETTINGS = BakeSettings(max_element_size=0.25, light_samples=64, gather_rays=1024, seed=3)


def errors(tuning=None):
    """(mean relative difference, rms relative difference) of the bottom rows."""
    sc, n_box = scene(floor_grid())
    idx, nrm = bottom_row(sc, n_box)
    ours = radiance_at(sc, bake(sc, SETTINGS, tuning=tuning), idx)[:, 0]
    # the output samples sit sample_nudge (normalised) up their faces: the same points here
    diag = float(np.linalg.norm(np.ptp(sc.vertices, axis=0)))
    pts = sc.vertices[idx] + np.array([0.0, 0.0, Tuning().sample_nudge * diag])
    ref = outgoing_radiance(sc, pts, nrm, paths=50_000, seed=1)[:, 0]
    return ours.mean() / ref.mean() - 1.0, float(np.sqrt(np.mean((ours / ref - 1.0) ** 2)))


def test_contact_rows_match_a_path_tracer():
    mean, rms = errors()
    # measured: -0.5 % mean, 1.2 % rms (path tracer noise ≈ 0.5 % per vertex)
    assert abs(mean) < 0.03
    assert rms < 0.04


def test_without_the_contact_handling_the_rows_are_too_dark():
    # the guard: hidden vertices left at 0 and no evaluation at contact hits
    mean, rms = errors(Tuning(contact_handling=False))
    # measured: -14 % mean, 14 % rms (with the handling: -0.5 %, 1.2 %); the bound sits
    # well clear of seed noise, which moves the mean by about ±0.5 %
    assert mean < -0.05
    assert rms > 0.08


def test_floor_beside_the_box_under_sun_and_sky_matches_a_path_tracer():
    # a sun casts the box's shadow onto the floor: gather rays from the box's bottom rows
    # and the floor land near a sharp shadow edge (the short-hit path, which must keep the
    # sky's share of the light it re-evaluates)
    from radiosity_addon.core.scene import SunLight

    sc, n_box = scene(floor_grid())
    sc.lights = [SunLight(direction=np.array([1.0, 0.4, 0.8]), irradiance=np.array([3.0] * 3))]
    v = sc.vertices
    floor_v = np.arange(n_box, len(v))
    gap = np.maximum(np.maximum(LO - v[floor_v, :2], v[floor_v, :2] - HI), 0).max(axis=1)
    near = floor_v[(gap > 0.05) & (gap < 0.6)]
    idx, nrm = bottom_row(sc, n_box)
    pts = np.concatenate([v[near], v[idx]])
    nrms = np.concatenate([np.tile([0.0, 0.0, 1.0], (len(near), 1)), nrm])
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    pts[len(near) :, 2] += Tuning().sample_nudge * diag
    ref = outgoing_radiance(sc, pts, nrms, paths=20_000, seed=2)[:, 0]
    # the mean of four seeds: one seed's rows spread 0.4-1.4 % rms, as wide as the error
    # this looks for
    at = np.concatenate([near, idx])
    ours = np.mean([radiance_at(sc, bake(sc, replace(SETTINGS, seed=s)), at)[:, 0]
                    for s in range(4)], axis=0)
    rel = ours / ref - 1.0
    k = len(near)
    # measured: floor +0.15 % mean / 0.39 % rms, bottom rows -0.13 % / 0.31 % (seeds 4-7:
    # +0.26 / 0.48, -0.44 / 0.71; path tracer noise ≈ 0.3 %); with the sky left out of
    # the short-hit path the rows are -0.73 % / 1.01 % (seeds 4-7: -1.02 / 1.48)
    for part in (rel[:k], rel[k:]):
        assert abs(part.mean()) < 0.006
        assert np.sqrt(np.mean(part**2)) < 0.009


def test_output_points_stay_at_their_corners_in_a_big_scene():
    # The box with a speck 150 m away: the scene's diagonal grows thirty-fold, and so
    # does everything set in normalised units. The output points (nudged into their
    # faces where a fan of corners is open, as at the box's bottom rows) must stay at
    # their corners, where Cycles bakes: within 2 % of the way to their faces' centres,
    # not a share of the scene's size (which on a game level lifted small crates'
    # corners out of their contact shadows: 9.5 % error against Cycles, 2.3 % after).
    from radiosity_addon.core.prepare import prepare

    sc, n_box = scene(floor_grid())
    speck = len(sc.vertices)
    sc.vertices = np.concatenate([sc.vertices, [[150.0, 0, 0], [150.1, 0, 0], [150.0, 0.1, 0]]])
    sc.triangles = np.concatenate([sc.triangles, [[speck, speck + 1, speck + 2]]])
    sc.tri_material = np.concatenate([sc.tri_material, [0]])
    sc.tri_flags = np.concatenate([sc.tri_flags, sc.tri_flags[:1]])
    prep = prepare(sc, SETTINGS)
    smp = prep.samples
    moved = np.linalg.norm(smp.position - smp.vertex_position, axis=1) * prep.scale
    # each sample's nearest face centre, through the corners that share it
    cs = prep.corner_sample
    corners = sc.vertices[sc.triangles]
    reach = np.linalg.norm(corners.mean(axis=1)[:, None] - corners, axis=2)  # (T, 3)
    nearest = np.full(len(smp), np.inf)
    np.minimum.at(nearest, cs[cs >= 0], reach[cs >= 0])
    nudged = moved > 1e-9
    assert nudged.sum() > 100  # the box's borders are nudged
    # (a sample may also rise above its faces' planes where they fold: a hair more)
    assert (moved[nudged] <= 0.021 * nearest[nudged]).all(), moved.max()
