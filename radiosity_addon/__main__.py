"""``python -m radiosity_addon bake INPUT.blend -o OUTPUT.blend [options]``

Runs the bake with Blender as a Python module (``pip install bpy``), with the same options
as ``blender -c radiosity_bake``; ``python -m radiosity_addon bake --help`` lists them.
"""

import os
import sys

PROG = "python -m radiosity_addon"
USAGE = f"""usage: {PROG} COMMAND [options]

commands:
  bake    bake radiosity into .blend files ({PROG} bake --help)
"""


def _fd_to_stderr() -> int:
    """Point file descriptor 1 at stderr; returns the saved stdout."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    return saved


def _restore_fd(saved: int) -> None:
    sys.stdout.flush()
    os.dup2(saved, 1)
    os.close(saved)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in {"-h", "--help"}:
        (sys.stdout if argv else sys.stderr).write(USAGE)
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command != "bake":
        sys.stderr.write(f"{USAGE}{PROG}: error: unknown command {command!r}\n")
        return 2

    # Importing bpy logs (the OCIO config in use, ...) on stdout, which --json keeps for
    # its one document: send it to stderr until the bake writes that
    quiet = _fd_to_stderr() if "--json" in rest else None
    try:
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
    finally:
        if quiet is not None:
            _restore_fd(quiet)
    try:
        return cli.run_namespace(ns)
    finally:
        unregister()


if __name__ == "__main__":
    sys.exit(main())
