#!/usr/bin/env bash
# servodrift: the full benchmarks against the README's speed targets, beside the
# equivalent NumPy/SciPy computation (tests/bench/scipy_baseline.py), then the
# service benchmarks (tests/bench/http_bench.sh).
#
#   tests/bench/run.sh [--strict] [--repeats N] [--service | --no-service]
#                      [-- BENCHMARK_ARGS...]
#
#  1. builds the release preset if needed (servodrift, servodrift_bench,
#     servodrift_ingest_load);
#  2. simulates the paper's 3-day campaign at 10 Hz (2.6 M rows) and 1 Hz into
#     build/bench-data/ (redone when the binary is newer than the data);
#  3. runs servodrift_bench (console, and JSON to build/bench-data/bench.json);
#  4. times `servodrift fit FILE` end to end (median of N runs, default 5);
#  5. runs scipy_baseline.py on the same data;
#  6. prints each servodrift figure beside SciPy's, the speed-up, the targets;
#  7. installs wrk and nginx if missing (deploy/lib/ensure-deps.sh:
#     servodrift_ensure_bench_deps) and runs tests/bench/http_bench.sh against a
#     live `servodrift serve`, with step 3's raw SQLite insert loops as the
#     ingest baselines; skipped with a message when they cannot be installed;
#     then tests/bench/campaign_bench.sh (ack latency of 50 live
#     runs at 10 Hz while scheduled fits run).
# --service: only step 7 (http_bench.sh runs the raw SQLite baselines itself).
# --no-service: skip step 7.
# --strict: exit non-zero when a target is missed (default: report only).
# Run alone on an idle machine: the figures are wall-clock times.
set -euo pipefail

cd "$(dirname "$0")/../.."

STRICT=0
REPEATS=5
SERVICE=both  # both | only | skip
BENCH_ARGS=()
while (($#)); do
  case "$1" in
    --strict) STRICT=1; shift ;;
    --repeats) REPEATS=${2:?--repeats needs a value}; shift 2 ;;
    --service) SERVICE=only; shift ;;
    --no-service) SERVICE=skip; shift ;;
    --) shift; BENCH_ARGS=("$@"); break ;;
    -h | --help) awk 'NR > 1 && /^#/ { if ($0 !~ /shellcheck/) { sub(/^# ?/, ""); print }; next } NR > 1 { exit }' "$0"; exit 0 ;;
    *) echo "tests/bench/run.sh: unknown option '$1'" >&2; exit 1 ;;
  esac
done

PY=/usr/bin/python3
JOBS=${SERVODRIFT_JOBS:-2}
# SERVODRIFT_BUILD_DIR: an already configured build tree to use instead of
# the release preset's (for experiments; it should be a Release build).
BUILD=${SERVODRIFT_BUILD_DIR:-build/release}
BIN=$BUILD/servodrift
BENCH_BIN=$BUILD/tests/bench/servodrift_bench
DATA=build/bench-data
CSV10=$DATA/paper-3d-10hz.csv
CSV1=$DATA/paper-3d-1hz.csv

heading() {
  if [[ -t 1 ]]; then printf '\n\033[1m=== %s ===\033[0m\n' "$*"; else printf '\n=== %s ===\n' "$*"; fi
}

STRICT_ARG=()
if ((STRICT)); then STRICT_ARG=(--strict); fi

heading "build (release)"
TARGETS=(servodrift servodrift_bench servodrift_ingest_load)
if [[ -n ${SERVODRIFT_BUILD_DIR:-} ]]; then
  cmake --build "$BUILD" --target "${TARGETS[@]}" --parallel "$JOBS"
else
  [[ -f $BUILD/build.ninja ]] || cmake --preset release
  cmake --build --preset release --target "${TARGETS[@]}" --parallel "$JOBS"
fi

# service_bench [HTTP_BENCH_ARGS...]: step 7; returns http_bench.sh's status.
service_bench() {
  # shellcheck source=deploy/lib/ensure-deps.sh
  source deploy/lib/ensure-deps.sh
  heading "benchmark packages (wrk, nginx)"
  if ! servodrift_ensure_bench_deps; then
    [[ $SERVICE == only ]] && return 1
    echo "service benchmarks skipped: wrk/nginx missing (run tests/bench/run.sh --service as root)"
    return 0
  fi
  local status=0
  SERVODRIFT_BUILD_DIR=$BUILD tests/bench/http_bench.sh "${STRICT_ARG[@]}" "$@" || status=$?
  heading "campaign benchmark"
  SERVODRIFT_BUILD_DIR=$BUILD tests/bench/campaign_bench.sh "${STRICT_ARG[@]}" || status=$?
  return "$status"
}

