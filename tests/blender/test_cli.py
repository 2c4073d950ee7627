"""Command line: ``python -m radiosity_addon bake ...`` in a subprocess (bpy as a module),
and the ``blender -c radiosity_bake`` callback in-process."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")

REPO = Path(__file__).resolve().parents[2]
TIMEOUT = 300
FAST = ["--hemicube-resolution", "16", "--light-samples", "8", "--gather-rays", "16",
        "--max-element-size", "0.5", "--refinement-passes", "0"]


# Builds test scenes with plain bpy (no add-on): python SCRIPT OUT.blend KIND
SCENE_SCRIPT = textwrap.dedent('''
    import math, sys
    import bpy
    out, kind = sys.argv[1], sys.argv[2]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("World")
    scene.world.color = (0, 0, 0)
    if kind != "empty":
        bpy.ops.mesh.primitive_grid_add(x_subdivisions=4, y_subdivisions=4, size=4)
        floor = bpy.context.object
        floor.name = "Floor"
    if kind == "lit":
        bpy.ops.mesh.primitive_plane_add(size=1, location=(0, 0, 1.5),
                                         rotation=(math.pi, 0, 0))
        lamp = bpy.context.object
        lamp.name = "Emitter"
        mat = bpy.data.materials.new("Light")
        if bpy.app.version < (5, 0, 0):
            mat.use_nodes = True
        nt = mat.node_tree
        nt.nodes.clear()
        em = nt.nodes.new("ShaderNodeEmission")
        em.inputs["Strength"].default_value = 10.0
        o = nt.nodes.new("ShaderNodeOutputMaterial")
        nt.links.new(em.outputs["Emission"], o.inputs["Surface"])
        lamp.data.materials.append(mat)
    if kind == "empty":
        light = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
        scene.collection.objects.link(light)
    bpy.ops.wm.save_as_mainfile(filepath=out)
''')

# Reads an output file back: prints the color attributes of Floor.
CHECK_SCRIPT = textwrap.dedent('''
    import sys
    import bpy
    bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
    me = bpy.data.objects["Floor"].data
    print("ATTRS", sorted(me.color_attributes.keys()))
    print("ACTIVE", me.color_attributes.active_color_name)
''')


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("RADIOSITY_DEBUG", None)
    return env


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "radiosity_addon", *map(str, args)],
        capture_output=True, text=True, timeout=TIMEOUT, env=_env(), cwd=cwd or REPO,
    )


def run_py(script: str, *args):
    return subprocess.run(
        [sys.executable, "-c", script, *map(str, args)],
        capture_output=True, text=True, timeout=TIMEOUT, env=_env(), cwd=REPO,
    )


@pytest.fixture(scope="module")
def blends(tmp_path_factory):
    """{kind: path} of freshly built test files (never modified by the tests)."""
    d = tmp_path_factory.mktemp("blends")
    paths = {}
    for kind in ("lit", "dark", "empty"):
        p = d / f"{kind}.blend"
        proc = run_py(SCENE_SCRIPT, p, kind)
        assert proc.returncode == 0 and p.is_file(), proc.stderr
        paths[kind] = p
    return paths


def digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def assert_clean_error(proc, *needles, code=None):
    assert proc.returncode != 0, proc.stdout + proc.stderr
    if code is not None:
        assert proc.returncode == code
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr
    for needle in needles:
        assert needle.lower() in proc.stderr.lower(), proc.stderr


# --- usage errors (fast, no bake) -------------------------------------------------------


def test_missing_file(tmp_path):
    proc = run_cli("bake", tmp_path / "nope.blend", "-o", tmp_path / "out.blend")
    assert_clean_error(proc, "nope.blend", "no such file", code=1)
    assert not (tmp_path / "out.blend").exists()


def test_not_a_blend_file(tmp_path):
    for name in ("notes.txt", "fake.blend"):
        p = tmp_path / name
        p.write_text("hello, not a blend file\n")
        proc = run_cli("bake", p, "-o", tmp_path / "out.blend")
        assert_clean_error(proc, "not a .blend file", code=1)
    d = tmp_path / "dir.blend"
    d.mkdir()
    assert_clean_error(run_cli("bake", d, "-o", tmp_path / "o.blend"), "directory")


def test_unknown_option_and_bad_values(blends):
    proc = run_cli("bake", blends["lit"], "--no-such-option")
    assert_clean_error(proc, "unrecognized arguments", "--no-such-option", code=2)
    proc = run_cli("bake", blends["lit"], "--gather-rays", "many")
    assert_clean_error(proc, "--gather-rays", code=2)
    proc = run_cli("bake", blends["lit"], "--mode", "sideways")
    assert_clean_error(proc, "--mode", code=2)
    assert_clean_error(run_cli("frobnicate"), "unknown command", code=2)
    assert_clean_error(run_cli(), code=2)


def test_help():
    proc = run_cli("bake", "--help")
    assert proc.returncode == 0, proc.stderr
    for option in ("--output", "--overwrite", "--hemicube-resolution", "--gather-rays",
                   "--mode", "--attribute-name", "--data-type", "--exposure", "--scope"):
        assert option in proc.stdout
    # the options carry the panel's own tooltips (one source for UI and CLI)
    assert "collect bounced (indirect)" in " ".join(proc.stdout.split())
    assert run_cli("--help").returncode == 0


def test_refuses_to_overwrite_input(blends, tmp_path):
    src = tmp_path / "scene.blend"
    src.write_bytes(blends["lit"].read_bytes())
    before = digest(src)
    assert_clean_error(run_cli("bake", src, "-o", src), "overwrite", code=1)
    assert_clean_error(run_cli("bake", src), "--output", code=1)  # no output given
    assert_clean_error(run_cli("bake", src, "-o", tmp_path), "overwrite", code=1)  # same dir
    assert digest(src) == before


def test_unwritable_output(blends, tmp_path):
    before = digest(blends["lit"])
    proc = run_cli("bake", blends["lit"], "-o", tmp_path / "missing_dir" / "out.blend")
    assert_clean_error(proc, "does not exist", code=1)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    proc = run_cli("bake", blends["lit"], "-o", blocker / "out.blend")
    assert_clean_error(proc, "cannot write", code=1)
    proc = run_cli("bake", blends["lit"], "-o", "/proc/radiosity_out.blend")  # read-only fs
    assert_clean_error(proc, "cannot write", code=1)
    proc = run_cli("bake", blends["lit"], "-o", tmp_path / "out.txt")
    assert_clean_error(proc, ".blend", code=1)
    proc = run_cli("bake", blends["lit"], blends["dark"], "-o", tmp_path / "one.blend")
    assert_clean_error(proc, "directory", code=1)
    assert digest(blends["lit"]) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # no temp files left


def test_blender_command_callback_in_process(capsys):
    """What ``blender -c radiosity_bake ...`` calls: returns codes, never raises."""
    from radiosity_addon.blender import cli

    assert cli.blender_command(["--definitely-not-an-option"]) == 2
    assert "unrecognized arguments" in capsys.readouterr().err
    assert cli.blender_command(["--help"]) == 0
    assert "blender -c radiosity_bake" in capsys.readouterr().out
    assert cli.blender_command(["/no/such/file.blend", "-o", "/tmp/x.blend"]) == 1
    assert "no such file" in capsys.readouterr().err


# --- baking -----------------------------------------------------------------------------


def test_bake_writes_output_and_keeps_input(blends, tmp_path):
    before = digest(blends["lit"])
    out = tmp_path / "baked.blend"
    proc = run_cli("bake", blends["lit"], "-o", out, *FAST)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert out.is_file() and out.stat().st_size > 0
    assert digest(blends["lit"]) == before
    lines = proc.stdout.splitlines()
    assert any("shots" in line and "unshot" in line for line in lines), proc.stdout  # progress
    assert any("saved" in line for line in lines)
    assert [p.name for p in tmp_path.iterdir()] == ["baked.blend"]  # temp file moved in place
    check = run_py(CHECK_SCRIPT, out)
    assert "ATTRS ['RadiosityBake']" in check.stdout, check.stdout + check.stderr
    assert "ACTIVE RadiosityBake" in check.stdout


def test_bake_options_and_overwrite_in_place(blends, tmp_path):
    src = tmp_path / "scene.blend"
    src.write_bytes(blends["lit"].read_bytes())
    proc = run_cli("bake", src, "--overwrite", "--attribute-name", "GI", "--data-type",
                   "byte", "--exposure", "1", "-q", *FAST)
    assert proc.returncode == 0, proc.stderr
    assert "unshot" not in proc.stdout  # --quiet: no progress lines
    check = run_py(CHECK_SCRIPT, src)
    assert "ATTRS ['GI']" in check.stdout, check.stdout + check.stderr
    # the file it replaced is kept as scene.blend1, as Blender's own save does
    assert [p.name for p in tmp_path.glob("*.blend1")] == ["scene.blend1"]
    assert digest(tmp_path / "scene.blend1") == digest(blends["lit"])
    assert "ATTRS []" in run_py(CHECK_SCRIPT, tmp_path / "scene.blend1").stdout


def test_batch_into_directory(blends, tmp_path):
    a, b = tmp_path / "a.blend", tmp_path / "b.blend"
    a.write_bytes(blends["lit"].read_bytes())
    b.write_bytes(blends["lit"].read_bytes())
    outdir = tmp_path / "out"
    outdir.mkdir()
    proc = run_cli("bake", a, b, "-o", outdir, *FAST)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in outdir.iterdir()) == ["a.blend", "b.blend"]
    assert "[1/2]" in proc.stdout and "[2/2]" in proc.stdout


def test_no_light_is_an_error(blends, tmp_path):
    before = digest(blends["dark"])
    out = tmp_path / "out.blend"
    proc = run_cli("bake", blends["dark"], "-o", out, "--no-world", *FAST)
    assert_clean_error(proc, "error", code=1)
    assert not out.exists() and digest(blends["dark"]) == before


def test_nothing_to_bake_is_an_error(blends, tmp_path):
    out = tmp_path / "out.blend"
    proc = run_cli("bake", blends["empty"], "-o", out, *FAST)
    assert_clean_error(proc, "nothing to bake", code=1)
    assert not out.exists()


def test_batch_continues_after_a_failing_file(blends, tmp_path):
    outdir = tmp_path / "out"
    outdir.mkdir()
    proc = run_cli("bake", blends["empty"], blends["lit"], "-o", outdir, *FAST)
    assert_clean_error(proc, "nothing to bake", "1 of 2", code=1)
    assert sorted(p.name for p in outdir.iterdir()) == ["lit.blend"]


def test_open_file_mode_like_blender_b_file_c(blends, tmp_path):
    """``blender -b scene.blend -c radiosity_bake -o out.blend``: no input argument, the
    open file is baked."""
    script = textwrap.dedent(f'''
        import sys
        sys.path.insert(0, {str(REPO)!r})
        import bpy, radiosity_addon
        radiosity_addon.register()
        from radiosity_addon.blender import cli
        bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
        code = cli.blender_command(["-o", sys.argv[2], *sys.argv[3:]])
        missing = cli.blender_command(["-q", *sys.argv[3:]])  # neither -o nor --overwrite
        radiosity_addon.unregister()
        print("CODES", code, missing)
    ''')
    out = tmp_path / "open.blend"
    before = digest(blends["lit"])
    proc = run_py(script, blends["lit"], out, *FAST)
    assert "CODES 0 1" in proc.stdout, proc.stdout + proc.stderr
    assert out.is_file() and digest(blends["lit"]) == before
    assert "--output" in proc.stderr


# --- the installed extension in a real Blender (4.3.2, 5.2.2) ----------------------------


@pytest.mark.blender_binary
def test_blender_c_radiosity_bake_with_installed_extension(real_blender, extension_zip, tmp_path):
    """``blender -c radiosity_bake IN -o OUT`` and ``blender -b IN -c radiosity_bake -o OUT``
    with the extension installed from its zip (files saved by that Blender)."""
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"), TMPDIR=str(tmp_path))
    (tmp_path / "user").mkdir()

    def blender(*args):
        return subprocess.run([str(real_blender), "blender", *map(str, args)], capture_output=True,
                              text=True, timeout=TIMEOUT, env=env, cwd=tmp_path)

    proc = blender("-b", "--factory-startup", "-c", "extension", "install-file", "-r",
                   "user_default", "-e", extension_zip)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    src = tmp_path / "cornell_box.blend"
    src.write_bytes((REPO / "sample_blends" / "cornell_box.blend").read_bytes())
    before = digest(src)

    # the sample is saved by Blender 4.2: this newer Blender refuses to upgrade it unasked
    proc = blender("-c", "radiosity_bake", src, "-o", tmp_path / "a.blend", *FAST)
    assert_clean_error(proc, "--allow-upgrade", code=1)
    assert not (tmp_path / "a.blend").exists()
    fast = [*FAST, "--allow-upgrade"]
    proc = blender("-c", "radiosity_bake", src, "-o", tmp_path / "a.blend", *fast)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "Radiosity baked" in proc.stdout and "unshot" in proc.stdout
    proc = blender("-b", src, "-c", "radiosity_bake", "-o", tmp_path / "b.blend", "-q", *fast)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert (tmp_path / "a.blend").is_file() and (tmp_path / "b.blend").is_file()
    assert digest(src) == before

    # a world Cycles renders for the bake (a Sky Texture): under `-c` a scene removed after
    # a render once took Blender 4.3.2 down; and nothing of the probe stays in the file
    sky = tmp_path / "sky.blend"
    script = tmp_path / "mksky.py"
    script.write_text(textwrap.dedent(f"""\
        import bpy, math
        nt = bpy.context.scene.world.node_tree
        sky = nt.nodes.new("ShaderNodeTexSky")
        kinds = [i.identifier for i in sky.bl_rna.properties["sky_type"].enum_items]
        sky.sky_type = "NISHITA" if "NISHITA" in kinds else "MULTIPLE_SCATTERING"
        sky.sun_elevation = math.radians(30)
        bg = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeBackground")
        bg.inputs["Strength"].default_value = 0.05
        nt.links.new(sky.outputs["Color"], bg.inputs["Color"])
        bpy.ops.wm.save_as_mainfile(filepath={str(sky)!r})
    """))
    courtyard = REPO / "sample_blends" / "hdri_courtyard.blend"
    proc = blender("-b", "--factory-startup", courtyard, "--python", script)
    assert proc.returncode == 0 and sky.is_file(), proc.stdout[-2000:] + proc.stderr[-2000:]
    for args in (("-c", "radiosity_bake", sky, "-o", tmp_path / "sky_a.blend"),
                 ("-b", sky, "-c", "radiosity_bake", "-o", tmp_path / "sky_b.blend")):
        proc = blender(*args, *fast)
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
        assert "Radiosity baked" in proc.stdout and "Cycles render" in proc.stdout + proc.stderr
    check = tmp_path / "scenes.py"
    check.write_text("import bpy\nprint('SCENES', sorted(s.name for s in bpy.data.scenes),"
                     " len(bpy.data.cameras), len(bpy.data.images))\n")
    before = blender("-b", sky, "--python", check).stdout
    after = blender("-b", tmp_path / "sky_a.blend", "--python", check).stdout
    line = [ln for ln in before.splitlines() if ln.startswith("SCENES")]
    assert line and line == [ln for ln in after.splitlines() if ln.startswith("SCENES")]

    proc = blender("-c", "radiosity_bake", "--no-such-option")
    assert_clean_error(proc, "unrecognized arguments", code=2)
    proc = blender("-c", "radiosity_bake", tmp_path / "missing.blend", "-o", tmp_path / "c.blend")
    assert_clean_error(proc, "no such file", code=1)


def _blend_version(path) -> tuple:
    """(major, minor) of the Blender that wrote ``path``, as this bpy reads it."""
    proc = run_py("import sys, bpy\nbpy.ops.wm.open_mainfile(filepath=sys.argv[1])\n"
                  "print('VERSION', *bpy.data.version[:2])", path)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("VERSION")]
    assert line, proc.stdout + proc.stderr
    return tuple(int(x) for x in line[0].split()[1:])


def test_a_file_of_an_older_blender_is_not_upgraded_unasked(tmp_path):
    """Saving in a newer Blender's format can make a file unreadable where it came from:
    the command refuses unless --allow-upgrade is given, and says which versions."""
    import bpy

    src = tmp_path / "old.blend"
    src.write_bytes((REPO / "sample_blends" / "cornell_box.blend").read_bytes())
    written = _blend_version(src)
    out = tmp_path / "out.blend"
    proc = run_cli("bake", src, "-o", out, *FAST)
    if written < tuple(bpy.app.version[:2]):
        assert_clean_error(proc, "--allow-upgrade", code=1)
        assert f"written by Blender {written[0]}.{written[1]}" in proc.stderr
        assert not out.exists()
        proc = run_cli("bake", src, "-o", out, "--allow-upgrade", *FAST)
    assert proc.returncode == 0, proc.stderr
    assert _blend_version(out) == tuple(bpy.app.version[:2])


def test_json_outcome_on_stdout(blends, tmp_path):
    import json

    out = tmp_path / "baked.blend"
    proc = run_cli("bake", blends["lit"], "-o", out, "--json", *FAST)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)  # stdout is the JSON document and nothing else
    assert doc["ok"] and len(doc["files"]) == 1
    (entry,) = doc["files"]
    assert entry["ok"] and entry["output"] == str(out)
    summary = entry["summary"]
    assert summary["attribute_name"] == "RadiosityBake" and summary["objects"] >= 1
    assert summary["stats"]["rays"] > 0 and summary["stats"]["elements"] > 0
    assert all(set(w) == {"kind", "subject", "text"} for w in summary["warnings"])
    assert "saved" in proc.stderr  # the human lines moved to stderr
    # a failure is in the JSON too, and in the exit code
    proc = run_cli("bake", blends["empty"], blends["lit"], "-o", tmp_path, "--json", *FAST)
    doc = json.loads(proc.stdout)
    assert proc.returncode == 1 and not doc["ok"]
    assert [f["ok"] for f in doc["files"]] == [False, True]
    assert "Nothing to bake" in doc["files"][0]["error"]
    proc = run_cli("bake", tmp_path / "missing.blend", "-o", out, "--json")
    doc = json.loads(proc.stdout)
    assert proc.returncode == 1 and "no such file" in doc["error"]


def test_json_stays_pure_when_blender_logs_at_import(blends, tmp_path):
    # with OCIO set (as a parent process that imported bpy leaves it), importing bpy
    # logs the config it uses on stdout, before the bake starts
    import json

    config = Path(bpy.utils.resource_path("LOCAL"), "datafiles", "colormanagement", "config.ocio")
    env = dict(_env(), OCIO=str(config))
    proc = subprocess.run(
        [sys.executable, "-m", "radiosity_addon", "bake", str(blends["lit"]), "-o",
         str(tmp_path / "b.blend"), "--json", *FAST],
        capture_output=True, text=True, timeout=TIMEOUT, env=env, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["ok"]
    assert "config.ocio" in proc.stderr  # the message went somewhere after all


def test_memory_estimate_is_shown_first_and_matches_the_peak(tmp_path):
    # the Cornell box with its default settings: the estimate printed before the solve
    # is within 20 % of the process's measured peak (the JSON carries both)
    import json

    src = Path(__file__).resolve().parents[2] / "sample_blends" / "cornell_box.blend"
    proc = run_cli("bake", src, "-o", tmp_path / "b.blend", "--allow-upgrade", "--json")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    shown = next(i for i, line in enumerate(lines) if "elements, ≈" in line)
    assert "at the peak" in lines[shown]
    assert shown < next(i for i, line in enumerate(lines) if "unshot" in line)  # first
    stats = json.loads(proc.stdout)["files"][0]["summary"]["stats"]
    estimate, peak = stats["estimated_peak_bytes"], stats["peak_bytes"]
    assert 0.8 < estimate / peak < 1.2, (estimate, peak)


def test_passes_option(blends, tmp_path):
    out = tmp_path / "passes.blend"
    proc = run_cli("bake", blends["lit"], "-o", out, "--passes", "light,ao", *FAST)
    assert proc.returncode == 0, proc.stderr
    check = run_py(CHECK_SCRIPT, out)
    assert "ATTRS ['RadiosityBake', 'RadiosityBake_AO', 'RadiosityBake_Light']" in check.stdout
    assert "ACTIVE RadiosityBake" in check.stdout
    proc = run_cli("bake", blends["lit"], "-o", out, "--passes", "light,glow")
    assert_clean_error(proc, "unknown pass glow", code=2)
