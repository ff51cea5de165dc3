#!/usr/bin/env bash
# vcan-vm.sh - run one command inside a throw-away QEMU guest that has a real
# SocketCAN interface (vcan0), on a host whose own kernel has no CAN support.
#
# Usage:
#   vcan-vm.sh COMMAND [ARG...]
#
#   e.g. vcan-vm.sh sh -c 'candump -n 20 vcan0 & sleep 1; cangen -n 20 -g 10 vcan0; wait'
#        vcan-vm.sh target/debug/deps/vcan-0123456789abcdef --nocapture
#
# What it does:
#   1. Installs what is missing (first run only, needs root): qemu-system-x86,
#      Debian's stock kernel (linux-image-amd64: it ships can.ko, can-raw.ko,
#      vcan.ko and the 9p/virtio modules), kmod, udev, busybox-static,
#      iproute2, can-utils, and virtme-ng (PyPI, in a private venv).
#   2. Boots that kernel with virtme-ng (`vng`). The guest's root filesystem is
#      the host's own "/" over 9p, read-only, with throw-away tmpfs overlays on
#      /etc /lib /home /opt /srv /usr /var /tmp (guest writes there vanish).
#      The current directory is shared read-write (so files the command writes
#      there land on the host), as is $VCAN_VM_SCRATCH if you set it.
#   3. In the guest, as root: loads can, can_raw and vcan, runs
#      `ip link add dev vcan0 type vcan && ip link set up vcan0`, cd's to the
#      host's current directory, runs COMMAND with the host's environment.
#   4. Streams the command's stdout/stderr to this script's stdout/stderr
#      (this script's own messages go to stderr, prefixed "vcan-vm:"), then
#      exits with the command's exit code.
#
# Exit codes: the command's own; 124 if the guest ran past VCAN_VM_TIMEOUT;
# 77 (SKIP_RC) when this machine cannot run the guest at all (not root and
# something is missing, apt/pip failed, no kernel with vcan.ko, or the guest
# never booted far enough to report an exit code); a line starting with
# "vcan-vm: SKIPPED:" on stderr then says why; 2 for a usage error.
#
# canav's copy of shared/recipes/vcan-vm.sh: same mechanism, plus the
# SKIPPED/77 reporting that .ci/run relies on, and vcan0 + vcan1 by default.
#
# Settings (environment variables, all optional):
#   VCAN_VM_TIMEOUT  seconds for boot + command before the guest is killed (600)
#   VCAN_VM_ACCEL    auto | kvm | tcg. auto = kvm only if /dev/kvm is usable AND
#                    the CPU shows vmx/svm; else tcg, i.e. software emulation
#                    (a /dev/kvm without vmx/svm, as on the hosts this was made
#                    on, cannot run a stock kernel at a useful speed)
#   VCAN_VM_MEMORY   guest memory, qemu -m syntax (1G)
#   VCAN_VM_CPUS     guest vCPUs (number of host cores)
#   VCAN_VM_IFACES   vcan interfaces to create ("vcan0 vcan1")
#   VCAN_VM_MODULES  extra kernel modules to load, e.g. "can_bcm can_isotp can_gw"
#   VCAN_VM_RW_CWD   1 = share the current directory read-write (1), 0 = read-only
#   VCAN_VM_SCRATCH  a host directory to share read-write (also exported to the
#                    command under that name); unset = none
#   VCAN_VM_KERNEL   kernel image to boot (newest /boot/vmlinuz-* with vcan.ko)
#   VCAN_VM_HOME     where the virtme-ng venv lives (/opt/vcan-vm)
#   VCAN_VM_VERBOSE  1 = show the guest kernel's console on stderr (0)
#   VCAN_VM_NO_INSTALL 1 = never install anything; fail if something is missing
# Inside the guest the command also sees VCAN_VM_GUEST=1.

set -euo pipefail

VNG_VERSION=1.42          # virtme-ng release this recipe was tested with
VCAN_VM_TIMEOUT=${VCAN_VM_TIMEOUT:-600}
VCAN_VM_ACCEL=${VCAN_VM_ACCEL:-auto}
VCAN_VM_MEMORY=${VCAN_VM_MEMORY:-1G}
VCAN_VM_CPUS=${VCAN_VM_CPUS:-$(nproc)}
VCAN_VM_IFACES=${VCAN_VM_IFACES:-vcan0 vcan1}
VCAN_VM_MODULES=${VCAN_VM_MODULES:-}
VCAN_VM_RW_CWD=${VCAN_VM_RW_CWD:-1}
VCAN_VM_HOME=${VCAN_VM_HOME:-/opt/vcan-vm}
VCAN_VM_VERBOSE=${VCAN_VM_VERBOSE:-0}
VCAN_VM_NO_INSTALL=${VCAN_VM_NO_INSTALL:-0}
VENV=$VCAN_VM_HOME/venv

