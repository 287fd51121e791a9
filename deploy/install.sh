#!/usr/bin/env bash
# servodrift: install the service on this machine (Debian 12, systemd), as root.
#
#   deploy/install.sh [--prefix /usr/local] [--no-build] [--no-start]
#   deploy/install.sh --uninstall [--prefix /usr/local]
#
# Builds what is missing or stale (as deploy/demo.sh --build-only: packages,
# release binary, web/dist when web/ has a dashboard), then installs
#   PREFIX/bin/servodrift                         the binary (0755)
#   PREFIX/share/servodrift/web/                  the dashboard (web/dist), if built
#   PREFIX/share/servodrift/servodrift.conf.example, PREFIX/share/doc/servodrift/README.md
#   /etc/systemd/system/servodrift.service, servodrift-backup.{service,timer}
#                                                 (paths rewritten for PREFIX)
#   /etc/servodrift/servodrift.conf               only if absent (0640 root:servodrift)
#   /etc/servodrift/admin.env                     only if absent: a random
#                                                 SERVODRIFT_ADMIN_TOKEN (0600 root)
# creates the system user and group `servodrift` if missing, and, when systemd
# runs (PID 1) and not --no-start, `systemctl daemon-reload` and
# `systemctl enable --now servodrift.service servodrift-backup.timer`
# (a running service is restarted onto the new binary). The database is in
# /var/lib/servodrift (the unit's StateDirectory). Run it again to upgrade:
# config and token stay as they are.
#
#   --prefix DIR   install prefix (default /usr/local; or $PREFIX)
#   --no-build     install the binary and web/dist as they are (build nothing)
#   --no-start     install only: no daemon-reload, enable or start
#   --uninstall    stop and disable the units, remove what was installed;
#                  keeps /etc/servodrift, /var/lib/servodrift (the data) and the user
# Environment: DESTDIR=DIR stages everything under DIR (no root needed; no
# user, no chown, no systemctl); SERVODRIFT_BIN installs that binary instead
# of build/release/servodrift (nothing is built); SERVODRIFT_WEB_DIST installs
# that directory as the dashboard instead of web/dist; SERVODRIFT_JOBS,
# SERVODRIFT_SKIP_DEPS as for deploy/demo.sh.
set -euo pipefail

cd "$(dirname "$0")/.."

PREFIX=${PREFIX:-/usr/local}
DESTDIR=${DESTDIR:-}
BUILD=1
START=1
UNINSTALL=0
die() { echo "deploy/install.sh: $*" >&2; exit 1; }
while (($#)); do
  case "$1" in
    --prefix) PREFIX=${2:?--prefix needs a directory}; shift 2 ;;
    --no-build) BUILD=0; shift ;;
    --no-start) START=0; shift ;;
    --uninstall) UNINSTALL=1; shift ;;
    -h | --help) awk 'NR > 1 && /^#/ { if ($0 !~ /shellcheck/) { sub(/^# ?/, ""); print }; next } NR > 1 { exit }' "$0"; exit 0 ;;
    *) die "unknown option '$1' (see --help)" ;;
  esac
