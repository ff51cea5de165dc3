#!/usr/bin/env bash
# run-vcan-tests.sh - canav's real-SocketCAN tests (tests/vcan.rs) in a throw-away VM.
#
# Builds `canav` and the `vcan` test binary on the host, boots Debian's kernel once under
# QEMU with vcan0 + vcan1 (tests/vm/vcan-vm.sh), runs the test binary there, and exits with
# its result. .ci/run calls this.
#
# Exit codes: 0 passed; 77 skipped because this machine cannot run the VM (the line
# "vcan-vm: SKIPPED: <reason>" says why: no root to install, apt/pip failed, no kernel with
# vcan, guest did not boot); anything else = failure (124 = guest timed out). Under CI=true
# .ci/run treats 77 as a failure: CI must run these tests, not skip them.
#
# Environment: CARGO_TARGET_DIR (target), VCAN_VM_* (see vcan-vm.sh), CANAV_VCAN_SECONDS
# (length of the replayed drive, 60), CANAV_VCAN_* (test inputs, see tests/vcan.rs).
set -uo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../.." && pwd)
cd "$root"
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$root/target}

log() { echo "run-vcan-tests: $*" >&2; }

log "building canav and the vcan test binary"
cargo build --bin canav || { log "FAILED: cargo build"; exit 1; }
json=$(cargo test --no-run --test vcan --message-format=json) || { log "FAILED: building tests/vcan.rs"; exit 1; }
bin=$(printf '%s\n' "$json" | sed -n 's/.*"executable":"\([^"]*\)".*"name":"vcan".*/\1/p; s/.*"name":"vcan".*"executable":"\([^"]*\)".*/\1/p' | head -n1)
if [[ -z $bin ]]; then
    # Field order differs between cargo versions; fall back to python if sed found nothing.
    bin=$(printf '%s\n' "$json" | python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "vcan":
        print(m["executable"])' | head -n1)
fi
[[ -n $bin && -x $bin ]] || { log "FAILED: cannot find the vcan test binary"; exit 1; }

export CANAV_BIN=$CARGO_TARGET_DIR/debug/canav
export VCAN_VM_IFACES="vcan0 vcan1"
# The test keeps its logs and candump captures here (shared read-write with the guest).
export VCAN_VM_SCRATCH=${VCAN_VM_SCRATCH:-$CARGO_TARGET_DIR/vcan-artifacts}
log "booting the VM: $bin"
# The vcan tests are #[ignore]d so that a host `cargo test` lists them as ignored rather than
# passing them; here they run (the latency benchmark stays out: bench/latency/run.sh runs it).
bash "$here/vcan-vm.sh" "$bin" --include-ignored --skip bench_latency_and_memory --test-threads=1 --nocapture
rc=$?
case $rc in
0) log "PASSED" ;;
77) log "SKIPPED, NOT PASSED: this machine cannot run the vcan VM (reason above); the vcan tests did not run" ;;
*) log "FAILED (exit $rc)" ;;
esac
exit "$rc"
