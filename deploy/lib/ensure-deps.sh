# shellcheck shell=bash
# Installs the Debian 12 packages servodrift needs to build, test and run.
# Sourced by deploy/demo.sh, deploy/install.sh, tests/run.sh and
# tests/bench/run.sh; defines
#   servodrift_ensure_deps        build + run: compilers, libraries, Node.js/npm
#                                 (for web/), clang for the fuzzers
#   servodrift_ensure_test_deps   tests/run.sh: Debian's chromium (browser
#                                 test), nginx + its stream module, curl,
#                                 openssl (proxy and TLS tests), socat
#                                 (serial adapter test), prometheus
#                                 (promtool checks /metrics and the alert rules)
#   servodrift_ensure_bench_deps  tests/bench/run.sh --service: wrk, nginx, curl
#
# Only missing packages are installed, and `apt-get update` runs only when
# something is missing, so a second run costs one dpkg-query.
# Node.js: a machine that already has `node` and `npm` on PATH (Debian's or
# NodeSource's) keeps them; otherwise Debian's nodejs and npm are installed.
# The dashboard builds with Debian 12's Node.js 18; the browser test
# (playwright-core) needs Node.js >= 20, which the CI machines have.
# Set SERVODRIFT_SKIP_DEPS=1 to skip the check (e.g. on a non-Debian machine
# where the dependencies were installed another way).

# libhowardhinnant-date-dev (date/tz.h, libdate-tz on the OS tzdb of tzdata):
# the lab's time zone in reports and the nightly report time.
SERVODRIFT_PACKAGES=(
  build-essential cmake ninja-build
  libeigen3-dev libsqlite3-dev libboost-dev libssl-dev nlohmann-json3-dev
  libcli11-dev libspdlog-dev libfmt-dev
  libhowardhinnant-date-dev tzdata
  libgtest-dev libgmock-dev libbenchmark-dev
  python3-scipy python3-numpy curl ca-certificates
  clang-format
  clang-14 libclang-rt-14-dev
)
# The browser test drives Debian's chromium (/usr/bin/chromium) headless.
# socat makes the pseudo-terminal pair of the serial adapter's test
# (tests/server/client/feed_serial_socat.sh); promtool (Debian's prometheus
# package) checks /metrics and deploy/prometheus/.
SERVODRIFT_TEST_PACKAGES=(chromium fonts-liberation nginx libnginx-mod-stream curl openssl socat
                          prometheus)
# wrk drives the HTTP benchmarks; nginx is their static-file baseline.
# Debian's nginx package enables and starts a system service on port 80 when
# installed (unless policy-rc.d forbids it); no test or benchmark uses that
# service: each runs its own nginx from a temp config on a free port.
SERVODRIFT_BENCH_PACKAGES=(wrk nginx curl)

# Prints the packages of "$@" that are not installed, one a line.
servodrift_missing_packages() {
  local pkg status
  for pkg in "$@"; do
    status=$(dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null || true)
    if [[ "$status" != "install ok installed" ]]; then
      printf '%s\n' "$pkg"
    fi
  done
}

# servodrift_install_packages LABEL PKG...: installs those of PKG... that are
# missing (apt-get update first), then checks that none is still missing.
servodrift_install_packages() {
  local label=$1
  shift
  if [[ "${SERVODRIFT_SKIP_DEPS:-0}" == 1 ]]; then
    echo "$label: skipped (SERVODRIFT_SKIP_DEPS=1)"
    return 0
  fi
  if ! command -v dpkg-query >/dev/null 2>&1; then
    echo "$label: dpkg-query not found; this script expects Debian 12." >&2
    echo "      Install: $*" >&2
    echo "      then rerun with SERVODRIFT_SKIP_DEPS=1." >&2
    return 1
  fi

  local missing=()
  mapfile -t missing < <(servodrift_missing_packages "$@")
  if ((${#missing[@]} == 0)); then
    echo "$label: all $# packages present"
    return 0
  fi

  echo "$label: installing ${#missing[@]} missing package(s): ${missing[*]}"
  local sudo=()
  if ((EUID != 0)); then
    if command -v sudo >/dev/null 2>&1; then
      sudo=(sudo)
    else
      echo "$label: not root and no sudo; install as root: apt-get install ${missing[*]}" >&2
      return 1
    fi
  fi
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -q --no-install-recommends "${missing[@]}"

  mapfile -t missing < <(servodrift_missing_packages "$@")
  if ((${#missing[@]} != 0)); then
    echo "$label: still missing after apt-get install: ${missing[*]}" >&2
    return 1
  fi
  echo "$label: done"
}

servodrift_ensure_deps() {
  local packages=("${SERVODRIFT_PACKAGES[@]}")
  if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
    packages+=(nodejs npm)
  fi
  servodrift_install_packages deps "${packages[@]}"
}

servodrift_ensure_test_deps() {
  servodrift_install_packages "test deps" "${SERVODRIFT_TEST_PACKAGES[@]}"
}

servodrift_ensure_bench_deps() {
  servodrift_install_packages "bench deps" "${SERVODRIFT_BENCH_PACKAGES[@]}"
}

# servodrift_build_web: web/dist from web/src with `npm ci` (from the
# committed package-lock.json, only when node_modules is older than the lock)
# and `npm run build` (only when a source is newer than dist). Needs network
# access to the npm registry on the first run only.
servodrift_build_web() {
  local web
  web="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)/web"
  if [[ ! -f "$web/package.json" ]]; then
    echo "web: no web/package.json; dashboard not built" >&2
    return 1
  fi
  local stamp="$web/node_modules/.servodrift-lock.sha256" want installed=0
  want=$(sha256sum "$web/package-lock.json" | cut -d' ' -f1)
  if [[ ! -f "$stamp" || "$(cat "$stamp")" != "$want" ]]; then
    echo "web: npm ci"
    (cd "$web" && npm ci --no-audit --no-fund --loglevel=error) || return 1
    echo "$want" >"$stamp"
    installed=1
  fi
  # Rebuilt after an npm ci too: the vendored libraries in dist come from node_modules.
  if ((installed)) || [[ ! -f "$web/dist/index.html" ]] ||
    [[ -n "$(find "$web/src" "$web/scripts" "$web/package.json" -newer "$web/dist/index.html" -print -quit 2>/dev/null)" ]]; then
    echo "web: npm run build"
    rm -rf "$web/dist"  # no file of an older build survives
    (cd "$web" && npm run --silent build) || return 1
  else
    echo "web: dist up to date"
  fi
}
