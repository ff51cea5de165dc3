#!/usr/bin/env bash
# FOS fit time: canav vs SysIdentPy's FROLS on the same data, candidate sets and number of terms.
#
#   bench/fos/compare.sh            # runs `cargo bench --bench fos` first (writes target/fos-bench/)
#   NO_BENCH=1 bench/fos/compare.sh # reuse target/fos-bench/canav_times.json from an earlier run
#
# Needs a python with sysidentpy: $CANAV_PYTHON or target/pyenv (as installed by .ci/run).
# Prints, per candidate set, both times (best-of / median of repeated fits, data already in
# memory), whether the selected terms agree, and the ratio SysIdentPy/canav.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY="${CANAV_PYTHON:-target/pyenv/bin/python}"
if ! "$PY" -c 'import sysidentpy' 2>/dev/null; then
  echo "compare.sh: no python with sysidentpy at $PY (python3 -m venv target/pyenv && target/pyenv/bin/pip install sysidentpy)" >&2
  exit 2
fi
if [ -z "${NO_BENCH:-}" ]; then
  nice -n 10 cargo bench --bench fos -- --noplot >&2
fi
OUT=target/fos-bench
[ -f "$OUT/canav_times.json" ] || { echo "compare.sh: $OUT/canav_times.json missing; run without NO_BENCH" >&2; exit 2; }
"$PY" - "$OUT" <<'PYEOF'
import json, subprocess, sys
out = sys.argv[1]
rows = json.load(open(f"{out}/canav_times.json"))
print(f"{'candidates':>10} {'terms':>5} {'canav FOS ms':>13} {'SysIdentPy ms':>14} {'same terms':>10} {'SysIdentPy/canav':>17} {'naive/canav':>12}")
for r in rows:
    res = subprocess.run([sys.executable, "tests/fos/sysidentpy_oracle.py", f"{out}/eq523_pp100_n1000.csv",
                          "--xlag", str(r["xlag"]), "--ylag", str(r["ylag"]), "--n-terms", str(r["terms"]),
                          "--repeat", "7"], check=True, capture_output=True, text=True)
    o = json.loads(res.stdout)
    same = sorted(o["terms"]) == sorted(r["selected"]) and len(o["terms"]) == len(r["selected"])
    same_order = o["terms"] == r["selected"]
    tag = "order" if same_order else ("set" if same else "NO")
    print(f"{r['candidates']:>10} {r['terms']:>5} {r['fos_s']*1e3:>13.3f} {o['fit_seconds']*1e3:>14.3f} {tag:>10} "
          f"{o['fit_seconds']/r['fos_s']:>16.1f}x {r['naive_s']/r['fos_s']:>11.0f}x")
PYEOF
