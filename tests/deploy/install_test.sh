#!/usr/bin/env bash
# servodrift: test of deploy/install.sh, staged with DESTDIR (no root changes).
#
#   tests/deploy/install_test.sh
#
#   1. DESTDIR install (prefix /usr/local): layout, modes, the units' ExecStart,
#      config = the example, a random admin token; `systemd-analyze verify`
#      of the units when it is available.
#   2. Again into the same DESTDIR: an edited config and the token are kept.
#   3. --prefix /opt/servodrift: every path in the units and config rewritten.
#   4. The installed binary runs with the installed config and token (db,
#      listen addresses and reports dir overridden to a temp dir and free
#      ports): /healthz, an admin write with the token and without, and /
#      serves the installed index.html.
#   5. --uninstall: the installed files go, config and token stay.
# Needs the release binary (SERVODRIFT_BIN, default build/release/servodrift),
# curl; nothing is built (install.sh uses SERVODRIFT_BIN).
set -euo pipefail

cd "$(dirname "$0")/../.."

BIN=${SERVODRIFT_BIN:-build/release/servodrift}
[[ -x $BIN ]] || { echo "install_test: no binary at $BIN" >&2; exit 1; }
BIN=$(realpath "$BIN")
export SERVODRIFT_BIN=$BIN

