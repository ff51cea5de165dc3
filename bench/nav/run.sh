#!/usr/bin/env bash
# Thesis experiment structure (spec §7): for every scenario × sensor preset × seed, simulate the
# drive, replay it through each integrated system with the scenario's GNSS outages, evaluate
# against truth, then write docs/results.md (mean and spread over seeds, next to the thesis's
# numbers) and PNGs of the first seed.
#
# Usage: bench/nav/run.sh            (from the repository root)
# Environment (all optional):
#   SYSTEMS    systems to replay            (default: "riss-gnss mag-riss-gnss")
#   PRESETS    sensor presets               (default: "xbow vti")
#   SCENARIOS  config/scenarios/<name>.toml (default: "urban_6x60 urban_extended")
#   SEEDS      seeds per scenario           (default: "1 2 3")
#   CANAV      canav binary                 (default: target/release/canav, built if missing)
#   OUT        work directory               (default: target/bench-nav)
#   RESULTS    markdown report              (default: docs/results.md)
#   NAV_CONFIG navigator tuning TOML passed to every replay (--nav-config), optional
#   LITERAL    1 = also replay every drive with bench/nav/thesis_literal.toml (thesis 9-state
#              model, no ZUPT/ZARU) into "$OUT-literal" and report it next to the default (default: 1)
#   REAL       1 = then run bench/real/run.sh: the real RAV4 drive and its simulated twin, written
#              into the "Real car" section of $RESULTS (default: 1). That section can be
#              regenerated alone with bench/real/run.sh; this report keeps it when REAL=0.
set -euo pipefail
cd "$(dirname "$0")/../.."

SYSTEMS=${SYSTEMS:-"riss-gnss mag-riss-gnss"}
PRESETS=${PRESETS:-"xbow vti"}
SCENARIOS=${SCENARIOS:-"urban_6x60 urban_extended"}
SEEDS=${SEEDS:-"1 2 3"}
OUT=${OUT:-target/bench-nav}
RESULTS=${RESULTS:-docs/results.md}
LITERAL=${LITERAL:-1}
REAL=${REAL:-1}

if [[ -z "${CANAV:-}" ]]; then
    CANAV=target/release/canav
    if [[ ! -x "$CANAV" ]]; then
        echo "building canav (release)..." >&2
        cargo build --release --quiet
    fi
fi
[[ -x "$CANAV" ]] || { echo "canav binary not found: $CANAV" >&2; exit 1; }

mkdir -p "$OUT"
for sc in $SCENARIOS; do
    for preset in $PRESETS; do
        for seed in $SEEDS; do
            dir="$OUT/$sc/$preset/seed$seed"
            "$CANAV" sim --scenario "config/scenarios/$sc.toml" --preset "$preset" --seed "$seed" --out "$dir" >&2
            outage_args=()
            while read -r line; do
                line=${line%%#*}
                [[ -n "${line// }" ]] && outage_args+=(--outage "$line")
            done < "$dir/outages.txt"
            nav_args=()
            [[ -n "${NAV_CONFIG:-}" ]] && nav_args=(--nav-config "$NAV_CONFIG")
            sols=()
            for sys in $SYSTEMS; do
                "$CANAV" replay --vehicle config/vehicles/reference.toml \
                    --can "$dir/can.candump.log" --nmea "$dir/gnss.nmea" \
                    --system "$sys" "${outage_args[@]}" "${nav_args[@]}" --out "$dir/$sys" >&2
                sols+=(--solution "$dir/$sys/solution.csv")
            done
            plot=()
            if [[ "$seed" == "$(echo $SEEDS | awk '{print $1}')" ]]; then
                plot=(--plot "docs/results/$sc-$preset")
            fi
            "$CANAV" eval --json "${sols[@]}" --truth "$dir/truth.csv" --outages-file "$dir/outages.txt" "${plot[@]}" > "$dir/eval.json"
            if [[ "$LITERAL" == 1 ]]; then
                ldir="$OUT-literal/$sc/$preset/seed$seed"
                mkdir -p "$ldir"
                lsols=()
                for sys in $SYSTEMS; do
                    "$CANAV" replay --vehicle config/vehicles/reference.toml \
                        --can "$dir/can.candump.log" --nmea "$dir/gnss.nmea" \
                        --system "$sys" "${outage_args[@]}" --nav-config bench/nav/thesis_literal.toml \
                        --out "$ldir/$sys" >&2
                    lsols+=(--solution "$ldir/$sys/solution.csv")
                done
                "$CANAV" eval --json "${lsols[@]}" --truth "$dir/truth.csv" --outages-file "$dir/outages.txt" > "$ldir/eval.json"
            fi
            echo "$sc $preset seed $seed: done" >&2
        done
    done
done

literal_args=()
[[ "$LITERAL" == 1 ]] && literal_args=(--literal-out "$OUT-literal")
tmp="$RESULTS.tmp"
python3 bench/nav/report.py --out "$OUT" "${literal_args[@]}" --scenarios "$SCENARIOS" --presets "$PRESETS" \
    --systems "$SYSTEMS" --seeds "$SEEDS" --keep-real "$RESULTS" > "$tmp"
mv "$tmp" "$RESULTS"
echo "wrote $RESULTS" >&2
if [[ "$REAL" == 1 ]]; then
    # Exit 2 = the real fixture is absent (section left as it was); 1 = the twin check failed.
    rc=0
    CANAV="$CANAV" RESULTS="$RESULTS" bench/real/run.sh || rc=$?
    if [[ "$rc" == 2 ]]; then
        echo "real-car section not regenerated (no fixture)" >&2
    elif [[ "$rc" != 0 ]]; then
        exit "$rc"
    fi
fi
