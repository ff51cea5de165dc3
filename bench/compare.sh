#!/usr/bin/env bash
# bench/compare.sh - canav against what a user would use instead, in one run on one machine
# (docs/performance.md explains the table). Sections:
#   (a) `canav dbc decode` vs python-cantools on the real RAV4 powertrain log x10 (538k can0
#       frames), same DBC, same JSONL and CSV columns; the outputs are compared value by
#       value (bench/decode/same_values.py), not only timed;
#   (b) `canav replay` of simulated drives: the 31-min two-bus RAV4 drive
#       (bench/scenarios/rav4_30min.toml) with the default system (auto: the profile's full
#       system, rad-riss-gnss on the RAV4), riss-gnss and --system fos, and the
#       1-hour drive with every sensor (bench/scenarios/full_1h.toml) with --system fos:
#       x real time and peak RSS; plus a batch replay of 4 drives with --jobs 1 and 2;
#   (c) FOS vs naive forward selection vs SysIdentPy FROLS (bench/fos/compare.sh);
#   (d) the live path in the vcan VM: bench/latency/run.sh (slow: minutes under TCG), only
#       with COMPARE_VM=1.
#
#   bench/compare.sh                 # all but (d); builds canav --release first
#   BEFORE=path/to/old/canav bench/compare.sh   # adds before/after ratios for (a) and (b)
#                                    # and stops when a replay's solution.csv differs, unless
#                                    # BEFORE_MAY_DIFFER=1 (a deliberate navigation change)
#   COMPARE_VM=1 bench/compare.sh    # also (d)
#   SECTIONS=a bench/compare.sh      # only the sections named (letters from a b c d; d still
#                                    # needs COMPARE_VM=1 or SECTIONS containing d)
#
# Times are CPU seconds (user+sys of the one child, to the microsecond: bench/rusage.py, where
# /usr/bin/time would round to 10 ms) of the best of $REPS runs (3): the
# machine is shared, and CPU time of the best run is what moves least with other load. Wall
# times are printed beside them. Python: a venv in target/bench-venv from BENCH_PYTHON
# (default /usr/bin/python3) with bench/requirements.txt (cantools 45.1.0, bitstruct 8.24.0,
# sysidentpy 0.9.0, ...), made on first use and remade when it does not match.
set -euo pipefail
cd "$(dirname "$0")/.."
REPS=${REPS:-3}
DATA=target/bench-data
mkdir -p "$DATA"
SHARED=${CANAV_SHARED:-}
for d in "$SHARED" ../shared /work/shared; do
  [[ -n $d && -f $d/fixtures/real/rav4_comma2k19/rav4.candump.log ]] && { SHARED=$d; break; }
done
[[ -f $SHARED/fixtures/real/rav4_comma2k19/rav4.candump.log ]] || { echo "compare.sh: the shared RAV4 drive is needed (CANAV_SHARED)" >&2; exit 2; }
# The Python side: a venv from BENCH_PYTHON with the versions pinned in bench/requirements.txt,
# remade when it does not match them. The default is the system's python3: Debian's is a
# static PGO/LTO build, and pyenv's builds (shared libpython, no PGO) run cantools about 1.5x
# slower, which would flatter canav. check_env.py also fails when cantools would decode with
# pure-Python bitstruct instead of its C extension.
BENCH_PYTHON=${BENCH_PYTHON:-/usr/bin/python3}
[[ -x $BENCH_PYTHON ]] || BENCH_PYTHON=$(command -v python3)
PY=target/bench-venv/bin/python
DBC=tests/data/opendbc/toyota_rav4_2017_pt_generated.dbc
check_env() { "$PY" bench/decode/check_env.py bench/requirements.txt "$DBC" --base "$BENCH_PYTHON"; }
if ! check_env >/dev/null 2>&1; then
  echo "== making target/bench-venv from $BENCH_PYTHON (bench/requirements.txt)" >&2
  rm -rf target/bench-venv
  "$BENCH_PYTHON" -m venv target/bench-venv
  target/bench-venv/bin/pip install --quiet -r bench/requirements.txt
