# shellcheck shell=bash
# Shared by the deploy tests (tests/deploy/*_test.sh): TAP-like check lines
# and stopping the processes a test started.
#   pass WHAT / fail WHAT      print "ok   - WHAT" / "FAIL - WHAT" (counts FAILS)
#   check WHAT CMD...          pass when CMD succeeds, else fail
#   stop_pids PID...           SIGTERM each non-empty PID and wait for it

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
stop_pids() {
  local pid
  for pid in "$@"; do
    if [[ -n $pid ]]; then
      kill -TERM "$pid" 2>/dev/null || true
      wait "$pid" 2>/dev/null || true
    fi
  done
}