TMP=$(mktemp -d "${TMPDIR:-/tmp}/servodrift-install-test.XXXXXX")
SERVER_PID=
# shellcheck source=tests/lib.sh
source tests/lib.sh
cleanup() {
  stop_pids "$SERVER_PID"
  rm -rf "$TMP"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

mode_is() { [[ -e $2 && $(stat -c %a "$2") == "$1" ]]; }
has_line() { grep -qxF -- "$2" "$1"; }

# The dashboard: web/dist when built, else a stand-in with modes install.sh
# must normalise (0600 file, 0700 dir).
if [[ -f web/dist/index.html ]]; then
  DIST=$(realpath web/dist)
else
  DIST=$TMP/dist
  mkdir -p "$DIST/assets"
  echo '<!doctype html><title>servodrift stand-in dashboard</title>' >"$DIST/index.html"
  echo 'console.log("stand-in")' >"$DIST/assets/app.js"
  chmod 0600 "$DIST/assets/app.js"
  chmod 0700 "$DIST/assets"
  echo "note: no web/dist here; installing a stand-in dashboard from $DIST"
fi
export SERVODRIFT_WEB_DIST=$DIST

ROOT=$TMP/root
P=$ROOT/usr/local
UNITS=$ROOT/etc/systemd/system
CONF=$ROOT/etc/servodrift/servodrift.conf
ENVF=$ROOT/etc/servodrift/admin.env

# --- 1. install ------------------------------------------------------------------
rc=0
DESTDIR=$ROOT deploy/install.sh >"$TMP/install-1.log" 2>&1 || rc=$?
check "install exits 0 ($rc)" test "$rc" -eq 0
((rc == 0)) || cat "$TMP/install-1.log"
check "it says it staged (no user, no systemctl)" grep -q "^staged under $ROOT" "$TMP/install-1.log"
check "binary $P/bin/servodrift, 0755" mode_is 755 "$P/bin/servodrift"
check "the installed binary is the source binary" cmp -s "$BIN" "$P/bin/servodrift"
check "the installed binary runs" "$P/bin/servodrift" --version >/dev/null
for u in servodrift.service servodrift-backup.service servodrift-backup.timer; do
  check "unit $u, 0644, same as deploy/systemd/$u (default prefix)" \
    bash -c "[[ \$(stat -c %a '$UNITS/$u') == 644 ]] && cmp -s '$UNITS/$u' 'deploy/systemd/$u'"
done
check "ExecStart runs the installed binary with the installed config" \
  has_line "$UNITS/servodrift.service" "ExecStart=/usr/local/bin/servodrift serve --config /etc/servodrift/servodrift.conf"
check "the unit runs as user servodrift with StateDirectory=servodrift" \
  bash -c "grep -qx 'User=servodrift' '$UNITS/servodrift.service' && grep -qx 'StateDirectory=servodrift' '$UNITS/servodrift.service'"
check "the unit reads /etc/servodrift/admin.env" \
  has_line "$UNITS/servodrift.service" "EnvironmentFile=-/etc/servodrift/admin.env"
check "/etc/servodrift is 0750" mode_is 750 "$ROOT/etc/servodrift"
check "config 0640, the example as is" \
  bash -c "[[ \$(stat -c %a '$CONF') == 640 ]] && cmp -s '$CONF' deploy/servodrift.conf.example"
check "config sets web_root to the installed dashboard" \
  has_line "$CONF" "web_root = /usr/local/share/servodrift/web"
check "example config and README installed" \
  test -f "$P/share/servodrift/servodrift.conf.example" -a -f "$P/share/doc/servodrift/README.md"
check "admin.env 0600 with one 64-hex-digit SERVODRIFT_ADMIN_TOKEN" \
  bash -c "[[ \$(stat -c %a '$ENVF') == 600 ]] && [[ \$(grep -cE '^SERVODRIFT_ADMIN_TOKEN=[0-9a-f]{64}\$' '$ENVF') == 1 ]]"
check "dashboard installed: the same files as $DIST" diff -r "$DIST" "$P/share/servodrift/web"
check "dashboard files are 0644 and dirs 0755" \
  test -z "$(find "$P/share/servodrift/web" \( -type f ! -perm 0644 \) -o \( -type d ! -perm 0755 \))"
if command -v systemd-analyze >/dev/null; then
  # verify the staged units with their binary path pointed into the stage
  mkdir -p "$TMP/verify"
  for u in servodrift.service servodrift-backup.service servodrift-backup.timer; do
    sed "s|/usr/local/bin/servodrift|$P/bin/servodrift|g" "$UNITS/$u" >"$TMP/verify/$u"
  done
  out=$(systemd-analyze verify "$TMP/verify/servodrift.service" "$TMP/verify/servodrift-backup.service" \
    "$TMP/verify/servodrift-backup.timer" 2>&1) || true
  check "systemd-analyze verify: no complaints${out:+: $out}" test -z "$out"
else
  echo "SKIP - systemd-analyze verify (not installed)"
fi

# --- 2. again: config and token kept ---------------------------------------------
echo "# local edit" >>"$CONF"
token_before=$(<"$ENVF")
rc=0
DESTDIR=$ROOT deploy/install.sh >"$TMP/install-2.log" 2>&1 || rc=$?
check "second install exits 0 ($rc)" test "$rc" -eq 0
check "second install keeps the edited config" has_line "$CONF" "# local edit"
check "second install keeps the admin token" test "$(<"$ENVF")" = "$token_before"
check "second install says what it kept" \
  bash -c "grep -q 'kept /etc/servodrift/servodrift.conf' '$TMP/install-2.log' && grep -q 'kept /etc/servodrift/admin.env' '$TMP/install-2.log'"
sed -i '/^# local edit$/d' "$CONF"

# --- 3. another prefix -------------------------------------------------------------
R2=$TMP/root-opt
rc=0
DESTDIR=$R2 deploy/install.sh --prefix /opt/servodrift >"$TMP/install-3.log" 2>&1 || rc=$?
check "--prefix /opt/servodrift exits 0 ($rc)" test "$rc" -eq 0
check "--prefix: binary in /opt/servodrift/bin" test -x "$R2/opt/servodrift/bin/servodrift"
check "--prefix: ExecStart rewritten" has_line "$R2/etc/systemd/system/servodrift.service" \
  "ExecStart=/opt/servodrift/bin/servodrift serve --config /etc/servodrift/servodrift.conf"
check "--prefix: Documentation rewritten" has_line "$R2/etc/systemd/system/servodrift.service" \
  "Documentation=file:///opt/servodrift/share/doc/servodrift/README.md"
check "--prefix: the backup unit calls the /opt binary" \
  grep -q '/opt/servodrift/bin/servodrift backup' "$R2/etc/systemd/system/servodrift-backup.service"
check "--prefix: no /usr/local left in units or config" \
  bash -c "! grep -rq /usr/local '$R2/etc'"
check "--prefix: config web_root rewritten" has_line "$R2/etc/servodrift/servodrift.conf" \
  "web_root = /opt/servodrift/share/servodrift/web"

# --- 3b. no dashboard to install ----------------------------------------------------
R3=$TMP/root-noweb
rc=0
DESTDIR=$R3 SERVODRIFT_WEB_DIST=$TMP/no-such-dist deploy/install.sh >"$TMP/install-noweb.log" 2>&1 || rc=$?
check "install without a dashboard exits 0 ($rc)" test "$rc" -eq 0
check "without a dashboard: no web dir, and it says so" \
  bash -c "[[ ! -e '$R3/usr/local/share/servodrift/web' ]] && grep -q 'the dashboard is not installed' '$TMP/install-noweb.log'"
check "without a dashboard: web_root commented out (servodrift refuses a missing web_root)" \
  has_line "$R3/etc/servodrift/servodrift.conf" "# web_root = /usr/local/share/servodrift/web"

# --- 4. the installed binary with the installed config ----------------------------
IBIN=$P/bin/servodrift
# the config's web_root names the live path; the staged copy is elsewhere
WEB_ARGS=(--web-root "$P/share/servodrift/web")
mkdir -p "$TMP/state" "$TMP/reports"
installed_serve() { # run by serve_spawn in a subshell: admin.env's token, in the state dir
  set -a
  # shellcheck disable=SC1090
  source "$ENVF"
  set +a
  cd "$TMP/state"
  exec env -u SERVODRIFT_READ_TOKEN SERVODRIFT_REPORTS_DIR="$TMP/reports" "$IBIN" serve --config "$CONF" \
    --db "$TMP/state/servodrift.db" --http-listen 127.0.0.1:0 --ingest-listen 127.0.0.1:0 "${WEB_ARGS[@]}"
}
started=0
serve_spawn "$TMP/server.log" installed_serve && started=1
check "the installed binary starts with the installed config" test "$started" = 1
if ((started)); then
  BASE=http://$SERVE_HTTP
  check "logs in JSON (log_format = json from the config)" grep -q '^{.*"listening http=' "$TMP/server.log"
  check "GET /healthz: 200" test "$(curl -sS -o /dev/null -w '%{http_code}' "$BASE/healthz")" = 200
  TOKEN=$(sed -n 's/^SERVODRIFT_ADMIN_TOKEN=//p' "$ENVF")
  code=$(curl -sS -o /dev/null -w '%{http_code}' -H 'Content-Type: application/json' \
    -d '{"name": "T-install", "latitude_deg": 45}' "$BASE/api/v1/tables")
  check "POST /api/v1/tables without the token: 401 ($code)" test "$code" = 401
  code=$(curl -sS -o /dev/null -w '%{http_code}' -H "Authorization: Bearer $TOKEN" \
    -H 'Content-Type: application/json' -d '{"name": "T-install", "latitude_deg": 45}' "$BASE/api/v1/tables")
  check "POST /api/v1/tables with admin.env's token: 201 ($code)" test "$code" = 201
  check "the database is where the flag put it" test -f "$TMP/state/servodrift.db"
  code=$(curl -sS -o "$TMP/index.html" -w '%{http_code} %{content_type}' "$BASE/")
  check "GET /: 200 text/html ($code)" bash -c "[[ '$code' == '200 text/html'* ]]"
  check "GET /: the installed index.html" cmp -s "$TMP/index.html" "$P/share/servodrift/web/index.html"
  rc=0
  serve_stop || rc=$?
  check "SIGTERM: the server exits 0 ($rc)" test "$rc" -eq 0
fi

# --- 5. uninstall ------------------------------------------------------------------
rc=0
DESTDIR=$ROOT deploy/install.sh --uninstall >"$TMP/uninstall.log" 2>&1 || rc=$?
check "--uninstall exits 0 ($rc)" test "$rc" -eq 0
check "--uninstall removes the binary, units and share" \
  test ! -e "$P/bin/servodrift" -a ! -e "$UNITS/servodrift.service" -a ! -e "$UNITS/servodrift-backup.timer" \
  -a ! -e "$P/share/servodrift" -a ! -e "$P/share/doc/servodrift"
check "--uninstall keeps the config and the token" test -f "$CONF" -a "$(<"$ENVF")" = "$token_before"
check "--uninstall says what it kept" grep -q '^kept: /etc/servodrift' "$TMP/uninstall.log"

# --- 6. a live install, in a private mount namespace ------------------------------
# As root with unshare(1): /etc and /usr/local are bind-mounted from copies in
# $TMP, so install.sh runs for real (useradd, chown; systemd is not PID 1 here)
# without changing this machine. Then the service user runs the binary.
cat >"$TMP/live.sh" <<'EOF'
set -u
TMP=$1
mount --bind "$TMP/etc" /etc && mount --bind "$TMP/usr-local" /usr/local || exit 99
ok() { # ok DESCRIPTION COMMAND...
  local what=$1
  shift
  if "$@"; then echo "ok   - live: $what"; else echo "FAIL - live: $what"; fi
}
if getent passwd servodrift >/dev/null; then
  echo "FAIL - live: a user servodrift exists already; cannot test its creation"
  exit 0
fi
rc=0
deploy/install.sh --no-start >"$TMP/live-install.log" 2>&1 || rc=$?
ok "install.sh (no DESTDIR) exits 0 ($rc)" test "$rc" -eq 0
ok "it created the system user and group servodrift" \
  grep -q 'created system user servodrift' "$TMP/live-install.log"
pw=$(getent passwd servodrift || true)
ok "the user: a system uid, home /var/lib/servodrift, shell /usr/sbin/nologin ($pw)" \
  bash -c "[[ '$pw' == servodrift:* ]] && (( \$(cut -d: -f3 <<<'$pw') < 1000 )) && [[ \$(cut -d: -f6,7 <<<'$pw') == /var/lib/servodrift:/usr/sbin/nologin ]]"
ok "its group servodrift" bash -c 'getent group servodrift >/dev/null'
ok "/etc/servodrift: 0750 root:servodrift" test "$(stat -c %a:%U:%G /etc/servodrift)" = 750:root:servodrift
ok "config: 0640 root:servodrift" test "$(stat -c %a:%U:%G /etc/servodrift/servodrift.conf)" = 640:root:servodrift
ok "admin.env: 0600 root:root" test "$(stat -c %a:%U:%G /etc/servodrift/admin.env)" = 600:root:root
ok "it says systemd is not running and starts nothing" grep -q 'systemd is not running' "$TMP/live-install.log"

chown servodrift:servodrift "$TMP/live-state"
as_service() { setpriv --reuid servodrift --regid servodrift --init-groups "$@"; }
ok "user servodrift can read the installed config" \
  bash -c 'setpriv --reuid servodrift --regid servodrift --init-groups cat /etc/servodrift/servodrift.conf >/dev/null'
ok "user servodrift cannot read admin.env" bash -c '! setpriv --reuid servodrift --regid servodrift --init-groups cat /etc/servodrift/admin.env 2>/dev/null'
conf=/etc/servodrift/servodrift.conf
web=()
if /usr/local/bin/servodrift serve --help | grep -q -- --web-root; then
  web=(--web-root /usr/local/share/servodrift/web)
else
  grep -v '^web_root' "$conf" >"$TMP/live.conf"
  chmod 0644 "$TMP/live.conf"
  conf=$TMP/live.conf
fi
set -a
. /etc/servodrift/admin.env
set +a
# shellcheck source=tests/lib.sh
source tests/lib.sh
addr=
serve_spawn "$TMP/live-serve.log" as_service /usr/local/bin/servodrift serve --config "$conf" \
  --http-listen 127.0.0.1:0 --ingest-listen 127.0.0.1:0 --db "$TMP/live-state/servodrift.db" "${web[@]}" &&
  addr=$SERVE_HTTP
pid=$SERVER_PID
ok "as user servodrift the installed binary starts (${addr:-$(head -c 300 "$TMP/live-serve.log")})" test -n "$addr"
ok "... and serves /healthz" test "$(curl -sS -o /dev/null -w '%{http_code}' "http://$addr/healthz")" = 200
ok "... its database belongs to servodrift" test "$(stat -c %U "$TMP/live-state/servodrift.db")" = servodrift
kill "$pid" 2>/dev/null
wait "$pid" 2>/dev/null
rc=0
deploy/install.sh --uninstall >"$TMP/live-uninstall.log" 2>&1 || rc=$?
ok "--uninstall exits 0 ($rc)" test "$rc" -eq 0
ok "--uninstall removed the binary, kept the user and /etc/servodrift" \
  bash -c '[[ ! -e /usr/local/bin/servodrift && -f /etc/servodrift/admin.env ]] && getent passwd servodrift >/dev/null'
EOF
if ((EUID == 0)) && command -v unshare >/dev/null && command -v setpriv >/dev/null && unshare -m true 2>/dev/null; then
  chmod 0711 "$TMP"
  cp -a /etc "$TMP/etc"
  mkdir -p "$TMP/usr-local" "$TMP/live-state"
  live_out=$(unshare -m --propagation private bash "$TMP/live.sh" "$TMP" 2>&1) || true
  echo "$live_out"
  FAILS=$((FAILS + $(grep -c '^FAIL' <<<"$live_out" || true)))
  check "the live install ran to its end (15 results)" test "$(grep -cE '^(ok  |FAIL) - live' <<<"$live_out")" -eq 15
  check "this machine's /etc/passwd has no servodrift user from the test" bash -c "! grep -q '^servodrift:' /etc/passwd"
else
  echo "SKIP - live install in a private mount namespace (needs root, unshare and setpriv)"
fi

# --- misc --------------------------------------------------------------------------
rc=0
DESTDIR=$ROOT deploy/install.sh --prefix relative/dir >"$TMP/bad.log" 2>&1 || rc=$?
check "a relative --prefix is refused ($rc)" \
  bash -c "(( $rc != 0 )) && grep -q 'must be an absolute path' '$TMP/bad.log'"

if ((FAILS)); then
  echo "install_test: $FAILS check(s) FAILED"
  exit 1
fi
echo "install_test: all checks passed"
