"""Form factors from ray-cast hemi-cubes against closed forms (Howell's catalog)."""

import numpy as np
import pytest
from reference_gathering import form_factor_rows
from scenes import closed_box

from radiosity_addon.core.hemicube import pixel_samples, ray_count
from radiosity_addon.core.mesh import build_elements, plane_groups
from radiosity_addon.core.raycast import make_engine
from radiosity_addon.core.settings import BakeSettings

R = BakeSettings().hemicube_resolution


def quads_mesh(quads, element_size=10.0):
    tris = []
    for q in quads:
        q = np.asarray(q, float)
        tris += [q[[0, 1, 2]], q[[0, 2, 3]]]
    corners = np.array(tris)
    owner = np.repeat(np.arange(len(quads)), 2)
    groups = plane_groups(corners, owner, np.zeros(len(corners), np.int64))
    mesh = build_elements(corners, groups, element_size, element_size)
    return mesh, owner[mesh.source]


def patch_ff(mesh, owner, a, cubes, seed=0):
    """Area-weighted F from surface a to every surface."""
    engine = make_engine(mesh.corners)
    rows = np.nonzero(owner == a)[0]
    f = form_factor_rows(mesh, engine, rows, R, cubes, np.random.default_rng(seed))
    per_surface = np.stack([f[:, owner == b].sum(1) for b in range(owner.max() + 1)], 1)
    w = mesh.area[rows]
    return (per_surface * w[:, None]).sum(0) / w.sum()


def test_delta_form_factors_reproduce_the_cosine_lobe():
    # Under the cosine-weighted measure, E[cos θ] = 2/3 and E[cos² θ] = 1/2.
    d, ff = pixel_samples(R, None)
    assert len(d) == ray_count(R)
    assert np.isclose(ff.sum(), 1.0)
    assert abs((ff * d[:, 2]).sum() - 2 / 3) < 0.005
    assert abs((ff * d[:, 2] ** 2).sum() - 0.5) < 0.005


@pytest.mark.parametrize("seed", [0, 1])
def test_parallel_unit_squares(seed):
    a = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]  # faces +z
    b = [(0, 0, 1), (0, 1, 1), (1, 1, 1), (1, 0, 1)]  # faces -z
    mesh, owner = quads_mesh([a, b])
    f = patch_ff(mesh, owner, 0, cubes=16, seed=seed)
    assert f[1] == pytest.approx(0.19982, rel=0.01)


def test_perpendicular_squares_sharing_an_edge():
    a = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]  # z = 0, faces +z
    b = [(0, 0, 0), (0, 1, 0), (0, 1, 1), (0, 0, 1)]  # x = 0, faces +x
    mesh, owner = quads_mesh([a, b])
    f = patch_ff(mesh, owner, 0, cubes=16)
    assert f[1] == pytest.approx(0.20004, rel=0.01)


def test_closed_box_rows_sum_to_one_and_reciprocity():
    sc = closed_box(cuts=1)
    corners = sc.vertices[sc.triangles]
    face = np.repeat(np.arange(6), 2)
    groups = plane_groups(corners, face, np.zeros(len(corners), np.int64))
    mesh = build_elements(corners, groups, 10.0, 10.0)
    owner = face[mesh.source]
    ffs = np.stack([patch_ff(mesh, owner, a, cubes=16, seed=a) for a in range(6)])
    assert np.allclose(ffs.sum(1), 1.0, atol=0.01)
    # unit cube: opposite faces 0.19982, adjacent 0.20004; all areas equal so F_ij = F_ji
    assert np.allclose(ffs, ffs.T, rtol=0.02, atol=0)
    off = ffs[~np.eye(6, dtype=bool)]
    assert np.allclose(off, 0.2, rtol=0.02)
    assert np.allclose(np.diag(ffs), 0.0)
