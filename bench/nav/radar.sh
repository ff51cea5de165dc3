#!/usr/bin/env bash
# Radar systems on the simulated drives (issue 9, spec §7.4): for every scenario × preset × seed,
# simulate, replay RISS/GNSS, Mag/RISS/GNSS and the two radar systems with each radar method
# (`--radar-method thesis` = spec §5.2-5.5, `doppler` = stationary-world ego-motion), evaluate,
# and write the "Radar aiding" section of docs/results.md between its markers
# (<!-- radar:begin --> ... <!-- radar:end -->); every other section of the report is kept.
#
# Usage: bench/nav/radar.sh          (from the repository root)
# Environment: SCENARIOS (default "urban_6x60 urban_extended"), PRESETS ("xbow real-car"),
#   SEEDS ("1 2 3"), CANAV (default target/release/canav), OUT (target/bench-radar),
#   RESULTS (docs/results.md).
set -euo pipefail
cd "$(dirname "$0")/../.."

SCENARIOS=${SCENARIOS:-"urban_6x60 urban_extended"}
PRESETS=${PRESETS:-"xbow real-car"}
SEEDS=${SEEDS:-"1 2 3"}
OUT=${OUT:-target/bench-radar}
RESULTS=${RESULTS:-docs/results.md}
CANAV=${CANAV:-target/release/canav}
[[ -x "$CANAV" ]] || { echo "canav binary not found: $CANAV (cargo build --release)" >&2; exit 1; }
# system[:radar method] -> output directory name
SYSTEMS="riss-gnss mag-riss-gnss rad-riss-gnss:thesis mag-rad-riss-gnss:thesis rad-riss-gnss:doppler mag-rad-riss-gnss:doppler"

for sc in $SCENARIOS; do
    for preset in $PRESETS; do
        for seed in $SEEDS; do
            dir="$OUT/$sc/$preset/seed$seed"
            "$CANAV" sim --scenario "config/scenarios/$sc.toml" --preset "$preset" --seed "$seed" --out "$dir" >/dev/null 2>&1
            outage_args=()
            while read -r line; do
                line=${line%%#*}
                [[ -n "${line// }" ]] && outage_args+=(--outage "$line")
            done < "$dir/outages.txt"
            sols=()
            for entry in $SYSTEMS; do
                sys=${entry%%:*}
                args=(--system "$sys")
                name=$sys
                if [[ "$entry" == *:* ]]; then
                    args+=(--radar-method "${entry#*:}")
                    name="$sys-${entry#*:}"
                fi
                "$CANAV" replay --vehicle config/vehicles/reference.toml \
                    --can "$dir/can.candump.log" --nmea "$dir/gnss.nmea" \
                    "${args[@]}" "${outage_args[@]}" --out "$dir/$name" >/dev/null 2>"$dir/$name.log" &
                sols+=(--solution "$dir/$name/solution.csv")
            done
            wait
            "$CANAV" eval --json "${sols[@]}" --truth "$dir/truth.csv" --outages-file "$dir/outages.txt" > "$dir/eval.json"
            echo "$sc $preset seed $seed: done" >&2
        done
    done
done
CANAV="$CANAV" python3 bench/nav/radar_report.py --out "$OUT" --scenarios "$SCENARIOS" --presets "$PRESETS" \
    --seeds "$SEEDS" --results "$RESULTS"
echo "wrote the radar section of $RESULTS" >&2
