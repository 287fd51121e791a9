#!/usr/bin/env bash
# servodrift demo: the main job, offline.
#
# Installs missing Debian packages, configures and builds the release binary,
# simulates a 3-day servo drift campaign with the paper's numbers (Wu & Han
# 2007, Table 1: α2 ≈ 1.99°, β2 ≈ 1.86°, noise 2.01″ / 7.45″), and prints the
# Table-1 style report of the paper's method and the refined method side by
# side, then the refined method's full report.
#
#   deploy/demo.sh [--seed N]      (default seed 1; output in var/demo/)
# Environment: SERVODRIFT_JOBS (build parallelism, default 2).
set -euo pipefail

cd "$(dirname "$0")/.."

SEED=1
while (($#)); do
  case "$1" in
    --seed) SEED=${2:?--seed needs a value}; shift 2 ;;
    -h | --help) awk 'NR > 1 && /^#/ { if ($0 !~ /shellcheck/) { sub(/^# ?/, ""); print }; next } NR > 1 { exit }' "$0"; exit 0 ;;
    *) echo "deploy/demo.sh: unknown option '$1'" >&2; exit 1 ;;
  esac
done

JOBS=${SERVODRIFT_JOBS:-2}
BIN=build/release/servodrift
OUT=var/demo
CSV=$OUT/paper.csv
TRUTH=$OUT/paper.truth.json

heading() {
  if [[ -t 1 ]]; then printf '\n\033[1m=== %s ===\033[0m\n' "$*"; else printf '\n=== %s ===\n' "$*"; fi
}

heading "1. Dependencies"
# shellcheck source=deploy/lib/ensure-deps.sh
source deploy/lib/ensure-deps.sh
servodrift_ensure_deps

heading "2. Build (release)"
cmake --preset release >/dev/null
cmake --build --preset release --target servodrift --parallel "$JOBS"
echo "binary: $BIN"

heading "3. Simulate a 3-day campaign with the paper's numbers (seed $SEED)"
mkdir -p "$OUT"
"$BIN" simulate --preset paper --seed "$SEED" --out "$CSV" --truth "$TRUTH"
rows=$(($(wc -l <"$CSV") - 1))
echo "record: $CSV ($rows samples, header: $(head -n 1 "$CSV"))"
echo "truth:  $TRUTH"
cat "$TRUTH"
echo

heading "4. Table 1: the paper's method beside the refined method"
echo "Day 1 warm-up (discarded), fit on day 2, residuals of the nominal curve over day 3."
echo "The paper reports 0.016\" / 2.01\" (inner) and 0.039\" / 7.45\" (outer); the bar is 8.64\"."
echo
"$BIN" compare "$CSV"

heading "5. Refined method: full report"
"$BIN" fit "$CSV" --method refined --format table

heading "Done"
echo "Data:      $CSV"
echo "JSON:      $BIN fit $CSV            (the JSON contract, see README)"
echo "Paper:     $BIN fit $CSV --method paper --format table"
