#!/usr/bin/env bash
# Take the README's GUI screenshots (docs/gui_panel.png, docs/gui_baking.png,
# docs/gui_baked.png) in the real Blender 4.3.2 of scripts/blender43: builds the extension
# zip, installs and enables it as an artist would (embreex from its bundled wheels), opens
# sample_blends/cornell_box.blend, runs the interactive bake and screenshots the window
# before, during and after it (scripts/gui_screenshots.py does the work inside Blender).
# Takes ~1 min.
#
#   scripts/gui_screenshots.sh [--out DIR] [--size WxH] [BAKE OPTIONS]
#
#   --out DIR          where the PNGs go (default: docs/ of the repo)
#   --size WxH         screen size = image size (default 1280x800)
#   bake options, passed to gui_screenshots.py (default: the add-on's own settings):
#   --gather-rays N  --light-samples N  --hemicube N  --smoothing N
#
# Blender runs on a private Xvfb display started for this run (not the shared :99 of
# `blender43 --xvfb`): the screenshots are of the whole X screen, so no other program's
# window may be on it. Requires root (see scripts/blender43).
set -euo pipefail

REPO="$(cd "$(dirname "$(readlink -f "${BASH_SOURCE[0]}")")/.." && pwd)"
OUT="$REPO/docs"
SIZE=1280x800
BAKE=()
while [[ $# -gt 0 ]]; do
    case $1 in
        --out) OUT=$2; shift 2 ;;
        --size) SIZE=$2; shift 2 ;;
        --gather-rays|--light-samples|--hemicube|--smoothing)
            [[ ${2:-} =~ ^[0-9]+$ ]] || { echo "gui_screenshots.sh: $1 needs a number" >&2; exit 2; }
            BAKE+=("$1" "$2"); shift 2 ;;
        -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        *) echo "gui_screenshots.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
[[ $SIZE =~ ^[0-9]+x[0-9]+$ ]] || { echo "gui_screenshots.sh: bad --size $SIZE" >&2; exit 2; }
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
WORK="$(mktemp -d /tmp/gui_screenshots.XXXXXX)"
trap 'rm -rf "$WORK"' EXIT

# The extension as an artist gets it: built zip (with its embreex wheels) installed into a
# fresh user resources dir, enabled there; Blender then starts with those preferences.
ZIP="$("$REPO/scripts/build_extension.sh" --output-dir "$WORK/dist" | tail -n 1)"
mkdir -p "$WORK/user"
BLENDER_USER_RESOURCES="$WORK/user" TMPDIR="$WORK" "$REPO/scripts/blender43" -- \
    blender -b --factory-startup -c extension install-file -r user_default -e "$ZIP" \
    >"$WORK/install.log" 2>&1 || { echo "gui_screenshots.sh: install failed:" >&2
                                     tail -n 20 "$WORK/install.log" >&2; exit 1; }

# Inside the chroot: own Xvfb (display number picked by Xvfb itself), Blender, then stop
# that Xvfb. The shots go to $WORK first and replace the ones in $OUT only on success.
"$REPO/scripts/blender43" -- /bin/bash -c '
    set -u
    repo=$1 work=$2 size=$3; shift 3
    export BLENDER_USER_RESOURCES=$work/user
    Xvfb -displayfd 3 -screen 0 "${size}x24" -nolisten tcp -ac +extension GLX \
        3>"$work/display" </dev/null >"$work/xvfb.log" 2>&1 &
    xpid=$!
    trap "kill $xpid 2>/dev/null" EXIT
    for _ in $(seq 1 100); do [[ -s $work/display ]] && break; sleep 0.1; done
    [[ -s $work/display ]] || { cat "$work/xvfb.log" >&2; kill $xpid; exit 1; }
    export DISPLAY=":$(cat "$work/display")"
    cd "$repo"
    export TMPDIR=$work  # Blender writes quit.blend there
    timeout 300 blender sample_blends/cornell_box.blend \
        --enable-event-simulate --python scripts/gui_screenshots.py \
        -- "$repo" "$work" --installed bl_ext.user_default.radiosity_bake "$@" \
        >"$work/blender.log" 2>&1
' gui_screenshots "$REPO" "$WORK" "$SIZE" "${BAKE[@]}" || {
    echo "gui_screenshots.sh: Blender failed; its output:" >&2
    tail -n 40 "$WORK/blender.log" >&2 || true
    cat "$WORK/gui_screenshots.log.json" >&2 2>/dev/null || true
    exit 1
}
grep -E "Radiosity baked|gui_screenshots:" "$WORK/blender.log" || true
for name in gui_panel gui_baking gui_baked; do
    [[ -s $WORK/$name.png ]] || { echo "gui_screenshots.sh: $name.png missing" >&2; exit 1; }
done
# Smaller files: drop metadata, 8-bit RGB, best zlib compression (chroot's ImageMagick).
for name in gui_panel gui_baking gui_baked; do
    "$REPO/scripts/blender43" -- convert "$WORK/$name.png" -strip -define png:color-type=2 \
        -define png:compression-level=9 "$WORK/$name.small.png"
    mv "$WORK/$name.small.png" "$OUT/$name.png"
    echo "wrote $OUT/$name.png"
done
grep -o '"bake_seconds": [0-9.]*' "$WORK/gui_screenshots.log.json" || true
