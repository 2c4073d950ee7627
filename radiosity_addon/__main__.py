"""``python -m radiosity_addon bake INPUT.blend -o OUTPUT.blend [options]``

Runs the bake with Blender as a Python module (``pip install bpy``); the same options as
``blender -c radiosity_bake``. ``python -m radiosity_addon bake --help`` lists them.
"""

import sys


def main(argv=None) -> int:
    from .blender import cli

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = cli._Parser(
        prog="python -m radiosity_addon",
        description="Radiosity Bake command line (Blender as a Python module).",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    bake = commands.add_parser(
        "bake", help="bake .blend files",
        description="Bake radiosity (diffuse global illumination) into .blend files.",
        epilog="Settings not given here come from each file's Radiosity panel.",
    )
    cli.add_arguments(bake)
    try:
        ns = parser.parse_args(argv)
    except cli._UsageError as exc:
        sys.stderr.write(f"{exc}\n")
        return cli.EXIT_USAGE
    except cli._ParserExit as exc:
        return exc.status

    from . import register, unregister

    register()
    try:
        return cli.run_namespace(ns)
    finally:
        unregister()


if __name__ == "__main__":
    sys.exit(main())
