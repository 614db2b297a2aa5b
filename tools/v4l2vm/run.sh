#!/usr/bin/env bash
# `make test-v4l2`: boots a stock Debian kernel under qemu with the vivid virtual camera
# and runs the repository's `v4l2_device` tests inside it, against a real kernel V4L2
# device. The guest mounts this machine's root read-only over 9p and chroots into it, so
# the tests run with the repository's own .venv. Exits with pytest's status from inside
# the guest: 0 only if the tests passed; a boot failure or timeout is a failure.
#
# Environment (all optional):
#   ARMCAL_V4L2VM_ACCEL    auto (default: KVM if a probe boot works, else TCG) | kvm | tcg
#   ARMCAL_V4L2VM_TIMEOUT  seconds for the whole test boot (default 600)
#   ARMCAL_V4L2VM_CACHE    cache folder (default <repo>/.cache/v4l2vm)
#   ARMCAL_V4L2VM_VIVID    vivid module parameters (default node_types=0x1: capture only)
#   ARMCAL_V4L2VM_SETUP    shell command run in the guest before pytest (e.g. v4l2-ctl)
#   ARMCAL_V4L2VM_PYTEST   extra pytest arguments (e.g. -k smoke, -x)
#   ARMCAL_V4L2_DEVICE     capture node inside the guest (default /dev/video0)
# Console log of the last run: $CACHE/console.log (probe boot: $CACHE/probe.log).
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
export ARMCAL_V4L2VM_CACHE="${ARMCAL_V4L2VM_CACHE:-$REPO/.cache/v4l2vm}"
CACHE="$ARMCAL_V4L2VM_CACHE"
ACCEL="${ARMCAL_V4L2VM_ACCEL:-auto}"
TIMEOUT="${ARMCAL_V4L2VM_TIMEOUT:-600}"
PROBE_TIMEOUT=15
DEVICE="${ARMCAL_V4L2_DEVICE:-/dev/video0}"
PYTHON="$REPO/.venv/bin/python"
LOG="$CACHE/console.log"

say() { echo "v4l2vm: $*" >&2; }
die() { echo "v4l2vm: FAILED: $*" >&2; exit 1; }

# Paths travel on the kernel command line and inside guest shell strings.
for p in "$REPO" "$CACHE"; do
    case "$p" in
        *[[:space:]\'\"\\\$\`]*) die "path '$p' contains a space or quote; move the checkout or set ARMCAL_V4L2VM_CACHE" ;;
    esac
done
case "$ACCEL" in auto | kvm | tcg) ;; *) die "ARMCAL_V4L2VM_ACCEL must be auto, kvm or tcg, not '$ACCEL'" ;; esac
[[ "$TIMEOUT" =~ ^[1-9][0-9]*$ ]] || die "ARMCAL_V4L2VM_TIMEOUT must be a whole number of seconds, not '$TIMEOUT'"
[ -x "$PYTHON" ] || die "$PYTHON not found: run 'make venv' first"

# One run at a time per cache folder: runs share the initramfs, job file and console log.
mkdir -p "$CACHE"
exec 9>"$CACHE/lock"
if ! flock -n 9; then
    say "another make test-v4l2 is using $CACHE: waiting for it (at most ${TIMEOUT}s)"
    flock -w "$TIMEOUT" 9 || die "the other run still holds $CACHE/lock after ${TIMEOUT}s"
fi

t0=$SECONDS
bash "$HERE/setup.sh"
# shellcheck disable=SC1091
. "$CACHE/vm.env"

# Every test module that uses the marker; the guest then selects by marker.
mapfile -t TESTS < <(cd "$REPO" && grep -l 'mark\.v4l2_device' tests/test_*.py 2>/dev/null | sort)
[ "${#TESTS[@]}" -gt 0 ] || die "no test module under tests/ is marked v4l2_device"