done
[[ $PREFIX == /* ]] || die "--prefix must be an absolute path, not '$PREFIX'"
PREFIX=${PREFIX%/}
[[ -z $DESTDIR || $DESTDIR == /* ]] || DESTDIR=$(realpath -m "$DESTDIR")
DESTDIR=${DESTDIR%/}

USER_NAME=servodrift
BIN_DIR=$PREFIX/bin
SHARE_DIR=$PREFIX/share/servodrift
WEB_DIR=$SHARE_DIR/web
DOC_DIR=$PREFIX/share/doc/servodrift
UNIT_DIR=/etc/systemd/system
CONF_DIR=/etc/servodrift
UNITS=(servodrift.service servodrift-backup.service servodrift-backup.timer)
STATE_DIR=/var/lib/servodrift
SRC_BIN=${SERVODRIFT_BIN:-build/release/servodrift}
SRC_WEB=${SERVODRIFT_WEB_DIST:-web/dist}

if [[ -z $DESTDIR ]] && ((EUID != 0)); then
  die "run as root (sudo deploy/install.sh ...), or stage with DESTDIR=DIR"
fi
# Live system changes (user, ownership, systemctl) only without DESTDIR.
LIVE=0
[[ -z $DESTDIR ]] && LIVE=1
SYSTEMD=0
if ((LIVE)) && [[ -d /run/systemd/system ]] && command -v systemctl >/dev/null; then SYSTEMD=1; fi

did() { echo "  $*"; }
d() { echo "$DESTDIR$1"; } # the staged path of an installed path

# --- uninstall -------------------------------------------------------------------
if ((UNINSTALL)); then
  echo "servodrift: uninstalling from ${DESTDIR:-/} (prefix $PREFIX)"
  if ((SYSTEMD)); then
    systemctl disable --now servodrift-backup.timer servodrift.service 2>/dev/null || true
    did "stopped and disabled servodrift.service, servodrift-backup.timer"
  fi
  for f in "$BIN_DIR/servodrift" "${UNITS[@]/#/$UNIT_DIR/}" "$SHARE_DIR" "$DOC_DIR"; do
    if [[ -e $(d "$f") ]]; then
      rm -rf -- "$(d "$f")"
      did "removed $f"
    fi
  done
  if ((SYSTEMD)); then systemctl daemon-reload && did "systemctl daemon-reload"; fi
  echo "kept: $CONF_DIR (config, admin token), $STATE_DIR (the database, backups, reports)," \
    "user $USER_NAME. Remove them by hand to purge."
  exit 0
fi

# --- build ---------------------------------------------------------------------
if ((BUILD)) && [[ -z ${SERVODRIFT_BIN:-} ]]; then
  echo "servodrift: build (deploy/demo.sh --build-only)"
  deploy/demo.sh --build-only
fi
[[ -x $SRC_BIN ]] || die "no binary at $SRC_BIN (run without --no-build, or set SERVODRIFT_BIN)"
"$SRC_BIN" --version >/dev/null || die "$SRC_BIN does not run"

echo "servodrift: installing into ${DESTDIR:-/} (prefix $PREFIX)"

# --- user ----------------------------------------------------------------------
if ((LIVE)); then
  if ! getent group "$USER_NAME" >/dev/null; then
    groupadd --system "$USER_NAME"
    did "created system group $USER_NAME"
  fi
  if ! getent passwd "$USER_NAME" >/dev/null; then
    useradd --system --gid "$USER_NAME" --no-create-home --home-dir "$STATE_DIR" \
      --shell /usr/sbin/nologin --comment "servodrift service" "$USER_NAME"
    did "created system user $USER_NAME"
  fi
fi

# --- binary, web assets, docs ----------------------------------------------------
install -d -m 0755 "$(d "$BIN_DIR")"
# Copy beside, then rename: a running server keeps its old inode.
install -m 0755 "$SRC_BIN" "$(d "$BIN_DIR")/.servodrift.new"
mv -f "$(d "$BIN_DIR")/.servodrift.new" "$(d "$BIN_DIR/servodrift")"
did "installed $BIN_DIR/servodrift ($("$(d "$BIN_DIR/servodrift")" --version))"

install -d -m 0755 "$(d "$SHARE_DIR")" "$(d "$DOC_DIR")"
WEB_INSTALLED=0
if [[ -f $SRC_WEB/index.html ]]; then
  WEB_INSTALLED=1
  rm -rf -- "$(d "$WEB_DIR").new"
  cp -R "$SRC_WEB" "$(d "$WEB_DIR").new"
  find "$(d "$WEB_DIR").new" -type d -exec chmod 0755 {} + -o -type f -exec chmod 0644 {} +
  rm -rf -- "$(d "$WEB_DIR")"
  mv "$(d "$WEB_DIR").new" "$(d "$WEB_DIR")"
  did "installed the dashboard to $WEB_DIR ($(find "$(d "$WEB_DIR")" -type f | wc -l) files)"
else
  echo "  no $SRC_WEB/index.html: the dashboard is not installed (build it: deploy/demo.sh --build-only)"
fi

# rewrite FILE: the installed paths of the repository's files for this PREFIX.
rewrite() {
  sed -e "s|/usr/local/bin/servodrift|$BIN_DIR/servodrift|g" \
    -e "s|/usr/local/share/servodrift/web|$WEB_DIR|g" \
    -e "s|/usr/local/share/doc/servodrift|$DOC_DIR|g" "$1"
}
rewrite deploy/servodrift.conf.example >"$(d "$SHARE_DIR")/servodrift.conf.example"
chmod 0644 "$(d "$SHARE_DIR")/servodrift.conf.example"
install -m 0644 README.md "$(d "$DOC_DIR")/README.md"
did "installed $SHARE_DIR/servodrift.conf.example and $DOC_DIR/README.md"

# --- systemd units -------------------------------------------------------------
install -d -m 0755 "$(d "$UNIT_DIR")"
for unit in "${UNITS[@]}"; do
  rewrite "deploy/systemd/$unit" >"$(d "$UNIT_DIR/$unit")"
  chmod 0644 "$(d "$UNIT_DIR/$unit")"
done
did "installed ${UNITS[*]} to $UNIT_DIR (ExecStart $BIN_DIR/servodrift)"

# --- config and admin token ----------------------------------------------------
OWNER=
((LIVE)) && OWNER=" root:$USER_NAME"
install -d -m 0750 "$(d "$CONF_DIR")"
((LIVE)) && chown "root:$USER_NAME" "$(d "$CONF_DIR")"
conf=$(d "$CONF_DIR/servodrift.conf")
if [[ -e $conf ]]; then
  did "kept $CONF_DIR/servodrift.conf (the current example: $SHARE_DIR/servodrift.conf.example)"
else
  if ((WEB_INSTALLED)) || [[ -f $(d "$WEB_DIR")/index.html ]]; then
    rewrite deploy/servodrift.conf.example >"$conf.new"
  else # servodrift refuses to start with a web_root that does not exist
    rewrite deploy/servodrift.conf.example | sed 's|^web_root = |# web_root = |' >"$conf.new"
    did "no dashboard installed: web_root commented out in the config"
  fi
  chmod 0640 "$conf.new"
  ((LIVE)) && chown "root:$USER_NAME" "$conf.new"
  mv "$conf.new" "$conf"
  did "installed $CONF_DIR/servodrift.conf (0640$OWNER)"
fi
envf=$(d "$CONF_DIR/admin.env")
if [[ -e $envf ]]; then
  did "kept $CONF_DIR/admin.env"
else
  token=$(od -An -N32 -tx1 /dev/urandom | tr -d ' \n')
  (umask 077 && printf '# servodrift admin token (read by servodrift.service as root)\nSERVODRIFT_ADMIN_TOKEN=%s\n' \
    "$token" >"$envf.new")
  ((LIVE)) && chown root:root "$envf.new"
  mv "$envf.new" "$envf"
  did "generated $CONF_DIR/admin.env with a random SERVODRIFT_ADMIN_TOKEN (0600; read it: sudo cat $CONF_DIR/admin.env)"
fi

# --- systemd -------------------------------------------------------------------
if ((!LIVE)); then
  echo "staged under $DESTDIR: no user, no ownership, no systemctl"
elif ((!SYSTEMD)); then
  echo "systemd is not running here (PID 1: $(ps -p 1 -o comm= 2>/dev/null || echo '?')): nothing started."
  echo "start by hand: sudo -u $USER_NAME env \$(sudo cat $CONF_DIR/admin.env | grep -v '^#') \\"
  echo "  $BIN_DIR/servodrift serve --config $CONF_DIR/servodrift.conf   (needs $STATE_DIR owned by $USER_NAME)"
elif ((!START)); then
  systemctl daemon-reload
  did "systemctl daemon-reload (--no-start: not enabled or started)"
else
  systemctl daemon-reload
  did "systemctl daemon-reload"
  if systemctl is-active --quiet servodrift.service; then
    systemctl restart servodrift.service
    did "restarted servodrift.service (new binary)"
  fi
  systemctl enable --now servodrift.service servodrift-backup.timer
  did "enabled and started servodrift.service and servodrift-backup.timer"
  http=$(sed -n 's/^[[:space:]]*http_listen[[:space:]]*=[[:space:]]*//p' "$conf" | tail -n 1)
  echo "status: systemctl status servodrift; logs: journalctl -u servodrift; http://${http:-127.0.0.1:8080}/"
fi
echo "servodrift: installed"
