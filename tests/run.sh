#!/usr/bin/env bash
# servodrift: every test.
#
#   tests/run.sh            deps, then release build + ctest, the dashboard's
#                           ESLint and node unit tests, the browser test
#                           and deploy tests, asan-ubsan build + ctest,
#                           fuzzing, the arrows between the rooms of server/
#                           (tests/check_arrows.py), clang-format check,
#                           benchmark smoke run
#   tests/run.sh --quick    release build + ctest, the dashboard's ESLint,
#                           unit and browser tests, the nginx and install
#                           tests (not the demo test), 5 s fuzzing, format
#                           and smoke
#   tests/run.sh --bench    also run the full benchmarks (tests/bench/run.sh)
#   tests/run.sh --no-bench-smoke   skip the benchmark smoke run
#
# Installs missing Debian packages first (deploy/lib/ensure-deps.sh). Every
# step runs even when an earlier one failed (except the build and tests of a
# preset whose configure failed), then a summary is printed; the exit status
# is non-zero when any step failed.
# Fuzzing: the `fuzz` preset (Clang 14, build/fuzz) builds only the libFuzzer
# targets of tests/fuzz (CSV, NDJSON, TCP hello/line/server-message parsers);
# each runs for a fixed time (30 s, 5 s with --quick) on a scratch copy of its
# seed corpus tests/fuzz/corpus/<target> under build/fuzz/run/<target> (the
# repository's corpus is never written). Each target counts as one test in
# the final line; a crash or broken invariant fails it, and the input is kept
# in build/fuzz/run/<target>/artifacts/ with the command that replays it.
# Environment: SERVODRIFT_JOBS (build parallelism, default 2 = CI's cores),
# SERVODRIFT_FUZZ_SECONDS (fuzzing time per target, overrides 30 / 5).
# shellcheck disable=SC2317  # functions below are called through step()
set -euo pipefail

cd "$(dirname "$0")/.."

usage() { awk 'NR > 1 && /^#/ { if ($0 !~ /shellcheck/) { sub(/^# ?/, ""); print }; next } NR > 1 { exit }' "$0"; }

QUICK=0
BENCH_FULL=0
BENCH_SMOKE=1
for arg in "$@"; do
  case "$arg" in
    --quick) QUICK=1 ;;
    --bench) BENCH_FULL=1 ;;
    --no-bench-smoke) BENCH_SMOKE=0 ;;
    -h | --help) usage; exit 0 ;;
    *) echo "tests/run.sh: unknown option '$arg'" >&2; usage >&2; exit 1 ;;
  esac
done

JOBS=${SERVODRIFT_JOBS:-2}
PRESETS=(release)
((QUICK)) || PRESETS+=(asan-ubsan)
FUZZ_TARGETS=(fuzz_csv fuzz_ndjson fuzz_ingest_line)
FUZZ_SECONDS=${SERVODRIFT_FUZZ_SECONDS:-$((QUICK ? 5 : 30))}

# --- step bookkeeping -------------------------------------------------------
STEP_NAMES=()
STEP_RESULTS=()
STEP_SECONDS=()
FAILED=0
TESTS_PASSED=0
TESTS_FAILED=0

heading() {
  if [[ -t 1 ]]; then printf '\n\033[1m=== %s ===\033[0m\n' "$*"; else printf '\n=== %s ===\n' "$*"; fi
}

# record NAME RESULT SECONDS
record() {
  STEP_NAMES+=("$1")
  STEP_RESULTS+=("$2")
  STEP_SECONDS+=("$3")
  [[ "$2" == FAIL ]] && FAILED=1
  return 0
}

# step NAME CMD...: runs CMD, records PASS/FAIL and its duration.
step() {
  local name=$1
  shift
  heading "$name"
  echo "+ $*"
  local start=$SECONDS rc=0
  "$@" || rc=$?
  if ((rc == 0)); then
    record "$name" PASS $((SECONDS - start))
  else
    echo "!!! $name failed (exit $rc)" >&2
    record "$name" FAIL $((SECONDS - start))
  fi
  return "$rc"
}

# run_ctest PRESET: ctest with its output kept, to count the tests.
run_ctest() {
  local preset=$1 log="build/$1/ctest.log"
  local rc=0
  ctest --preset "$preset" --no-tests=error 2>&1 | tee "$log" || rc=$?
  # "100% tests passed, 0 tests failed out of 57"
  local line passed failed total
  line=$(grep -E '[0-9]+% tests passed, [0-9]+ tests? failed out of [0-9]+' "$log" | tail -n 1 || true)
  if [[ -n "$line" ]]; then
    failed=$(sed -E 's/.* ([0-9]+) tests? failed out of.*/\1/' <<<"$line")
    total=$(sed -E 's/.*out of ([0-9]+).*/\1/' <<<"$line")
    passed=$((total - failed))
    TESTS_PASSED=$((TESTS_PASSED + passed))
    TESTS_FAILED=$((TESTS_FAILED + failed))
  elif ((rc == 0)); then
    rc=1  # ctest said nothing we understand: do not call it a pass
  fi
  return "$rc"
}

