#!/usr/bin/env bash
# The version matrix (CI runs it after scripts/test.sh, which covers the newest bpy and
# the real Blender 4.3.2):
#   - the Blender-layer tests (marked bpy) on the bpy modules of Blender 4.2 LTS, 4.5 LTS
#     and 5.0 (Python 3.11);
#   - the real-program tests (marked blender_binary: the installed zip, blender -b -c,
#     the GUI bake under Xvfb) on Debian sid's Blender 5.2.2 LTS (Python 3.14).
#
#   scripts/test_matrix.sh [LEG...]      legs: bpy-4.2.23 bpy-4.5.18 bpy-5.0.1 blender-5.2.2
#
# Every leg runs even when one fails; the summary names each failed version.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
legs=("$@")
[[ ${#legs[@]} -gt 0 ]] || legs=(bpy-4.2.23 bpy-4.5.18 bpy-5.0.1 blender-5.2.2)

failed=()
for leg in "${legs[@]}"; do
    t0=$SECONDS
    printf '\n[matrix] === %s ===\n' "$leg"
    case $leg in
        bpy-*)
            scripts/test.sh --bpy "${leg#bpy-}" -m "bpy and not blender_binary" ;;
        blender-5.2.2)
            scripts/provision_blender.sh --release sid &&
                RADIOSITY_REAL_BLENDER=sid scripts/test.sh -m blender_binary ;;
        *)
            echo "[matrix] unknown leg $leg"; false ;;
    esac
    rc=$?
    printf '[matrix] %s: %s in %ss\n' "$leg" "$([[ $rc == 0 ]] && echo passed || echo "FAILED ($rc)")" \
        "$((SECONDS - t0))"
    [[ $rc == 0 ]] || failed+=("$leg")
done
if [[ ${#failed[@]} -gt 0 ]]; then
    printf '[matrix] failed on: %s\n' "${failed[*]}"
    exit 1
fi
printf '[matrix] all passed: %s\n' "${legs[*]}"
