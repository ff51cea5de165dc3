#!/usr/bin/env bash
# Runs the cargo-fuzz targets one after another (stable toolchain through RUSTC_BOOTSTRAP=1).
#   bash fuzz/run.sh [SECONDS_PER_TARGET] [TARGET...]     (default 600 s, all targets)
# Builds once (cargo fuzz build -s none -O -a: no sanitizer, canav has no unsafe code; overflow
# checks and debug assertions on), then runs each libFuzzer binary directly, so editing the
# sources while a long run goes on does not trigger a rebuild per target. The working corpus
# grows in fuzz/corpus/<target> (not committed), seeded from fuzz/seeds/<target>. A crash leaves
# its input in fuzz/artifacts/<target>/; fix it and copy the input to
# fuzz/regressions/<target>/, which `cargo test` replays (tests/it/fuzz_regressions.rs).
# Prints one line per target (executions, crashes); exits non-zero when any target crashed.
set -uo pipefail
cd "$(dirname "$0")"
secs=${1:-600}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(candump dbc nmea profile config state)
command -v cargo-fuzz >/dev/null 2>&1 || cargo install cargo-fuzz --version 0.13.2 --locked
RUSTC_BOOTSTRAP=1 cargo fuzz build -s none -O -a || exit 2
bin=$(pwd)/target/x86_64-unknown-linux-gnu/release
failed=0
for t in "${targets[@]}"; do
  max_len=4096
  case $t in dbc | profile | config) max_len=131072 ;; esac
  mkdir -p "corpus/$t" "artifacts/$t"
  # libFuzzer writes crash-*/oom-*/timeout-* into its working directory.
  (cd "artifacts/$t" && "$bin/$t" "../../corpus/$t" "../../seeds/$t" \
    -max_total_time="$secs" -max_len="$max_len" -timeout=20 -rss_limit_mb=2048 \
    -print_final_stats=1 >run.log 2>&1)
  rc=$?
  log="artifacts/$t/run.log"
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  crashes=$(find "artifacts/$t" -maxdepth 1 -type f \( -name 'crash-*' -o -name 'oom-*' -o -name 'timeout-*' \) | wc -l)
  echo "fuzz $t: ${execs:-?} executions in ${secs} s, ${crashes} crashes (exit $rc, log fuzz/$log)"
  if [ "$rc" -ne 0 ] || [ "$crashes" -gt 0 ]; then
    tail -40 "$log"
    failed=1
  fi
done
exit $failed
