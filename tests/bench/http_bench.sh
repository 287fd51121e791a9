#!/usr/bin/env bash
# servodrift: the service benchmarks, each beside a baseline
# measured in the same run, against a live `servodrift serve`.
#
#   tests/bench/http_bench.sh [--strict] [--baselines BENCH_JSON] [--quick]
#
#  1. starts `servodrift serve` on a temp database (HTTP and ingest on port 0,
#     a generated admin token), creates a table and a run, and POSTs the 3-day
#     10 Hz campaign (2,592,000 samples, build/bench-data/paper-3d-10hz.csv;
#     simulated if missing) in 100 k-line CSV batches (samples/s reported);
#  2. a. GET …/samples?max_points=2000: latency median and p90 (wrk -t1 -c1
#        --latency, ≥ 50 requests), beside StoreReader::Decimated alone
#        (BM_Decimated);                                      target ≤ 30 ms median
#     b. GET …/samples?format=csv, the full range: samples/s (median of 3 curl
#        downloads), beside nginx sending the same bytes as a static file and
#        the store scan alone (BM_ReadSamples);             target ≥ 1 M samples/s
#     c. wrk -t2 -c64 on GET /api/v1/runs/{id}, beside nginx serving a static
#        file of the same bytes: req/s and their ratio;     target ≥ 20 k req/s
#  3. d. when the server has a TCP ingest listener (its listening line does not
#        say ingest=off), each on a fresh server and database (synchronous=FULL,
#        the default), with servodrift_ingest_load:
#        16 streams at full speed for 20 s → acked samples/s;  target ≥ 1 M/s
#        beside the raw SQLite insert loops of store_bench.cc (one row per
#        sample; 4096-sample BLOBs) and Store::InsertSamples;
#        100 streams at 10 Hz for 30 s → the server's VmRSS (max of 0.5 s
#        samples) and VmHWM;                                    target ≤ 100 MB;
#  4. prints a table and writes build/bench-data/service.json.
# The store baselines come from --baselines (run.sh passes the bench.json of
# its same invocation), else servodrift_bench runs here (BM_Raw*,
# BM_StoreInsert, BM_Decimated, BM_ReadSamples).
# --strict: exit 1 when a target is missed. --quick: shorter runs (a smoke test).
# Needs curl, wrk and nginx (deploy/lib/ensure-deps.sh: servodrift_ensure_bench_deps).
# nginx runs as a child of this script from a temp config (127.0.0.1, a free
# port, access_log off, one worker per core), never as a system service.
# Server, clients and nginx share this machine's cores: the ratios to nginx and
# the load averages printed beside the figures say how much that weighed.
set -euo pipefail

cd "$(dirname "$0")/../.."

STRICT=0
BASELINES=
QUICK=0
while (($#)); do
  case "$1" in
    --strict) STRICT=1; shift ;;
    --baselines) BASELINES=${2:?--baselines needs a file}; shift 2 ;;
    --quick) QUICK=1; shift ;;
    -h | --help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
    *) echo "tests/bench/http_bench.sh: unknown option '$1'" >&2; exit 1 ;;
  esac
done

PY=/usr/bin/python3
BUILD=${SERVODRIFT_BUILD_DIR:-build/release}
BIN=$BUILD/servodrift
LOAD_BIN=$BUILD/tests/bench/servodrift_ingest_load
BENCH_BIN=$BUILD/tests/bench/servodrift_bench
DATA=build/bench-data
CSV10=$DATA/paper-3d-10hz.csv
RESULTS=$DATA/service.json
NCPU=$(nproc)
if ((QUICK)); then
  WRK_S=3 QUERY_S=3 INGEST_S=5 PACED_S=8 WARMUP_S=1
else
  WRK_S=10 QUERY_S=10 INGEST_S=20 PACED_S=30 WARMUP_S=3
fi

heading() {
  if [[ -t 1 ]]; then printf '\n\033[1m=== %s ===\033[0m\n' "$*"; else printf '\n=== %s ===\n' "$*"; fi
}
# shellcheck source=tests/lib.sh
source tests/lib.sh
loadavg() { cut -d' ' -f1-3 /proc/loadavg; }

for tool in curl wrk nginx; do
  command -v "$tool" >/dev/null 2>&1 || [[ -x /usr/sbin/$tool ]] ||
    die "$tool not found (source deploy/lib/ensure-deps.sh; servodrift_ensure_bench_deps)"
