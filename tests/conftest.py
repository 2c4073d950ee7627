"""Shared fixtures. Importable without bpy.

- ``blender43``: path to scripts/blender43, the wrapper that runs a command in the
  Debian trixie chroot holding the real Blender 4.3.2 (Python 3.13).
- ``extension_zip``: the extension zip, built once per session by scripts/build_extension.sh.

Missing prerequisites skip; with RADIOSITY_STRICT=1 (set by .ci/run) they fail instead.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
BLENDER43 = REPO / "scripts" / "blender43"
BUILD_EXTENSION = REPO / "scripts" / "build_extension.sh"
NOT_PROVISIONED = "real Blender 4.3.2 not provisioned: run scripts/provision_blender.sh"


def _skip_or_fail(reason: str) -> None:
    if os.environ.get("RADIOSITY_STRICT") == "1":
        pytest.fail(f"{reason} (RADIOSITY_STRICT=1)", pytrace=False)
    pytest.skip(reason)


def _blender_root() -> Path:
    return Path(os.environ.get("RADIOSITY_BLENDER_ROOT", "/var/cache/radiosity-bake/trixie"))


@pytest.fixture(scope="session")
def blender43() -> Path:
    """Path to scripts/blender43; e.g. ``[blender43, "blender", "-b", ...]``."""
    root = _blender_root()
    if not (root / "usr/bin/blender").exists() or not (root / ".radiosity-provisioned").exists():
        _skip_or_fail(NOT_PROVISIONED)
    if os.geteuid() != 0:
        _skip_or_fail("scripts/blender43 needs root (chroot, mount namespace)")
    return BLENDER43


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
