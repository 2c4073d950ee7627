#!/usr/bin/env bash
# Build the Blender extension zip: dist/<id>-<version>.zip (radiosity_bake-0.1.0.zip).
#
#   scripts/build_extension.sh [--addon-dir DIR] [--output-dir DIR] [--split-platforms]
#
# The manifest lives at the repo root but the add-on package is radiosity_addon/, and an
# extension zip must have __init__.py at its root. So: fetch the wheels if missing, stage
# radiosity_addon/* + blender_manifest.toml + wheels/ into a temp dir, run Blender's own
# builder (blender_ext.py from the bpy wheel in .venv) `build` on it, then `validate` the
# zip. On success the zip path is the only line printed on stdout (logs go to stderr).
# Exit 3: the add-on package (DIR/__init__.py) does not exist yet.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ADDON_DIR="${RADIOSITY_ADDON_DIR:-$ROOT/radiosity_addon}"
OUT_DIR="$ROOT/dist"
SPLIT=()

log() { printf '[build_extension] %s\n' "$*" >&2; }

while [[ $# -gt 0 ]]; do
    case $1 in
        --addon-dir) ADDON_DIR=$2; shift 2 ;;
        --output-dir) OUT_DIR=$2; shift 2 ;;
        --split-platforms) SPLIT=(--split-platforms); shift ;;
        -h|--help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) log "unknown argument $1"; exit 2 ;;
    esac
done

if [[ ! -f "$ADDON_DIR/__init__.py" ]]; then
    log "no add-on package: $ADDON_DIR/__init__.py does not exist"
    exit 3
fi

"$ROOT/scripts/setup.sh"
PY="$ROOT/.venv/bin/python"
BLENDER_EXT="$(ls "$ROOT"/.venv/lib/python3.*/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py 2>/dev/null | head -n1)"
[[ -n $BLENDER_EXT ]] || { log "blender_ext.py not found in the bpy wheel (.venv)"; exit 1; }

"$PY" "$ROOT/scripts/fetch_wheels.py" --check 2>/dev/null || "$PY" "$ROOT/scripts/fetch_wheels.py"

# The manifest's wheel list must match what fetch_wheels.py pins.
"$PY" - "$ROOT" <<'EOF'
import sys, tomllib, pathlib
root = pathlib.Path(sys.argv[1])
sys.path.insert(0, str(root / "scripts"))
import fetch_wheels
m = tomllib.loads((root / "blender_manifest.toml").read_text())
want = sorted(f"./wheels/{w[2]}" for w in fetch_wheels.WHEELS)
if sorted(m.get("wheels", [])) != want:
    sys.exit("build_extension: blender_manifest.toml wheels != scripts/fetch_wheels.py WHEELS\n"
             "  fix with: .venv/bin/python scripts/fetch_wheels.py --manifest")
EOF

read -r EXT_ID EXT_VERSION < <("$PY" -c '
import sys, tomllib
m = tomllib.load(open(sys.argv[1], "rb")); print(m["id"], m["version"])' "$ROOT/blender_manifest.toml")

STAGE="$(mktemp -d "${TMPDIR:-/tmp}/radiosity-stage.XXXXXX")"
trap 'rm -rf "$STAGE"' EXIT
# Copy the working tree of the package (not only committed files), minus caches.
tar -C "$ADDON_DIR" --exclude=__pycache__ --exclude='*.pyc' --exclude=blender_manifest.toml \
    -cf - . | tar -C "$STAGE" -xf -
cp "$ROOT/blender_manifest.toml" "$STAGE/"
mkdir -p "$STAGE/wheels"
"$PY" -c '
import sys, shutil, pathlib
sys.path.insert(0, sys.argv[1] + "/scripts")
import fetch_wheels
for w in fetch_wheels.WHEELS:
    shutil.copy2(pathlib.Path(sys.argv[1]) / "wheels" / w[2], pathlib.Path(sys.argv[2]) / "wheels")
' "$ROOT" "$STAGE"

mkdir -p "$OUT_DIR"
OUT_DIR="$(cd "$OUT_DIR" && pwd)"
ZIP="$OUT_DIR/$EXT_ID-$EXT_VERSION.zip"
rm -f "$ZIP"
log "building from stage $STAGE"
"$PY" "$BLENDER_EXT" build --source-dir "$STAGE" --output-dir "$OUT_DIR" "${SPLIT[@]}" >&2

if [[ ${#SPLIT[@]} -gt 0 ]]; then
    ZIPS=("$OUT_DIR/$EXT_ID-$EXT_VERSION"-*.zip)
else
    ZIPS=("$ZIP")
fi
for z in "${ZIPS[@]}"; do
    [[ -f $z ]] || { log "expected $z was not built"; exit 1; }
    "$PY" "$BLENDER_EXT" validate "$z" >&2
    # Layout sanity: package at the zip root, no dev files.
    "$PY" - "$z" <<'EOF'
import sys, zipfile
names = zipfile.ZipFile(sys.argv[1]).namelist()
bad = [n for n in names if n.split("/")[0] in
       {"tests", "bench", "scripts", "sample_blends", ".venv", "docs", "radiosity_addon"}
       or "__pycache__" in n]
if "__init__.py" not in names or "blender_manifest.toml" not in names or bad:
    sys.exit(f"build_extension: bad zip layout in {sys.argv[1]}: unexpected {bad[:5]}")
EOF
    echo "$z"
done
