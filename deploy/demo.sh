#!/usr/bin/env bash
# servodrift demo: the live service with a simulated lab, on this machine.
#
# Sets up (missing Debian packages, the release build, the web dashboard when
# web/package.json exists), starts `servodrift serve` on 127.0.0.1:8080
# (TCP ingest 127.0.0.1:7411) with its SQLite database in var/demo/, creates
# four servo tables with a run each, and streams simulated 3-day campaigns
# into three of them at 4320x real time (three days in a minute):
#   ESG-0101 passes   (encoder noise 2.01"/7.45", the paper's),
#   ESG-0102 marginal (outer-axis noise 8.64", at the limit),
#   ESG-0103 fails    (outer-axis noise 12").
# It prints progress until their scheduled fits and verdicts are in, makes an
# acceptance report, then prints the dashboard URL and the admin token. A
# fourth gyro (ESG-0104) keeps streaming at 10x real time, so the dashboard's
# plots advance. Runs until Ctrl-C, which stops the streams, then the server
# (SIGTERM, drained), and keeps the database. A second run reuses it: the
# tables stay, an unfinished run resumes where it stopped, a finished
# campaign gets a new run (the report compares it with the earlier one).
#
#   deploy/demo.sh [--port 8080] [--ingest-port 7411] [--dir var/demo]
#                  [--speed 4320] [--live-speed 10] [--no-build | --build-only]
#                  [--exit-after-report]
#
#   --port N, --ingest-port N  HTTP and TCP ingest ports on 127.0.0.1 (0: any free port)
#   --dir DIR            database, admin token, logs and run state (default var/demo)
#   --speed X            data time per wall time of the three campaigns (default 4320)
#   --live-speed X       the same for the live run (default 10)
#   --no-build           skip the package check and both builds: use the existing
#                        binary and web/dist
#   --build-only         only the setup (packages, binary, web/dist), then exit
#                        (deploy/install.sh uses it)
#   --exit-after-report  do not wait for Ctrl-C: exit 0 once the report is made and
#                        the verdicts are pass, marginal and fail; otherwise exit 1
# Environment: SERVODRIFT_JOBS (build parallelism, default 2),
# SERVODRIFT_SKIP_DEPS=1 (no package check), SERVODRIFT_BIN (use this binary,
# no C++ build; default build/release/servodrift).
set -euo pipefail

cd "$(dirname "$0")/.."
REPO=$PWD

PORT=8080
INGEST_PORT=7411
DIR=var/demo
SPEED=4320
LIVE_SPEED=10
BUILD=1
BUILD_ONLY=0
EXIT_AFTER_REPORT=0
usage_error() { echo "deploy/demo.sh: $*" >&2; exit 1; }
while (($#)); do
  case "$1" in
    --port) PORT=${2:?--port needs a value}; shift 2 ;;
    --ingest-port) INGEST_PORT=${2:?--ingest-port needs a value}; shift 2 ;;
    --dir) DIR=${2:?--dir needs a value}; shift 2 ;;
    --speed) SPEED=${2:?--speed needs a value}; shift 2 ;;
    --live-speed) LIVE_SPEED=${2:?--live-speed needs a value}; shift 2 ;;
    --no-build) BUILD=0; shift ;;
    --build-only) BUILD_ONLY=1; shift ;;
    --exit-after-report) EXIT_AFTER_REPORT=1; shift ;;
    -h | --help) awk 'NR > 1 && /^#/ { if ($0 !~ /shellcheck/) { sub(/^# ?/, ""); print }; next } NR > 1 { exit }' "$0"; exit 0 ;;
    *) usage_error "unknown option '$1' (see --help)" ;;
  esac
done
for p in "$PORT" "$INGEST_PORT"; do
  if ! [[ $p =~ ^[0-9]+$ ]] || ((p > 65535)); then usage_error "bad port '$p'"; fi
done
for s in "$SPEED" "$LIVE_SPEED"; do
  [[ $s =~ ^[0-9]+([.][0-9]+)?$ ]] || usage_error "bad speed '$s'"
done

