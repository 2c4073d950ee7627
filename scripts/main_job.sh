#!/usr/bin/env bash
# The main job: set up, bake a scene, render the bake next to a Cycles path-traced reference.
#
#   scripts/main_job.sh [IN.blend] [OUT_DIR] [BAKE OPTIONS...]
#
# IN.blend defaults to sample_blends/cornell_box.blend, OUT_DIR to out/. Arguments starting
# with "-" go to the bake (python -m radiosity_addon bake --help lists them), e.g.
#   scripts/main_job.sh sample_blends/window_room.blend out/ --gather-rays 512
# Environment: RESOLUTION (512), REFERENCE_SAMPLES (128), BAKED_SAMPLES (16).
# Writes OUT_DIR/NAME_baked.blend, NAME_baked.png (the bake shown as emission),
# NAME_pathtraced.png (Cycles from IN.blend) and NAME_side_by_side.png (baked | path-traced).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
positional=()
bake_opts=()
for arg in "$@"; do
    if [[ "$arg" == -* || ${#positional[@]} -ge 2 ]]; then bake_opts+=("$arg"); else positional+=("$arg"); fi
done
IN="$(realpath -m "${positional[0]:-$ROOT/sample_blends/cornell_box.blend}")"
OUT="$(realpath -m "${positional[1]:-$ROOT/out}")"
NAME="$(basename "$IN" .blend)"
log() { printf '[main_job] %s\n' "$*" >&2; }

[[ -f "$IN" ]] || { log "no such file: $IN"; exit 1; }
cd "$ROOT"
t0=$SECONDS
scripts/setup.sh
mkdir -p "$OUT"
PY="$ROOT/.venv/bin/python"
BPY_VERSION="$(cat "$ROOT/.venv/.radiosity-bpy")"
log "Blender: the bpy $BPY_VERSION module ($("$PY" -c 'import sys; print("Python %d.%d" % sys.version_info[:2])'))"

BAKED="$OUT/${NAME}_baked.blend"
t1=$SECONDS
log "baking $IN -> $BAKED ${bake_opts[*]}"
"$PY" -m radiosity_addon bake "$IN" -o "$BAKED" --allow-upgrade "${bake_opts[@]}"
bake_s=$((SECONDS - t1))

t2=$SECONDS
log "rendering (Cycles, CPU): baked as emission + path-traced reference"
"$PY" scripts/render_result.py "$BAKED" \
    --out "$OUT/${NAME}_baked.png" \
    --reference "$IN" \
    --reference-out "$OUT/${NAME}_pathtraced.png" \
    --side-by-side "$OUT/${NAME}_side_by_side.png" \
    --resolution "${RESOLUTION:-512}" \
    --samples "${BAKED_SAMPLES:-16}" \
    --reference-samples "${REFERENCE_SAMPLES:-128}" \
    --background world
render_s=$((SECONDS - t2))

cat <<EOF

Radiosity Bake main job done in $((SECONDS - t0)) s with bpy $BPY_VERSION (bake ${bake_s} s, renders ${render_s} s):
  baked file     $BAKED
  baked render   $OUT/${NAME}_baked.png        (color attribute as emission)
  path-traced    $OUT/${NAME}_pathtraced.png   (Cycles, ${REFERENCE_SAMPLES:-128} samples)
  side by side   $OUT/${NAME}_side_by_side.png (left: baked, right: path-traced)
EOF