done
NGINX=$(command -v nginx || echo /usr/sbin/nginx)
[[ -x $BIN ]] || die "$BIN not built"
SERVODRIFT_BIN=$BIN # for serve_start

TMP=$(mktemp -d "${TMPDIR:-/tmp}/servodrift-http-bench.XXXXXX")
PIDS=()
cleanup() {
  local pid
  for pid in "${PIDS[@]}"; do
    kill "$pid" 2>/dev/null || true
    wait "$pid" 2>/dev/null || true
  done
  rm -rf "$TMP"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

ADMIN_TOKEN=$(openssl rand -hex 32)
export SERVODRIFT_ADMIN_TOKEN=$ADMIN_TOKEN
unset SERVODRIFT_READ_TOKEN

# start_server NAME: starts `servodrift serve` on $TMP/NAME.db; sets SERVER_PID,
# HTTP_ADDR, INGEST_ADDR from its listening line.
start_server() {
  local ok=0
  serve_start "$TMP/$1.log" --db "$TMP/$1.db" && ok=1
  PIDS+=("$SERVER_PID")
  ((ok)) || die "no listening line from servodrift serve"
  HTTP_ADDR=$SERVE_HTTP
  INGEST_ADDR=$SERVE_INGEST
  echo "servodrift serve (pid $SERVER_PID): http=$HTTP_ADDR ingest=$INGEST_ADDR db=$TMP/$1.db"
}

# stop_server: SIGTERM (graceful drain) and wait.
stop_server() { stop_pids "$SERVER_PID"; }

# admin_post PATH BODY: prints the response; fails unless 201.
admin_post() {
  curl -sS --fail-with-body -H "Authorization: Bearer $ADMIN_TOKEN" \
    -H 'Content-Type: application/json' -d "$2" "http://$HTTP_ADDR$1"
}

# Results, appended as "key value" lines and turned into JSON at the end.
FIGURES=$TMP/figures.txt
: >"$FIGURES"
fig() { printf '%s %s\n' "$1" "$2" >>"$FIGURES"; }
median() { sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }

heading "data"
mkdir -p "$DATA"
if [[ ! -s $CSV10 || $BIN -nt $CSV10 ]]; then
  echo "simulating $CSV10 (3 days at 10 Hz)"
  "$BIN" simulate --preset paper --seed 1 --days 3 --rate-hz 10 --out "$CSV10.tmp"
  mv "$CSV10.tmp" "$CSV10"
fi
ROWS=$(($(wc -l <"$CSV10") - 1))
echo "$CSV10: $ROWS rows"

heading "servodrift serve: load 3 days at 10 Hz over HTTP"
start_server http
fig load_start "$(loadavg | cut -d' ' -f1)"
fig server_idle_rss_kb "$(awk '/^VmRSS:/ {print $2}' "/proc/$SERVER_PID/status")"
admin_post /api/v1/tables '{"name":"bench","latitude_deg":45.0}' >/dev/null
RUN_JSON=$(admin_post /api/v1/runs '{"gyro":"BENCH-1","table":"bench"}')
RUN_ID=$(json_get id <<<"$RUN_JSON")
RUN_TOKEN=$(json_get ingest_token <<<"$RUN_JSON")
BASE=http://$HTTP_ADDR/api/v1/runs/$RUN_ID
tail -n +2 "$CSV10" | split -l 100000 -a 3 - "$TMP/chunk_"
HEADER=$(head -1 "$CSV10")
t0=$(date +%s.%N)
for chunk in "$TMP"/chunk_*; do
  { echo "$HEADER"; cat "$chunk"; } |
    curl -sS --fail-with-body -o "$TMP/post.json" -H "Authorization: Bearer $RUN_TOKEN" \
      -H 'Content-Type: text/csv' --data-binary @- "$BASE/samples"
  [[ $(json_get rejected_total <"$TMP/post.json") == 0 ]] || die "rejects: $(cat "$TMP/post.json")"
  rm "$chunk"
done
t1=$(date +%s.%N)
POST_S=$(awk -v a="$t0" -v b="$t1" 'BEGIN {printf "%.3f", b - a}')
STORED=$(curl -sS --fail "$BASE" | json_get samples)
[[ $STORED == "$ROWS" ]] || die "the run holds $STORED samples, expected $ROWS"
echo "POSTed $ROWS samples in $POST_S s ($(awk -v n="$ROWS" -v s="$POST_S" 'BEGIN {printf "%.0f", n / s}') samples/s, 100 k per request, curl one request at a time)"
fig http_post_samples_per_s "$(awk -v n="$ROWS" -v s="$POST_S" 'BEGIN {printf "%.0f", n / s}')"

# nginx: a static server of the same bytes, started here, foreground child.
NGROOT=$TMP/nginx
mkdir -p "$NGROOT/html" "$NGROOT/logs"
# Started as root, nginx's workers run as nobody: let them reach the files.
chmod 711 "$TMP" "$NGROOT"
chmod 755 "$NGROOT/html"
NGPORT=$($PY -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
cat >"$NGROOT/nginx.conf" <<EOF
daemon off;
master_process on;
worker_processes $NCPU;
pid $NGROOT/nginx.pid;
error_log $NGROOT/logs/error.log warn;
events { worker_connections 1024; }
http {
  access_log off;
  default_type application/json;
  types { text/csv csv; application/json json; }
  sendfile on;
  keepalive_requests 1000000;
  client_body_temp_path $NGROOT/tmp_body;
  proxy_temp_path $NGROOT/tmp_proxy;
  fastcgi_temp_path $NGROOT/tmp_fastcgi;
  uwsgi_temp_path $NGROOT/tmp_uwsgi;
  scgi_temp_path $NGROOT/tmp_scgi;
  server {
    listen 127.0.0.1:$NGPORT;
    root $NGROOT/html;
  }
}
EOF
curl -sS --fail -o "$NGROOT/html/run.json" "$BASE"
chmod 644 "$NGROOT/html/run.json"
"$NGINX" -c "$NGROOT/nginx.conf" -p "$NGROOT" >"$NGROOT/logs/stdout.log" 2>&1 &
PIDS+=("$!")
wait_until 5 curl -s -o /dev/null "http://127.0.0.1:$NGPORT/run.json" || true
cmp -s "$NGROOT/html/run.json" <(curl -sS "http://127.0.0.1:$NGPORT/run.json") ||
  { cat "$NGROOT/logs/error.log" >&2; die "nginx did not start"; }
echo "nginx $("$NGINX" -v 2>&1 | sed 's/.*nginx\///') on 127.0.0.1:$NGPORT, $NCPU workers"

# wrk_field FILE WHAT: from wrk output, "rps" (Requests/sec), "pNN" (latency
# percentile, ms), "requests" (total), "errors" (socket errors + non-2xx).
wrk_field() {
  awk -v what="$2" '
    function ms(v) { if (v ~ /us$/) return v * 1e-3; if (v ~ /ms$/) return v + 0; if (v ~ /s$/) return v * 1e3; return v }
    /Requests\/sec:/ { rps = $2 }
    / requests in / { req = $1 }
    /Socket errors:/ { for (i = 3; i <= NF; i++) { gsub(",", "", $(i + 1)); if ($i ~ /^(connect|read|write|timeout)$/) err += $(i + 1) } }
    /Non-2xx or 3xx responses:/ { err += $NF }
    /^ +[0-9]+% / { sub("%", "", $1); p[$1] = ms($2) }
    END {
      if (what == "rps") print rps + 0
      else if (what == "requests") print req + 0
      else if (what == "errors") print err + 0
      else { q = substr(what, 2); print p[q] + 0 }
    }' "$1"
}

heading "a. GET samples?max_points=2000 over 3 days at 10 Hz (load $(loadavg))"
Q="$BASE/samples?max_points=2000"
curl -sS --fail -o "$TMP/decimated.json" "$Q"
$PY - "$TMP/decimated.json" "$ROWS" <<'PYEOF'
import json, sys
d = json.load(open(sys.argv[1]))
n = len(d["t"])
assert d["source_count"] == int(sys.argv[2]) and 2 <= n <= 2000 and d["decimated"], d["source_count"]
print(f"response: {n} points of {d['source_count']}, decimated")
PYEOF
wrk -t1 -c1 -d"${QUERY_S}s" --latency "$Q" >"$TMP/wrk_query.txt"
cat "$TMP/wrk_query.txt"
QN=$(wrk_field "$TMP/wrk_query.txt" requests)
((QN >= 50)) || die "only $QN requests in ${QUERY_S}s (need ≥ 50)"
[[ $(wrk_field "$TMP/wrk_query.txt" errors) == 0 ]] || die "errors in the query run"
fig query_requests "$QN"
fig query_median_ms "$(wrk_field "$TMP/wrk_query.txt" p50)"
fig query_p90_ms "$(wrk_field "$TMP/wrk_query.txt" p90)"
fig query_load "$(loadavg | cut -d' ' -f1)"

heading "b. CSV export, full range (load $(loadavg))"
# The first export is kept as nginx's static file: the baseline sends the same bytes.
curl -sS --fail -o "$NGROOT/html/export.csv" "$BASE/samples?format=csv"
chmod 644 "$NGROOT/html/export.csv"
EXPORT_ROWS=$(($(wc -l <"$NGROOT/html/export.csv") - 1))
[[ $EXPORT_ROWS == "$ROWS" ]] || die "export has $EXPORT_ROWS rows, expected $ROWS"
EXPORT_BYTES=$(stat -c %s "$NGROOT/html/export.csv")
# time_get URL: median time_total (s) of 3 downloads to /dev/null.
time_get() {
  local i
  for ((i = 0; i < 3; i++)); do
    curl -sS --fail -o /dev/null -w '%{time_total}\n' "$1"
  done | tee -a "$TMP/times.txt" | median
}
EXPORT_S=$(time_get "$BASE/samples?format=csv")
NGINX_CSV_S=$(time_get "http://127.0.0.1:$NGPORT/export.csv")
echo "servodrift export: $EXPORT_ROWS rows, $EXPORT_BYTES bytes, median $EXPORT_S s"
echo "nginx, same bytes as a static file: median $NGINX_CSV_S s"
fig export_bytes "$EXPORT_BYTES"
fig export_samples_per_s "$(awk -v n="$ROWS" -v s="$EXPORT_S" 'BEGIN {printf "%.0f", n / s}')"
fig nginx_csv_samples_per_s "$(awk -v n="$ROWS" -v s="$NGINX_CSV_S" 'BEGIN {printf "%.0f", n / s}')"
fig export_load "$(loadavg | cut -d' ' -f1)"
rm -f "$NGROOT/html/export.csv"

heading "c. GET /api/v1/runs/{id}, wrk -t2 -c64 -d${WRK_S}s (load $(loadavg))"
echo "run JSON: $(stat -c %s "$NGROOT/html/run.json") bytes"
wrk -t2 -c64 -d"${WRK_S}s" --latency "$BASE" >"$TMP/wrk_run.txt"
cat "$TMP/wrk_run.txt"
wrk -t2 -c64 -d"${WRK_S}s" --latency "http://127.0.0.1:$NGPORT/run.json" >"$TMP/wrk_nginx.txt"
cat "$TMP/wrk_nginx.txt"
for f in wrk_run wrk_nginx; do
  [[ $(wrk_field "$TMP/$f.txt" errors) == 0 ]] || die "errors in $f"
done
fig run_json_bytes "$(stat -c %s "$NGROOT/html/run.json")"
fig run_rps "$(wrk_field "$TMP/wrk_run.txt" rps)"
fig nginx_rps "$(wrk_field "$TMP/wrk_nginx.txt" rps)"
fig run_p99_ms "$(wrk_field "$TMP/wrk_run.txt" p99)"
fig nginx_p99_ms "$(wrk_field "$TMP/wrk_nginx.txt" p99)"
fig rps_load "$(loadavg | cut -d' ' -f1)"
stop_server

heading "d. TCP ingest"
start_server ingest16
if [[ $INGEST_ADDR == off ]]; then
  echo "this servodrift serve has no TCP ingest listener (ingest=off): skipped"
  fig ingest_skipped 1
  stop_server
else
  [[ -x $LOAD_BIN ]] || die "$LOAD_BIN not built"
  echo "16 streams, full speed, ${WARMUP_S} s warm-up + ${INGEST_S} s (load $(loadavg))"
  "$LOAD_BIN" --ingest "$INGEST_ADDR" --http "$HTTP_ADDR" --admin-token "$ADMIN_TOKEN" \
    --streams 16 --rate 0 --warmup "$WARMUP_S" --duration "$INGEST_S" --watch-pid "$SERVER_PID" \
    >"$TMP/ingest16.json" || { cat "$TMP/ingest16.json"; die "ingest load (16 streams) failed"; }
  cat "$TMP/ingest16.json"
  fig ingest16_load "$(loadavg | cut -d' ' -f1)"
  stop_server
  start_server ingest100
  fig ingest100_idle_rss_kb "$(awk '/^VmRSS:/ {print $2}' "/proc/$SERVER_PID/status")"
  echo "100 streams at 10 Hz, ${WARMUP_S} s warm-up + ${PACED_S} s (load $(loadavg))"
  "$LOAD_BIN" --ingest "$INGEST_ADDR" --http "$HTTP_ADDR" --admin-token "$ADMIN_TOKEN" \
    --streams 100 --rate 10 --warmup "$WARMUP_S" --duration "$PACED_S" --watch-pid "$SERVER_PID" \
    >"$TMP/ingest100.json" || { cat "$TMP/ingest100.json"; die "ingest load (100 streams) failed"; }
  cat "$TMP/ingest100.json"
  fig ingest100_load "$(loadavg | cut -d' ' -f1)"
  stop_server
fi

heading "store baselines (servodrift_bench, store_bench.cc)"
if [[ -z $BASELINES ]]; then
  [[ -x $BENCH_BIN ]] || die "$BENCH_BIN not built"
  BASELINES=$TMP/store_bench.json
  "$BENCH_BIN" --benchmark_filter='BM_Raw|BM_StoreInsert|BM_Decimated|BM_ReadSamples' --benchmark_out="$BASELINES" \
    --benchmark_out_format=json --benchmark_counters_tabular=true
else
  echo "from $BASELINES (the same run.sh invocation)"
fi

heading "service summary"
FIGURES=$FIGURES BASELINES=$BASELINES RESULTS=$RESULTS STRICT=$STRICT NCPU=$NCPU \
  INGEST16=$TMP/ingest16.json INGEST100=$TMP/ingest100.json $PY - <<'PYEOF'
import json, os, sys

f = {}
for line in open(os.environ["FIGURES"]):
    k, v = line.split(maxsplit=1)
    f[k] = float(v)

def load_json(path):
    try:
        return json.load(open(path))
    except (OSError, ValueError):
        return None

ing16, ing100 = load_json(os.environ["INGEST16"]), load_json(os.environ["INGEST100"])

BENCH = (load_json(os.environ["BASELINES"]) or {}).get("benchmarks", [])

def bench_rows(prefix):
    """Rows of the benchmarks named prefix*: their medians if aggregated, else the runs."""
    rows = [x for x in BENCH if x.get("run_name", x["name"]).startswith(prefix)
            and not x.get("error_occurred")]
    med = [x for x in rows if x.get("aggregate_name") == "median"]
    return med or [x for x in rows if x.get("run_type") != "aggregate"]

def base(prefix):
    """Best items_per_second (samples/s) of the benchmarks named prefix*."""
    rates = [x["items_per_second"] for x in bench_rows(prefix) if "items_per_second" in x]
    return max(rates) if rates else None

def base_ms(prefix):
    """Real time per iteration (ms) of the benchmark named prefix*."""
    rows = bench_rows(prefix)
    if not rows:
        return None
    scale = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}[rows[0].get("time_unit", "ns")]
    return rows[0]["real_time"] * scale

raw_row, raw_blob, store_ins = base("BM_RawRowPerSample"), base("BM_RawChunkBlob"), base("BM_StoreInsert")

def mps(v):
    """samples/s as M/s."""
    return "—" if v is None else f"{v / 1e6:.2f} M/s"

def kps(v):
    """requests/s as k/s."""
    return "—" if v is None else f"{v / 1e3:.2f} k/s"

rows = []  # label, value text, baseline text, ratio text, target text, met
def row(label, value, baseline, ratio, target, met):
    rows.append((label, value, baseline, ratio, target, met))

q = f["query_median_ms"]
dec = base_ms("BM_Decimated")
row("a. samples?max_points=2000, median", f"{q:.2f} ms",
    "—" if dec is None else f"BM_Decimated {dec:.2f} ms", f"{q / dec:.2f}" if dec else "—", "≤ 30 ms", q <= 30)
row("   p90 (of %d requests)" % f["query_requests"], f"{f['query_p90_ms']:.2f} ms", "—", "—", "—", None)
e, n = f["export_samples_per_s"], f["nginx_csv_samples_per_s"]
row("b. CSV export, full range", mps(e), "nginx " + mps(n), f"{e / n:.2f}", "≥ 1 M/s", e >= 1e6)
scan = base("BM_ReadSamples")
row("   beside the store scan alone", "", "BM_ReadSamples " + mps(scan), f"{e / scan:.2f}" if scan else "—", "—", None)
r, ng = f["run_rps"], f["nginx_rps"]
row("c. GET /runs/{id}, 64 conns", kps(r), "nginx " + kps(ng), f"{r / ng:.2f}", "≥ 20 k/s", r >= 20e3)
row("   latency p99", f"{f['run_p99_ms']:.2f} ms", f"nginx {f['nginx_p99_ms']:.2f} ms", "—", "—", None)
row("   HTTP POST load (1 client)", mps(f["http_post_samples_per_s"]), "—", "—", "—", None)
if ing16:
    s = ing16["acked_samples_per_s"]
    row("d. TCP ingest, 16 streams, acked", mps(s),
        "raw rows " + mps(raw_row), f"{s / raw_row:.2f}" if raw_row else "—", "≥ 1 M/s", s >= 1e6)
    row("   beside raw chunk BLOBs", "", "blobs " + mps(raw_blob), f"{s / raw_blob:.2f}" if raw_blob else "—", "—", None)
    row("   beside Store::InsertSamples", "", "store " + mps(store_ins), f"{s / store_ins:.2f}" if store_ins else "—", "—", None)
    lat = ing16["latency_ms"]
    row("   ack latency p50 / p99 / max", f"{lat['p50']:.0f} / {lat['p99']:.0f} / {lat['max']:.0f} ms", "—", "—", "—", None)
else:
    row("d. TCP ingest", "skipped (ingest=off)", "raw rows " + mps(raw_row), "—", "≥ 1 M/s", None)
    row("", "", "blobs " + mps(raw_blob), "—", "—", None)
if ing100:
    srv = ing100.get("server", {})
    rss = srv.get("rss_max_kb", 0) / 1024
    row("d. 100 streams @ 10 Hz, RSS max", f"{rss:.1f} MB", "idle %.1f MB" % (f["ingest100_idle_rss_kb"] / 1024), "—", "≤ 100 MB", rss <= 100)
    row("   VmHWM", f"{srv.get('hwm_kb', 0) / 1024:.1f} MB", "—", "—", "—", None)
    lat = ing100["latency_ms"]
    row("   ack latency p50 / p99 / max", f"{lat['p50']:.0f} / {lat['p99']:.0f} / {lat['max']:.0f} ms", "—", "—", "—", None)

w = max(len(x[0]) for x in rows)
print(f"  {'benchmark':<{w}}  {'servodrift':>18}  {'baseline (same run)':>24}  {'ratio':>5}  {'target':>9}  met")
print("  " + "-" * (w + 72))
missed = []
for label, value, baseline, ratio, target, met in rows:
    yn = "—" if met is None else ("yes" if met else "NO")
    if met is False:
        missed.append(f"{label.strip()}: {value} (target {target})")
    print(f"  {label:<{w}}  {value:>18}  {baseline:>24}  {ratio:>5}  {target:>9}  {yn:>3}")
print()
print(f"load average (1 min) at: start {f['load_start']:.2f}, query {f['query_load']:.2f}, "
      f"export {f['export_load']:.2f}, req/s {f['rps_load']:.2f}"
      + (f", ingest {f['ingest16_load']:.2f} / {f['ingest100_load']:.2f}" if ing16 else ""))
print(f"{os.environ['NCPU']} CPUs shared by server, wrk/curl/load generator and nginx: the ratios to "
      "nginx are the fairer figure when the machine is busy.")
if ing16:
    print(f"16-stream run: client CPU {ing16['client_cpu_fraction']:.2f} core(s), server CPU "
          f"{ing16.get('server', {}).get('cpu_fraction', float('nan')):.2f} core(s) during the window.")
out = {
    "ncpu": int(os.environ["NCPU"]),
    "figures": f,
    "baselines": {
        "raw_row_per_sample_samples_per_s": raw_row,
        "raw_chunk_blob_samples_per_s": raw_blob,
        "store_insert_best_samples_per_s": store_ins,
        "store_read_samples_per_s": scan,
        "store_decimated_ms": dec,
    },
    "ingest16": ing16,
    "ingest100": ing100,
    "missed": missed,
}
json.dump(out, open(os.environ["RESULTS"], "w"), indent=1)
print(f"results: {os.environ['RESULTS']}")
if missed:
    print("\nmissed:\n  " + "\n  ".join(missed))
    sys.exit(1 if os.environ["STRICT"] == "1" else 0)
print("\nall measured service targets met")
PYEOF
