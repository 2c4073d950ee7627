"""Command line baking, shared by ``blender -c radiosity_bake ...`` and
``python -m radiosity_addon bake ...``.

Examples::

    blender -c radiosity_bake room.blend -o room_baked.blend --gather-rays 512
    blender -b room.blend -c radiosity_bake --overwrite          # bake the open file
    python -m radiosity_addon bake a.blend b.blend -o baked/     # batch into a directory

Settings start from what is stored in each file's Radiosity panel; options given here
override them (and are saved with the output). Progress goes to stdout, errors to stderr
as ``radiosity_bake: error: ...``; the exit code is 0 only when every input was baked and
saved. Inputs are never written unless ``--overwrite`` is given; outputs are written to a
temporary file in the same directory and moved into place, so a failed save leaves no
half-written file.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import sys
import time

NAME = "radiosity_bake"
BLEND_MAGICS = (b"BLENDER", b"\x1f\x8b", b"\x28\xb5\x2f\xfd")  # plain, gzip, zstd

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


class CliError(Exception):
    """A problem to print as one line on stderr (no traceback)."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that raises instead of exiting, so Blender's -c callback returns."""

    def error(self, message):
        self.print_usage(sys.stderr)
        raise UsageError(f"{self.prog}: error: {message}")

    def exit(self, status=0, message=None):
        if message:
            sys.stderr.write(message)
        raise ParserExit(status)


class UsageError(Exception):
    pass


class ParserExit(Exception):
    def __init__(self, status):
        super().__init__(status)
        self.status = status


# --- the parser -------------------------------------------------------------------------

_ENUMS = {
    "mode": {"attribute": "ATTRIBUTE", "copies": "COPIES"},
    "data_type": {"float": "FLOAT_COLOR", "byte": "BYTE_COLOR"},
    "scope": {"visible": "VISIBLE", "selected": "SELECTED", "collection": "COLLECTION"},
}


def _prop_help(name: str, fallback: str = "") -> str:
    """The panel tooltip of a scene setting, so the CLI and the UI say the same thing."""
    try:
        from . import properties
        from .properties import RadiosityBakeSettings

        deferred = RadiosityBakeSettings.__annotations__.get(name)
        if isinstance(deferred, str):  # postponed annotations: evaluate our own expression
            deferred = eval(deferred, vars(properties))  # noqa: S307
        text = deferred.keywords.get("description", "") if deferred is not None else ""
    except Exception:  # noqa: BLE001 - help text only
        text = ""
    return (text or fallback).replace("%", "%%")


def _solver_fields():
    from ..core.settings import BakeSettings

    return dataclasses.fields(BakeSettings), BakeSettings()


_SOLVER_UNITS = {
    "max_element_size": "scene units",
    "max_patch_size": "scene units",
    "min_element_size": "scene units",
    "time_limit": "seconds",
    "crease_angle": "degrees",
    "ao_distance": "scene units",
}


_PASSES = ("light", "direct", "indirect", "rays", "ao")


