#!/usr/bin/env bash
# servodrift: with 50 runs live at 10 Hz, scheduled fits must not
# push TCP ingest ack latency past 100 ms at p99.
#
#   tests/bench/campaign_bench.sh [--strict] [--quick]
#
# One `servodrift serve` on a temp database (synchronous=FULL). Each run is
# preloaded with a 3-day 1 Hz campaign (servo generator) cut short, then 50
# streams continue it live at 10 Hz (servodrift_ingest_load --rate 10):
#   baseline: 50 runs cut 1 h before the end of their 72 h plan — no window
#             completes while they stream, so no fit runs;
#   with fits: 50 runs cut 10 s before the end — within ~10 s every campaign
#             window completes and the scheduler runs 50 fits of 2 days of
#             samples each while the streams go on.
# Reported: ack latency p50/p99/max of both phases, the scheduled fits that
# completed during the second, and the server's CPU. --strict: exit 1 when
# p99 with fits exceeds 100 ms. --quick: 10 runs, shorter phases (a smoke test).
set -euo pipefail

cd "$(dirname "$0")/../.."

STRICT=0
QUICK=0
while (($#)); do
  case "$1" in
    --strict) STRICT=1; shift ;;
    --quick) QUICK=1; shift ;;
    -h | --help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
    *) echo "tests/bench/campaign_bench.sh: unknown option '$1'" >&2; exit 1 ;;
  esac
done

PY=/usr/bin/python3
BUILD=${SERVODRIFT_BUILD_DIR:-build/release}
BIN=$BUILD/servodrift
LOAD_BIN=$BUILD/tests/bench/servodrift_ingest_load
DATA=build/bench-data
CSV=$DATA/servo-3d-1hz.csv
RESULTS=$DATA/campaign.json
if ((QUICK)); then RUNS=10 BASE_S=10 FITS_S=30; else RUNS=50 BASE_S=30 FITS_S=60; fi

# shellcheck source=tests/lib.sh
source tests/lib.sh
[[ -x $BIN && -x $LOAD_BIN ]] || die "build $BIN and $LOAD_BIN first"
SERVODRIFT_BIN=$BIN # for serve_start

TMP=$(mktemp -d "${TMPDIR:-/tmp}/servodrift-campaign-bench.XXXXXX")
SERVER_PID=
cleanup() {
  stop_pids "$SERVER_PID"
  rm -rf "$TMP"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

mkdir -p "$DATA"
if [[ ! -s $CSV || $BIN -nt $CSV ]]; then
  "$BIN" simulate --days 3 --rate-hz 1 --seed 5 --out "$CSV.tmp" && mv "$CSV.tmp" "$CSV"
fi
T0=$(sed -n 2p "$CSV" | cut -d, -f1)
cut_before() { awk -F, -v end="$1" 'NR == 1 || $1 < end' "$CSV" >"$2"; }
cut_before "$(awk -v t="$T0" 'BEGIN { printf "%.6f", t + 72 * 3600 - 3600 }')" "$TMP/base.csv"
cut_before "$(awk -v t="$T0" 'BEGIN { printf "%.6f", t + 72 * 3600 - 10 }')" "$TMP/fits.csv"

export SERVODRIFT_ADMIN_TOKEN=$(openssl rand -hex 32)
serve_start "$TMP/server.log" --db "$TMP/lab.db" || die "no listening line"
HTTP=$SERVE_HTTP
INGEST=$SERVE_INGEST

post() {
  curl -sS --fail-with-body -H "Authorization: Bearer $SERVODRIFT_ADMIN_TOKEN" \
    -H 'Content-Type: application/json' -d "$2" "http://$HTTP$1"
}
metric() { curl -sS "http://$HTTP/metrics" | awk -v m="$1" '$1 == m { print $2 }'; }

# make_runs SET FILE: RUNS tables+runs, each preloaded with FILE through
# `servodrift feed`; prints "ID:TOKEN" per run.
make_runs() {
  local set=$1 file=$2 k run id token
  for ((k = 0; k < RUNS; k++)); do
    post /api/v1/tables "{\"name\":\"$set-$k\",\"latitude_deg\":45}" >/dev/null
    run=$(post /api/v1/runs "{\"gyro\":\"$set-G$k\",\"table\":\"$set-$k\"}")
    id=$(json_get id <<<"$run")
    token=$(json_get ingest_token <<<"$run")
    "$BIN" feed --server "$INGEST" --run "$id" --token "$token" --quiet "$file" >&2 ||
      die "preloading run $id failed"
    echo "$id:$token"
  done
}

# stream NAME SECONDS RUNS...: 10 Hz on every run; the load generator's JSON.
stream() {
  local name=$1 secs=$2
  shift 2
  local args=()
  for r in "$@"; do args+=(--run "$r"); done
  "$LOAD_BIN" --ingest "$INGEST" "${args[@]}" --rate 10 --warmup 3 --duration "$secs" \
    --watch-pid "$SERVER_PID" >"$TMP/$name.json"
  cat "$TMP/$name.json"
}

echo "preloading $RUNS + $RUNS runs ($(($(wc -l <"$TMP/base.csv") - 1)) and $(($(wc -l <"$TMP/fits.csv") - 1)) samples each)"
mapfile -t BASE_RUNS < <(make_runs base "$TMP/base.csv")
mapfile -t FIT_RUNS < <(make_runs fits "$TMP/fits.csv")
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"

echo "baseline: $RUNS streams at 10 Hz for $BASE_S s, no window completes"
stream baseline "$BASE_S" "${BASE_RUNS[@]}"
fits_before=$(metric servodrift_scheduled_fits_run_total)
echo "with fits: $RUNS streams at 10 Hz for $FITS_S s, every campaign window completes"
stream fits "$FITS_S" "${FIT_RUNS[@]}"
fits_after=$(metric servodrift_scheduled_fits_run_total)

$PY - "$TMP/baseline.json" "$TMP/fits.json" "$fits_before" "$fits_after" "$RUNS" "$RESULTS" \
  "$STRICT" <<'EOF'
import json, sys
base, fits = (json.load(open(p)) for p in sys.argv[1:3])
before, after, runs = float(sys.argv[3] or 0), float(sys.argv[4] or 0), int(sys.argv[5])
strict = sys.argv[7] == "1"
def row(name, j):
    l = j["latency_ms"]
    s = j.get("server", {})
    print(f"  {name:<24} p50 {l['p50']:7.1f} ms  p99 {l['p99']:7.1f} ms  max {l['max']:7.1f} ms"
          f"  acked {j['acked_samples_per_s']:7.0f}/s  server CPU {s.get('cpu_fraction', 0):.2f} core")
print("\n=== campaign summary (p99 ≤ 100 ms with fits) ===")
row("baseline (no fits)", base)
row("with scheduled fits", fits)
print(f"  scheduled fits completed during the second phase: {after - before:.0f} of {runs}")
p99 = fits["latency_ms"]["p99"]
ok = p99 <= 100 and after - before >= runs
print(f"  target met: {'yes' if ok else 'NO'}")
json.dump({"baseline": base, "with_fits": fits, "scheduled_fits": after - before,
           "runs": runs, "target_met": ok}, open(sys.argv[6], "w"), indent=1)
print(f"results: {sys.argv[6]}")
sys.exit(1 if strict and not ok else 0)
EOF
