# shellcheck shell=bash
# The shell tests' library, sourced by the scripts under tests/ that run the
# real binary (tests/deploy/*_test.sh, tests/bench/*_bench.sh) from the
# repository root. Needs bash, python3 (json_get) and coreutils.
#
#   die MESSAGE...         "NAME: MESSAGE" on stderr (NAME: the script's file
#                          name without .sh), exit 1
#   pass WHAT / fail WHAT  print "ok   - WHAT" / "FAIL - WHAT" (fail counts FAILS)
#   check WHAT CMD...      pass when CMD succeeds, else fail
#   json_get PATH...       the values at PATH (dotted keys, list indices: a.b.0)
#                          in the JSON on stdin, one a line (strings as they
#                          are, other values as JSON); exit 1 naming a missing one
#   wait_until SECONDS CMD...  runs CMD every 0.05 s until it succeeds (0) or
#                          SECONDS pass (1)
#   serve_start LOG [ARG...]   starts "$SERVODRIFT_BIN" serve --http-listen
#                          127.0.0.1:0 --ingest-listen 127.0.0.1:0 ARG... without
#                          SERVODRIFT_READ_TOKEN (reads open), as serve_spawn
#   serve_spawn LOG CMD... runs CMD (a `servodrift serve` command line, or a
#                          function that execs one) in the background, stdout
#                          and stderr to LOG; sets SERVER_PID, then waits for the
#                          listening line (deploy/lib/wait-listening.sh, at most
#                          SERVE_TIMEOUT_S, default 30 s) and sets SERVE_HTTP and
#                          SERVE_INGEST (HOST:PORT, or "off"). Returns 1, the log
#                          printed on stderr, if the server exits or times out
#                          first (SERVER_PID stays set, for the cleanup).
#   serve_stop             SIGTERM (a drained stop) to SERVER_PID, wait for it and
#                          clear SERVER_PID; returns the server's exit status
#   stop_pids PID...       SIGTERM each non-empty PID and wait for it (cleanup)

# shellcheck source=deploy/lib/wait-listening.sh
source "$(dirname "${BASH_SOURCE[0]}")/../deploy/lib/wait-listening.sh"

die() {
  echo "$(basename "$0" .sh): $*" >&2
  exit 1
}

FAILS=0
pass() { echo "ok   - $*"; }
fail() {
  echo "FAIL - $*"
  FAILS=$((FAILS + 1))
}
check() {
  local what=$1
  shift
  if "$@"; then pass "$what"; else fail "$what"; fi
}

json_get() {
  python3 -c '
import json, sys
doc = json.load(sys.stdin)
for path in sys.argv[1:]:
    v = doc
    for k in path.split("."):
        if isinstance(v, dict) and k in v:
            v = v[k]
        elif isinstance(v, list) and k.lstrip("-").isdigit() and -len(v) <= int(k) < len(v):
            v = v[int(k)]
        else:
            sys.exit("json_get: no %r in the JSON (at %r)" % (path, k))
    print(v if isinstance(v, str) else json.dumps(v))
' "$@"
}

wait_until() {
  local secs=$1 i
  shift
  for ((i = 0; ; i++)); do
    "$@" && return 0
    ((i >= secs * 20)) && return 1
    sleep 0.05
  done
}

serve_start() {
  local log=$1
  shift
  serve_spawn "$log" env -u SERVODRIFT_READ_TOKEN "${SERVODRIFT_BIN:?serve_start: set SERVODRIFT_BIN}" \
    serve --http-listen 127.0.0.1:0 --ingest-listen 127.0.0.1:0 "$@"
}

serve_spawn() {
  local log=$1
  shift
  "$@" >"$log" 2>&1 </dev/null &
  SERVER_PID=$!
  servodrift_wait_listening "$SERVER_PID" "$log" 1 "${SERVE_TIMEOUT_S:-30}"
}

serve_stop() {
  local rc=0
  [[ -n ${SERVER_PID:-} ]] || return 0
  kill -TERM "$SERVER_PID" 2>/dev/null || true
  wait "$SERVER_PID" || rc=$?
  SERVER_PID=
  return "$rc"
}

stop_pids() {
  local pid
  for pid in "$@"; do
    if [[ -n $pid ]]; then
      kill -TERM "$pid" 2>/dev/null || true
      wait "$pid" 2>/dev/null || true
    fi
  done
}
