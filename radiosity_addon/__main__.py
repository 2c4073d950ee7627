"""``python -m radiosity_addon bake INPUT.blend -o OUTPUT.blend [options]``

Runs the bake with Blender as a Python module (``pip install bpy``), with the same options
as ``blender -c radiosity_bake``; ``python -m radiosity_addon bake --help`` lists them.
"""

import sys

PROG = "python -m radiosity_addon"
USAGE = f"""usage: {PROG} COMMAND [options]

commands:
  bake    bake radiosity into .blend files ({PROG} bake --help)
"""


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in {"-h", "--help"}:
        (sys.stdout if argv else sys.stderr).write(USAGE)
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command != "bake":
        sys.stderr.write(f"{USAGE}{PROG}: error: unknown command {command!r}\n")
        return 2

    from .blender import cli

    try:
        ns = cli.build_parser(f"{PROG} bake").parse_intermixed_args(rest)
    except cli.UsageError as exc:
        sys.stderr.write(f"{exc}\n")
        return cli.EXIT_USAGE
    except cli.ParserExit as exc:
        return exc.status

    from . import register, unregister

    register()
    try:
        return cli.run_namespace(ns)
    finally:
        unregister()


if __name__ == "__main__":
    sys.exit(main())