fi
PY_ENV=$(check_env) || exit 2
nice -n 5 cargo build --release --bin canav >&2
CANAV=${CANAV:-target/release/canav}
BEFORE=${BEFORE:-}
SECTIONS=${SECTIONS:-abc${COMPARE_VM:+d}}
[[ $SECTIONS =~ ^[abcd]+$ ]] || { echo "compare.sh: SECTIONS must be letters from abcd, not '$SECTIONS'" >&2; exit 2; }
section() { [[ $SECTIONS == *"$1"* ]]; }

# cpu_time OUT CMD...: runs CMD $REPS times (stdout to OUT), prints "cpu_s wall_s maxrss_kib"
# of the run with the least CPU time.
cpu_time() {
  local out=$1; shift
  local best=""
  for _ in $(seq "$REPS"); do
    python3 bench/rusage.py "$DATA/time.txt" "$@" > "$out" 2> "$DATA/stderr.txt" || { cat "$DATA/stderr.txt" >&2; return 1; }
    read -r u s e m < "$DATA/time.txt"
    local cpu; cpu=$(python3 -c "print(f'{$u + $s:.4f}')")
    if [[ -z $best ]] || python3 -c "import sys; sys.exit(0 if $cpu < ${best%% *} else 1)"; then
      best="$cpu $e $m"
    fi
  done
  echo "$best"
}
ratio() { python3 -c "print(f'{$1 / $2:.1f}')"; }

echo "canav compare: $(date -u +%FT%TZ), $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg), canav $(git rev-parse --short HEAD)$(git diff --quiet || echo '+dirty')"

if section a; then
echo
echo "== (a) canav dbc decode vs python-cantools"
echo "python side: $PY_ENV"
LOG=$DATA/rav4x10.log
[[ -f $LOG ]] || "$PY" bench/decode/repeat_log.py "$SHARED/fixtures/real/rav4_comma2k19/rav4.candump.log" 10 > "$LOG"
echo "input: real RAV4 drive x10 ($(wc -l < "$LOG") frames, $(grep -c ' can0 ' "$LOG") on can0), --bus can0, $DBC"
printf '%-6s %10s %10s %10s %12s %9s  %s\n' format "cantools s" "canav s" "before s" "cantools/canav" "after/bef" "values"
for fmt in jsonl csv; do
  ct=$(cpu_time "$DATA/cantools.$fmt" "$PY" bench/decode/cantools_decode.py "$DBC" "$LOG" --bus can0 --format "$fmt")
  cv=$(cpu_time "$DATA/canav.$fmt" "$CANAV" dbc decode --dbc "$DBC" --log "$LOG" --bus can0 --format "$fmt")
  same=$("$PY" bench/decode/same_values.py "$fmt" "$DATA/canav.$fmt" "$DATA/cantools.$fmt") || { echo "$same"; exit 1; }
  bf="-"; bfr="-"
  if [[ -n $BEFORE ]]; then
    b=$(cpu_time "$DATA/before.$fmt" "$BEFORE" dbc decode --dbc "$DBC" --log "$LOG" --bus can0 --format "$fmt")
    cmp -s "$DATA/before.$fmt" "$DATA/canav.$fmt" || { echo "before and after outputs differ ($fmt)"; exit 1; }
    bf=${b%% *}; bfr=$(ratio "${b%% *}" "${cv%% *}")x
  fi
  printf '%-6s %10s %10s %10s %11sx %9s  %s\n' "$fmt" "${ct%% *}" "${cv%% *}" "$bf" "$(ratio "${ct%% *}" "${cv%% *}")" "$bfr" "$same"
done
fi

