# shellcheck shell=bash
# Reads the line `servodrift serve` logs once its listeners are bound
# (server/app/serve.cc):
#   listening http=HOST:PORT ingest=HOST:PORT|off db=PATH[ tls=on]
# in a plain log as it is, in a JSON log (log_format = json) inside the
# message string. Sourced by deploy/demo.sh and tests/lib.sh (which starts
# servers with it); defines
#   servodrift_wait_listening PID LOG [FROM_BYTE] [TIMEOUT_S]
#       polls LOG from byte FROM_BYTE (default 1: the whole file) every 0.05 s
#       until it holds that line, then sets SERVE_HTTP (HOST:PORT) and
#       SERVE_INGEST (HOST:PORT, or "off") and returns 0. Returns 1 when the
#       process PID exits first or TIMEOUT_S (default 30) passes, after
#       printing why and the end of the log (from FROM_BYTE) on stderr.

servodrift_wait_listening() {
  local pid=$1 log=$2 from=${3:-1} timeout_s=${4:-30}
  local line='' why='' i
  SERVE_HTTP=''
  # shellcheck disable=SC2034  # read by the caller, as SERVE_HTTP
  SERVE_INGEST=''
  for ((i = 0; ; i++)); do
    line=$(tail -c "+$from" "$log" 2>/dev/null | grep -o -m1 'listening http=[^ "]* ingest=[^ "]*' || true)
    [[ -n $line ]] && break
    if ! kill -0 "$pid" 2>/dev/null; then
      why="exited before it was listening"
      break
    fi
    if ((i >= timeout_s * 20)); then
      why="not listening after ${timeout_s} s"
      break
    fi
    sleep 0.05
  done
  if [[ -z $line ]]; then
    {
      echo "servodrift serve (pid $pid) $why; the end of its log $log:"
      tail -c "+$from" "$log" 2>/dev/null | tail -n 60
    } >&2
    return 1
  fi
  SERVE_HTTP=${line#listening http=}
  SERVE_HTTP=${SERVE_HTTP%% *}
  # shellcheck disable=SC2034
  SERVE_INGEST=${line##* ingest=}
}
