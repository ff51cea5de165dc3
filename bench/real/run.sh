#!/usr/bin/env bash
# Real-car results: the real RAV4 drive (shared/fixtures/real/rav4_comma2k19) and its simulated
# twin (config/scenarios/real_car_highway.toml, `real-car` preset, encoded as RAV4 frames).
#
# 1. Baselines on the real drive that need no canav code (bench/real/baselines.py): raw u-blox
#    fixes (as stamped / best clock shift) and naive wheel+yaw dead reckoning, and the measured
#    car parameters (bench/real/measure.py).
# 2. canav replay of the real drive with config/vehicles/toyota_rav4_2017.toml, default
#    system (`auto`: the profile's full system, rad-riss-gnss on the RAV4): GNSS throughout
#    (evaluated over t0+5..55 s) and one replay per 30 s outage (t0+15, +20, +25 s), evaluated
#    by `canav eval`; the same with $ALSO_SYSTEM (riss-gnss, no radar) for comparison, and with
#    a deliberately wrong profile (yaw-rate and lateral signs flipped, gravity declared on the
#    gravity-free ACCEL_X) that self-calibration must detect and correct.
# 3. The same for SEEDS simulated drives, plus the baselines and measurements on them.
# 4. bench/real/report.py writes the "Real car" section into docs/results.md (between its
#    markers; the simulated sections are left as they are) and checks that the simulated
#    drives are not better than the real one by more than a factor of two (exit 1 otherwise).
#
# Usage: bench/real/run.sh   (from anywhere; ~1-2 min with a release build on 2 cores)
# Environment: CANAV (default target/release/canav, built if missing), OUT (target/bench-real),
#   RESULTS (docs/results.md), SEEDS ("1 2 3"), SYSTEM (auto), ALSO_SYSTEM (riss-gnss),
#   CANAV_SHARED (fixtures), NAV_CONFIG (a --nav-config file for every replay, e.g. one with
#   `[ekf] covariance_interval_s = 0.05`; none by default).
set -euo pipefail
cd "$(dirname "$0")/../.."

OUT=${OUT:-target/bench-real}
RESULTS=${RESULTS:-docs/results.md}
SEEDS=${SEEDS:-"1 2 3"}
SYSTEM=${SYSTEM:-auto}
ALSO_SYSTEM=${ALSO_SYSTEM:-riss-gnss}
PROFILE=config/vehicles/toyota_rav4_2017.toml
STARTS="15 20 25"
NAV_ARGS=()
[[ -n ${NAV_CONFIG:-} ]] && NAV_ARGS=(--nav-config "$NAV_CONFIG")
DUR=30

if [[ -z "${CANAV:-}" ]]; then
    CANAV=target/release/canav
    if [[ ! -x "$CANAV" ]]; then
        echo "building canav (release)..." >&2
        nice -n 10 cargo build --release --quiet
    fi
fi
[[ -x "$CANAV" ]] || { echo "canav binary not found: $CANAV" >&2; exit 1; }

REAL=$(python3 -c 'import sys; sys.path.insert(0, "bench/real"); import rav4_data; print(rav4_data.shared_dir() or "")')
[[ -n "$REAL" ]] || { echo "SKIPPED: real RAV4 fixture not found (set CANAV_SHARED)" >&2; exit 2; }
mkdir -p "$OUT"

# Truth restricted to [t0+a, t0+b) (eval only scores solution epochs inside the truth span).
trim_truth() { # in out a b
    python3 - "$1" "$2" "$3" "$4" <<'PY'
import sys
src, dst, a, b = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
lines = open(src).read().splitlines()
t0 = float(lines[1].split(",")[0])
keep = [l for l in lines[1:] if t0 + a <= float(l.split(",")[0]) < t0 + b]
open(dst, "w").write("\n".join([lines[0]] + keep) + "\n")
PY
}

first_t() { sed -n 2p "$1" | cut -d, -f1; }