if [[ $SERVICE == only ]]; then
  service_bench
  exit
fi

heading "data"
mkdir -p "$DATA"
# make_data FILE RATE_HZ
make_data() {
  if [[ -s $1 && $1 -nt $BIN ]]; then
    echo "$1: up to date"
    return
  fi
  echo "simulating $1 (3 days at $2 Hz)"
  "$BIN" simulate --preset paper --seed 1 --days 3 --rate-hz "$2" --out "$1.tmp"
  mv "$1.tmp" "$1"
}
make_data "$CSV10" 10
make_data "$CSV1" 1
for f in "$CSV10" "$CSV1"; do
  echo "$f: $(($(wc -l <"$f") - 1)) rows, $(du -h "$f" | cut -f1)"
done

heading "servodrift_bench (Google Benchmark)"
"$BENCH_BIN" --benchmark_out="$DATA/bench.json" --benchmark_out_format=json \
  --benchmark_counters_tabular=true "${BENCH_ARGS[@]}"

heading "servodrift fit FILE, end to end (median of $REPEATS)"
# median: the median of the numbers on stdin.
median() { sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
# time_fit FILE: prints "WALL_S CPU_S", the medians of REPEATS runs.
time_fit() {
  local i walls=() cpus=() real user sys TIMEFORMAT='%R %U %S'
  for ((i = 0; i < REPEATS; i++)); do
    if ! { time "$BIN" fit "$1" >"$DATA/fit.json" 2>"$DATA/fit.err"; } 2>"$DATA/time.txt"; then
      echo "servodrift fit $1 failed:" >&2
      cat "$DATA/fit.err" >&2
      return 1
    fi
    read -r real user sys <"$DATA/time.txt"
    walls+=("$real")
    cpus+=("$(awk -v u="$user" -v s="$sys" 'BEGIN {printf "%.3f", u + s}')")
  done
  echo "  $1: wall ${walls[*]} s; cpu ${cpus[*]} s" >&2
  echo "$(printf '%s\n' "${walls[@]}" | median) $(printf '%s\n' "${cpus[@]}" | median)"
}
FIT10=$(time_fit "$CSV10")
FIT1=$(time_fit "$CSV1")
echo "median wall, cpu (s): 10 Hz $FIT10; 1 Hz $FIT1"

heading "NumPy/SciPy baseline"
$PY tests/bench/scipy_baseline.py --csv "$CSV10" --csv "$CSV1" --repeats "$REPEATS" |
  tee "$DATA/scipy.jsonl"

heading "comparison"
STATUS=0
FIT10=$FIT10 FIT1=$FIT1 CSV10=$CSV10 CSV1=$CSV1 STRICT=$STRICT $PY - "$DATA" <<'PYEOF' || STATUS=$?
import json, os, sys

data = sys.argv[1]
bench = json.load(open(os.path.join(data, "bench.json")))
ctx = bench.get("context", {})

def cpp(name):
    """(wall s, cpu s) per iteration of a benchmark; its median aggregate if any."""
    rows = [b for b in bench["benchmarks"] if b.get("run_name", b["name"]) == name]
    med = [b for b in rows if b.get("aggregate_name") == "median"]
    row = (med or [b for b in rows if b.get("run_type") != "aggregate"] or [None])[0]
    if row is None or row.get("error_occurred"):
        return None
    scale = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}[row.get("time_unit", "ns")]
    return row["real_time"] * scale, row["cpu_time"] * scale

scipy = {}
for line in open(os.path.join(data, "scipy.jsonl")):
    o = json.loads(line)
    scipy[o["bench"] + ("@" + o["file"] if "file" in o else "")] = o

def sp(key):
    o = scipy.get(key)
    return (o["median_s"], o["cpu_median_s"]) if o else None

def cli(var):
    wall, cpu = os.environ[var].split()
    return float(wall), float(cpu)

