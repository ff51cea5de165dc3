#!/usr/bin/env bash
# Real-drive figures (issue 8): the comma2k19 RAV4 drive through `canav replay` with the RAV4
# profile and the default system, GNSS throughout and 30 s outages from t0+15/20/25 s, each
# evaluated against truth.csv with `canav eval`.
#
#   bench/real/run.sh [PROFILE.toml] [OUT_DIR] [extra replay args...]
#
# Warm start (the learned bias, odometer scale and clock offset of a previous pass, as
# `canav run` persists them):
#   bench/real/run.sh "" out/real && bench/real/run.sh "" out/real-warm --state-in out/real/gnss/nav_state.json
# Wrong profile: pass a copy of the RAV4 profile with flipped signs / gravity = true.
#
# Needs the shared fixture (CANAV_SHARED or ../shared or /work/shared).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
profile=${1:-}
[ -n "$profile" ] || profile=$root/config/vehicles/toyota_rav4_2017.toml
out=${2:-$root/out/real}
shift $(( $# > 2 ? 2 : $# )) || true
shared=${CANAV_SHARED:-}
for c in "$shared" "$root/../shared" /work/shared; do
  if [ -n "$c" ] && [ -f "$c/fixtures/real/rav4_comma2k19/truth.csv" ]; then shared=$c; break; fi
done
F=$shared/fixtures/real/rav4_comma2k19
[ -f "$F/truth.csv" ] || { echo "RAV4 fixture not found" >&2; exit 1; }
bin=${CANAV_BIN:-$root/target/debug/canav}
t0=1533226488.193115
mkdir -p "$out"
run() { # name, outage args...
  local name=$1; shift
  "$bin" replay --vehicle "$profile" --can "$F/rav4.candump.log" --nmea "$F/rav4.nmea" \
    --out "$out/$name" "$@" "${extra[@]}" 2>"$out/$name.log"
}
extra=("$@")
run gnss
"$bin" eval --solution "$out/gnss/solution.csv" --truth "$F/truth.csv" \
  --outage "$(echo "$t0 + 5" | bc):50" --json > "$out/gnss.eval.json"
for s in 15 20 25; do
  st=$(echo "$t0 + $s" | bc)
  run "outage$s" --outage "$st:30"
  "$bin" eval --solution "$out/outage$s/solution.csv" --truth "$F/truth.csv" \
    --outage "$st:30" --json > "$out/outage$s.eval.json"
done
python3 - "$out" <<'PY'
import json, sys
out = sys.argv[1]
def m(name):
    r = json.load(open(f"{out}/{name}.eval.json"))
    r = r[0] if isinstance(r, list) else r
    o = r["outages"][0]["metrics"]
    return o["rmse_2d_m"], o["max_2d_m"]
g = m("gnss")
print(f"GNSS throughout t0+5..55: RMSE {g[0]:.2f} m, max {g[1]:.2f} m")
for s in (15, 20, 25):
    r = m(f"outage{s}")
    print(f"30 s outage from t0+{s}: RMSE {r[0]:.2f} m, max {r[1]:.2f} m")
c = json.load(open(f"{out}/gnss/summary.json"))["calibration"]["clock_offset"]
print(f"clock offset {c['offset_s']*1e3:+.1f} ms ± {c['sigma_s']*1e3:.1f} ms")
PY
