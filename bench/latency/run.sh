#!/usr/bin/env bash
# bench/latency/run.sh - the live path's latency, drops and memory: `canav run` (release build)
# on real SocketCAN in the vcan VM (tests/vm/vcan-vm.sh), Toyota RAV4 profile, two input buses.
#
#   bench/latency/run.sh [SCENARIOS]     # default real,real-sat,real-sat-nofilter
#
# Scenarios (tests/vcan.rs `bench_latency_and_memory_requires_vcan`, comma-separated):
#   real      the real RAV4 drive (../shared/fixtures/real/rav4_comma2k19, 60 s): can0
#             powertrain on vcan0 and can1 radar on vcan1 at the car's own rates, its u-blox
#             NMEA on a pty, solutions out on vcan2;
#   sim       a simulated RAV4 drive (`canav sim --car toyota_rav4_2017` of
#             bench/scenarios/rav4_30min.toml, made here on the host), its first
#             CANAV_BENCH_SECONDS (default 300) s, for stabler percentiles;
#   real-sat, sim-sat  the same plus filler frames (ids the DBC has and ids it does not) so that
#             each bus carries CANAV_BENCH_RATE (default 8900) frames/s: a saturated 1 Mbit/s bus;
#   ...-nofilter  any of them with `kernel_filter = false` (every frame up to canav).
# The frames are written by the test's own paced generator (tests/vm/load.rs; canplayer cannot
# reach these rates under emulation), and a plain reader on the same sockets measures the rate
# each bus really carried and the latency a trivial program gets (kernel rx timestamp ->
# read() returns), the reference for what the emulator itself costs.
#
# Printed (lines starting with BENCH, per scenario): the end-to-end latency (the generator's
# write of the frame that triggered a solution -> a client's read() of that solution's
# CANAV_Position on vcan2, exact per solution), canav's own loop latency p50/p90/p99 (its
# histogram canav_loop_latency_seconds, kernel rx timestamp of the triggering frame -> the
# solution's frames written, bucket-interpolated, ±12 %), the plain reader's, the solution age
# on the bus, drops (kernel socket -> canav: frames its socket should have delivered minus
# frames it received; the interfaces' rx_dropped; canav's input queue and output; kernel ->
# plain reader), canav's CPU time and RSS. Under software emulation (TCG: no vmx/svm on this host) every figure is
# several times what real hardware gives; compare canav with the plain reader, not with 10 ms.
#
# Environment: CANAV_BENCH_SECONDS (sim length, 300), CANAV_BENCH_RATE (8900),
# CANAV_BENCH_THREADS (canav's --threads), CANAV_BENCH_PROFILE (release; `dev` for the debug build), CANAV_BIN (a given binary, no build),
# VCAN_VM_* (tests/vm/vcan-vm.sh).
set -uo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
cd "$root"
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$root/target}
export CANAV_BENCH_SCENARIOS=${1:-${CANAV_BENCH_SCENARIOS:-real,real-sat,real-sat-nofilter}}
export CANAV_BENCH_SECONDS=${CANAV_BENCH_SECONDS:-300}
profile=${CANAV_BENCH_PROFILE:-release}
# CANAV_BIN set: that binary as it is (e.g. a saved build of an older commit, for before/after).
[[ -n ${CANAV_BIN:-} ]] && profile=given
case $profile in
given) ;;
release) cargo build --release --bin canav || exit 1; export CANAV_BIN=$CARGO_TARGET_DIR/release/canav ;;
dev) cargo build --bin canav || exit 1; export CANAV_BIN=$CARGO_TARGET_DIR/debug/canav ;;
*) echo "CANAV_BENCH_PROFILE must be release or dev" >&2; exit 2 ;;
esac
json=$(cargo test --no-run --test vcan --message-format=json) || exit 1
bin=$(printf '%s\n' "$json" | python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "vcan":
        print(m["executable"])' | head -n1)
[[ -n $bin ]] || { echo "cannot find the vcan test binary" >&2; exit 1; }
if [[ $CANAV_BENCH_SCENARIOS == *sim* ]]; then
    export CANAV_BENCH_SIM_DIR=$CARGO_TARGET_DIR/bench-data/latency-rav4-sim
    if [[ ! -s $CANAV_BENCH_SIM_DIR/can.candump.log ]]; then
        rm -rf "$CANAV_BENCH_SIM_DIR"
        "$CANAV_BIN" sim --scenario bench/scenarios/rav4_30min.toml --car toyota_rav4_2017 \
            --out "$CANAV_BENCH_SIM_DIR" >/dev/null || exit 1
    fi
fi
# Guest time: each scenario's drive in real time plus start-up and teardown.
budget=120
IFS=, read -ra scs <<<"$CANAV_BENCH_SCENARIOS"
for s in "${scs[@]}"; do
    case $s in real*) budget=$((budget + 200)) ;; *) budget=$((budget + ${CANAV_BENCH_SECONDS%.*} + 90)) ;; esac
done
export VCAN_VM_TIMEOUT=${VCAN_VM_TIMEOUT:-$budget}
export VCAN_VM_IFACES="vcan0 vcan1 vcan2"
echo "latency bench: $profile build, scenarios $CANAV_BENCH_SCENARIOS, host $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)" >&2
bash "$root/tests/vm/vcan-vm.sh" "$bin" --ignored --exact bench_latency_and_memory_requires_vcan --nocapture --test-threads=1