csv10, csv1 = os.environ["CSV10"], os.environ["CSV1"]
rows = [
    # label, servodrift, NumPy/SciPy, time target (s), does the ≥ 20× goal apply
    ("refined fit, 24 h @ 1 Hz", cpp("BM_FitRefined24h_1Hz"), sp("scipy_refined_fit_24h_1hz"), 0.010, True),
    ("refined fit, 24 h @ 10 Hz", cpp("BM_FitRefined24h_10Hz"), sp("scipy_refined_fit_24h_10hz"), 0.100, True),
    ("paper fit, 24 h @ 1 Hz", cpp("BM_FitPaper24h_1Hz"), None, None, False),
    ("CSV parse, 3 d @ 10 Hz (2.6 M rows)", cpp("BM_ParseSamplesCsv3d_10Hz"), sp("numpy_csv_load@" + csv10), None, False),
    ("campaign, no I/O, 3 d @ 10 Hz", cpp("BM_Campaign3d_10Hz"), None, None, False),
    ("campaign, no I/O, 3 d @ 1 Hz", cpp("BM_Campaign3d_1Hz"), None, None, False),
    ("servodrift fit FILE, 3 d @ 10 Hz", cli("FIT10"), sp("scipy_fit_file@" + csv10), 1.5, True),
    ("servodrift fit FILE, 3 d @ 1 Hz", cli("FIT1"), sp("scipy_fit_file@" + csv1), 0.150, False),
]

def fmt(s):
    if s is None:
        return "—"
    return f"{s * 1e3:.2f} ms" if s < 1 else f"{s:.3f} s"

def fmt_target(s):
    return "—" if s is None else (f"≤ {s * 1e3:g} ms" if s < 1 else f"≤ {s:g} s")

yn = lambda b: "—" if b is None else ("yes" if b else "NO")

def table(which, title):
    """which: 0 wall-clock, 1 CPU time. Returns the missed targets."""
    missed = []
    w = 36
    print(title)
    print(f"  {'benchmark':<{w}} {'servodrift':>10} {'NumPy/SciPy':>11} {'speed-up':>8}  {'target':>9} {'met':>3}  {'≥20×':>4}")
    print("  " + "-" * (w + 55))
    for label, s, p, target, goal in rows:
        s1 = s[which] if s else None
        p1 = p[which] if p else None
        ratio = p1 / s1 if (s1 and p1) else None
        t_ok = None if (target is None or s1 is None) else s1 <= target
        r_ok = None if (ratio is None or not goal) else ratio >= 20
        if t_ok is False:
            missed.append(f"{label}: {fmt(s1)} > {fmt_target(target)[2:]}")
        if r_ok is False:
            missed.append(f"{label}: only {ratio:.1f}× faster than NumPy/SciPy")
        print(f"  {label:<{w}} {fmt(s1):>10} {fmt(p1):>11} {('%.1f×' % ratio) if ratio else '—':>8}  "
              f"{fmt_target(target):>9} {yn(t_ok):>3}  {yn(r_ok):>4}")
    return missed

missed = table(0, "Wall-clock time (the targets' measure):")
print()
table(1, "CPU time (this process; fairer when the machine is busy):")
print()
load = ctx.get("load_avg", [0])[0]
ncpu = ctx.get("num_cpus", 1)
print(f"machine: {ncpu} CPUs @ {ctx.get('mhz_per_cpu', '?')} MHz, load average {load:.2f} "
      "when the benchmarks started.")
if load > 0.5 * ncpu:
    print("WARNING: the machine was busy; wall-clock figures are inflated, see the CPU-time table.")
print("servodrift runs on one core; NumPy/SciPy on the installed BLAS/LAPACK (Debian's reference")
print("BLAS: one core). The ≥ 20× goal applies to the fits and to `servodrift fit` at 10 Hz. The")
print("SciPy fit-file times exclude interpreter start-up and imports; servodrift's include process")
print("start-up, and it does more (standard errors, drift coefficients, Allan deviation, verdict).")
for o in scipy.values():
    if o["bench"] == "scipy_fit_file":
        print(f"SciPy's day-3 residual std on {os.path.basename(o['file'])}: "
              f"{o['residual_std_arcsec'][0]:.2f}\" / {o['residual_std_arcsec'][1]:.2f}\"")
if missed:
    print("\nmissed (wall-clock):\n  " + "\n  ".join(missed))
    sys.exit(1 if os.environ.get("STRICT") == "1" else 0)
print("\nall targets met")
PYEOF

if [[ $SERVICE == both ]]; then
  service_bench --baselines "$DATA/bench.json" || STATUS=$?
fi
exit "$STATUS"
