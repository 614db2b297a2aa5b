#!/usr/bin/env bash
# Prepares everything `run.sh` boots: the host packages (qemu, a static busybox, kmod,
# v4l-utils), a stock Debian kernel unpacked into a cache folder, and a fresh initramfs
# holding busybox, the guest /init and the decompressed modules in insmod order.
#
# Idempotent: packages already installed and a kernel already unpacked are reused; the
# initramfs (a few MB, about a second) is rebuilt every time so it never goes stale.
#
# Environment:
#   ARMCAL_V4L2VM_CACHE       cache folder (default: <repo>/.cache/v4l2vm)
#   ARMCAL_V4L2VM_KERNEL_PKG  kernel package, e.g. linux-image-6.1.0-58-amd64
#                             (default: a kernel already in the cache, else the one
#                             Debian's linux-image-amd64 depends on)
#
# Prints nothing on success but a few progress lines on stderr; writes
# $CACHE/vm.env with KVER, KERNEL (vmlinuz path) and INITRD for run.sh.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
CACHE="${ARMCAL_V4L2VM_CACHE:-$REPO/.cache/v4l2vm}"
# Modules the guest needs, in the order they are loaded (each with its dependencies first):
# the virtio PCI transport and 9p for the host root, overlay to make it writable in RAM,
# then the virtual camera.
GUEST_MODULES=(virtio_pci 9pnet_virtio 9p overlay vivid)
# Host packages: command or file that proves each one is there.
declare -A PACKAGES=(
    [qemu-system-x86]=qemu-system-x86_64
    [busybox-static]=/bin/busybox
    [kmod]=depmod
    [v4l-utils]=v4l2-ctl
    [xz-utils]=xz
    [gzip]=gzip
)

log() { echo "v4l2vm setup: $*" >&2; }
die() { echo "v4l2vm setup: error: $*" >&2; exit 1; }

apt_updated=0
apt_update_once() {
    if [ "$apt_updated" = 0 ]; then
        log "apt-get update"
        apt-get update -qq >&2 || die "apt-get update failed"
        apt_updated=1
    fi
}

is_installed() {
    [ "$(dpkg-query -W -f='${db:Status-Status}' "$1" 2>/dev/null)" = installed ]
}

ensure_packages() {
    local missing=() pkg
    for pkg in "${!PACKAGES[@]}"; do
        # busybox-static specifically: the dynamic `busybox` package would not run in an
        # initramfs that has no libc.
        if [ "$pkg" = busybox-static ]; then
            is_installed busybox-static || missing+=("$pkg")
        elif ! command -v "${PACKAGES[$pkg]}" >/dev/null 2>&1; then
            missing+=("$pkg")
        fi
    done
    [ "${#missing[@]}" = 0 ] && return 0
    if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
        die "missing packages: ${missing[*]} (install them: apt-get install --no-install-recommends ${missing[*]})"
    fi
    apt_update_once
    log "apt-get install ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        "${missing[@]}" >&2 || die "apt-get install ${missing[*]} failed"
}