def _passes(text: str) -> tuple:
    names = tuple(p.strip().lower() for p in text.split(",") if p.strip())
    if names == ("none",):
        return ()
    bad = [p for p in names if p not in _PASSES]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown pass {', '.join(bad) or repr(text)} (choose from {', '.join(_PASSES)})")
    return names


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the bake options to ``parser`` (used by both entry points)."""
    parser.add_argument(
        "inputs", nargs="*", metavar="INPUT.blend",
        help="files to bake; none = the file Blender has open (blender -b FILE -c ...)",
    )
    out = parser.add_argument_group("files")
    out.add_argument(
        "-o", "--output", metavar="PATH",
        help="output .blend file, or an existing directory (required for several inputs); "
        "outputs there keep the input file names",
    )
    out.add_argument(
        "--overwrite", action="store_true",
        help="allow writing over an input file (without --output: bake in place); the file "
        "it replaces is kept as FILE.blend1, as Blender does",
    )
    out.add_argument(
        "--allow-upgrade", action="store_true",
        help="allow saving a file written by an older Blender in this Blender's newer "
        "format, which the older one may not open (without it such a file is refused)",
    )
    out.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    out.add_argument(
        "--json", action="store_true",
        help="print the outcome as JSON on stdout (per file: output, summary, warnings as "
        "items, the solver's figures); progress and messages go to stderr",
    )

    what = parser.add_argument_group("what to bake")
    what.add_argument("--scene", metavar="NAME", help="scene to bake (default: the active one)")
    what.add_argument("--scope", choices=sorted(_ENUMS["scope"]), help=_prop_help("scope"))
    what.add_argument(
        "--collection", metavar="NAME",
        help="collection whose meshes receive the bake (implies --scope collection)",
    )
    what.add_argument("--lights", dest="include_lights", action=argparse.BooleanOptionalAction,
                      default=None, help=_prop_help("include_lights"))
    what.add_argument("--world", dest="include_world", action=argparse.BooleanOptionalAction,
                      default=None, help=_prop_help("include_world"))

    output = parser.add_argument_group("output")
    output.add_argument("--mode", choices=sorted(_ENUMS["mode"]),
                        help="attribute: color attribute on each mesh; copies: new objects "
                        "with the refined mesh")
    output.add_argument("--attribute-name", metavar="NAME", help=_prop_help("attribute_name"))
    output.add_argument("--data-type", choices=sorted(_ENUMS["data_type"]),
                        help=_prop_help("data_type"))
    output.add_argument("--exposure", type=float, metavar="STOPS", help=_prop_help("exposure"))
    output.add_argument("--copies-collection", metavar="NAME",
                        help=_prop_help("copies_collection"))
    output.add_argument("--preview-material", action=argparse.BooleanOptionalAction,
                        default=None, help=_prop_help("preview_material"))
    output.add_argument("--dither", dest="byte_dither", action=argparse.BooleanOptionalAction,
                        default=None, help=_prop_help("byte_dither"))
    output.add_argument("--passes", metavar="LIST", type=_passes,
                        help="comma-separated passes to write beside the bake, each into "
                        "<attribute>_<Pass>: light (without the surface color), direct, "
                        "indirect, rays (where adaptive sampling spent its rays), ao "
                        "(ambient occlusion); 'none' for none")
    output.add_argument("--light-groups", dest="light_groups",
                        action=argparse.BooleanOptionalAction, default=None,
                        help=_prop_help("light_groups"))

    solver = parser.add_argument_group("solver (0 = automatic where the panel says so)")
    fields, defaults = _solver_fields()
    for f in fields:
        flag = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        unit = _SOLVER_UNITS.get(f.name)
        text = _prop_help(f.name, f.name.replace("_", " "))
        if unit:
            text += f" [{unit}]"
        if isinstance(default, bool):
            solver.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                                default=None, help=text)
        else:
            solver.add_argument(flag, dest=f.name, type=type(default), default=None,
                                metavar="N" if isinstance(default, int) else "X", help=text)
    return parser


def build_parser(prog: str = NAME) -> argparse.ArgumentParser:
    parser = _Parser(
        prog=prog,
        usage="%(prog)s [options] [INPUT.blend ...]",
        description="Bake radiosity (diffuse global illumination) into .blend files.",
        epilog="Settings not given here come from each file's Radiosity panel.",
    )
    return add_arguments(parser)


# --- helpers ----------------------------------------------------------------------------

def _err(message: str) -> None:
    sys.stderr.write(f"{NAME}: error: {message}\n")
    sys.stderr.flush()


def _out(message: str) -> None:
    sys.stdout.write(message + "\n")
    sys.stdout.flush()


@contextlib.contextmanager
def _stdout_to_stderr():
    """Send everything written to stdout (ours and Blender's own C-level messages) to
    stderr, so that stdout can carry one JSON document."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def check_blend_file(path: str) -> None:
    if not os.path.exists(path):
        raise CliError(f"{path}: no such file")
    if os.path.isdir(path):
        raise CliError(f"{path}: is a directory, not a .blend file")
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except OSError as exc:
        raise CliError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not any(head.startswith(m) for m in BLEND_MAGICS):
        raise CliError(f"{path}: not a .blend file")


def _blender_message(exc: BaseException) -> str:
    """An operator's RuntimeError as one line ("Error: ..." prefixes dropped)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    text = lines[-1] if lines else type(exc).__name__
    while text.startswith("Error:"):
        text = text[len("Error:"):].strip()
    return text


def _same_file(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def _probe_writable(path: str) -> None:
    """Fail now (before a long bake) if ``path`` cannot be written."""
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise CliError(f"{path}: cannot write: directory {directory} does not exist")
    if os.path.isdir(path):
        raise CliError(f"{path}: cannot write: is a directory")
    probe = os.path.join(directory, f".{NAME}-probe-{os.getpid()}")
    try:
        with open(probe, "xb"):
            pass
    except OSError as exc:
        raise CliError(f"{path}: cannot write to {directory}: {exc.strerror or exc}") from None
    finally:
        try:
            os.remove(probe)
        except OSError:
            pass


def plan_outputs(inputs: list, output: str | None, overwrite: bool) -> list:
    """(input, output) pairs, validated before anything is baked."""
    pairs = []
    if output is None:
        if not overwrite:
            raise CliError("no output: give --output FILE.blend (or --overwrite to bake in place)")
        pairs = [(i, i) for i in inputs]
    else:
        to_dir = os.path.isdir(output)
        if len(inputs) > 1 and not to_dir:
            raise CliError(f"{output}: with several inputs --output must be an existing "
                           "directory")
        if not to_dir and not output.lower().endswith(".blend"):
            raise CliError(f"{output}: output must be a .blend file or an existing directory")
        for i in inputs:
            o = os.path.join(output, os.path.basename(i)) if to_dir else output
            pairs.append((i, o))
    seen = {}
    for i, o in pairs:
        key = os.path.realpath(o)
        if key in seen:
            raise CliError(f"{seen[key]} and {i} would both be written to {o}")
        seen[key] = i
        if _same_file(i, o) and not overwrite:
            raise CliError(f"{o}: refusing to overwrite the input file (pass --overwrite)")
        _probe_writable(o)
    return pairs


def check_options(ns) -> None:
    """Contradictions and impossible values the parser cannot see, found before any file
    is opened (UsageError: exit code 2)."""
    if ns.collection is not None and ns.scope not in (None, "collection"):
        raise UsageError(f"{NAME}: error: --collection {ns.collection!r} bakes that "
                         f"collection; it contradicts --scope {ns.scope}")
    if ns.attribute_name is not None:
        from ..core.errors import BakeInputError
        from .attributes import check_name

        try:
            check_name(ns.attribute_name.strip())
        except BakeInputError as exc:
            raise UsageError(f"{NAME}: error: --attribute-name: {exc}") from None


def apply_overrides(props, ns) -> None:
    """Write the options given on the command line into ``scene.radiosity``."""
    import bpy

    fields, _defaults = _solver_fields()
    for f in fields:
        value = getattr(ns, f.name, None)
        if value is None:
            continue
        if f.name == "crease_angle":
            value = math.radians(value)
        try:
            setattr(props, f.name, value)
        except (TypeError, ValueError) as exc:
            raise CliError(f"--{f.name.replace('_', '-')}: {exc}") from None
        got = getattr(props, f.name)
        if not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-9):
            raise CliError(f"--{f.name.replace('_', '-')} {getattr(ns, f.name)}: out of range")
    if ns.collection is not None:
        coll = bpy.data.collections.get(ns.collection)
        if coll is None:
            raise CliError(f"no collection named {ns.collection!r}")
        props.collection = coll
        if ns.scope is None:
            props.scope = "COLLECTION"
    if ns.scope is not None:
        props.scope = _ENUMS["scope"][ns.scope]
    if ns.mode is not None:
        props.output_mode = _ENUMS["mode"][ns.mode]
    if ns.data_type is not None:
        props.data_type = _ENUMS["data_type"][ns.data_type]
    for name in ("attribute_name", "copies_collection"):
        value = getattr(ns, name)
        if value is not None:
            if not value.strip():
                raise CliError(f"--{name.replace('_', '-')}: empty name")
            # Blender silently cuts a longer value, even inside a UTF-8 character.
            limit = props.bl_rna.properties[name].length_max - 1  # without the NUL
            if limit > 0 and len(value.encode()) > limit:
                raise CliError(f"--{name.replace('_', '-')}: {value[:20]!r}… is too long "
                               f"(at most {limit} bytes)")
            setattr(props, name, value)
    for name in ("exposure", "include_lights", "include_world", "preview_material",
                 "byte_dither", "light_groups"):
        value = getattr(ns, name)
        if value is not None:
            setattr(props, name, value)
    if ns.passes is not None:
        for name in _PASSES:
            setattr(props, f"pass_{name}", name in ns.passes)


def check_file_version(path: str, allow_upgrade: bool) -> str | None:
    """Refuse to save ``path`` (open now) in a newer format than the Blender that wrote it;
    returns a warning when a newer Blender wrote it (this one may drop what it does not
    know), else None."""
    import bpy

    written = tuple(bpy.data.version[:2])
    running = tuple(bpy.app.version[:2])
    old, new = ".".join(map(str, written)), ".".join(map(str, running))
    if written < running and not allow_upgrade:
        raise CliError(
            f"{path}: written by Blender {old}; saving it with Blender {new} would store "
            f"it in {new}'s format, which Blender {old} may not open. Bake it in Blender "
            f"{old} (blender -b FILE -c {NAME} ...), or pass --allow-upgrade")
    if written > running:
        return (f"written by Blender {old}, newer than this Blender {new}: data that "
                f"{new} does not know is not saved")
    return None


def save_blend(path: str) -> None:
    """Save the open file as ``path`` via a temporary file in the same directory. A file
    it replaces is kept as ``path + "1"`` (FILE.blend1), as Blender's own save does."""
    import bpy

    directory = os.path.dirname(os.path.abspath(path))
    stem = os.path.basename(path)
    tmp = os.path.join(directory, f".{stem}.{NAME}-{os.getpid()}.tmp.blend")
    try:
        bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, check_existing=False)
        if not os.path.isfile(tmp):
            raise CliError(f"{path}: Blender did not write the file")
        if os.path.isfile(path):
            os.replace(path, path + "1")
        os.replace(tmp, path)
    except CliError:
        raise
    except (RuntimeError, OSError) as exc:
        raise CliError(f"{path}: cannot save: {_blender_message(exc)}") from None
    finally:
        for leftover in (tmp, tmp + "@"):
            if os.path.exists(leftover):
                try:
                    os.remove(leftover)
                except OSError:
                    pass


