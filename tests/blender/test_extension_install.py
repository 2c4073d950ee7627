"""The built extension zip, installed as an artist would, bakes the sample Cornell box.

Installs into a temporary extensions repository of the bpy module, enables it, opens
``sample_blends/cornell_box.blend`` and runs the installed operator; checks the result
against the core run directly on the same extraction, and against what the scene must
look like (color bleeding, brightest emitter)."""

import importlib

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from conftest import REPO  # noqa: E402

SETTINGS = dict(hemicube_resolution=32, light_samples=32, gather_rays=64, seed=5)
REPO_MODULE = "rb_pytest"


@pytest.fixture()
def installed(extension_zip, tmp_path):
    prefs = bpy.context.preferences.extensions
    repo = prefs.repos.new(name=REPO_MODULE, module=REPO_MODULE,
                           custom_directory=str(tmp_path / "ext"))
    try:
        result = bpy.ops.extensions.package_install_files(
            filepath=str(extension_zip), repo=REPO_MODULE, enable_on_install=True)
        assert result == {"FINISHED"}
        module = f"bl_ext.{REPO_MODULE}.radiosity_bake"
        assert module in bpy.context.preferences.addons, "extension did not enable"
        mod = importlib.import_module(module)
        # the operator that runs is the installed one, not the source tree's
        assert bpy.types.RADIOSITY_OT_bake.__module__.startswith(module)
        yield mod
    finally:
        import addon_utils

        addon_utils.disable(f"bl_ext.{REPO_MODULE}.radiosity_bake")
        prefs.repos.remove(repo)


def test_installed_extension_bakes_the_cornell_box(installed):
    bpy.ops.wm.open_mainfile(filepath=str(REPO / "sample_blends" / "cornell_box.blend"))
    props = bpy.context.scene.radiosity
    for k, v in SETTINGS.items():
        setattr(props, k, v)
    name = props.attribute_name
    assert bpy.ops.radiosity.bake() == {"FINISHED"}

    meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    values = {}
    for o in meshes:
        attr = o.data.color_attributes.get(name)
        assert attr is not None, f"{o.name} has no {name}"
        assert attr.domain == "CORNER"
        buf = np.zeros(len(attr.data) * 4, np.float32)
        attr.data.foreach_get("color", buf)
        values[o.name] = buf.reshape(-1, 4)[:, :3]

    # the same solution as the core run directly on the same extraction
    extract = importlib.import_module(installed.__name__ + ".blender.extract")
    job = importlib.import_module(installed.__name__ + ".core.job")
    properties = importlib.import_module(installed.__name__ + ".blender.properties")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ex = extract.extract_scene(depsgraph, meshes)
    res = job.bake(ex.scene, properties.core_settings(props))
    for t in ex.targets:
        got = values[t.object_name][t.loops.ravel()]
        want = res.corner_radiance[t.triangles()].reshape(-1, 3)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)

    # the emitter is brightest; the floor is redder near the red wall than near the green
    light = values["light"].mean()
    assert all(light > v.mean() * 10 for n, v in values.items() if n != "light")
    floor = bpy.context.scene.objects["floor"]
    loops = floor.data.loops
    vidx = np.zeros(len(loops), np.int64)
    loops.foreach_get("vertex_index", vidx)
    co = np.zeros(len(floor.data.vertices) * 3)
    floor.data.vertices.foreach_get("co", co)
    x = (np.array(floor.matrix_world) @ np.c_[co.reshape(-1, 3), np.ones(len(co) // 3)].T)[0]
    xs = x[vidx]
    fv = values["floor"]
    red_side, green_side = fv[xs > 0.45], fv[xs < 0.1]
    assert red_side[:, 0].mean() / red_side[:, 1].mean() > \
        1.1 * green_side[:, 0].mean() / green_side[:, 1].mean()
