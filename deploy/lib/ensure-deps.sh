# shellcheck shell=bash
# Installs the Debian 12 packages servodrift needs to build, test and run.
# Sourced by deploy/demo.sh and tests/run.sh; defines servodrift_ensure_deps.
#
# Only missing packages are installed, and `apt-get update` runs only when
# something is missing, so a second run costs one dpkg-query.
# Set SERVODRIFT_SKIP_DEPS=1 to skip the check (e.g. on a non-Debian machine
# where the dependencies were installed another way).

SERVODRIFT_PACKAGES=(
  build-essential cmake ninja-build
  libeigen3-dev libsqlite3-dev libboost-dev libssl-dev nlohmann-json3-dev
  libcli11-dev libspdlog-dev libfmt-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  python3-scipy python3-numpy
  clang-format
  clang-14 libclang-rt-14-dev
)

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

servodrift_ensure_deps() {
  if [[ "${SERVODRIFT_SKIP_DEPS:-0}" == 1 ]]; then
    echo "deps: skipped (SERVODRIFT_SKIP_DEPS=1)"
    return 0
  fi
  if ! command -v dpkg-query >/dev/null 2>&1; then
    echo "deps: dpkg-query not found; this script expects Debian 12." >&2
    echo "      Install the packages listed in deploy/lib/ensure-deps.sh, then" >&2
    echo "      rerun with SERVODRIFT_SKIP_DEPS=1." >&2
    return 1
  fi

  local missing=()
  mapfile -t missing < <(servodrift_missing_packages "${SERVODRIFT_PACKAGES[@]}")
  if ((${#missing[@]} == 0)); then
    echo "deps: all ${#SERVODRIFT_PACKAGES[@]} packages present"
    return 0
  fi

  echo "deps: installing ${#missing[@]} missing package(s): ${missing[*]}"
  local sudo=()
  if ((EUID != 0)); then
    if command -v sudo >/dev/null 2>&1; then
      sudo=(sudo)
    else
      echo "deps: not root and no sudo; install as root: apt-get install ${missing[*]}" >&2
      return 1
    fi
  fi
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -q --no-install-recommends "${missing[@]}"

  mapfile -t missing < <(servodrift_missing_packages "${SERVODRIFT_PACKAGES[@]}")
  if ((${#missing[@]} != 0)); then
    echo "deps: still missing after apt-get install: ${missing[*]}" >&2
    return 1
  fi
  echo "deps: done"
}

# --- benchmarks only (tests/bench/http_bench.sh) ---------------------------------
# wrk drives the HTTP benchmarks; nginx is their static-file baseline. Needed
# only by tests/bench/run.sh --service, which calls servodrift_ensure_bench_deps.
# Debian's nginx package enables and starts a system service on port 80 when
# installed (unless policy-rc.d forbids it); the benchmark never uses that
# service: it runs its own nginx from a temp config on a free port.
SERVODRIFT_BENCH_PACKAGES=(wrk nginx curl)

servodrift_ensure_bench_deps() {
  if [[ "${SERVODRIFT_SKIP_DEPS:-0}" == 1 ]]; then
    echo "bench deps: skipped (SERVODRIFT_SKIP_DEPS=1)"
    return 0
  fi
  if ! command -v dpkg-query >/dev/null 2>&1; then
    echo "bench deps: dpkg-query not found; install: ${SERVODRIFT_BENCH_PACKAGES[*]}" >&2
    return 1
  fi

  local missing=()
  mapfile -t missing < <(servodrift_missing_packages "${SERVODRIFT_BENCH_PACKAGES[@]}")
  if ((${#missing[@]} == 0)); then
    echo "bench deps: all ${#SERVODRIFT_BENCH_PACKAGES[@]} packages present"
    return 0
  fi

  echo "bench deps: installing ${#missing[@]} missing package(s): ${missing[*]}"
  local sudo=()
  if ((EUID != 0)); then
    if command -v sudo >/dev/null 2>&1; then
      sudo=(sudo)
    else
      echo "bench deps: not root and no sudo; install as root: apt-get install ${missing[*]}" >&2
      return 1
    fi
  fi
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -q
  "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -q --no-install-recommends "${missing[@]}"

  mapfile -t missing < <(servodrift_missing_packages "${SERVODRIFT_BENCH_PACKAGES[@]}")
  if ((${#missing[@]} != 0)); then
    echo "bench deps: still missing after apt-get install: ${missing[*]}" >&2
    return 1
  fi
  echo "bench deps: done"
}
