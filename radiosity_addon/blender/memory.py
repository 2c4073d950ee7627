"""How much memory this process holds and held at most (no bpy).

A bake's peak is Blender's own memory plus what the solver adds, so the figure shown
before a bake is what the process holds now plus the solver's estimate for the scene.
Linux reads /proc; elsewhere the peak so far (``ru_maxrss``, in bytes on macOS) stands in
for "now"; without the ``resource`` module (Windows) both are unknown.
"""

from __future__ import annotations

import os
import sys

try:
    import resource
except ImportError:  # Windows
    resource = None


def peak_bytes() -> int | None:
    """The most this process has held so far (resident), or None where unknown. Linux's
    VmHWM, not ru_maxrss: that one keeps the parent's size across fork and exec, so a
    bake started from a big process would report the parent's peak."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    if resource is None:
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


def resident_bytes() -> int | None:
    """What this process holds now (resident), or None where unknown."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError, AttributeError):
        return peak_bytes()


def format_bytes(n: float) -> str:
    """1.4 GB, 850 MB: decimal units, as the status bar has room for."""
    if n >= 1e9:
        return f"{n / 1e9:.1f} GB"
    return f"{max(n, 1e6) / 1e6:.0f} MB"