# One drive: replays (GNSS throughout + one per outage) and their evaluations.
run_drive() { # dir can nmea truth [system [profile]]
    local dir=$1 can=$2 nmea=$3 truth=$4 system=${5:-$SYSTEM} profile=${6:-$PROFILE}
    mkdir -p "$dir"
    local t0
    t0=$(first_t "$truth")
    trim_truth "$truth" "$dir/truth_5_55.csv" 5 55
    "$CANAV" replay --vehicle "$profile" --can "$can" --nmea "$nmea" \
        --system "$system" "${NAV_ARGS[@]}" --out "$dir/gnss" >"$dir/gnss.log" 2>&1
    "$CANAV" eval --json --solution "$dir/gnss/solution.csv" --truth "$dir/truth_5_55.csv" >"$dir/gnss/eval.json"
    for s in $STARTS; do
        local o
        o=$(python3 -c "print(f'{$t0 + $s:.6f}:$DUR')")
        "$CANAV" replay --vehicle "$profile" --can "$can" --nmea "$nmea" \
            --system "$system" "${NAV_ARGS[@]}" --outage "$o" --out "$dir/out$s" >"$dir/out$s.log" 2>&1
        "$CANAV" eval --json --solution "$dir/out$s/solution.csv" --truth "$truth" --outage "$o" >"$dir/out$s/eval.json"
    done
}

echo "real drive: baselines and measurements" >&2
mkdir -p "$OUT/real"
python3 bench/real/baselines.py --json "$OUT/real/baselines.json" >/dev/null
python3 bench/real/measure.py --json "$OUT/real/measured.json" >/dev/null
echo "real drive: canav replays" >&2
run_drive "$OUT/real" "$REAL/rav4.candump.log" "$REAL/rav4.nmea" "$REAL/truth.csv"
run_drive "$OUT/real_also" "$REAL/rav4.candump.log" "$REAL/rav4.nmea" "$REAL/truth.csv" "$ALSO_SYSTEM"
# The wrong profile, made from the shipped one exactly as tests/it/real_rav4.rs makes it.
python3 - "$PROFILE" "$OUT/wrong_profile.toml" <<'PY'
import os, re, sys
s = open(sys.argv[1]).read()
# DBC paths are relative to the profile's folder; the copy lives elsewhere.
base = os.path.dirname(os.path.abspath(sys.argv[1]))
s = re.sub(r'^dbc = "([^"]+)"', lambda m: f'dbc = "{os.path.normpath(os.path.join(base, m.group(1)))}"', s, flags=re.M)
for sig in ("YAW_RATE", "ACCEL_Y"):
    a = f'signal = "{sig}"\nsign = 1\n'
    assert a in s, f"profile layout changed: {sig}"
    s = s.replace(a, f'signal = "{sig}"\nsign = -1\n')
assert "gravity = false\n" in s
open(sys.argv[2], "w").write(s.replace("gravity = false\n", "gravity = true\n"))
PY
run_drive "$OUT/real_wrong" "$REAL/rav4.candump.log" "$REAL/rav4.nmea" "$REAL/truth.csv" "$SYSTEM" "$OUT/wrong_profile.toml"

for seed in $SEEDS; do
    dir="$OUT/sim/seed$seed"
    echo "simulated twin, seed $seed" >&2
    "$CANAV" sim --scenario config/scenarios/real_car_highway.toml --seed "$seed" \
        --car toyota_rav4_2017 --out "$dir" >&2
    python3 bench/real/baselines.py --dir "$dir" --json "$dir/baselines.json" >/dev/null
    python3 bench/real/measure.py --dir "$dir" --json "$dir/measured.json" >/dev/null
    run_drive "$dir" "$dir/can.candump.log" "$dir/gnss.nmea" "$dir/truth.csv"
done

python3 bench/real/report.py --out "$OUT" --seeds "$SEEDS" --system "$SYSTEM" --also-system "$ALSO_SYSTEM" --splice "$RESULTS"
