"""Shared fixtures and markers. Importable without bpy.

- ``real_blender``: the wrapper that runs a command in the Debian chroot holding a real
  Blender: ``scripts/blender43`` (trixie, Blender 4.3.2, Python 3.13, the default) or, with
  ``RADIOSITY_REAL_BLENDER=sid``, ``scripts/blender52`` (Blender 5.2.2, Python 3.14).
- ``extension_zip``: the extension zip, built once per session by scripts/build_extension.sh.
- Every test of a module that imports ``bpy`` is marked ``bpy``: the Blender layer, run
  on each Blender of the version matrix (``scripts/test_matrix.sh``).

Missing prerequisites skip; with RADIOSITY_STRICT=1 (set by .ci/run) they fail instead.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
BUILD_EXTENSION = REPO / "scripts" / "build_extension.sh"
REAL_BLENDERS = {  # release -> (wrapper, version)
    "trixie": (REPO / "scripts" / "blender43", "4.3.2"),
    "sid": (REPO / "scripts" / "blender52", "5.2.2"),
}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        module = getattr(item, "module", None)
        if module is not None and getattr(module, "bpy", None) is not None:
            item.add_marker(pytest.mark.bpy)


def _skip_or_fail(reason: str) -> None:
    if os.environ.get("RADIOSITY_STRICT") == "1":
        pytest.fail(f"{reason} (RADIOSITY_STRICT=1)", pytrace=False)
    pytest.skip(reason)


def real_blender_release() -> str:
    return os.environ.get("RADIOSITY_REAL_BLENDER", "trixie")


@pytest.fixture(scope="session")
def real_blender() -> Path:
    """The wrapper of the selected real Blender; e.g. ``[real_blender, "blender", "-b", ...]``."""
    release = real_blender_release()
    if release not in REAL_BLENDERS:
        pytest.fail(f"RADIOSITY_REAL_BLENDER={release!r}: expected one of {sorted(REAL_BLENDERS)}")
    wrapper, version = REAL_BLENDERS[release]
    root = Path("/var/cache/radiosity-bake") / release
    if not (root / "usr/bin/blender").exists() or not (root / ".radiosity-provisioned").exists():
        _skip_or_fail(f"real Blender {version} not provisioned: "
                      f"run scripts/provision_blender.sh --release {release}")
    if os.geteuid() != 0:
        _skip_or_fail(f"{wrapper.name} needs root (chroot, mount namespace)")
    return wrapper


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The built extension zip (radiosity_bake-<version>.zip) in a session temp dir."""
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run(
        [str(BUILD_EXTENSION), "--output-dir", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    if proc.returncode == 3:
        _skip_or_fail("extension zip not buildable: radiosity_addon/__init__.py does not exist")
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
        _skip_or_fail(f"scripts/build_extension.sh failed ({proc.returncode}):\n{tail}")
    return Path(proc.stdout.strip().splitlines()[-1])
