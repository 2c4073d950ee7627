"""Environment maps (equirectangular radiance around the scene) against closed forms."""

import numpy as np
import pytest
from scenes import grid_quad

import radiosity_addon.core.environment as environment
from radiosity_addon.core.environment import EnvironmentMap, split_suns
from radiosity_addon.core.errors import BakeInputError
from radiosity_addon.core.job import bake
from radiosity_addon.core.scene import SceneInput
from radiosity_addon.core.settings import BakeSettings
from radiosity_addon.core.tuning import Tuning

RHO = 0.8
H, W = 64, 128


def plane(normal, cuts=6) -> SceneInput:
    """A one-sided 2 × 2 plane through the origin facing ``normal``."""
    v, t = grid_quad([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], cuts)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s, c = np.linalg.norm(axis), float(z @ n)
    if s < 1e-12:
        rot = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = axis / s
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rot = np.eye(3) + s * kx + (1 - c) * kx @ kx  # Rodrigues: z -> n
    return SceneInput(
        v @ rot.T, t, np.zeros(len(t), np.int64), np.array([[RHO] * 3]), np.zeros((1, 3))
    )


def env_from(fn, h=H, w=W) -> EnvironmentMap:
    """A map whose pixel radiance is ``fn(direction)`` at its centre (RGB)."""
    probe = EnvironmentMap(np.zeros((h, w, 3), np.float32))
    return EnvironmentMap(fn(probe.directions()).astype(np.float32))


def vertex_mean(sc, res) -> np.ndarray:
    return res.corner_radiance.reshape(-1, 3).mean(axis=0)


def test_mapping_follows_cycles_equirectangular_convention():
    # u = 0.5 - atan2(y, x) / 2π, v = 1 - acos(z) / π, rows bottom-up (Cycles)
    rad = np.zeros((H, W, 3), np.float32)
    rad[..., 0] = np.arange(H)[:, None]  # row index
    rad[..., 1] = np.arange(W)[None, :]  # column index
    env = EnvironmentMap(rad)
    # just past the column seams at azimuths 0° (+X), 90° (+Y) and -90° (-Y)
    phi = np.radians([-2.0, 88.0, -92.0])
    probe = np.concatenate(
        [[[0, 0.01, 1.0], [0, 0.01, -1.0]], np.stack([np.cos(phi), np.sin(phi), 0 * phi], 1)]
    )
    got = env.lookup(probe / np.linalg.norm(probe, axis=1, keepdims=True))
    assert got[0, 0] == H - 1 and got[1, 0] == 0  # zenith on top, nadir at the bottom
    assert got[2, 1] == W // 2  # +X in the middle column
    assert got[3, 1] == W // 4 and got[4, 1] == 3 * W // 4  # +Y left of it, -Y right
    # every pixel centre's direction looks that pixel up
    d = env.directions().reshape(-1, 3)
    np.testing.assert_array_equal(env.lookup(d), rad.reshape(-1, 3))


def test_rotation_turns_the_map_about_the_world():
    ang = np.radians(90)
    rz = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    rad = np.random.default_rng(0).random((H, W, 3)).astype(np.float32)
    turned = EnvironmentMap(rad, rotation=rz)
    d = np.random.default_rng(1).normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    np.testing.assert_array_equal(turned.lookup(d), EnvironmentMap(rad).lookup(d @ rz.T))


