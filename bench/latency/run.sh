#!/usr/bin/env bash
# bench/latency/run.sh - loop latency (CAN frame in -> solution frames out) and memory of
# `canav run` on real SocketCAN, in the vcan VM (tests/vm/vcan-vm.sh).
#
#   bench/latency/run.sh [SECONDS]      # default 300 s of generated drive, replayed in real time
#
# Replays a generated drive (reference vehicle, ~260 frames/s on vcan0, 10 Hz GNSS on a pty)
# with canplayer in real time and prints (lines starting with BENCH):
#   - p50/p90/p99 of canav_loop_latency_seconds: kernel receive timestamp of the triggering
#     frame -> the solution's frames written to vcan1 (bucket-interpolated, ±12%);
#   - the solution age on the bus: candump time of CANAV_Position - its CANAV_Time epoch
#     (includes waiting for the frame that crosses the output epoch);
#   - canav's RSS at start and end, and its peak (VmHWM).
# Build: the dev profile (dependencies at opt-level 2) unless CANAV_BENCH_OPT=2, which builds
# canav itself at opt-level 2 too. Under software emulation (TCG) expect several times the
# latency of real hardware; the numbers are an upper bound.
set -uo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
cd "$root"
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$root/target}
export CANAV_BENCH_SECONDS=${1:-${CANAV_BENCH_SECONDS:-300}}
[[ -n ${CANAV_BENCH_OPT:-} ]] && export CARGO_PROFILE_DEV_OPT_LEVEL=$CANAV_BENCH_OPT CARGO_PROFILE_TEST_OPT_LEVEL=$CANAV_BENCH_OPT
cargo build --bin canav || exit 1
json=$(cargo test --no-run --test vcan --message-format=json) || exit 1
bin=$(printf '%s\n' "$json" | python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "vcan":
        print(m["executable"])' | head -n1)
export CANAV_BIN=$CARGO_TARGET_DIR/debug/canav VCAN_VM_IFACES="vcan0 vcan1"
export VCAN_VM_TIMEOUT=$((${CANAV_BENCH_SECONDS%.*} + 300))
bash "$root/tests/vm/vcan-vm.sh" "$bin" --ignored --exact bench_latency_and_memory_requires_vcan --nocapture --test-threads=1
