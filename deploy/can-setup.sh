#!/usr/bin/env bash
# can-setup.sh - bring up the CAN interfaces canav uses.
#
#   can-setup.sh can  [IFACE...]   real controllers (default can0 can1): bitrate, automatic
#                                  bus-off restart, bus-error reporting, then up
#   can-setup.sh vcan [IFACE...]   virtual buses (default vcan0 vcan1) for bench tests
#   can-setup.sh down [IFACE...]   take interfaces down (vcan: delete them)
#
# Settings (environment): BITRATE (500000), DBITRATE (unset = classic CAN; set = CAN FD with
# this data bitrate), RESTART_MS (100: the controller leaves bus-off by itself after 100 ms;
# canav counts every bus-off in canav_can_bus_off_total), TXQUEUELEN (1000).
# Needs root (CAP_NET_ADMIN; vcan also modprobe).
set -euo pipefail

BITRATE=${BITRATE:-500000}
DBITRATE=${DBITRATE:-}
RESTART_MS=${RESTART_MS:-100}
TXQUEUELEN=${TXQUEUELEN:-1000}

usage() { sed -n '2,/^$/s/^# \{0,1\}//p' "$0" >&2; exit 2; }
[[ $# -ge 1 ]] || usage
mode=$1; shift

case $mode in
vcan)
    [[ $# -gt 0 ]] || set -- vcan0 vcan1
    modprobe vcan 2>/dev/null || true
    for i in "$@"; do
        ip link show dev "$i" >/dev/null 2>&1 || ip link add dev "$i" type vcan
        ip link set dev "$i" txqueuelen "$TXQUEUELEN"
        ip link set up dev "$i"
        echo "can-setup: $i up (vcan)"
    done ;;
can)
    [[ $# -gt 0 ]] || set -- can0 can1
    for i in "$@"; do
        ip link set dev "$i" down 2>/dev/null || true
        if [[ -n $DBITRATE ]]; then
            ip link set dev "$i" type can bitrate "$BITRATE" dbitrate "$DBITRATE" fd on \
                restart-ms "$RESTART_MS" berr-reporting on
        else
            ip link set dev "$i" type can bitrate "$BITRATE" restart-ms "$RESTART_MS" berr-reporting on
        fi
        ip link set dev "$i" txqueuelen "$TXQUEUELEN"
        ip link set up dev "$i"
        echo "can-setup: $i up (bitrate $BITRATE${DBITRATE:+, FD data bitrate $DBITRATE})"
    done ;;
down)
    for i in "$@"; do
        if [[ $(cat "/sys/class/net/$i/type" 2>/dev/null) == 280 ]] && ip -d link show dev "$i" | grep -q vcan; then
            ip link del dev "$i"
        else
            ip link set dev "$i" down
        fi
    done ;;
*) usage ;;
esac