def test_solid_angles_cover_the_sphere_and_weight_the_mean():
    env = EnvironmentMap(np.zeros((H, W, 3), np.float32))
    assert env.solid_angles().sum() * W == pytest.approx(4 * np.pi, rel=1e-12)
    # bright only in the top eighth of the rows: 1/8 of the pixels, but the cap
    # above θ = π/8 is (1 - cos(π/8)) / 2 = 3.8 % of the sphere
    env.radiance[H - H // 8 :] = 1.0
    assert env.mean()[0] == pytest.approx((1 - np.cos(np.pi / 8)) / 2, rel=1e-9)


def test_uniform_map_bakes_as_the_uniform_sky():
    sky = np.array([0.5, 0.6, 0.7])
    a = plane([0, 0, 1])
    a.sky = sky
    b = plane([0, 0, 1])
    b.environment = EnvironmentMap(np.broadcast_to(sky, (H, W, 3)))
    st = BakeSettings(max_element_size=0.5)
    ra, rb = bake(a, st), bake(b, st)
    np.testing.assert_allclose(rb.corner_radiance, ra.corner_radiance, rtol=1e-6)


@pytest.mark.parametrize(
    "normal, want",
    [([0, 0, 1], 2.0), ([0, 0, -1], 0.5), ([1, 0, 0], 1.25), ([0.3, -0.5, 0.2], None)],
)
def test_bright_upper_hemisphere(normal, want):
    # L = 2 above the horizon, 0.5 below. A plane facing up sees only the upper half,
    # one facing down only the lower; a vertical one half of each. Any plane: the
    # cosine-weighted share of its hemisphere above the horizon is (1 + n_z) / 2.
    env = env_from(lambda d: np.where(d[..., 2:3] > 0, 2.0, 0.5) * np.ones(3))
    sc = plane(normal)
    sc.environment = env
    res = bake(sc, BakeSettings(max_element_size=0.5, gather_rays=2048))
    nz = np.asarray(normal, float)[2] / np.linalg.norm(normal)
    if want is None:
        want = 2.0 * (1 + nz) / 2 + 0.5 * (1 - nz) / 2
    assert vertex_mean(sc, res)[0] == pytest.approx(RHO * want, rel=0.01)


@pytest.mark.parametrize("normal, share", [([1, 0, 0], 1.0), ([-1, 0, 0], 0.0), ([0, 1, 0], 0.5)])
def test_light_from_one_azimuth_half(normal, share):
    # L = 1 where x > 0: a wall facing +X sees all of it, one facing -X none, one facing
    # +Y half (in cosine weight). Pins the map's azimuth to world directions.
    env = env_from(lambda d: np.where(d[..., 0:1] > 0, 1.0, 0.0) * np.ones(3))
    sc = plane(normal)
    sc.environment = env
    res = bake(sc, BakeSettings(max_element_size=0.5, gather_rays=2048))
    assert vertex_mean(sc, res)[0] == pytest.approx(RHO * share, abs=0.01)


def sun_map(sun_dir, radius_deg=1.5, sky=0.2, spot=5000.0) -> EnvironmentMap:
    s = np.asarray(sun_dir, float) / np.linalg.norm(sun_dir)
    cos_r = np.cos(np.radians(radius_deg))
    return env_from(lambda d: np.where(d @ s >= cos_r, spot, sky)[..., None] * [1.0, 0.9, 0.8],
                    h=256, w=512)


def test_split_suns_keeps_all_the_light_and_finds_the_sun():
    s = np.array([0.3, 0.4, np.sqrt(1 - 0.25)])
    env = sun_map(s)
    residual, suns = split_suns(env)
    assert len(suns) == 1
    sun = suns[0]
    assert np.degrees(np.arccos(np.clip(sun.direction @ s, -1, 1))) < 0.3
    # ∫ L dΩ over the sphere is kept: what the map lost, the sun holds
    total = 4 * np.pi * env.mean()
    np.testing.assert_allclose(4 * np.pi * residual.mean() + sun.irradiance, total, rtol=1e-9)
    # the spot's solid angle, π (1.5°)² within the pixels' resolution, gives the angle
    assert np.degrees(sun.angle) == pytest.approx(3.0, rel=0.15)
    assert residual.radiance.max() == pytest.approx(0.2, rel=1e-6)  # the sky alone


def test_sun_pixels_go_to_the_sun_and_the_rest_stays():
    env = sun_map([0.3, 0.4, np.sqrt(1 - 0.25)])
    residual, _ = split_suns(env)
    spot = env.radiance[..., 0] > 1000
    assert spot.sum() > 10 and np.all(residual.radiance[spot] == 0)
    np.testing.assert_array_equal(residual.radiance[~spot], env.radiance[~spot])


def test_sun_of_a_turned_map_points_where_the_turned_map_looks():
    # d_map = R d_world: a spot at s in the map is seen from the world along Rᵀ s
    a, b = np.radians(30), np.radians(70)
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    rz = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
    rot = rz @ rx
    s = np.array([0.3, 0.4, np.sqrt(1 - 0.25)])
    env = EnvironmentMap(sun_map(s).radiance, rotation=rot)
    _, suns = split_suns(env)
    assert len(suns) == 1
    assert np.degrees(np.arccos(np.clip(suns[0].direction @ (rot.T @ s), -1, 1))) < 0.3
    assert env.lookup(suns[0].direction[None])[0, 0] > 1000  # and the map agrees


def test_a_sun_in_a_glow_is_as_sharp_as_its_core():
    # a 0.5° core at 50 000 in a 6° glow at 60 (both sun pixels): 85 % of the light is
    # in the core, so the disc spreads as √(0.15 · 6²/2 + 0.85 · 0.5²/2)·√2 ≈ 2.4° from
    # the axis, about 5° across, not the glow's 12°
    s = np.array([0.3, 0.4, np.sqrt(1 - 0.25)])

    def fn(d):
        c = d @ s
        return np.where(c > np.cos(np.radians(0.5)), 50000.0,
                        np.where(c > np.cos(np.radians(6)), 60.0, 0.2))[..., None] * np.ones(3)

    env = env_from(fn, h=1024, w=2048)
    _, suns = split_suns(env)
    assert len(suns) == 1
    assert np.degrees(suns[0].angle) == pytest.approx(4.8, rel=0.15)
    # a uniform spot keeps its own size: radius 1.5°, 3° across (the pixels blur it a bit)
    _, (sun,) = split_suns(sun_map(s))
    assert np.degrees(sun.angle) == pytest.approx(3.0, rel=0.15)


def test_two_spots_apart_are_two_suns():
    s1 = np.array([np.cos(np.radians(40)), 0.0, np.sin(np.radians(40))])
    s2 = np.array([np.cos(np.radians(48)), 0.0, np.sin(np.radians(48))])
    two = env_from(lambda d: np.where((d @ s1 > np.cos(np.radians(1))) |
                                      (d @ s2 > np.cos(np.radians(1))), 5000.0, 0.2)[..., None]
                   * np.ones(3), h=256, w=512)
    _, suns = split_suns(two)
    assert len(suns) == 2
    for want in (s1, s2):
        assert max(sun.direction @ want for sun in suns) > np.cos(np.radians(0.3))


@pytest.mark.parametrize("normal", [[0, 0, 1], [1, 0, 0.3]])
def test_a_wide_bright_cap_is_several_suns_and_lights_as_the_map(normal):
    # a 15° cap 100× the rest (a big softbox): wider than one sun, so several share it;
    # a plane under it gets the map's own quadrature, smoothly (shadow rays, no speckle)
    env = env_from(lambda d: np.where(d[..., 2:3] > np.cos(np.radians(15)), 100.0, 0.5)
                   * np.ones(3), h=256, w=512)
    residual, suns = split_suns(env)
    assert 2 < len(suns) <= environment.MAX_SUNS
    np.testing.assert_allclose(4 * np.pi * residual.mean() + sum(s.irradiance for s in suns),
                               4 * np.pi * env.mean(), rtol=1e-6)  # the map is float32
    sc = plane(normal)
    sc.environment = env
    got = bake(sc, BakeSettings(max_element_size=0.5)).corner_radiance.reshape(-1, 3)[:, 0]
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    d = env.directions()
    cos = np.maximum(d @ n, 0) * env.solid_angles()[:, None]
    want = RHO * (env.radiance[..., 0] * cos).sum() / np.pi
    assert got.mean() == pytest.approx(want, rel=0.01)
    assert got.std() / got.mean() < 0.02


def test_a_map_without_a_bright_spot_has_no_sun():
    env = env_from(lambda d: (1.5 + d[..., 2:3]) * np.ones(3))  # a smooth gradient
    residual, suns = split_suns(env)
    assert suns == [] and residual is env


def test_sun_in_a_map_lights_a_plane_as_the_map_integrates():
    s = np.array([0.3, 0.4, np.sqrt(1 - 0.25)])
    env = sun_map(s)
    sc = plane([0, 0, 1])
    sc.environment = env
    res = bake(sc, BakeSettings(max_element_size=0.5))
    # irradiance by quadrature over the map's own pixels: Σ L max(0, cos θ) Ω
    d = env.directions()
    om = env.solid_angles()[:, None]
    e = (env.radiance * (np.maximum(d[..., 2], 0) * om)[..., None]).sum(axis=(0, 1))
    got = res.corner_radiance.reshape(-1, 3)
    np.testing.assert_allclose(got.mean(axis=0), RHO * e / np.pi, rtol=0.01)
    # shadow rays to the extracted sun, not gather rays that rarely find it: smooth
    assert got[:, 0].std() / got[:, 0].mean() < 0.01


def test_without_sun_extraction_the_same_map_speckles():
    # why split_suns exists: the spot covers 0.02 % of the sky, so a vertex's 1024
    # gather rays find it a handful of times and vertices differ by tens of percent
    sc = plane([0, 0, 1])
    sc.environment = sun_map([0.3, 0.4, np.sqrt(1 - 0.25)])
    got = bake(sc, BakeSettings(max_element_size=0.5), tuning=Tuning(max_suns=0))
    got = got.corner_radiance.reshape(-1, 3)
    assert got[:, 0].std() / got[:, 0].mean() > 0.1


def test_bad_environment_is_refused():
    sc = plane([0, 0, 1])
    rad = np.ones((8, 16, 3), np.float32)
    rad[3, 4, 1] = np.nan
    sc.environment = EnvironmentMap(rad)
    with pytest.raises(BakeInputError, match="environment"):
        bake(sc)
    with pytest.raises(ValueError, match="environment radiance"):
        EnvironmentMap(np.ones((8, 16)))
    sc.environment = EnvironmentMap(np.ones((8, 16, 3)), rotation=np.diag([1.0, 2.0, 1.0]))
    with pytest.raises(BakeInputError, match="rotation"):
        bake(sc)
