"""Run a piece of a test module inside the real Blender 4.3.2 (the oldest Blender the
extension supports), where pytest is not installed: the module is imported under a stub
``pytest`` whose marks leave functions as they are and whose importorskip returns bpy."""

from __future__ import annotations

import subprocess
import textwrap
from pathlib import Path

_PREAMBLE = """\
import math, sys, types
sys.path[:0] = [{repo!r}, {tests!r}]
import bpy
import numpy as np
def deco(*a, **k):  # any pytest.mark.X / pytest.mark.X(...): leave the function as is
    return a[0] if len(a) == 1 and callable(a[0]) and not k else (lambda f: f)

class Mark:
    def __getattr__(self, name):
        return deco

stub = types.ModuleType("pytest")
stub.importorskip = lambda name: bpy
stub.mark = Mark()
sys.modules["pytest"] = stub
"""

DONE = "IN-BLENDER-43-DONE"


def run_in_blender43(blender43: Path, tmp_path: Path, body: str, timeout: int = 600) -> str:
    """Run ``body`` (Python, dedented) after the preamble in Blender 4.3.2; assert it
    finished without an error and return its stdout."""
    here = Path(__file__).resolve().parent
    script = tmp_path / "in_blender43.py"
    script.write_text(_PREAMBLE.format(repo=str(here.parent), tests=str(here))
                      + textwrap.dedent(body) + f"\nprint({DONE!r})\n")
    proc = subprocess.run(
        [str(blender43), "blender", "-b", "--factory-startup", "--python-exit-code", "1",
         "--python", str(script)],
        capture_output=True, text=True, timeout=timeout,
    )
    assert proc.returncode == 0 and DONE in proc.stdout, (
        proc.stdout[-3000:] + proc.stderr[-3000:])
    return proc.stdout
