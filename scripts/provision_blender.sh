#!/usr/bin/env bash
# Provision a real Blender from Debian in a chroot, for tests that run the real program.
# Idempotent: does nothing if DIR/usr/bin/blender exists and runs the expected version.
#
#   scripts/provision_blender.sh [--release trixie|sid] [DIR]
#
#   trixie: Blender 4.3.2 on Python 3.13 (the default)
#   sid:    Blender 5.2.2 LTS on Python 3.14 (sid's Release file is past its Valid-Until
#           date on some mirrors' snapshots, so apt is told not to check it)
#   DIR defaults to /var/cache/radiosity-bake/RELEASE
#
# Needs root (debootstrap, chroot, mount). Takes a few minutes and ~1-2 GB the first time.
set -euo pipefail

RELEASE=trixie
if [[ "${1:-}" == "--release" ]]; then
    RELEASE="${2:?--release needs trixie or sid}"; shift 2
fi
case $RELEASE in
    trixie) WANT_VERSION='4\.3' ;;
    sid) WANT_VERSION='5\.2' ;;
    *) printf '[provision_blender] unknown release %s (trixie or sid)\n' "$RELEASE" >&2; exit 2 ;;
esac
DIR="${1:-/var/cache/radiosity-bake/$RELEASE}"
MIRROR="${RADIOSITY_DEBIAN_MIRROR:-http://deb.debian.org/debian}"
APT_OPTS="-o Acquire::Check-Valid-Until=false"
PACKAGES=(blender python3-numpy xvfb libgl1-mesa-dri xauth imagemagick)
# Blender 5.2's extension manager imports these Python modules (Debian's package does not
# depend on them); bpy from PyPI asks for the same.
[[ $RELEASE == sid ]] && PACKAGES+=(python3-cattr python3-requests python3-zstandard)
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"

log() { printf '[provision_blender] %s\n' "$*" >&2; }

if [[ $(id -u) -ne 0 ]]; then
    log "must run as root (debootstrap/chroot/mount)"; exit 1
fi

mkdir -p "$(dirname "$DIR")"
# Serialise concurrent runs (several engineers / CI on the same machine).
exec 9>"$DIR.lock"
flock 9

# Runs a command in the chroot with /proc, /sys, /dev mounted in a private mount
# namespace (nothing stays mounted on the host). See scripts/real_blender.
in_chroot() { "$HERE/real_blender" --root "$DIR" --no-bind "$@"; }

blender_works() {
    [[ -x "$DIR/usr/bin/blender" && -f "$DIR/.radiosity-provisioned" ]] || return 1
    # provisioned with this package list (a longer list installs the rest)
    [[ "$(cat "$DIR/.radiosity-provisioned")" == "${PACKAGES[*]}" ]] || return 1
    in_chroot /usr/bin/blender -b --factory-startup --python-expr \
        'import bpy,sys; print("RB_VERSION", bpy.app.version_string); sys.exit(0)' \
        2>/dev/null | grep -q "^RB_VERSION $WANT_VERSION"
}

# Blender looks up mounts via /etc/mtab, which minbase does not create (the link
# dangles outside the chroot, hence -L).
fix_mtab() {
    if [[ -d "$DIR/etc" && ! -L "$DIR/etc/mtab" ]]; then
        ln -sfn ../proc/self/mounts "$DIR/etc/mtab"
    fi
}
fix_mtab
if blender_works; then
    log "already provisioned: $DIR"
    exit 0
fi

start=$SECONDS
if ! command -v debootstrap >/dev/null; then
    log "installing debootstrap"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
fi

if [[ ! -x "$DIR/usr/bin/apt-get" || ! -f "$DIR/.radiosity-debootstrap-done" ]]; then
    if [[ -e "$DIR" ]]; then
        log "removing incomplete chroot $DIR"
        if grep -qF " $DIR/" /proc/self/mounts; then
            log "refusing: something is still mounted under $DIR"; exit 1
        fi
        rm -rf --one-file-system "$DIR"
    fi
    log "debootstrap $RELEASE -> $DIR"
    debootstrap --variant=minbase "$RELEASE" "$DIR" "$MIRROR" >"$DIR.debootstrap.log" 2>&1 || {
        tail -n 30 "$DIR.debootstrap.log" >&2; exit 1; }
    touch "$DIR/.radiosity-debootstrap-done"
    log "debootstrap done in $((SECONDS - start))s"
fi

cp -L /etc/resolv.conf "$DIR/etc/resolv.conf" 2>/dev/null || true
# never start services inside the chroot
printf '#!/bin/sh\nexit 101\n' >"$DIR/usr/sbin/policy-rc.d"
chmod +x "$DIR/usr/sbin/policy-rc.d"

log "apt-get install ${PACKAGES[*]}"
fix_mtab
in_chroot /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root \
    DEBIAN_FRONTEND=noninteractive LC_ALL=C \
    sh -c "apt-get $APT_OPTS update -qq && apt-get $APT_OPTS install -y -qq --no-install-recommends ${PACKAGES[*]} && apt-get clean" \
    >"$DIR.apt.log" 2>&1 || { tail -n 30 "$DIR.apt.log" >&2; exit 1; }
echo "${PACKAGES[*]}" >"$DIR/.radiosity-provisioned"

if ! blender_works; then
    log "blender installed but does not run; see: chroot $DIR blender -b"; exit 1
fi
log "provisioned $DIR in $((SECONDS - start))s"
