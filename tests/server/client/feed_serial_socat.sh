#!/usr/bin/env bash
# servodrift: `feed --serial` end to end through a socat pseudo-terminal pair.
#
#   tests/server/client/feed_serial_socat.sh   (ctest: feed_serial_socat)
#
# Starts `servodrift serve` on free ports, creates a table and a run, links
# two ptys with socat (the table's end and the feed's end, as a null-modem
# cable would), runs `servodrift feed --serial` on one end and writes NMEA
# frames ($ANG,t,x,y*HH, one with a bad checksum, a status sentence) to the
# other; then "unplugs" the cable (kills socat: the feed's device disappears),
# plugs it back (a new socat under the same link name) and writes more. Checks:
#   - the feed logs the loss and the reopen;
#   - after SIGTERM the feed exits 3 (a bad frame was seen), its summary
#     counts the frames, the bad one and the other sentence;
#   - the run holds exactly the good frames (GET /api/v1/runs/{id}).
# Needs socat, curl, openssl, python3 and the release binary
# (SERVODRIFT_BIN, default build/release/servodrift). Exits 77 (skipped)
# without socat.
set -euo pipefail

cd "$(dirname "$0")/../../.."

BIN=${SERVODRIFT_BIN:-build/release/servodrift}
[[ -x $BIN ]] || { echo "feed_serial_socat: no binary at $BIN" >&2; exit 1; }
BIN=$(realpath "$BIN")
SERVODRIFT_BIN=$BIN # for serve_start
command -v socat >/dev/null || { echo "feed_serial_socat: socat not installed: skipped" >&2; exit 77; }
for tool in curl openssl python3; do
  command -v "$tool" >/dev/null || { echo "feed_serial_socat: needs $tool" >&2; exit 1; }
done

TMP=$(mktemp -d "${TMPDIR:-/tmp}/servodrift-table-adapter-test.XXXXXX")
SERVER_PID=
SOCAT_PID=
FEED_PID=
# shellcheck source=tests/lib.sh
source tests/lib.sh
cleanup() {
  exec 3>&- || true
  stop_pids "$FEED_PID" "$SOCAT_PID" "$SERVER_PID"
  rm -rf "$TMP"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

ADMIN=$(openssl rand -hex 32)
SERVODRIFT_ADMIN_TOKEN=$ADMIN serve_start "$TMP/server.log" --db "$TMP/servodrift.db" ||
  die "servodrift did not start"
admin() { # admin METHOD PATH JSON
  curl -sS --max-time 30 -X "$1" -H "Authorization: Bearer $ADMIN" \
    -H 'Content-Type: application/json' --data-binary "$3" "http://$SERVE_HTTP$2"
}
admin POST /api/v1/tables '{"name": "T-serial", "latitude_deg": 45}' >/dev/null
run=$(admin POST /api/v1/runs '{"gyro": "G-serial", "table": "T-serial"}')
RUN_ID=$(json_get id <<<"$run")
RUN_TOKEN=$(json_get ingest_token <<<"$run")

TABLE=$TMP/table # the table's end of the "cable"
DEV=$TMP/ttyfeed # the feed's end
# The table's end stays open on fd 3 while plugged (socat ends when a pty it
# made is closed by its last user).
plug() {
  socat -d -d "pty,raw,echo=0,link=$TABLE" "pty,raw,echo=0,link=$DEV" 2>>"$TMP/socat.log" &
  SOCAT_PID=$!
  wait_until 10 test -e "$TABLE" -a -e "$DEV" || die "socat made no ptys: $(cat "$TMP/socat.log")"
  exec 3>"$TABLE"
}
unplug() {
  exec 3>&-
  stop_pids "$SOCAT_PID"
  SOCAT_PID=
}
# frames FROM TO: NMEA frames i = FROM..TO-1 (t = T0 + i/10 s), CR LF ended.
T0=$(($(date +%s) - 4 * 86400))
frames() {
  python3 - "$T0" "$1" "$2" <<'EOF'
import functools, sys
t0, a, b = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
for i in range(a, b):
    body = "ANG,%.1f,%.6f,%.6f" % (t0 + i / 10, 0.001 * i, -0.002 * i)
    cs = functools.reduce(lambda x, c: x ^ ord(c), body, 0)
    sys.stdout.write("$%s*%02X\r\n" % (body, cs))
EOF
}

plug
SERVODRIFT_TOKEN=$RUN_TOKEN "$BIN" feed --server "$SERVE_INGEST" --run "$RUN_ID" \
  --serial "$DEV" --baud 115200 --serial-format 8N1 --frame-tag '$ANG' \
  --frame-columns _,t,x,y --frame-checksum nmea >"$TMP/feed.out" 2>"$TMP/feed.log" &
FEED_PID=$!
sleep 0.3 # the feed opens the device
{
  frames 0 100
  printf '$ANG,1,2,3*00\r\n' # bad checksum
  printf '$STS,OK*7C\r\n'    # another sentence (valid checksum, other tag)
} >&3

samples() { # samples N: the run holds N samples
  [[ $(curl -sS "http://$SERVE_HTTP/api/v1/runs/$RUN_ID" | json_get samples) == "$1" ]]
}
check "the first 100 frames are stored" wait_until 20 samples 100

# Unplug: the feed's device disappears; plug back under the same name.
unplug
check "the feed logs the lost device" wait_until 10 grep -q "serial device $DEV lost" "$TMP/feed.log"
plug
check "the feed reopens the device" wait_until 20 grep -q "serial device $DEV reopened" "$TMP/feed.log"
frames 100 150 >&3
check "the frames after the reopen are stored" wait_until 20 samples 150

kill -TERM "$FEED_PID"
rc=0
wait "$FEED_PID" || rc=$?
FEED_PID=
check "feed exits 3 after SIGTERM (a bad frame was seen; got $rc)" test "$rc" = 3
summary=$(tail -1 "$TMP/feed.log")
check "summary: sent 150, acked 150 ($summary)" grep -q "sent 150, acked 150" <<<"$summary"
check "summary counts frames, the bad one and the other sentence" \
  grep -q "frames 150, bad 1 (checksum 1), other sentences 1, reopens 1" <<<"$summary"
check "the bad frame is reported with its line" grep -q "$DEV:101: bad line: checksum" "$TMP/feed.log"
first=$(curl -sS "http://$SERVE_HTTP/api/v1/runs/$RUN_ID" | json_get first_t)
check "first stored t is frame 0's ($first)" python3 -c "import sys; sys.exit(abs(float('$first') - $T0) > 1e-6)"

if ((FAILS > 0)); then
  echo "--- feed log" >&2
  cat "$TMP/feed.log" >&2
  die "$FAILS check(s) failed"
fi
echo "feed_serial_socat: all checks passed"