class _ProgressPrinter:
    def __init__(self, label: str, quiet: bool, interval: float = 1.0):
        self.label = label
        self.quiet = quiet
        self.interval = interval
        self._last = 0.0
        self._stage = None

    def __call__(self, session) -> bool:
        if self.quiet:
            return True
        p = session.progress
        if p is None:
            return True
        now = time.perf_counter()
        if self._stage is None and session.peak_estimate:
            from .memory import format_bytes

            elements = session.job.prepared.estimated_elements
            _out(f"{self.label} about {elements:,} elements, "
                 f"≈{format_bytes(session.peak_estimate)} at the peak")
        if p.stage != self._stage or now - self._last >= self.interval:
            self._stage = p.stage
            self._last = now
            left = f"  ~{p.remaining:.0f} s left" if p.remaining is not None else ""
            _out(
                f"{self.label} {p.stage:<10} {100.0 * p.fraction:5.1f}%  shots {p.shots:>6}"
                f"  unshot {100.0 * p.unshot_fraction:7.3f}%  {session.elapsed:7.1f} s{left}"
            )
        return True


# --- running ----------------------------------------------------------------------------

def bake_open_file(ns, label: str = ""):
    """Bake the file Blender has open with the options in ``ns``; returns the summary."""
    import bpy

    from ..core.errors import BakeInputError
    from . import viewport
    from .session import BakeSession

    if ns.scene is not None:
        scene = bpy.data.scenes.get(ns.scene)
        if scene is None:
            raise CliError(f"no scene named {ns.scene!r}")
        window = bpy.context.window
        if window is not None:
            window.scene = scene
        view_layer = bpy.context.view_layer if window is not None else scene.view_layers[0]
    else:
        scene = bpy.context.scene
        view_layer = bpy.context.view_layer
    props = getattr(scene, "radiosity", None)
    if props is None:
        raise CliError("the Radiosity Bake add-on is not registered")
    apply_overrides(props, ns)
    session = BakeSession(scene, view_layer, show_in_viewport=False)
    try:
        summary = session.run(_ProgressPrinter(label, ns.quiet), budget_seconds=0.25)
    except BakeInputError as exc:
        raise CliError(str(exc) or "the scene cannot be baked") from None
    # The saved file opens showing the bake in Solid mode.
    try:
        viewport.show_attribute(bpy.context, include_saved_screens=True)
    except Exception:  # noqa: BLE001 - cosmetic only
        pass
    return summary


