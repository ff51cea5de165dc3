#!/bin/bash
# bench/latency/guest-ab.sh - several latency bench runs in ONE vcan VM boot, so that binaries are
# compared under the same host load (the load of this shared host moves the absolute figures
# several-fold between boots). Also prints the guest's clocksource and the cost of one clock read.
#
#   RUNS="/path/canav-main::real /path/canav-new::real /path/canav-new:1:real" \
#   VCAN_VM_TIMEOUT=720 VCAN_VM_IFACES="vcan0 vcan1 vcan2" \
#   tests/vm/vcan-vm.sh bench/latency/guest-ab.sh target/debug/deps/vcan-<hash>
#
# RUNS: space-separated BINARY:THREADS:SCENARIOS (THREADS empty = canav's default); the vcan test
# binary is `cargo test --no-run --test vcan` (bench/latency/run.sh shows how to find it).
bin=$1
echo "clocksource $(cat /sys/devices/system/clocksource/clocksource0/current_clocksource)"
python3 -c 'import time;n=20000;t=time.perf_counter();[time.time() for _ in range(n)];d=time.perf_counter()-t;t=time.perf_counter();[None for _ in range(n)];e=time.perf_counter()-t;print("clock read %.2f us (loop alone %.2f us)"%(d/n*1e6,e/n*1e6))'
for v in $RUNS; do
    b=$(echo "$v" | cut -d: -f1); th=$(echo "$v" | cut -d: -f2); sc=$(echo "$v" | cut -d: -f3)
    echo "## CANAV_BIN=$b threads=${th:-default} scenarios $sc, guest load $(cut -d' ' -f1-3 /proc/loadavg)"
    env CANAV_BIN="$b" ${th:+CANAV_BENCH_THREADS=$th} CANAV_BENCH_SCENARIOS="$sc" "$bin" --ignored --exact \
        bench_latency_and_memory_requires_vcan --nocapture --test-threads=1 2>&1 | grep BENCH
done