# The job file is sourced by the guest's sh: single-quote every value.
shq() { local q="'\\''"; printf "'%s'" "${1//\'/$q}"; }
{
    echo "REPO=$(shq "$REPO")"
    echo "PYTHON=$(shq "$PYTHON")"
    echo "DEVICE=$(shq "$DEVICE")"
    echo "TESTS=$(shq "${TESTS[*]}")"
    echo "PYTEST_ARGS=$(shq "-q --color=no -m v4l2_device ${ARMCAL_V4L2VM_PYTEST:-}")"
    echo "VIVID_PARAMS=$(shq "${ARMCAL_V4L2VM_VIVID:-node_types=0x1}")"
    echo "SETUP_CMD=$(shq "${ARMCAL_V4L2VM_SETUP:-true}")"
} >"$CACHE/job.env"

# qemu_boot ACCEL_ARGS MODE SECONDS LOGFILE: boots once, console to stdout and LOGFILE.
qemu_boot() {
    local accel_args="$1" mode="$2" seconds="$3" logfile="$4"
    # shellcheck disable=SC2086  # accel_args is a word list on purpose
    timeout --kill-after=10 "$seconds" qemu-system-x86_64 \
        $accel_args -smp 2 -m 2G \
        -nodefaults -display none -monitor none -serial stdio -no-reboot \
        -kernel "$KERNEL" -initrd "$INITRD" \
        -append "console=ttyS0 quiet loglevel=3 panic=-1 mitigations=off armcal.mode=$mode armcal.job=$CACHE/job.env" \
        -virtfs local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap \
        </dev/null 2>&1 | tr -d '\r' | tee "$logfile"
    return "${PIPESTATUS[0]}"
}

TCG="-accel tcg,thread=multi -cpu max"
KVM="-accel kvm -cpu host"
case "$ACCEL" in
    tcg) accel_args="$TCG" ;;
    kvm) accel_args="$KVM" ;;
    auto)
        # /dev/kvm may exist yet not boot a stock kernel (nested PVM): prove it with a
        # short boot that only prints a marker.
        accel_args="$TCG"
        if [ -d /sys/module/kvm_pvm ] && [ ! -d /sys/module/kvm_intel ] && [ ! -d /sys/module/kvm_amd ]; then
            say "/dev/kvm is PVM (kvm_pvm loaded), which cannot boot a stock kernel; using TCG"
        elif [ -r /dev/kvm ] && [ -w /dev/kvm ]; then
            if qemu_boot "$KVM" probe "$PROBE_TIMEOUT" "$CACHE/probe.log" >/dev/null 2>&1 \
                && grep -q '^ARMCAL_V4L2VM: probe ok' "$CACHE/probe.log"; then
                accel_args="$KVM"
            else
                say "KVM did not boot the kernel (see $CACHE/probe.log); using TCG"
            fi
        fi
        ;;
esac

say "booting $KVER ($accel_args), tests: ${TESTS[*]}; console log: $LOG"
t1=$SECONDS
set +e
qemu_boot "$accel_args" run "$TIMEOUT" "$LOG"
qemu_status=$?
set -e
t2=$SECONDS

# Anchored at the end only: a kernel message may share the console line.
status="$(sed -n 's/^.*ARMCAL_V4L2VM_STATUS=\([0-9][0-9]*\)$/\1/p' "$LOG" | tail -n1)"
if [ -z "$status" ]; then
    if [ "$qemu_status" = 124 ] || [ "$qemu_status" = 137 ]; then
        die "the VM did not finish within ${TIMEOUT}s (console log: $LOG)"
    fi
    die "the VM stopped without reporting a test status (qemu exit $qemu_status; boot failure? console log: $LOG)"
fi
say "guest status $status; setup and accelerator choice $((t1 - t0))s, VM $((t2 - t1))s"
if [ "$status" != 0 ]; then
    die "v4l2_device tests failed in the VM with status $status (console log: $LOG)"
fi
exit 0
