#!/usr/bin/env python3
"""Download the embreex wheels that the extension zip bundles into ./wheels/.

    .venv/bin/python scripts/fetch_wheels.py            # fetch missing / bad wheels
    .venv/bin/python scripts/fetch_wheels.py --check    # only verify, exit 1 if any missing
    .venv/bin/python scripts/fetch_wheels.py --manifest # print the manifest `wheels = [...]`

embreex 4.4.0.post1 is published on PyPI for exactly four platforms (no linux aarch64,
no windows arm64, no macOS < 13): macosx_13_0_arm64, macosx_13_0_x86_64,
manylinux_2_27/2_28_x86_64 and win_amd64. Each wheel bundles its own Embree 4 and TBB
shared libraries (embreex.libs/ or embreex/.dylibs/), so nothing else native is needed;
its only Python dependency, numpy, ships with Blender.

We take every Python a supported Blender runs: cp311 (official Blender 4.2 - 5.0 builds),
cp313 (official 5.1 and newer; Debian trixie's Blender 4.3.2 on its system Python) and
cp314 (distribution builds on Python 3.14, such as Debian sid's Blender 5.2.2). Files
and sha256 are pinned (the hashes are the ones PyPI publishes); a wheel already present
with the right hash is not downloaded again.
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
from pathlib import Path

PACKAGE = "embreex"
VERSION = "4.4.0.post1"

# (python version, pip --platform, wheel file name, sha256)
WHEELS: list[tuple[str, str, str, str]] = [
    (
        "3.11",
        "manylinux_2_28_x86_64",
        "embreex-4.4.0.post1-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
        "2cd0f7d5c6342e6247e31f700761689cae7829454d8c6de0c41e62124a023e1f",
    ),
    (
        "3.11",
        "macosx_13_0_arm64",
        "embreex-4.4.0.post1-cp311-cp311-macosx_13_0_arm64.whl",
        "3ed370224566681071f245bbc5104feebee1354097679ab69cb3a70c94633cb3",
    ),
    (
        "3.11",
        "macosx_13_0_x86_64",
        "embreex-4.4.0.post1-cp311-cp311-macosx_13_0_x86_64.whl",
        "85d9b232805e95be845ee5d77ddea4e6b21c992b7e60fa7bdf4f578b84797a15",
    ),
    (
        "3.11",
        "win_amd64",
        "embreex-4.4.0.post1-cp311-cp311-win_amd64.whl",
        "3df27becf6a12b59f5a469bc5271622e26387d52a15880edd29aa564246e7176",
    ),
    (
        "3.13",
        "manylinux_2_28_x86_64",
        "embreex-4.4.0.post1-cp313-cp313-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
        "83165d2bb0436ab9b07d8e7236a0f2509c7868b3a85f2fbd8c41b4d023e88e38",
    ),
    (
        "3.13",
        "macosx_13_0_arm64",
        "embreex-4.4.0.post1-cp313-cp313-macosx_13_0_arm64.whl",
        "8e0ec6325caab812cb428da4cecb8905b40c6d5bda386ffb73d44bbf2aa7af56",
    ),
    (
        "3.13",
        "macosx_13_0_x86_64",
        "embreex-4.4.0.post1-cp313-cp313-macosx_13_0_x86_64.whl",
        "b8bd326b36151373adaad23268b60b39d20ec8a371eb1bae309a31e4ab78ac71",
    ),
    (
        "3.13",
        "win_amd64",
        "embreex-4.4.0.post1-cp313-cp313-win_amd64.whl",
        "506009885b72923661f2b5cd3decd593b9340e3ef06ddb70763303fc5982253e",
    ),
    (
        "3.14",
        "manylinux_2_28_x86_64",
        "embreex-4.4.0.post1-cp314-cp314-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
        "cb799b02e9b140b6e64a6e5a4caf476494ea12c67828d92709effcec990fc47f",
    ),
    (
        "3.14",
        "macosx_13_0_arm64",
        "embreex-4.4.0.post1-cp314-cp314-macosx_13_0_arm64.whl",
        "d1d9193b99fb4b704b5982970dd79cd68a12603ac6d72d6ea59c701bd705b8e3",
    ),
    (
        "3.14",
        "macosx_13_0_x86_64",
        "embreex-4.4.0.post1-cp314-cp314-macosx_13_0_x86_64.whl",
        "78408e6bebf154294acee729bd1e0ea0d8d843f37f190f8c4ed058347d9eff3a",
    ),
    (
        "3.14",
        "win_amd64",
        "embreex-4.4.0.post1-cp314-cp314-win_amd64.whl",
        "9b8d24212eff720f4308d3861621d8cdfbf5d7259fa2412269d35f30d989f50c",
    ),
]

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_DEST = ROOT / "wheels"


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def is_good(path: Path, digest: str) -> bool:
    return path.is_file() and sha256(path) == digest


def download(py: str, platform: str, name: str, digest: str, dest: Path) -> None:
    with tempfile.TemporaryDirectory(dir=dest) as tmp:
        cmd = [
            sys.executable,
            "-m",
            "pip",
            "download",
            "--quiet",
            "--disable-pip-version-check",
            "--no-deps",
            "--only-binary=:all:",
            "--no-cache-dir",
            "--platform",
            platform,
            "--python-version",
            py,
            "--implementation",
            "cp",
            "--dest",
            tmp,
            f"{PACKAGE}=={VERSION}",
        ]
        subprocess.run(cmd, check=True)
        got = Path(tmp) / name
        if not got.is_file():
            found = ", ".join(p.name for p in Path(tmp).iterdir()) or "nothing"
            raise SystemExit(f"fetch_wheels: expected {name}, pip downloaded {found}")
        if sha256(got) != digest:
            raise SystemExit(f"fetch_wheels: sha256 mismatch for {name}")
        got.replace(dest / name)


def manifest_lines() -> str:
    items = "".join(f'  "./wheels/{name}",\n' for _, _, name, _ in WHEELS)
    return f"wheels = [\n{items}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dest", type=Path, default=DEFAULT_DEST)
    ap.add_argument("--check", action="store_true", help="verify only, download nothing")
    ap.add_argument("--manifest", action="store_true", help="print the manifest wheels list")
    args = ap.parse_args(argv)

    if args.manifest:
        print(manifest_lines())
        return 0

    dest: Path = args.dest
    dest.mkdir(parents=True, exist_ok=True)
    missing = []
    for py, platform, name, digest in WHEELS:
        path = dest / name
        if is_good(path, digest):
            continue
        if args.check:
            missing.append(name)
            continue
        print(f"fetch_wheels: downloading {name}", file=sys.stderr)
        download(py, platform, name, digest, dest)
    if missing:
        print("fetch_wheels: missing or corrupt:\n  " + "\n  ".join(missing), file=sys.stderr)
        return 1
    wanted = {name for _, _, name, _ in WHEELS}
    for extra in sorted(p.name for p in dest.glob("*.whl") if p.name not in wanted):
        print(f"fetch_wheels: note: {extra} in {dest} is not listed (not bundled)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