JOBS=${SERVODRIFT_JOBS:-2}
BIN=${SERVODRIFT_BIN:-build/release/servodrift}
PY=python3

# The simulated lab: serial, table, simulate options (beyond the seed), role.
# The marginal gyro's outer-axis noise sits at the 8.64" limit, so the 95 %
# interval of its residual std contains the limit; its seeds are ones whose
# verdict was checked to come out marginal (a few in a hundred would not).
GYRO_MODEL=ESG-A
FAST_SERIALS=(ESG-0101 ESG-0102 ESG-0103)
declare -A TABLE_OF=([ESG-0101]=table-1 [ESG-0102]=table-2 [ESG-0103]=table-3 [ESG-0104]=table-4)
declare -A SIM_OPTS_OF=([ESG-0101]="" [ESG-0102]="--noise-y 8.64" [ESG-0103]="--noise-y 12" [ESG-0104]="")
declare -A EXPECT_OF=([ESG-0101]=pass [ESG-0102]=marginal [ESG-0103]=fail)
MARGINAL_SEEDS=(11 38 4 36 37 35 9 18)
LIVE_SERIAL=ESG-0104

heading() {
  if [[ -t 1 ]]; then printf '\n\033[1m=== %s ===\033[0m\n' "$*"; else printf '\n=== %s ===\n' "$*"; fi
}
die() { echo "deploy/demo.sh: $*" >&2; exit 1; }
now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

# --- 1-2. Setup ----------------------------------------------------------------
heading "1. Dependencies and build"
if ((BUILD)); then
  # shellcheck source=deploy/lib/ensure-deps.sh disable=SC1091
  source deploy/lib/ensure-deps.sh
  servodrift_ensure_deps
  if [[ -n ${SERVODRIFT_BIN:-} ]]; then
    echo "build: skipped, SERVODRIFT_BIN=$BIN"
  else
    cmake --preset release >/dev/null
    cmake --build --preset release --target servodrift --parallel "$JOBS"
  fi
else
  echo "deps and build: skipped (--no-build)"
fi
[[ -x $BIN ]] || die "no binary at $BIN (run without --no-build, or set SERVODRIFT_BIN)"
echo "binary: $BIN ($("$BIN" --version 2>/dev/null || echo '?'))"

# The dashboard (deploy/lib/ensure-deps.sh servodrift_build_web): npm ci only
# when package-lock.json changed since the last one, npm run build only when
# a source is newer than web/dist. A failed web build is reported and the
# demo goes on without the dashboard.
build_web() {
  servodrift_build_web ||
    echo "web: the dashboard build failed (see above); going on without it" >&2
}

heading "2. Web dashboard"
if ((BUILD)); then
  build_web
else
  echo "web: build skipped (--no-build)"
fi
if [[ -f web/dist/index.html ]]; then echo "web: web/dist"; else echo "web: no web/dist"; fi
if ((BUILD_ONLY)); then
  echo "setup done (--build-only)"
  exit 0
fi
for tool in curl "$PY" setsid; do
  command -v "$tool" >/dev/null || die "'$tool' is needed (apt-get install curl python3 util-linux)"
done
mkdir -p "$DIR"
DIR=$(cd "$DIR" && pwd)
DB=$DIR/servodrift.db
LOG=$DIR/server.log

# --- 3. Server -------------------------------------------------------------------
heading "3. Server"
umask 077
TOKEN_FILE=$DIR/admin.token
if [[ ! -s $TOKEN_FILE ]]; then
  od -An -N32 -tx1 /dev/urandom | tr -d ' \n' >"$TOKEN_FILE"
  echo "admin token: generated into $TOKEN_FILE"
fi
ADMIN_TOKEN=$(<"$TOKEN_FILE")
[[ $ADMIN_TOKEN =~ ^[0-9a-f]{64}$ ]] || die "$TOKEN_FILE does not hold a token; delete it to make a new one"
umask 022
mkdir -p "$DIR/runs" "$DIR/logs"

