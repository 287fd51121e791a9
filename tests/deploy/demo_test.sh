#!/usr/bin/env bash
# servodrift: end-to-end test of deploy/demo.sh (the README's main command).
#
#   tests/deploy/demo_test.sh [--once]
#
# Runs `deploy/demo.sh --no-build --exit-after-report` on ports picked by the
# server (--port 0 --ingest-port 0) with its state in a temp dir, beside any
# other server. Checks, apart from the demo's own exit status:
#   1. a port in use is refused with a clear message (and nothing started);
#   2. session 1: the three campaigns get the verdicts pass, marginal, fail and
#      the report counts one of each; then, on the database the demo left,
#      through a fresh server: the runs, verdicts, the report JSON and HTML,
#      and the live run holding samples;
#   3. session 2 (skipped with --once): the tables are reused, new runs are
#      made for the three finished campaigns, the live run resumes (same run,
#      more samples), and a second report has its own three campaigns, with
#      the earlier campaign in each gyro's history.
# Prints the demo's timings (server ready -> each fit -> report) and the
# elapsed time of each session. Needs the release binary
# (SERVODRIFT_BIN, default build/release/servodrift), curl and python3.
set -euo pipefail

cd "$(dirname "$0")/../.."

ONCE=0
while (($#)); do
  case "$1" in
    --once) ONCE=1; shift ;;
    -h | --help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
    *) echo "tests/deploy/demo_test.sh: unknown option '$1'" >&2; exit 1 ;;
  esac
done

BIN=${SERVODRIFT_BIN:-build/release/servodrift}
[[ -x $BIN ]] || { echo "demo_test: no binary at $BIN" >&2; exit 1; }
BIN=$(realpath "$BIN")
export SERVODRIFT_BIN=$BIN

TMP=$(mktemp -d "${TMPDIR:-/tmp}/servodrift-demo-test.XXXXXX")
DEMO_PID=
SERVER_PID=
HOLDER_PID=
# shellcheck source=tests/lib.sh
source tests/lib.sh
cleanup() {
  stop_pids "$DEMO_PID" "$SERVER_PID" "$HOLDER_PID"
  rm -rf "$TMP"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }

# --- 1. a port in use ------------------------------------------------------------
python3 -c '
import socket, sys, time
s = socket.socket(); s.bind(("127.0.0.1", 0)); s.listen(8)
print(s.getsockname()[1], flush=True)
time.sleep(120)' >"$TMP/holder.port" &
HOLDER_PID=$!
wait_until 5 test -s "$TMP/holder.port" || die "the port holder did not start"
busy=$(<"$TMP/holder.port")
rc=0
deploy/demo.sh --no-build --exit-after-report --port "$busy" --ingest-port 0 --dir "$TMP/busy" \
  >"$TMP/busy.log" 2>&1 || rc=$?
check "port $busy in use: demo exits non-zero ($rc)" test "$rc" -ne 0
check "port in use: the message names the port and --port" \
  grep -q "127.0.0.1:$busy is already in use.*--port" "$TMP/busy.log"
check "port in use: no server was started" test ! -e "$TMP/busy/servodrift.db"
kill "$HOLDER_PID" 2>/dev/null || true
wait "$HOLDER_PID" 2>/dev/null || true
HOLDER_PID=

# --- helpers ---------------------------------------------------------------------
DEMO_DIR=$TMP/demo
run_demo() { # run_demo SESSION: runs the demo to completion; its output in demo-N.log
  local t0 rc=0
  t0=$(now)
  deploy/demo.sh --no-build --exit-after-report --port 0 --ingest-port 0 --dir "$DEMO_DIR" \
    >"$TMP/demo-$1.log" 2>&1 &
  DEMO_PID=$!
  wait "$DEMO_PID" || rc=$?
  DEMO_PID=
  ELAPSED=$(since "$t0")
  DEMO_RC=$rc
  echo "--- session $1: demo.sh exited $rc after $ELAPSED s; its timings:"
  sed -n '/^=== Timings/,/report: +/p' "$TMP/demo-$1.log" | sed 's/^/    /'
  if ((rc != 0)); then
    echo "--- demo output (session $1):"
    tail -n 40 "$TMP/demo-$1.log"
  fi
}

# start_server: a fresh server on the database the demo left (reads are open).
start_server() {
  serve_start "$TMP/check-server.log" --db "$DEMO_DIR/servodrift.db" || die "check server did not start"
  BASE=http://$SERVE_HTTP
}
stop_server() {
  serve_stop || die "the check server exited $? on SIGTERM"
}