format_check() {
  local files=()
  mapfile -t files < <(find core server tests -type f \( -name '*.h' -o -name '*.cc' \) | sort)
  if ((${#files[@]} == 0)); then
    echo "no C++ sources found"
    return 1
  fi
  echo "$(clang-format --version | head -n 1): checking ${#files[@]} files"
  local out rc=0
  out=$(clang-format --dry-run --Werror "${files[@]}" 2>&1) || rc=$?
  if ((rc != 0)); then
    printf '%s\n' "$out" | head -n 40
    echo "..."
    echo "files that need clang-format (fix: clang-format -i FILE...):"
    grep -oE '^[^ :]+\.(h|cc):[0-9]+:[0-9]+: error' <<<"$out" | cut -d: -f1 | sort -u | sed 's/^/  /'
    return 1
  fi
  echo "all formatted"
}

# fuzz_run: each fuzz target for FUZZ_SECONDS on a scratch corpus; prints
# libFuzzer's final figures and counts one test per target.
fuzz_run() {
  local target bin work rc failed=0 done_line artifact
  for target in "${FUZZ_TARGETS[@]}"; do
    bin=build/fuzz/tests/fuzz/$target
    work=build/fuzz/run/$target
    rm -rf "$work"
    mkdir -p "$work/corpus" "$work/artifacts"
    cp tests/fuzz/corpus/"$target"/* "$work/corpus/"
    rc=0
    "$bin" -max_total_time="$FUZZ_SECONDS" -timeout=10 -print_final_stats=1 \
      -dict=tests/fuzz/wire.dict -artifact_prefix="$work/artifacts/" "$work/corpus" \
      >"$work/fuzz.log" 2>&1 || rc=$?
    # "#81234 DONE cov: 612 ft: 2301 corp: 310/14Kb lim: 4096 exec/s: 2707 rss: 80Mb"
    done_line=$(grep -E '^#[0-9]+[[:space:]]+DONE' "$work/fuzz.log" | tail -n 1 || true)
    printf '%-17s %s s: %s execs, %s exec/s, cov %s, ft %s, corpus %s\n' "$target" \
      "$FUZZ_SECONDS" \
      "$(sed -nE 's/^stat::number_of_executed_units: *([0-9]+).*/\1/p' "$work/fuzz.log")" \
      "$(sed -nE 's/^stat::average_exec_per_sec: *([0-9]+).*/\1/p' "$work/fuzz.log")" \
      "$(sed -nE 's/.* cov: ([0-9]+).*/\1/p' <<<"$done_line")" \
      "$(sed -nE 's/.* ft: ([0-9]+).*/\1/p' <<<"$done_line")" \
      "$(sed -nE 's/.* corp: ([^ ]+).*/\1/p' <<<"$done_line")"
    if ((rc != 0)) || [[ -z "$done_line" ]] || [[ -n "$(ls -A "$work/artifacts")" ]]; then
      echo "!!! $target: libFuzzer exit $rc; log $work/fuzz.log:" >&2
      grep -E 'ERROR|invariant violated|runtime error|SUMMARY|^artifact_prefix|Test unit written' \
        "$work/fuzz.log" | head -n 20 >&2 || true
      for artifact in "$work"/artifacts/*; do
        [[ -e "$artifact" ]] && echo "    replay: $bin $artifact" >&2
      done
      TESTS_FAILED=$((TESTS_FAILED + 1))
      failed=1
    else
      TESTS_PASSED=$((TESTS_PASSED + 1))
    fi
  done
  return "$failed"
}

# script_test CMD...: a test that is a whole program (browser, deploy);
# counts as one test in the final line.
script_test() {
  local rc=0
  "$@" || rc=$?
  if ((rc == 0)); then
    TESTS_PASSED=$((TESTS_PASSED + 1))
  else
    TESTS_FAILED=$((TESTS_FAILED + 1))
  fi
  return "$rc"
}

# arrows_check: the rooms of server/ link only what tests/check_arrows.py's
# table allows (cmake --graphviz on a scratch configure); its self-test first
# proves that the check catches planted wrong arrows.
arrows_check() {
  python3 tests/check_arrows.py --self-test && python3 tests/check_arrows.py
}

# web_lint: ESLint (web/eslint.config.js; installed by npm ci from web/package-lock.json, so it
# runs offline) over the dashboard, its build script and the node tests of tests/web and
# tests/bench.
web_lint() {
  (cd web && npm run --silent lint) && echo "eslint: no problems"
}

bench_smoke() {
  local bin=build/release/tests/bench/servodrift_bench
  if [[ ! -x "$bin" ]]; then
    echo "$bin not built"
    return 1
  fi
  # Only proves that every benchmark runs; the figures mean nothing here.
  # (Google Benchmark 1.7 takes --benchmark_min_time in seconds, no suffix.)
  "$bin" --benchmark_min_time=0.001 --benchmark_repetitions=1
}

# --- the run ----------------------------------------------------------------
TOTAL_START=$SECONDS
heading "dependencies"
# shellcheck source=deploy/lib/ensure-deps.sh
source deploy/lib/ensure-deps.sh
dep_start=$SECONDS
if servodrift_ensure_deps; then
  record "dependencies" PASS $((SECONDS - dep_start))
else
  record "dependencies" FAIL $((SECONDS - dep_start))
  echo "cannot continue without the dependencies" >&2
  exit 1
fi
step "test dependencies" servodrift_ensure_test_deps || true

for preset in "${PRESETS[@]}"; do
  if step "$preset: configure" cmake --preset "$preset"; then
    if step "$preset: build" cmake --build --preset "$preset" --parallel "$JOBS"; then
      step "$preset: ctest" run_ctest "$preset" || true
    else
      record "$preset: ctest" SKIP 0
    fi
  else
    record "$preset: build" SKIP 0
    record "$preset: ctest" SKIP 0
  fi
done

# The dashboard and the deployment, on the release binary: the browser test
# (tests/web, Playwright driving Debian's chromium; screenshots in
# tests/artifacts/web/) and the scripts of tests/deploy (nginx proxy, install,
# the demo).
if step "web: npm ci + build" servodrift_build_web; then
  step "web: eslint" web_lint || true
  step "web: SSE client unit test" script_test node --test tests/web/sse_test.mjs || true
  step "web: holes unit test" script_test node --test tests/web/gaps_test.mjs || true
  step "web: plot data unit test" script_test node --test tests/web/plot_data_test.mjs || true
  step "web: run view data unit test" script_test node --test tests/web/run_prepare_test.mjs || true
  step "web: OpenAPI contract (redocly lint + Ajv on real answers)" script_test node tests/web/openapi_validate.mjs || true
  step "web: notes unit test" script_test node --test tests/web/notes_test.mjs || true
  step "web: early verdict unit test" script_test node --test tests/web/early_verdict_test.mjs || true
  step "web: sign-off unit test" script_test node --test tests/web/signoff_test.mjs || true
  step "web: compare page data unit test" script_test node --test tests/web/compare_test.mjs || true
  step "browser e2e (tests/web)" script_test node tests/web/dashboard_e2e.mjs || true
else
  record "web: eslint" SKIP 0
  record "web: SSE client unit test" SKIP 0
  record "web: holes unit test" SKIP 0
  record "web: plot data unit test" SKIP 0
  record "web: run view data unit test" SKIP 0
  record "web: OpenAPI contract (redocly lint + Ajv on real answers)" SKIP 0
  record "web: notes unit test" SKIP 0
  record "web: early verdict unit test" SKIP 0
  record "web: sign-off unit test" SKIP 0
  record "browser e2e (tests/web)" SKIP 0
fi
for deploy_test in tests/deploy/*_test.sh; do
  [[ -e "$deploy_test" ]] || continue
  name="deploy: $(basename "$deploy_test" .sh)"
  if ((QUICK)) && [[ $deploy_test == */demo_test.sh ]]; then
    record "$name" SKIP 0  # minutes: the demo twice
    continue
  fi
  step "$name" script_test bash "$deploy_test" || true
done

# Fuzzing: only the fuzz targets are built in build/fuzz.
fuzz_step="fuzz: run (${FUZZ_SECONDS} s per target)"
if step "fuzz: configure" cmake --preset fuzz; then
  if step "fuzz: build" cmake --build --preset fuzz --parallel "$JOBS"; then
    step "$fuzz_step" fuzz_run || true
  else
    record "$fuzz_step" SKIP 0
  fi
else
  record "fuzz: build" SKIP 0
  record "$fuzz_step" SKIP 0
fi

step "arrows between rooms" arrows_check || true
step "clang-format" format_check || true

if ((BENCH_SMOKE)); then
  step "benchmark smoke run" bench_smoke || true
else
  record "benchmark smoke run" SKIP 0
fi

if ((BENCH_FULL)); then
  step "full benchmarks (tests/bench/run.sh)" tests/bench/run.sh || true
fi

# --- summary ----------------------------------------------------------------
heading "summary"
for i in "${!STEP_NAMES[@]}"; do
  printf '  %-4s  %-40s %5ss\n' "${STEP_RESULTS[$i]}" "${STEP_NAMES[$i]}" "${STEP_SECONDS[$i]}"
done
printf '  total time %ss (presets: %s)\n' $((SECONDS - TOTAL_START)) "${PRESETS[*]}"
if ((FAILED)); then
  echo "tests/run.sh: FAILED (see the steps marked FAIL above)"
else
  echo "tests/run.sh: all steps passed"
fi
# The plain closing line: ctest test cases over all presets.
echo "tests: ${TESTS_PASSED} passed, ${TESTS_FAILED} failed"
exit "$FAILED"
