#!/usr/bin/env bash
# Full soak (issue 11 item 9): a simulated 24-hour drive through the navigator at full speed,
# VmRSS and covariance checks every simulated hour. Writes bench/soak/results.txt.
#   bash bench/soak/run.sh [HOURS]      (default 24; about 2 min for 24 h here)
set -euo pipefail
cd "$(dirname "$0")/../.."
hours=${1:-24}
# The dev profile (deps at opt-level 2, canav at 1, see Cargo.toml): no separate release build.
nice -n 5 cargo bench --profile dev --bench soak -- "$hours" | tee bench/soak/results.txt