def run(ns) -> int:
    """Run a parsed command line; returns the exit code. With ``--json`` stdout holds
    only the outcome as JSON (also for a command that fails before any file)."""
    import json

    import bpy

    if not ns.json:
        return _run(ns, [])
    report: list = []
    failure: Exception | None = None
    code = EXIT_FAILED
    with _stdout_to_stderr():
        try:
            code = _run(ns, report)
        except (UsageError, CliError) as exc:  # printed by run_namespace, after the JSON
            failure = exc
    doc = {"ok": code == EXIT_OK and failure is None, "blender": bpy.app.version_string,
           "files": report}
    if failure is not None:
        doc["error"] = str(failure)
    sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    sys.stdout.flush()
    if failure is not None:
        raise failure
    return code


def _run(ns, report: list) -> int:
    import bpy

    check_options(ns)
    inputs = list(ns.inputs)
    use_open_file = not inputs
    if use_open_file:
        if not bpy.data.filepath:
            raise CliError("no input file: pass INPUT.blend (or open one with "
                           "blender -b FILE.blend -c radiosity_bake ...)")
        inputs = [bpy.data.filepath]
    for path in inputs:
        check_blend_file(path)
    pairs = plan_outputs(inputs, ns.output, ns.overwrite)

    failures = 0
    for n, (src, dst) in enumerate(pairs, 1):
        label = f"[{n}/{len(pairs)}]" if len(pairs) > 1 else f"[{os.path.basename(src)}]"
        _out(f"{label} baking {src} -> {dst}")
        entry = {"input": src, "output": dst, "ok": False}
        report.append(entry)
        try:
            if not use_open_file:
                try:
                    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(src), load_ui=True,
                                             use_scripts=False)
                except RuntimeError as exc:
                    raise CliError(f"{src}: cannot open: {_blender_message(exc)}") from None
            newer = check_file_version(src, ns.allow_upgrade)
            if newer:
                sys.stderr.write(f"{NAME}: warning: {src}: {newer}\n")
            summary = bake_open_file(ns, label)
            for warning in summary.warnings:
                sys.stderr.write(f"{NAME}: warning: {src}: {warning}\n")
            save_blend(dst)
        except CliError as exc:
            failures += 1
            message = f"{src}: {exc}" if not str(exc).startswith(src) else str(exc)
            entry["error"] = message
            _err(message)
            continue
        entry.update(ok=True, summary=summary.as_dict())
        _out(f"{label} {summary.message()}; saved {dst}")
    if failures and len(pairs) > 1:
        _err(f"{failures} of {len(pairs)} files failed")
    return EXIT_FAILED if failures else EXIT_OK


def main(argv=None, prog: str = NAME) -> int:
    """Parse ``argv`` and bake. Never raises; errors become stderr lines and exit codes."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        ns = build_parser(prog).parse_intermixed_args(argv)
    except UsageError as exc:
        sys.stderr.write(f"{exc}\n")
        return EXIT_USAGE
    except ParserExit as exc:
        return exc.status
    return run_namespace(ns)


def run_namespace(ns) -> int:
    try:
        return run(ns)
    except UsageError as exc:
        sys.stderr.write(f"{exc}\n")
        return EXIT_USAGE
    except CliError as exc:
        _err(str(exc))
        return EXIT_FAILED
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except Exception as exc:  # noqa: BLE001 - never a traceback on the command line
        _err(f"internal error: {type(exc).__name__}: {exc}")
        if os.environ.get("RADIOSITY_DEBUG"):
            import traceback

            traceback.print_exc()
        return EXIT_FAILED


def blender_command(argv) -> int:
    """Callback for ``bpy.utils.register_cli_command``."""
    return main(list(argv), prog=f"blender -c {NAME}")