if section b; then
echo
echo "== (b) canav replay, simulated drives"
sim() {
  local name=$1; shift
  [[ -f $DATA/$name/can.candump.log ]] || "$CANAV" sim --scenario "bench/scenarios/$name.toml" --out "$DATA/$name" "$@" >&2
}
sim rav4_30min --car toyota_rav4_2017
sim full_1h
printf '%-11s %-10s %8s %9s %8s %9s %9s %9s %10s\n' drive system frames "span s" "cpu s" "x real" "RSS MiB" "before s" "after/bef"
for spec in "rav4_30min auto toyota_rav4_2017" "rav4_30min riss-gnss toyota_rav4_2017" "rav4_30min fos toyota_rav4_2017" "full_1h fos reference"; do
  read -r name sys veh <<< "$spec"
  D=$DATA/$name
  args=(replay --vehicle "config/vehicles/$veh.toml" --can "$D/can.candump.log" --nmea "$D/gnss.nmea" --system "$sys")
  r=$(cpu_time /dev/null "$CANAV" "${args[@]}" --out "$DATA/out/$name-$sys")
  span=$(python3 -c "import json; print(f\"{json.load(open('$DATA/out/$name-$sys/summary.json'))['span_s']:.0f}\")")
  frames=$(wc -l < "$D/can.candump.log")
  read -r cpu _ rss <<< "$r"
  bf="-"; bfr="-"
  if [[ -n $BEFORE ]]; then
    b=$(cpu_time /dev/null "$BEFORE" "${args[@]}" --out "$DATA/out-before/$name-$sys")
    if ! cmp -s "$DATA/out-before/$name-$sys/solution.csv" "$DATA/out/$name-$sys/solution.csv"; then
      echo "before and after solutions differ ($name $sys)"
      [[ ${BEFORE_MAY_DIFFER:-0} == 1 ]] || exit 1
    fi
    bf=${b%% *}; bfr=$(ratio "${b%% *}" "$cpu")x
  fi
  printf '%-11s %-10s %8s %9s %8s %8sx %9s %9s %10s\n' "$name" "$sys" "$frames" "$span" "$cpu" "$(python3 -c "print(f'{$span / $cpu:.0f}')")" "$(python3 -c "print(f'{$rss / 1024:.1f}')")" "$bf" "$bfr"
done
echo "batch: 4 copies of the 31-min drive, --drives DIR (one per thread)"
mkdir -p "$DATA/fleet"
for k in 1 2 3 4; do
  mkdir -p "$DATA/fleet/drive$k"
  ln -sf "$PWD/$DATA/rav4_30min/can.candump.log" "$DATA/fleet/drive$k/can.candump.log"
  ln -sf "$PWD/$DATA/rav4_30min/gnss.nmea" "$DATA/fleet/drive$k/gnss.nmea"
done
for jobs in 1 2; do
  python3 bench/rusage.py "$DATA/time.txt" "$CANAV" replay --vehicle config/vehicles/toyota_rav4_2017.toml --drives "$DATA/fleet" --jobs "$jobs" --out "$DATA/out/fleet-j$jobs" > "$DATA/fleet-j$jobs.txt" 2>/dev/null
  echo "  --jobs $jobs: $(awk '{printf "%.2f", $3}' "$DATA/time.txt") s wall; $(tail -1 "$DATA/fleet-j$jobs.txt" | sed 's/.*; //')"
done
fi

if section c; then
echo
echo "== (c) FOS vs naive forward selection vs SysIdentPy FROLS (bench/fos/compare.sh)"
CANAV_PYTHON=$PY bash bench/fos/compare.sh 2>/dev/null
fi

if section d; then
  echo
  echo "== (d) live path in the vcan VM (bench/latency/run.sh)"
  CANAV_BENCH_SECONDS=${COMPARE_VM_SECONDS:-60} bash bench/latency/run.sh 2>&1 | grep -E '^BENCH|vcan-vm:'
fi