# state_check SESSION: the stored runs and reports, as the demo should have left them.
state_check() {
  python3 - "$BASE" "$1" "$DEMO_DIR" <<'EOF'
import json, sys, urllib.request
base, session, d = sys.argv[1], int(sys.argv[2]), sys.argv[3]
def get(path):
    with urllib.request.urlopen(base + path, timeout=30) as r:
        return r.status, r.headers.get("Content-Type", ""), r.read()
def getj(path):
    return json.loads(get(path)[2])
fails = 0
def check(what, cond):
    global fails
    print(("ok   - " if cond else "FAIL - ") + what)
    fails += 0 if cond else 1

state = {}
for serial in ("ESG-0101", "ESG-0102", "ESG-0103", "ESG-0104"):
    env = dict(l.strip().split("=", 1) for l in open("%s/runs/%s.env" % (d, serial)) if "=" in l)
    state[serial] = int(env["RUN_ID"])
tables = sorted(t["name"] for t in getj("/api/v1/tables")["tables"])
check("session %d: tables table-1..4, once each: %s" % (session, tables),
      tables == ["table-1", "table-2", "table-3", "table-4"])
want = {"ESG-0101": "pass", "ESG-0102": "marginal", "ESG-0103": "fail"}
for serial, verdict in want.items():
    run = getj("/api/v1/runs/%d" % state[serial])
    fit = run.get("latest_fit") or {}
    check("session %d: %s run %d finished, campaign done, verdict %s (got %s/%s/%s)" % (
        session, serial, run["id"], verdict, run["status"], run["schedule"]["stage"], run["verdict"]),
        run["status"] == "finished" and run["schedule"]["stage"] == "done"
        and run["verdict"] == verdict and run["samples"] == 3 * 86400)
    check("session %d: %s fit is the scheduler's (trigger schedule, window campaign)" % (session, serial),
          fit.get("trigger") == "schedule" and fit.get("window_key") == "campaign")
    runs = getj("/api/v1/runs?gyro=%s" % serial)["runs"]
    check("session %d: %s has %d run(s)" % (session, serial, len(runs)), len(runs) == session)
live = getj("/api/v1/runs/%d" % state["ESG-0104"])
check("session %d: live run %d active with samples (%d)" % (session, live["id"], live["samples"]),
      live["status"] == "active" and live["samples"] > 0)
live_runs = getj("/api/v1/runs?gyro=ESG-0104")["runs"]
check("session %d: the live gyro has one run (resumed, not remade): %d" % (session, len(live_runs)),
      len(live_runs) == 1)

reports = getj("/api/v1/reports")["reports"]
check("session %d: %d report(s) stored" % (session, len(reports)), len(reports) == session)
rep = getj("/api/v1/reports/%d" % reports[0]["id"])["report"]
s = rep["summary"]
check("session %d: newest report: 3 campaigns, 1 pass / 1 marginal / 1 fail (%s)" % (session, s),
      (s["campaigns"], s["pass"], s["marginal"], s["fail"], s["not_evaluated"]) == (3, 1, 1, 1, 0))
got = {c["run"]["id"]: c["verdict"]["result"] for c in rep["campaigns"]}
check("session %d: the report's campaigns are this session's runs: %s" % (session, got),
      got == {state[k]: v for k, v in want.items()})
hist = [len(c.get("history") or []) for c in rep["campaigns"]]
check("session %d: each gyro's history holds its %d earlier campaign(s): %s" % (session, session - 1, hist),
      hist == [session - 1] * 3)
status, ctype, body = get("/api/v1/reports/%d.html" % reports[0]["id"])
check("session %d: report HTML: 200 text/html, names the three gyros" % session,
      status == 200 and ctype.startswith("text/html")
      and all(k.encode() in body for k in want))
print("STATE_FAILS=%d LIVE_SAMPLES=%d LIVE_RUN=%d" % (fails, live["samples"], live["id"]))
EOF
}

# --- 2. session 1 ----------------------------------------------------------------
run_demo 1
check "session 1: demo.sh --exit-after-report exits 0" test "$DEMO_RC" -eq 0
check "session 1: demo printed its OK line" grep -q '^demo: OK' "$TMP/demo-1.log"
check "session 1: demo printed the dashboard URL and the admin token" \
  grep -qE '^admin token: [0-9a-f]{64}' "$TMP/demo-1.log"
check "session 1: the server was stopped (no pid file)" test ! -e "$DEMO_DIR/server.pid"
check "session 1: the admin token file is private (0600)" \
  test "$(stat -c %a "$DEMO_DIR/admin.token")" = 600
TOKEN1=$(<"$DEMO_DIR/admin.token")
start_server
state_check 1 | tee "$TMP/state-1.txt"
stop_server
grep -q '^STATE_FAILS=0 ' "$TMP/state-1.txt" || FAILS=$((FAILS + 1))
read -r LIVE1 LIVE_RUN1 < <(sed -n 's/.*LIVE_SAMPLES=\([0-9]*\) LIVE_RUN=\([0-9]*\).*/\1 \2/p' "$TMP/state-1.txt")

# --- 3. session 2: the same directory again --------------------------------------
if ((!ONCE)); then
  run_demo 2
  check "session 2: demo.sh --exit-after-report exits 0" test "$DEMO_RC" -eq 0
  check "session 2: the admin token is reused" test "$(<"$DEMO_DIR/admin.token")" = "$TOKEN1"
  check "session 2: the tables existed" test "$(grep -c '^table table-[1-4]: exists' "$TMP/demo-2.log")" -eq 4
  check "session 2: the live run $LIVE_RUN1 resumed" grep -q "^run $LIVE_RUN1 (ESG-0104 on table-4): resumed" "$TMP/demo-2.log"
  start_server
  state_check 2 | tee "$TMP/state-2.txt"
  stop_server
  grep -q '^STATE_FAILS=0 ' "$TMP/state-2.txt" || FAILS=$((FAILS + 1))
  read -r LIVE2 LIVE_RUN2 < <(sed -n 's/.*LIVE_SAMPLES=\([0-9]*\) LIVE_RUN=\([0-9]*\).*/\1 \2/p' "$TMP/state-2.txt")
  check "session 2: the live run is the same ($LIVE_RUN2) and grew ($LIVE1 -> $LIVE2 samples)" \
    test "$LIVE_RUN2" = "$LIVE_RUN1" -a "${LIVE2:-0}" -gt "${LIVE1:-0}"
fi

echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
if ((FAILS)); then
  echo "demo_test: $FAILS check(s) FAILED"
  exit 1
fi
echo "demo_test: all checks passed"
