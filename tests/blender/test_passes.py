"""Passes beside the bake, each against the matching Cycles bake of the same corners:
Light (Diffuse, Direct + Indirect, no Color), Direct and Indirect (with Color), Ambient
Occlusion; and emission + Direct + Indirect = the bake."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import cycles_bake, floor_and_wall  # noqa: E402

import radiosity_addon  # noqa: E402
from radiosity_addon.blender.session import BakeSession  # noqa: E402

ATTR = "RadiosityBake"


@pytest.fixture(scope="module", autouse=True)
def addon():
    radiosity_addon.register()
    yield
    radiosity_addon.unregister()


def room():
    """A floor and a wall of different colours that light each other, an area light over
    them and a blue sky (sky light is direct light in Cycles' passes)."""
    sc, world, floor, wall = floor_and_wall(samples=512)
    world.light_settings.distance = 0.8
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "AREA"))
    lamp.data.energy, lamp.data.size = 30.0, 0.5
    lamp.location, lamp.rotation_euler = (0, -0.3, 1.2), (0.6, 0, 0)
    sc.collection.objects.link(lamp)
    p = sc.radiosity
    p.pass_light = p.pass_direct = p.pass_indirect = p.pass_ao = True
    p.ao_distance = 0.0  # the world's, as Cycles
    return sc, floor, wall


def values(obj, name) -> np.ndarray:
    me = obj.data
    buf = np.empty(len(me.loops) * 4, np.float32)
    me.attributes[name].data.foreach_get("color", buf)
    return buf.reshape(-1, 4)[:, :3]


def assert_like_cycles(ours, ref, what, mean_tol=0.03, corner_tol=0.08):
    np.testing.assert_allclose(ours.mean(axis=0), ref.mean(axis=0), rtol=mean_tol,
                               err_msg=what)
    big = ref > 0.2 * ref.max()
    rel = np.abs(ours[big] / ref[big] - 1.0)
    assert np.percentile(rel, 90) < corner_tol, (what, np.percentile(rel, 90))


def test_passes_match_cycles_and_add_up():
    sc, floor, wall = room()
    summary = BakeSession.from_context(bpy.context).run()
    names = {f"{ATTR}_{p}" for p in ("Light", "Direct", "Indirect", "AO")}
    for obj in (floor, wall):
        assert names <= set(obj.data.color_attributes.keys())
        assert obj.data.color_attributes.active_color_name == ATTR
        combined = values(obj, ATTR)
        direct, indirect = values(obj, f"{ATTR}_Direct"), values(obj, f"{ATTR}_Indirect")
        np.testing.assert_allclose(direct + indirect, combined, rtol=1e-5, atol=1e-6)
        cases = [
            ("Light", "DIFFUSE", {"DIRECT", "INDIRECT"}),
            ("Direct", "DIFFUSE", {"DIRECT", "COLOR"}),
            ("Indirect", "DIFFUSE", {"INDIRECT", "COLOR"}),
            ("AO", "AO", None),
        ]
        for suffix, kind, flt in cases:
            ref = cycles_bake(obj, "CORNER", name=f"cycles_{suffix}", kind=kind,
                              pass_filter=flt)
            ours = values(obj, f"{ATTR}_{suffix}")
            # the bounce light is small and Cycles' own noise is largest there
            tol = (0.05, 0.15) if suffix == "Indirect" else (0.03, 0.08)
            assert_like_cycles(ours, ref, f"{obj.name} {suffix}", *tol)
    assert not [w for w in summary.warnings if "Passes" in w.text]


def test_rays_pass_shows_where_adaptive_sampling_spent_its_rays():
    sc, floor, wall = room()
    p = sc.radiosity
    p.pass_light = p.pass_direct = p.pass_indirect = p.pass_ao = False
    p.pass_rays = True
    BakeSession.from_context(bpy.context).run()
    got = np.concatenate([values(o, f"{ATTR}_Rays") for o in (floor, wall)])
    # shadow rays' share in red, gather rays' in green, their mean in blue
    assert np.allclose(got[:, 2], got[:, :2].mean(axis=1), atol=1e-6)
    # every point took the probe (1/8), and some went on (the rest of the rays being where
    # the light is still noisy: not known beforehand)
    assert got.min() >= 1 / 8 - 1e-6 and got[:, :2].max() >= 1 / 2 - 1e-6
    assert got[:, 1].min() < got[:, 1].max()
    p.noise_threshold = 0.0  # off: every point takes every ray
    BakeSession.from_context(bpy.context).run()
    assert (values(floor, f"{ATTR}_Rays") == 1.0).all()