port_in_use() { (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }
if [[ -s $DIR/server.pid ]] && kill -0 "$(<"$DIR/server.pid")" 2>/dev/null; then
  die "a demo server already runs on $DIR (pid $(<"$DIR/server.pid")); stop it first (Ctrl-C in its terminal, or kill $(<"$DIR/server.pid"))"
fi
for p in "$PORT" "$INGEST_PORT"; do
  if ((p != 0)) && port_in_use "$p"; then
    die "127.0.0.1:$p is already in use (see: ss -ltnp 'sport = :$p'); stop that program or choose other ports with --port N --ingest-port M"
  fi
done

SERVER_PID=
declare -A STREAM_OF=() # serial -> pid of its running stream
# stop_streams: SIGTERM to every running stream's process group, then wait.
stop_streams() {
  local pid
  for pid in "${STREAM_OF[@]}"; do kill -TERM -- "-$pid" 2>/dev/null || true; done
  wait "${STREAM_OF[@]}" 2>/dev/null || true
  STREAM_OF=()
}

cleanup() {
  local rc=$?
  trap - EXIT INT TERM HUP
  if ((${#STREAM_OF[@]})); then
    echo "stopping the streams ..."
    stop_streams
  fi
  if [[ -n $SERVER_PID ]] && kill -0 "$SERVER_PID" 2>/dev/null; then
    echo "stopping the server (SIGTERM, pid $SERVER_PID) ..."
    kill -TERM "$SERVER_PID" 2>/dev/null || true
    local i=0
    while kill -0 "$SERVER_PID" 2>/dev/null && ((i++ < 600)); do sleep 0.1; done
    if kill -0 "$SERVER_PID" 2>/dev/null; then
      echo "the server did not stop within 60 s; killing it" >&2
      kill -KILL "$SERVER_PID" 2>/dev/null || true
    fi
    wait "$SERVER_PID" 2>/dev/null || true
    rm -f "$DIR/server.pid"
    echo "server stopped; database kept: $DB (log: $LOG)"
    echo "run deploy/demo.sh again for a second look (unfinished runs resume)"
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM HUP

WEB_ARGS=()
WEB_NOTE=
if [[ ! -f web/dist/index.html ]]; then
  WEB_NOTE="no web/dist (no dashboard built yet): / is not served"
elif ! "$BIN" serve --help 2>/dev/null | grep -q -- '--web-root'; then
  WEB_NOTE="this binary has no --web-root: / is not served"
else
  WEB_ARGS=(--web-root "$REPO/web/dist")
fi

printf '\n--- %s: demo session ---\n' "$(date -u +%FT%TZ)" >>"$LOG"
log_offset=$(($(stat -c %s "$LOG") + 1))
# setsid: Ctrl-C reaches this script only, which stops the streams before the server.
SERVODRIFT_ADMIN_TOKEN=$ADMIN_TOKEN setsid env -u SERVODRIFT_READ_TOKEN "$BIN" serve \
  --http-listen "127.0.0.1:$PORT" --ingest-listen "127.0.0.1:$INGEST_PORT" --db "$DB" \
  "${WEB_ARGS[@]}" >>"$LOG" 2>&1 </dev/null &
SERVER_PID=$!
echo "$SERVER_PID" >"$DIR/server.pid"
T_START=$(now)
# The listening line of this session (the log is appended to): the helper
# tests/lib.sh uses too; the demo depends on deploy/ only.
# shellcheck source=deploy/lib/wait-listening.sh
source deploy/lib/wait-listening.sh
servodrift_wait_listening "$SERVER_PID" "$LOG" "$log_offset" 30 ||
  die "the server did not start (log above, in $LOG)"
HTTP=$SERVE_HTTP
INGEST=$SERVE_INGEST
BASE=http://$HTTP
for ((i = 0; i < 300; i++)); do
  curl -fsS -o /dev/null "$BASE/readyz" 2>/dev/null && break
  kill -0 "$SERVER_PID" 2>/dev/null || die "the server exited (log: $LOG)"
  sleep 0.1
done
curl -fsS -o /dev/null "$BASE/readyz" || die "the server is not ready after 30 s (log: $LOG)"
T_UP=$(now)
T_UP_WALL=$(date +%s)
echo "server: pid $SERVER_PID, http $HTTP, ingest $INGEST, db $DB (ready in $(since "$T_START") s)"
[[ -z $WEB_NOTE ]] || echo "dashboard: $WEB_NOTE"

# api METHOD PATH [JSON]: sets API_STATUS (000: no answer); the body is in $BODY.
BODY=$DIR/.api-body
API_STATUS=
api() {
  local args=(-sS -X "$1" -o "$BODY" -w '%{http_code}' --max-time 30
    -H "Authorization: Bearer $ADMIN_TOKEN")
  [[ $# -ge 3 ]] && args+=(-H 'Content-Type: application/json' --data-binary "$3")
  : >"$BODY"
  API_STATUS=$(curl "${args[@]}" "$BASE$2" 2>/dev/null) || API_STATUS=000
}
api_ok() { # api_ok METHOD PATH JSON WANT...: dies unless the status is one of WANT
  local method=$1 path=$2 body=$3
  shift 3
  api "$method" "$path" "$body"
  local w
  for w in "$@"; do [[ $API_STATUS == "$w" ]] && return 0; done
  die "$method $path: HTTP $API_STATUS $(head -c 500 "$BODY")"
}
# jget PATH...: dotted paths into the last answer, one line, "-" for a
# missing or null value (values here hold no blanks).
jget() {
  $PY - "$BODY" "$@" <<'EOF'
import json, sys
out = []
for path in sys.argv[2:]:
    v = json.load(open(sys.argv[1]))
    for k in path.split("."):
        v = v.get(k) if isinstance(v, dict) else None
    out.append("-" if v is None or v == "" else str(v))
print(" ".join(out))
EOF
}

# --- 4. The lab ------------------------------------------------------------------
heading "4. Tables and runs"
SESSION=$(($(cat "$DIR/session" 2>/dev/null || echo 0) + 1))
echo "$SESSION" >"$DIR/session"
api_ok PUT "/api/v1/profiles/$GYRO_MODEL" \
  '{"limits": {"residual_std_inner_arcsec": 8.64, "residual_std_outer_arcsec": 8.64}}' 200
echo "profile $GYRO_MODEL: residual std limit 8.64\" per axis"
for serial in "${FAST_SERIALS[@]}" "$LIVE_SERIAL"; do
  table=${TABLE_OF[$serial]}
  api_ok POST /api/v1/tables "{\"name\": \"$table\", \"latitude_deg\": 45.0}" 201 409
  [[ $API_STATUS == 201 ]] && echo "table $table: created" || echo "table $table: exists"
done

declare -A RUN_OF=() TOKEN_OF=() START_OF=() SEED_OF=()
# prepare_run SERIAL SEED: resumes the run in runs/SERIAL.env if it is still
# active and its campaign not yet evaluated, else creates a new one.
prepare_run() {
  local serial=$1 seed=$2 state=$DIR/runs/$1.env
  local RUN_ID='' RUN_TOKEN='' RUN_START='' RUN_SEED=''
  if [[ -f $state ]]; then
    # shellcheck disable=SC1090
    source "$state"
    api GET "/api/v1/runs/$RUN_ID"
    local status=- stage=- data_h=-
    [[ $API_STATUS == 200 ]] &&
      read -r status stage data_h < <(jget status stage schedule.progress.data_time_h)
    if [[ $status == active && $stage != "done" ]]; then
      RUN_OF[$serial]=$RUN_ID TOKEN_OF[$serial]=$RUN_TOKEN START_OF[$serial]=$RUN_START
      SEED_OF[$serial]=$RUN_SEED
      echo "run $RUN_ID ($serial on ${TABLE_OF[$serial]}): resumed after $(printf '%.1f' "${data_h/#-/0}") h of data"
      return 0
    fi
    if [[ $status == active ]]; then
      api_ok POST "/api/v1/runs/$RUN_ID/finish" '{}' 200 409
      echo "run $RUN_ID ($serial): its campaign is evaluated; finished it"
    fi
  fi
  local limits='"limits": {"residual_std_inner_arcsec": 8.64, "residual_std_outer_arcsec": 8.64}'
  [[ $serial == "$LIVE_SERIAL" ]] && limits='"metadata": {"demo": "live stream"}'
  api_ok POST /api/v1/runs "{\"gyro\": \"$serial\", \"table\": \"${TABLE_OF[$serial]}\",
    \"gyro_model\": \"$GYRO_MODEL\", \"plan\": {\"warmup_h\": 24, \"fit_h\": 24, \"eval_h\": 24},
    $limits}" 201
  read -r RUN_ID RUN_TOKEN < <(jget id ingest_token)
  RUN_START=$((T_UP_WALL - 3 * 86400)) # the campaign ends about now
  RUN_SEED=$seed
  (umask 077 && printf 'RUN_ID=%s\nRUN_TOKEN=%s\nRUN_START=%s\nRUN_SEED=%s\n' \
    "$RUN_ID" "$RUN_TOKEN" "$RUN_START" "$RUN_SEED" >"$state")
  RUN_OF[$serial]=$RUN_ID TOKEN_OF[$serial]=$RUN_TOKEN START_OF[$serial]=$RUN_START
  SEED_OF[$serial]=$RUN_SEED
  echo "run $RUN_ID ($serial on ${TABLE_OF[$serial]}): created"
}
prepare_run ESG-0101 "$SESSION"
prepare_run ESG-0102 "${MARGINAL_SEEDS[$(((SESSION - 1) % ${#MARGINAL_SEEDS[@]}))]}"
prepare_run ESG-0103 "$((100 + SESSION))"
prepare_run "$LIVE_SERIAL" "$((200 + SESSION))"

# stream SERIAL SPEED: `servodrift simulate --live` streams the serial's
# 3-day record to its run at SPEED x real time, in the background, in its own
# process group (stop_streams signals it: the feeder drains and exits 0). A
# resumed run gets the same record again (same seed and start); the feeder
# skips what the server already holds (it asks for the run's holes in the
# hello and sends only what is missing; holes are filled at once, unpaced).
stream() {
  local serial=$1 speed=$2
  # shellcheck disable=SC2086 # SIM_OPTS_OF holds separate options
  SERVODRIFT_TOKEN=${TOKEN_OF[$serial]} setsid "$BIN" simulate --days 3 \
    --seed "${SEED_OF[$serial]}" --start "${START_OF[$serial]}" ${SIM_OPTS_OF[$serial]} \
    --live --server "$INGEST" --run "${RUN_OF[$serial]}" --speed "$speed" --quiet \
    >"$DIR/logs/$serial.log" 2>&1 </dev/null &
  STREAM_OF[$serial]=$!
}
heading "5. Streaming three 3-day campaigns at ${SPEED}x, $LIVE_SERIAL live at ${LIVE_SPEED}x"
for serial in "${FAST_SERIALS[@]}"; do
  stream "$serial" "$SPEED"
  echo "$serial: run ${RUN_OF[$serial]}, seed ${SEED_OF[$serial]} ${SIM_OPTS_OF[$serial]:-(paper noise 2.01\"/7.45\")}, expected ${EXPECT_OF[$serial]}"
done
stream "$LIVE_SERIAL" "$LIVE_SPEED"
echo "$LIVE_SERIAL: run ${RUN_OF[$LIVE_SERIAL]}, live"
echo "streams started +$(since "$T_UP") s after the server was ready"
echo "the plan of each: 24 h warm-up, fit day 2, evaluate day 3 (72 h of data, ~$(awk -v s="$SPEED" 'BEGIN { printf "%.0f", 259200 / s }') s here)"

# run_lines ID...: one line per run, "stage data_h verdict fit_id std_inner
# std_outer" ("?" when the server does not answer); one process for all.
run_lines() {
  $PY - "$BASE" "$@" <<'EOF'
import json, sys, urllib.request
def n(x, fmt):
    return "-" if x is None else fmt % x
for rid in sys.argv[2:]:
    try:
        with urllib.request.urlopen("%s/api/v1/runs/%s" % (sys.argv[1], rid), timeout=30) as r:
            j = json.load(r)
    except Exception:
        print("? ? ? ? ? ?")
        continue
    f = j.get("latest_fit") or {}
    print(j["schedule"]["stage"], n(j["schedule"]["progress"]["data_time_h"], "%.1f"),
          j.get("verdict") or "-", f.get("id", "-"),
          n(f.get("residual_std_inner_arcsec"), "%.2f"),
          n(f.get("residual_std_outer_arcsec"), "%.2f"))
EOF
}

FAIL_MSG=
declare -A VERDICT_OF=() T_FIT_OF=()
wait_s=$(awk -v s="$SPEED" 'BEGIN { printf "%d", 259200 / s + 120 }')
last_print=0
while ((${#VERDICT_OF[@]} < ${#FAST_SERIALS[@]})); do
  kill -0 "$SERVER_PID" 2>/dev/null || die "the server exited (log: $LOG)"
  for serial in "${FAST_SERIALS[@]}"; do
    pid=${STREAM_OF[$serial]:-}
    if [[ -n $pid ]] && ! kill -0 "$pid" 2>/dev/null; then
      rc=0
      wait "$pid" || rc=$?
      unset "STREAM_OF[$serial]"
      ((rc == 0)) || die "the stream of $serial exited with status $rc: $(tail -n 3 "$DIR/logs/$serial.log")"
      api_ok POST "/api/v1/runs/${RUN_OF[$serial]}/finish" '{}' 200 409
      echo "  +$(since "$T_UP") s  $serial: all 72 h streamed, run ${RUN_OF[$serial]} finished"
    fi
  done
  mapfile -t lines < <(run_lines "${RUN_OF[ESG-0101]}" "${RUN_OF[ESG-0102]}" "${RUN_OF[ESG-0103]}")
  elapsed=$(since "$T_UP")
  progress=()
  for k in "${!FAST_SERIALS[@]}"; do
    serial=${FAST_SERIALS[$k]}
    if [[ -n ${VERDICT_OF[$serial]:-} ]]; then
      progress+=("$serial ${VERDICT_OF[$serial]}")
      continue
    fi
    read -r stage data_h verdict fit_id std_in std_out <<<"${lines[$k]:-? ? ? ? ? ?}"
    if [[ $stage == "done" && $verdict != - ]]; then
      VERDICT_OF[$serial]=$verdict
      T_FIT_OF[$serial]=$elapsed
      echo "  +${elapsed} s  $serial: scheduled fit #$fit_id in: residual std $std_in\" / $std_out\" (limit 8.64\") -> $verdict"
      progress+=("$serial $verdict")
    elif [[ $stage == insufficient_data ]]; then
      die "$serial: the campaign window has insufficient data (run ${RUN_OF[$serial]})"
    else
      progress+=("$serial $stage $data_h/72 h")
    fi
  done
  if ((${elapsed%.*} > wait_s)); then
    FAIL_MSG="no verdict for every campaign within $wait_s s"
    break
  fi
  if ((${elapsed%.*} - last_print >= 5)); then
    last_print=${elapsed%.*}
    line=
    for p in "${progress[@]}"; do line+="${line:+  |  }$p"; done
    printf '  +%s s  %s\n' "$elapsed" "$line"
  fi
  sleep 1 &
  wait $! || true
done

T_REPORT=
REPORT_ID=
if [[ -z $FAIL_MSG ]]; then
  heading "6. Acceptance report"
  api_ok POST /api/v1/reports "{\"since\": $T_UP_WALL}" 200 201
  read -r REPORT_ID < <(jget id)
  T_REPORT=$(since "$T_UP")
  summary=$($PY - "$BODY" "${RUN_OF[ESG-0101]} ${RUN_OF[ESG-0102]} ${RUN_OF[ESG-0103]}" \
    "pass marginal fail" <<'EOF'
import json, sys
r = json.load(open(sys.argv[1]))["report"]
s = r["summary"]
want = dict(zip(sys.argv[2].split(), sys.argv[3].split()))
got = {str(c["run"]["id"]): c["verdict"]["result"] for c in r["campaigns"]}
print("%d campaigns: %d pass, %d marginal, %d fail" % (s["campaigns"], s["pass"], s["marginal"], s["fail"]))
for c in r["campaigns"]:
    print("  %s run %s: %s" % (c["serial"], c["run"]["id"], c["verdict"]["result"]))
bad = ["run %s: %s, expected %s" % (k, got.get(k, "missing"), v)
       for k, v in want.items() if got.get(k) != v]
if bad:
    print("MISMATCH " + "; ".join(bad))
EOF
  )
  echo "report #$REPORT_ID (+$T_REPORT s after the server was up): ${summary%%$'\n'*}"
  printf '%s\n' "$summary" | tail -n +2 | grep -v '^MISMATCH' || true
  if grep -q '^MISMATCH' <<<"$summary"; then
    FAIL_MSG="report verdicts: $(grep '^MISMATCH' <<<"$summary" | cut -d' ' -f2-)"
  fi
fi
for serial in "${FAST_SERIALS[@]}"; do
  v=${VERDICT_OF[$serial]:-none}
  [[ $v == "${EXPECT_OF[$serial]}" ]] || FAIL_MSG="${FAIL_MSG:+$FAIL_MSG; }$serial: verdict $v, expected ${EXPECT_OF[$serial]}"
done

heading "Timings (from the server being ready)"
for serial in "${FAST_SERIALS[@]}"; do
  echo "  $serial fit and verdict: +${T_FIT_OF[$serial]:-?} s"
done
echo "  report: +${T_REPORT:-?} s"
echo "timings: fits ${T_FIT_OF[ESG-0101]:-?} ${T_FIT_OF[ESG-0102]:-?} ${T_FIT_OF[ESG-0103]:-?} report ${T_REPORT:-?} (s after ready)" >>"$DIR/timings.log"

if [[ -n $FAIL_MSG ]]; then
  echo "deploy/demo.sh: FAILED: $FAIL_MSG" >&2
  ((EXIT_AFTER_REPORT)) && exit 1
fi

heading "Ready"
if ((${#WEB_ARGS[@]})); then
  echo "dashboard:   http://$HTTP/"
else
  echo "dashboard:   http://$HTTP/  ($WEB_NOTE)"
fi
[[ -n $REPORT_ID ]] && echo "report:      http://$HTTP/api/v1/reports/$REPORT_ID.html"
for serial in "${FAST_SERIALS[@]}"; do
  echo "campaign:    http://$HTTP/api/v1/runs/${RUN_OF[$serial]}/report.html  ($serial)"
done
echo "live run:    http://$HTTP/api/v1/runs/${RUN_OF[$LIVE_SERIAL]}  ($LIVE_SERIAL, ${LIVE_SPEED}x real time)"
echo "API:         http://$HTTP/api/v1/openapi.json"
echo "admin token: $ADMIN_TOKEN   (kept in $TOKEN_FILE)"
echo "database:    $DB"

if ((EXIT_AFTER_REPORT)); then
  read -r stage data_h _ < <(run_lines "${RUN_OF[$LIVE_SERIAL]}")
  echo "live run ${RUN_OF[$LIVE_SERIAL]}: $stage at $data_h h of data"
  if ((${#WEB_ARGS[@]})); then
    code=$(curl -sS -o "$DIR/.index.html" -w '%{http_code}' "http://$HTTP/" || echo 000)
    if [[ $code != 200 ]] || ! cmp -s "$DIR/.index.html" web/dist/index.html; then
      die "dashboard: GET http://$HTTP/ answered $code, not web/dist/index.html"
    fi
    echo "dashboard: GET / serves web/dist/index.html"
  fi
  echo "demo: OK (--exit-after-report)"
  exit 0
fi

echo
echo "Ctrl-C stops the streams and the server; the database stays."
while :; do
  for ((k = 0; k < 60; k++)); do
    kill -0 "$SERVER_PID" 2>/dev/null || die "the server exited (log: $LOG)"
    sleep 1 &
    wait $! || true
  done
  read -r stage data_h _ < <(run_lines "${RUN_OF[$LIVE_SERIAL]}")
  echo "  $(date +%T)  live $LIVE_SERIAL (run ${RUN_OF[$LIVE_SERIAL]}): $stage, $data_h/72 h of data"
done