SKIP_RC=77
log() { echo "vcan-vm: $*" >&2; }
die() { log "error: $*"; exit 125; }
# The machine cannot run the guest: say so on one greppable line, distinct code.
skip() { echo "vcan-vm: SKIPPED: $*" >&2; exit "$SKIP_RC"; }

if [[ $# -eq 0 || $1 == -h || $1 == --help ]]; then
    sed -n '2,/^$/s/^# \{0,1\}//p' "${BASH_SOURCE[0]}" >&2
    exit 2
fi

# ---------------------------------------------------------------------------
# 1. One-time install of what is missing.
# ---------------------------------------------------------------------------
pkg_installed() { [[ $(dpkg-query -W -f='${db:Status-Status}' "$1" 2>/dev/null) == installed ]]; }

# A kernel image in /boot whose modules directory has vcan.ko (newest wins).
find_kernel() {
    local k v found=
    for k in $(printf '%s\n' /boot/vmlinuz-* | sort -V); do
        v=${k#/boot/vmlinuz-}
        if compgen -G "/lib/modules/$v/kernel/drivers/net/can/vcan.ko*" >/dev/null; then
            found=$k
        fi
    done
    echo "$found"
}

apt_install() {
    # --no-remove: never let a dependency conflict silently uninstall something.
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
        --no-remove -o DPkg::Lock::Timeout=300 "$@"
}

ensure_installed() {
    local pkgs=() qemu_opts=() p qu codename apt_updated=0

    for p in kmod udev iproute2 busybox-static can-utils file; do
        pkg_installed "$p" || pkgs+=("$p")
    done
    if [[ -z ${VCAN_VM_KERNEL:-} && -z $(find_kernel) ]]; then
        pkgs+=(linux-image-amd64)
        # The kernel package wants an initramfs generator. virtme-ng makes its
        # own initramfs, so take the tiny one unless one is already installed.
        pkg_installed initramfs-tools || pkg_installed dracut ||
            pkg_installed tiny-initramfs || pkgs+=(tiny-initramfs)
    fi
    local need_qemu=0
    command -v qemu-system-x86_64 >/dev/null || need_qemu=1
    local need_vng=0
    [[ -x $VENV/bin/vng ]] &&
        compgen -G "$VENV/lib/python3*/site-packages/virtme_ng-$VNG_VERSION.dist-info" >/dev/null ||
        need_vng=1

    [[ ${#pkgs[@]} -eq 0 && $need_qemu == 0 && $need_vng == 0 ]] && return 0
    [[ $VCAN_VM_NO_INSTALL == 1 ]] &&
        skip "missing: ${pkgs[*]} $( ((need_qemu)) && echo qemu-system-x86) $( ((need_vng)) && echo virtme-ng) (VCAN_VM_NO_INSTALL=1)"
    [[ $EUID -eq 0 ]] || skip "not root, cannot install: ${pkgs[*]} $( ((need_qemu)) && echo qemu-system-x86) $( ((need_vng)) && echo virtme-ng)"
    command -v apt-get >/dev/null || skip "no apt-get on this machine to install ${pkgs[*]}"

    # Serialise concurrent first runs.
    exec 9>/var/lock/vcan-vm-install.lock
    flock 9
    local t0=$SECONDS
    log "installing (one time): ${pkgs[*]} $( ((need_qemu)) && echo qemu-system-x86) $( ((need_vng)) && echo "virtme-ng==$VNG_VERSION")"

    if [[ ${#pkgs[@]} -gt 0 || $need_qemu == 1 ]]; then
        apt-get update -q >&2 || skip "apt-get update failed (no network or mirror?)"
        apt_updated=1
    fi
    if [[ ${#pkgs[@]} -gt 0 ]]; then
        apt_install "${pkgs[@]}" >&2 || skip "apt-get install ${pkgs[*]} failed"
    fi

    if [[ $need_qemu == 1 ]]; then
        # qemu-system-x86 must match the qemu-utils already on the machine. The
        # rust machine image ships qemu-utils from bookworm-backports, and the
        # bookworm qemu-system-common "Breaks" it, so take qemu from the same
        # backports suite (pinned at priority 100: nothing else gets upgraded).
        qu=$(dpkg-query -W -f='${Version}' qemu-utils 2>/dev/null || true)
        if [[ $qu == *~bpo* ]]; then
            codename=$(. /etc/os-release && echo "$VERSION_CODENAME")
            if ! grep -rqs -- "$codename-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
                log "enabling $codename-backports (installed qemu-utils $qu comes from there)"
                # Reuse the mirror this machine is already configured with for the main suite.
                uri=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null)
                [[ -n $uri ]] || uri=$(awk '$1 == "deb" && $0 !~ /security/ {print $2; exit}' /etc/apt/sources.list 2>/dev/null)
                [[ -n $uri ]] || die "cannot find the Debian mirror in /etc/apt to add $codename-backports"
                cat >/etc/apt/sources.list.d/"$codename"-backports.sources <<EOF
Types: deb
URIs: $uri
Suites: $codename-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
                apt-get update -q >&2
            fi
            qemu_opts=(-t "$codename-backports")
        fi
        apt_install "${qemu_opts[@]}" qemu-system-x86 >&2 || skip "apt-get install qemu-system-x86 failed"
    fi

    if [[ $need_vng == 1 ]]; then
        mkdir -p "$VCAN_VM_HOME"
        if ! python3 -m venv --clear "$VENV" >&2; then
            ((apt_updated)) || apt-get update -q >&2
            apt_install python3-venv >&2
            /usr/bin/python3 -m venv --clear "$VENV" >&2
        fi
        "$VENV/bin/pip" install -q --disable-pip-version-check "virtme-ng==$VNG_VERSION" >&2 ||
            skip "pip install virtme-ng==$VNG_VERSION failed (no network?)"
    fi
    log "install done in $((SECONDS - t0)) s"
    flock -u 9
    exec 9>&-
}

ensure_installed

KERNEL=${VCAN_VM_KERNEL:-$(find_kernel)}
[[ -n $KERNEL && -r $KERNEL ]] || skip "no kernel image with vcan.ko found in /boot"

# ---------------------------------------------------------------------------
# 2. Accelerator: KVM only where it can really run a stock kernel.
# ---------------------------------------------------------------------------
case $VCAN_VM_ACCEL in
auto)
    if [[ -r /dev/kvm && -w /dev/kvm ]] && grep -qwE 'vmx|svm' /proc/cpuinfo; then
        ACCEL=kvm
    else
        ACCEL=tcg
    fi ;;
kvm | tcg) ACCEL=$VCAN_VM_ACCEL ;;
*) log "VCAN_VM_ACCEL must be auto, kvm or tcg"; exit 2 ;;
esac

# ---------------------------------------------------------------------------
# 3. A private work dir (shared read-write with the guest) holding the guest
#    script, the exit-code file and the FIFOs that carry the guest's output.
# ---------------------------------------------------------------------------
WORK=$(mktemp -d /tmp/vcan-vm.XXXXXX)
VNG_PID=
cleanup() {
    [[ -n $VNG_PID ]] && kill -TERM "$VNG_PID" 2>/dev/null || true
    rm -rf "$WORK"
}
trap cleanup EXIT
# On Ctrl-C / CI cancel: `timeout` passes the signal on to its whole process
# group (vng, virtme-run, qemu), so nothing is left running.
trap 'log "interrupted"; exit 130' INT
trap 'log "terminated"; exit 143' TERM HUP

# vng's --rwdir accepts only these characters in a path.
safe_path() { [[ $1 =~ ^[a-zA-Z0-9_+\ /.-]+$ ]]; }

VNG_ARGS=(--run "$KERNEL" --name vcan-vm --memory "$VCAN_VM_MEMORY" --cpus "$VCAN_VM_CPUS"
    --rwdir "$WORK")
[[ $ACCEL == tcg ]] && VNG_ARGS+=(--disable-kvm)
[[ $VCAN_VM_VERBOSE == 1 ]] && VNG_ARGS+=(--verbose)
if [[ $VCAN_VM_RW_CWD == 1 && $PWD != / ]]; then
    if safe_path "$PWD"; then
        VNG_ARGS+=(--rwdir "$PWD")
    else
        log "warning: current directory has characters vng cannot share read-write; it stays read-only"
    fi
fi
if [[ -n ${VCAN_VM_SCRATCH:-} ]]; then
    mkdir -p "$VCAN_VM_SCRATCH"
    VCAN_VM_SCRATCH=$(cd "$VCAN_VM_SCRATCH" && pwd)
    safe_path "$VCAN_VM_SCRATCH" || die "VCAN_VM_SCRATCH path has characters vng cannot share"
    export VCAN_VM_SCRATCH
    VNG_ARGS+=(--rwdir "$VCAN_VM_SCRATCH")
fi

# The guest script. Everything is quoted with printf %q, so any argv and any
# environment value survive the trip unchanged.
{
    echo '#!/bin/bash'
    echo '# generated by vcan-vm.sh; runs as root inside the guest'
    # The host environment (the guest's init would otherwise start with a
    # minimal one), minus what describes this particular shell.
    for v in $(compgen -e); do
        case $v in PWD | OLDPWD | SHLVL | _ | HOSTNAME | BASH_* | SHELLOPTS | BASHOPTS) continue ;; esac
        printf 'export %s=%q\n' "$v" "${!v}"
    done
    echo 'export VCAN_VM_GUEST=1'
    echo 'PATH=$PATH:/usr/local/sbin:/usr/sbin:/sbin   # for modprobe and ip'
    printf 'rcfile=%q\n' "$WORK/exit-code"
    printf 'ifaces=(%s)\n' "$VCAN_VM_IFACES"
    printf 'modules=(can can_raw vcan %s)\n' "$VCAN_VM_MODULES"
    printf 'cwd=%q\n' "$PWD"
    printf 'cmd=('; printf '%q ' "$@"; printf ')\n'
    cat <<'EOF'
fail() { echo "vcan-vm (guest): $*" >&2; echo 125 >"$rcfile"; exit 125; }
modprobe -a "${modules[@]}" || fail "modprobe ${modules[*]} failed"
# vcan hands every sent frame to netif_rx: under software emulation softirqs fall behind a
# canplayer burst and the per-CPU backlog (netdev_max_backlog, 1000 by default) drops frames
# for every reader alike (counted in /proc/net/softnet_stat, second column).
echo 100000 >/proc/sys/net/core/netdev_max_backlog || fail "cannot raise netdev_max_backlog"
for i in "${ifaces[@]}"; do
    ip link add dev "$i" type vcan && ip link set up "$i" || fail "could not bring up $i"
done
cd -- "$cwd" || fail "cannot cd to $cwd"
"${cmd[@]}"
rc=$?
echo "$rc" >"$rcfile"
exit "$rc"
EOF
} >"$WORK/guest.sh"
chmod 700 "$WORK/guest.sh"

# ---------------------------------------------------------------------------
# 4. Boot, run, stream. virtme-ng hands the guest's stdout/stderr to qemu as
#    "file" character devices opened on /proc/self/fd/1 and /2. qemu opens
#    them with O_TRUNC, so if our stdout were a regular file (CI redirecting
#    to a log) it would be truncated and overwritten from offset 0, and a
#    socket cannot be opened that way at all. Hence: always hand vng FIFOs,
#    and copy them to our real stdout/stderr with cat.
# ---------------------------------------------------------------------------
mkfifo "$WORK/out" "$WORK/err"
cat "$WORK/out" &
CAT_OUT=$!
cat "$WORK/err" >&2 &
CAT_ERR=$!

# Pass our stdin on to the guest command (a background job would otherwise
# get /dev/null), except a terminal: `timeout` runs qemu in its own process
# group, and a read from the terminal there would stop it (SIGTTIN). A closed
# stdin becomes /dev/null too.
if [[ -t 0 ]] || ! { exec 5<&0; } 2>/dev/null; then exec 5</dev/null; fi

log "booting $(basename "$KERNEL") (accel=$ACCEL, ${VCAN_VM_CPUS} vCPU, $VCAN_VM_MEMORY), running: $*"
T0=$(date +%s.%N)
export PATH="$VENV/bin:$PATH"          # vng runs virtme-run from PATH
set +e
timeout --kill-after=10 "$VCAN_VM_TIMEOUT" \
    vng "${VNG_ARGS[@]}" --exec "/bin/bash $WORK/guest.sh" \
    <&5 >"$WORK/out" 2>"$WORK/err" 5<&- &
VNG_PID=$!
wait "$VNG_PID"
VNG_RC=$?
VNG_PID=
wait "$CAT_OUT" "$CAT_ERR"
set -e
ELAPSED=$(awk -v a="$T0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }')

# ---------------------------------------------------------------------------
# 5. Exit with the command's exit code (written by the guest script into the
#    shared work dir; vng's own code is only used when that is missing).
# ---------------------------------------------------------------------------
if [[ -s $WORK/exit-code ]]; then
    RC=$(<"$WORK/exit-code")
elif [[ $VNG_RC == 124 || $VNG_RC == 137 ]]; then
    log "guest timed out after ${VCAN_VM_TIMEOUT} s"
    RC=124
else
    log "guest exited (vng code $VNG_RC) without reporting the command's exit code; rerun with VCAN_VM_VERBOSE=1 to see its console"
    RC=$SKIP_RC
    echo "vcan-vm: SKIPPED: the guest did not boot or could not set up vcan (vng code $VNG_RC)" >&2
fi
log "guest done in ${ELAPSED} s, exit code $RC"
exit "$RC"
