"""Run a piece of a test module inside a real Blender (4.3.2 or 5.2.2, see conftest's
``real_blender``), where pytest is not installed: the module is imported under a stub
``pytest`` whose marks leave functions as they are and whose importorskip returns bpy."""

from __future__ import annotations

import subprocess
import textwrap
from pathlib import Path

_PREAMBLE = """\
import math, sys, types
sys.path[:0] = [{repo!r}, {tests!r}, {tests!r} + "/core", {tests!r} + "/blender"]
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

DONE = "IN-REAL-BLENDER-DONE"


def run_in_real_blender(real_blender: Path, tmp_path: Path, body: str, timeout: int = 600) -> str:
    """Run ``body`` (Python, dedented) after the preamble in the real Blender; assert it
    finished without an error and return its stdout."""
    here = Path(__file__).resolve().parent
    script = tmp_path / "in_real_blender.py"
    script.write_text(_PREAMBLE.format(repo=str(here.parent), tests=str(here))
                      + textwrap.dedent(body) + f"\nprint({DONE!r})\n")
    proc = subprocess.run(
        [str(real_blender), "blender", "-b", "--factory-startup", "--python-exit-code", "1",
         "--python", str(script)],
        capture_output=True, text=True, timeout=timeout,
    )
    assert proc.returncode == 0 and DONE in proc.stdout, (
        proc.stdout[-3000:] + proc.stderr[-3000:])
    return proc.stdout