# Echoes the kernel release (e.g. 6.1.0-58-amd64) unpacked under $CACHE/kernel/<release>.
ensure_kernel() {
    local pkg="${ARMCAL_V4L2VM_KERNEL_PKG:-}" kver dir
    if [ -z "$pkg" ]; then
        # Reuse a kernel already unpacked (newest first) before asking apt.
        for dir in $(ls -1d "$CACHE"/kernel/*/ 2>/dev/null | sort -rV); do
            if [ -f "$dir/.unpacked" ]; then basename "$dir"; return 0; fi
        done
        pkg="$(apt-cache depends linux-image-amd64 2>/dev/null \
            | sed -n 's/^ *Depends: \(linux-image-[^ ]*\)$/\1/p' | head -n1)"
        if [ -z "$pkg" ]; then
            apt_update_once
            pkg="$(apt-cache depends linux-image-amd64 2>/dev/null \
                | sed -n 's/^ *Depends: \(linux-image-[^ ]*\)$/\1/p' | head -n1)"
        fi
        [ -n "$pkg" ] || die "cannot find Debian's kernel package (apt-cache depends linux-image-amd64 gave nothing)"
    fi
    kver="${pkg#linux-image-}"
    dir="$CACHE/kernel/$kver"
    if [ -f "$dir/.unpacked" ]; then echo "$kver"; return 0; fi

    local dl="$CACHE/download"
    mkdir -p "$dl"
    rm -f "$dl"/*.deb
    log "apt-get download $pkg"
    # apt's sandbox user cannot write into a root-owned cache folder; downloading as root
    # there is intended, so silence that one warning.
    if ! (cd "$dl" && apt-get download -q "$pkg" 2>&1 | grep -v 'unsandboxed' >&2; \
          [ "${PIPESTATUS[0]}" = 0 ]); then
        apt_update_once
        (cd "$dl" && apt-get download -q "$pkg" 2>&1 | grep -v 'unsandboxed' >&2; \
         [ "${PIPESTATUS[0]}" = 0 ]) || die "apt-get download $pkg failed"
    fi
    log "unpacking $pkg"
    rm -rf "$dir"
    mkdir -p "$dir"
    dpkg-deb -x "$dl"/"$pkg"_*.deb "$dir" || die "dpkg-deb -x failed for $pkg"
    [ -f "$dir/boot/vmlinuz-$kver" ] || die "$pkg has no /boot/vmlinuz-$kver"
    # The .deb ships no modules.dep: build it so modprobe can resolve the load order.
    depmod -b "$dir" "$kver" || die "depmod -b $dir $kver failed"
    extract_vmlinux "$dir/boot/vmlinuz-$kver" "$dir/boot/vmlinux-$kver" \
        || log "no ELF kernel inside vmlinuz-$kver: booting the bzImage (slower)"
    rm -f "$dl"/*.deb
    touch "$dir/.unpacked"
    echo "$kver"
}

# Writes the uncompressed ELF kernel inside a bzImage to $2 and succeeds, or fails when no
# payload decompresses to an ELF. qemu boots that ELF through its PVH entry (CONFIG_PVH), which
# skips the in-guest decompression: about 10 s less per boot under TCG.
extract_vmlinux() {
    local bz="$1" out="$2" magic tool off
    for magic in xz zstd gzip; do
        case "$magic" in
            xz) off="$(grep -abo $'\xfd7zXZ' "$bz" | head -n1 | cut -d: -f1)"; tool="xz -dc --single-stream" ;;
            zstd) off="$(grep -abo $'\x28\xb5\x2f\xfd' "$bz" | head -n1 | cut -d: -f1)"; tool="zstd -qdc" ;;
            gzip) off="$(grep -abo $'\x1f\x8b\x08' "$bz" | head -n1 | cut -d: -f1)"; tool="gzip -dc" ;;
        esac
        [ -n "$off" ] && command -v "${tool%% *}" >/dev/null || continue
        # Trailing bytes after the payload make the decompressors complain: judge by the result.
        tail -c +"$((off + 1))" "$bz" | $tool >"$out.tmp" 2>/dev/null || true
        if [ "$(head -c 4 "$out.tmp" | od -An -tx1 | tr -d ' \n')" = 7f454c46 ]; then
            mv "$out.tmp" "$out"
            return 0
        fi
    done
    rm -f "$out.tmp"
    return 1
}

# Copies one module into the initramfs staging folder, decompressed (busybox insmod does
# not read .ko.xz / .ko.zst).
stage_module() {
    local src="$1" dst="$2"
    case "$src" in
        *.ko) cp "$src" "$dst" ;;
        *.ko.xz) xz -dc "$src" >"$dst" ;;
        *.ko.zst) zstd -qdc "$src" >"$dst" ;;
        *.ko.gz) gzip -dc "$src" >"$dst" ;;
        *) die "unknown module file type: $src" ;;
    esac
}

build_initramfs() {
    local kver="$1" kdir="$CACHE/kernel/$1" stage="$CACHE/initramfs.d"
    rm -rf "$stage"
    mkdir -p "$stage"/{bin,dev,proc,sys,lower,rw,host,modules}
    cp /bin/busybox "$stage/bin/busybox"
    ln -s busybox "$stage/bin/sh"
    cp "$HERE/init" "$stage/init"
    chmod 755 "$stage/init"

    # Resolve the insmod order: every dependency before its user, each module once.
    local order="$stage/modules/order" seen=" " n=0 mod deps line path name
    : >"$order"
    for mod in "${GUEST_MODULES[@]}"; do
        deps="$(modprobe -d "$kdir" -S "$kver" --show-depends "$mod" 2>&1)" \
            || die "modprobe --show-depends $mod failed for $kver: $deps"
        while read -r line; do
            case "$line" in
                builtin\ *) continue ;;
                insmod\ *) ;;
                *) die "unexpected modprobe output for $mod: $line" ;;
            esac
            path="${line#insmod }"
            path="${path%% *}"
            name="$(basename "$path")"
            name="${name%%.ko*}"
            case "$seen" in *" $name "*) continue ;; esac
            seen="$seen$name "
            n=$((n + 1))
            stage_module "$path" "$stage/modules/$name.ko"
            echo "$name" >>"$order"
        done <<<"$deps"
    done
    grep -qx vivid "$order" || die "vivid is not in $kver's modules"
    log "initramfs: $n modules for $kver"

    (cd "$stage" && find . | busybox cpio -o -H newc -R 0:0 2>/dev/null) \
        | gzip -1 >"$CACHE/initramfs.cpio.gz.tmp"
    mv "$CACHE/initramfs.cpio.gz.tmp" "$CACHE/initramfs.cpio.gz"
}

main() {
    mkdir -p "$CACHE"
    ensure_packages
    local kver
    kver="$(ensure_kernel)"
    build_initramfs "$kver"
    local kernel="$CACHE/kernel/$kver/boot/vmlinux-$kver"
    [ -f "$kernel" ] || kernel="$CACHE/kernel/$kver/boot/vmlinuz-$kver"
    cat >"$CACHE/vm.env" <<EOF
KVER=$kver
KERNEL=$kernel
INITRD=$CACHE/initramfs.cpio.gz
EOF
}

main "$@"
